"""The GLR detector in the generating pass, on a generated dataset: it names the faulty
sensor of large gyro and accelerometer steps and stays quiet without a fault."""

import h5py
import numpy as np
import pytest

from drinsgen.detection import GlrDetector, make_detector
from drinsgen.detection.base import DetectorMeta
from drinsgen.detection.settings import DetectionSettings
from drinsgen.pipeline import run_shard


def test_glr_detects_and_isolates_large_steps_and_is_quiet_without_a_fault(make_run_config):
    # the paper's design (0.1-0.3 °/h, 1000-3000 µg) with onsets after the filter has settled
    rc = make_run_config("faults=paper_mc", "faults.onset_window_h=[0.5,0.6]", "duration_h=1.0",
                         "faults.fault_fraction=0.7", "n_trajectories=24", "detectors=[glr]",
                         "filter.normalisation=[1,1,1,1,1,1,1,1,1]")
    path = run_shard(rc).path
    with h5py.File(path, "r") as f:
        g, sensor = f["detectors/glr"], f["labels/fault_sensor"][...]
        onset = f["labels/fault_time_s"][...]
        faulty = sensor >= 0
        assert 4 <= (~faulty).sum() and faulty.sum() >= 12  # both kinds of run are there
        assert g["n_alarms_pre_onset"][...].sum() == 0  # no false alarm in any run
        assert not g["alarm"][...][~faulty].any()
        assert g["alarm"][...][faulty].all()
        delay = (g["time_s"][...] - onset)[faulty]
        assert (delay > 0).all() and (delay < 600).all()
        right = g["sensor"][...][faulty] == sensor[faulty]
        gyro = sensor[faulty] < 6
        assert right[gyro].mean() >= 0.8 and right[~gyro].mean() >= 0.8
        assert "Willsky" in g.attrs["description"]
    # over the stored dataset it is refused with one line: Φ and γ at every step are not stored
    from drinsgen.detection.offline import make_offline_detector
    from drinsgen.estimation.diagnosis import DiagnosisSettings
    from drinsgen.io.data import open_dataset
    with pytest.raises(ValueError, match="generating pass"):
        make_offline_detector("glr", open_dataset(path), DetectionSettings(), DiagnosisSettings())


def test_glr_refuses_to_run_without_the_filters_model():
    det = make_detector("glr", DetectionSettings(), None)
    assert isinstance(det, GlrDetector)
    with pytest.raises(ValueError, match="generating pass"):
        det.reset(DetectorMeta(4, 1.0, np.ones(12)))


@pytest.mark.parametrize("override, field", [("detection.glr.window_s=0.5", "window_s"),
                                             ("detection.glr.onset_step_s=7200", "onset_step_s"),
                                             ("detection.glr.false_alarm_per_h=0", "false_alarm_per_h"),
                                             ("detection.glr.isolation_lag_s=-1", "isolation_lag_s")])
def test_bad_glr_settings_are_refused_by_name(override, field):
    from conftest import run_config
    with pytest.raises(ValueError, match=f"detection.glr.{field}"):
        run_config("detectors=[glr]", override)


def test_the_compiled_glr_in_the_pass_decides_as_the_eager_one(make_run_config):
    """backend=compiled (the GLR's kernels, and the compiled filter and truth) against
    backend=torch (every eager reference) on the same runs: the same alarms, times and
    sensors, and the statistic's interval maxima to rounding."""
    import os

    from drinsgen.io.definitions import SENSOR_NAMES

    args = ("faults=cases", "faults.cases=[{sensor:acc2_x,magnitude:1500,onset_s:500},"
            "{sensor:gyro1_y,magnitude:0.3,onset_s:500}]", "duration_h=0.4", "n_trajectories=2",
            "detectors=[glr]", "filter=kf", "store.every_s=10")
    records = []
    for backend in ("compiled", "torch"):
        path = run_shard(make_run_config(*args, f"backend={backend}")).path
        with h5py.File(path, "r") as f:
            g = f["detectors/glr"]
            records.append({k: g[k][...] for k in ("alarm", "sensor", "time_s", "statistic_max")})
        os.remove(path)  # the next backend writes the same shard (the backend is not data)
    a, b = records
    assert a["alarm"].all() and list(a["sensor"]) == [SENSOR_NAMES.index("acc2_x"),
                                                      SENSOR_NAMES.index("gyro1_y")]
    for k in ("alarm", "sensor", "time_s"):
        assert np.array_equal(a[k], b[k]), k
    np.testing.assert_allclose(a["statistic_max"], b["statistic_max"], rtol=1e-6)
