"""The nominal ship motion: sampling in blocks is exact."""

import torch

from drinsgen.model import trajectory
from drinsgen.model.trajectory import ShipMotion, sample_blocks

CRUISE = ShipMotion(kind="cruise", heading_deg=30.0, speed_mps=10.0, roll_amplitude_deg=5.0,
                    pitch_amplitude_deg=2.0, yaw_amplitude_deg=1.0)


def test_a_long_grid_is_sampled_in_blocks_with_the_bits_of_one_pass(one_thread, monkeypatch):
    """``sample`` evaluates a long grid in blocks (for the cache); every quantity depends on
    its own time only, so the blocks give the bits of a single pass over the whole grid."""
    size = sample_blocks(1)[0].stop
    t = torch.arange(3 * size + 17, dtype=torch.float64) * 0.02 + 3600.0
    blocks = sample_blocks(t.shape[0])
    assert len(blocks) == 4 and blocks[-1] == slice(3 * size, 4 * size)
    blocked = CRUISE.sample(t)
    monkeypatch.setattr(trajectory, "SAMPLES_PER_THREAD", 10 ** 9)
    assert len(sample_blocks(t.shape[0])) == 1
    whole = CRUISE.sample(t)
    for name, v in whole.items():
        assert torch.equal(blocked[name], v), name
    assert whole["lat"].shape == t.shape and whole["c_bn"].shape == (t.shape[0], 3, 3)
    assert bool((whole["lat"].diff() > 0).all())  # the course heads north-east: L grows
