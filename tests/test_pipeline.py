"""End to end: a short fault scenario is detected, isolated and declared on time."""

import h5py
import numpy as np

from drinsgen.io.definitions import SENSOR_NAMES
from drinsgen.pipeline import run_shard


def test_short_fault_scenario_end_to_end(make_run_config):
    rc = make_run_config("faults=cases", "duration_h=1.2",
                         "faults.cases=[{sensor:acc1_y,magnitude:2000,onset_s:2400},"
                         "{sensor:gyro2_z,magnitude:0.3,onset_s:2400}]",
                         "n_trajectories=2", "store.every_s=1")
    result = run_shard(rc)
    assert result.n_faults == 2 and result.n_correct == 2
    with h5py.File(result.path, "r") as f:
        d = f["diagnosis/d"][...]
        t = f["time_s"][...]
        v_time = f["verdicts/time_s"][...]
        v_sensor = f["verdicts/sensor"][...]
        assert list(v_sensor) == [SENSOR_NAMES.index("acc1_y"), SENSOR_NAMES.index("gyro2_z")]
        for b in range(2):
            # some sensor's d crossed the threshold exactly M = 160 s before the declared time
            # and stayed above it through the confirmation window
            k = int(np.nonzero(t == v_time[b])[0][0])
            above = d[b] > np.float32(100.0)
            confirming = above[k - 160:k + 1].all(0) & ~above[k - 161]
            assert confirming.any()
        delay = v_time - 2400.0
        assert 160 < delay[0] < 600 and 160 < delay[1] < 1200
