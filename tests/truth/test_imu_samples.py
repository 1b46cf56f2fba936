"""The ideal IMU samples: their rates and forces in blocks are exact."""

import torch
from conftest import run_config

from drinsgen.model import trajectory
from drinsgen.truth.imu_samples import rates_and_forces


def test_rates_and_forces_in_blocks_have_the_bits_of_one_pass(one_thread, monkeypatch):
    """System 2's rates and forces on the swaying cruise over 3½ blocks of sample times:
    the same bits in blocks as in one pass over the grid."""
    sc = run_config("trajectory=cruise", "duration_h=1", "faults=none").scenario
    size = trajectory.sample_blocks(1)[0].stop
    t = torch.arange(3 * size + size // 2, dtype=torch.float64) / 150.0 + 100.0
    mounting = torch.eye(3, dtype=torch.float64)
    blocked = rates_and_forces(sc.motion, sc.rotation, 120.0, mounting, t)
    monkeypatch.setattr(trajectory, "SAMPLES_PER_THREAD", 10 ** 9)
    whole = rates_and_forces(sc.motion, sc.rotation, 120.0, mounting, t)
    for a, b in zip(blocked, whole):
        assert a.shape == (t.shape[0], 3) and torch.equal(a, b)
    # the sway turns about the IMU, the course is straight: |f| is gravity's 9.79 m/s²
    assert abs(float(torch.linalg.vector_norm(whole[1], dim=-1).mean()) - 9.79) < 0.01
