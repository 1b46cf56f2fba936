"""The nominal ship motion: sampling in blocks is exact."""

import torch

from drinsgen.model.trajectory import ShipMotion, sample_blocks

CRUISE = ShipMotion(kind="cruise", heading_deg=30.0, speed_mps=10.0, roll_amplitude_deg=5.0,
                    pitch_amplitude_deg=2.0, yaw_amplitude_deg=1.0)


def test_a_long_grid_is_sampled_in_blocks_with_the_bits_of_each_sample_alone():
    """``sample`` evaluates a long grid in blocks (for the cache); every quantity depends on
    its own time only, so a sample's bits are those it has when asked for alone, wherever
    it falls (first, last, either side of a block's edge)."""
    size = sample_blocks(1)[0].stop
    t = torch.arange(3 * size + 17, dtype=torch.float64) * 0.02 + 3600.0
    blocks = sample_blocks(t.shape[0])
    assert len(blocks) == 4 and blocks[-1] == slice(3 * size, 4 * size)
    whole = CRUISE.sample(t)
    for k in (0, size - 1, size, 2 * size + 5, t.shape[0] - 1):
        alone = CRUISE.sample(t[k:k + 1])
        for name, v in whole.items():
            assert torch.equal(v[k:k + 1], alone[name]), (name, k)
    assert whole["lat"].shape == t.shape and whole["C_bn"].shape == (t.shape[0], 3, 3)
    assert bool((whole["lat"].diff() > 0).all())  # the course heads north-east: L grows
