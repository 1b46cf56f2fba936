"""Content digests: equal for equal data however the shards were written, and naming the
array a changed value is in."""

import h5py
from conftest import run_config

from drinsgen.io.digest import differences, digests
from drinsgen.pipeline import run_shard

SMALL = ("duration_h=0.1", "faults=paper_mc", "faults.onset_window_h=[0.03,0.06]", "store.every_s=30")


def test_digest_depends_on_the_values_only(tmp_path):
    a = run_shard(run_config(*SMALL, "n_trajectories=5", "batch_size=5", "threads=1",
                             output_dir=str(tmp_path / "a"))).path
    b = run_shard(run_config(*SMALL, "n_trajectories=5", "batch_size=2", "threads=2",
                             output_dir=str(tmp_path / "b"))).path
    da, db = digests([str(tmp_path / "a")]), digests([str(tmp_path / "b")])
    # the files differ (creation time, timings, batch size in the stored config) ...
    assert open(a, "rb").read() != open(b, "rb").read()
    # ... the data do not
    rename = lambda d: {k.split("/", 1)[1]: v for k, v in d.items()}  # noqa: E731
    assert rename(da) == rename(db)
    assert {"labels/fault_sensor", "verdicts/alarm", "estimates/theta", "diagnosis/d"} <= set(
        next(iter(da.values())))
    with h5py.File(b, "r+") as f:
        f["estimates/theta"][2, 3, 4] = f["estimates/theta"][2, 3, 4] * 1.5 + 1.0  # any change
    changed = rename(digests([str(tmp_path / "b")]))
    assert differences(rename(da), changed) == ["shard-00000.h5: estimates/theta"]
