"""The nominal ship motion: sampling in blocks is exact; a repeat of the same times is
served from the recent results with the bits of a fresh computation."""

from dataclasses import replace

import torch

from drinsgen.model import trajectory
from drinsgen.model.trajectory import ShipMotion, sample_blocks

CRUISE = ShipMotion(kind="cruise", heading_deg=30.0, speed_mps=10.0, roll_amplitude_deg=5.0,
                    pitch_amplitude_deg=2.0, yaw_amplitude_deg=1.0)


def test_a_long_grid_is_sampled_in_blocks_with_the_bits_of_one_pass(one_thread, monkeypatch):
    """``sample`` evaluates a long grid in blocks (for the cache); every quantity depends on
    its own time only, so the blocks give the bits of a single pass over the whole grid."""
    monkeypatch.setattr(trajectory, "RECENT_SAMPLES", 0)  # both passes computed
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


def test_a_repeat_of_the_same_times_is_not_computed_again_and_has_the_same_bits(monkeypatch):
    """The times of a chunk's step means are sampled by the nominal model and again for
    each system's sensor inputs: the repeat is looked up (one rhumb line for three calls),
    equal bit for bit to a computation from scratch; other times, or another motion at the
    same times, are computed."""
    computed = []
    rhumb = trajectory.rhumb_line
    monkeypatch.setattr(trajectory, "rhumb_line", lambda *a: computed.append(1) or rhumb(*a))
    t = torch.arange(1200, dtype=torch.float64) * 0.25 + 7200.125
    first = CRUISE.sample(t)
    first.pop("lat")  # the caller's dict is its own
    first["v"].zero_()  # and so are its tensors: a later repeat is unchanged
    again, third = CRUISE.sample(t.clone()), CRUISE.sample(t.clone())
    assert len(computed) == 1 and "lat" in again
    later = CRUISE.sample(t + 0.25)
    other = replace(CRUISE, heading_deg=31.0).sample(t)
    assert len(computed) == 3
    monkeypatch.setattr(trajectory, "RECENT_SAMPLES", 0)
    fresh, fresh_later = CRUISE.sample(t), CRUISE.sample(t + 0.25)
    assert len(computed) == 5
    for name, v in fresh.items():
        assert torch.equal(again[name], v) and torch.equal(third[name], v), name
        assert torch.equal(later[name], fresh_later[name]), name
    assert not torch.equal(other["lon"], fresh["lon"])


def test_the_navigation_state_alone_has_the_bits_of_the_full_sample(one_thread, monkeypatch):
    """``navigation`` (what A is formed from) gives ``sample``'s position, velocity and
    specific force bit for bit, on a cruise with sway and moored, in one block and in several;
    and no attitude."""
    monkeypatch.setattr(trajectory, "RECENT_SAMPLES", 0)
    t = torch.arange(40000, dtype=torch.float64) * 0.25 + 1800.125
    for motion in (CRUISE, ShipMotion()):
        full, nav = motion.sample(t), motion.navigation(t)
        assert set(nav) == {"lat", "lon", "h", "v", "f"}
        for k, v in nav.items():
            assert torch.equal(v.view(torch.int64), full[k].view(torch.int64)), k
        short = motion.navigation(t[:300])
        assert all(torch.equal(short[k].view(torch.int64), nav[k][:300].view(torch.int64)) for k in nav)
