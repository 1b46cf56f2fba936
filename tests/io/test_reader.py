"""The reader serves every stored series at its own rate: the raw observations z on their own
time axis (every store.z_every_s), beside the filter's series (every store.every_s), and the
noise σ of z that the filter assumes."""

import h5py
import numpy as np
import pytest

from drinsgen.io.data import TIME_AXES, WindowDataset, observation_sigma, open_dataset
from drinsgen.model.nominal import NominalModel
from drinsgen.pipeline import run_shard

#: Λ² given, so that the fixture skips the calibration run
NORMALISATION = "filter.normalisation=[0.245,0.243,0.247,0.0376,0.0376,1.59,1.26,0.996,0.997]"
#: z every filter step, the series every minute: two time axes; a latitude and a position σ
#: of their own, so that σ is not the defaults'
DESIGN = ("duration_h=0.5", "n_trajectories=3", "faults=none", "store.every_s=60", "store.z_every_s=1",
          "trajectory.latitude_deg=45", "observation.position_m=3", NORMALISATION)


@pytest.fixture(scope="module")
def two_axes(tmp_path_factory):
    from conftest import run_config
    out = tmp_path_factory.mktemp("two-axes")
    for shard in (0, 1):
        rc = run_config(*DESIGN, f"shard={shard}", output_dir=str(out))
        run_shard(rc)
    return open_dataset(str(out)), rc


def _stored(ds, name):
    parts = []
    for p in ds.paths:
        with h5py.File(p) as f:
            parts.append(f[name][...])
    return np.concatenate(parts) if parts[0].ndim > 1 else parts[0]


def test_series_serves_z_on_its_own_axis(two_axes):
    ds, _ = two_axes
    z = ds.series("observations/z")
    t_z = ds.times("observations/z")
    assert z.shape == (6, 1800, 9) and t_z.shape == (1800,)
    assert ds.time_s.shape == (30,) and ds.series("residuals").shape == (6, 30, 9)
    np.testing.assert_array_equal(z, _stored(ds, "observations/z"))
    np.testing.assert_array_equal(t_z, _stored(ds, "observations/time_s"))
    np.testing.assert_array_equal(ds.series("observations/z", runs=[4, 1]), z[[4, 1]])
    assert np.all(np.isfinite(z)) and np.any(z != 0)


def test_iter_chunks_streams_z_with_its_axis(two_axes):
    ds, _ = two_axes
    z, t_z = ds.series("observations/z"), ds.times("observations/z")
    seen = np.full_like(z, np.nan)
    blocks = list(ds.iter_chunks(["observations/z"], batch=4, samples=700))  # straddling the shards
    assert len(blocks) == 2 * 3
    for b in blocks:
        assert b.time_axis == "observations/time_s"
        np.testing.assert_array_equal(b.time_s, t_z[b.start:b.start + len(b.time_s)])
        seen[b.runs, b.start:b.start + len(b.time_s)] = b.arrays["observations/z"]
    np.testing.assert_array_equal(seen, z)
    (b,) = list(ds.iter_chunks(["residuals", "innovation/nis"], batch=8, samples=100))
    assert b.time_axis == "time_s" and len(b.time_s) == 30


def test_iter_chunks_refuses_two_axes_in_one_call(two_axes):
    ds, _ = two_axes
    with pytest.raises(ValueError, match=r"residuals on /time_s \(30 samples\) and observations/z on "
                                         r"/observations/time_s \(1800 samples\): different time axes"):
        next(ds.iter_chunks(["residuals", "observations/z"]))
    with pytest.raises(KeyError, match="not a stored series; allowed: residuals"):
        ds.series("observations/zz")


def test_trajectories_carry_z_and_both_axes(two_axes):
    ds, _ = two_axes
    runs = list(ds.trajectories())
    assert [r["run"] for r in runs] == list(range(6))
    z = ds.series("observations/z")
    for r in runs:
        np.testing.assert_array_equal(r["observations/z"], z[r["run"]])
        assert r["observations/time_s"].shape == (1800,) and r["time_s"].shape == (30,)
        assert r["residuals"].shape == (30, 9)
    assert set(TIME_AXES) <= set(runs[0]) | {"truth/x"}  # every series but the truth (not stored)


def test_observation_sigma_is_the_filters(two_axes):
    ds, rc = two_axes
    want = NominalModel(rc.scenario).obs_sigma_si.numpy()
    np.testing.assert_allclose(ds.observation_sigma, want, rtol=1e-12)
    np.testing.assert_allclose(observation_sigma(ds.config), want, rtol=1e-12)
    # the latitude σ is the configured 3 m over the meridian radius at 45°, not the default's
    assert ds.observation_sigma[5] == pytest.approx(3 / 6.367e6, rel=2e-3)
    np.testing.assert_array_equal(WindowDataset(ds, window_s=600).scale["observations/z"], want)
