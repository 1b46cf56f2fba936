import math

import pytest
import torch

from drinsgen.model.rotation import RotationScheme

SIXTEEN = "Z+ X- Z+ X- X- Z+ X- Z+ Z- X+ Z- X+ X+ Z- X+ Z-".split()


def scheme(seq=SIXTEEN):
    return RotationScheme.from_table("t", seq, 10.0, 60.0)


def test_sixteen_position_timing():
    s = scheme()
    assert s.position_durations_s == [78.0] * 16
    assert s.cycle_s == 1248.0


def test_cycle_returns_the_imu_to_its_start_orientation():
    s = scheme()
    c = s.imu_to_body(torch.tensor([0.0, 1248.0, 2 * 1248.0, 5 * 1248.0], dtype=torch.float64))
    assert torch.allclose(c, torch.eye(3, dtype=torch.float64).expand(4, 3, 3), atol=1e-12)
    # and it really moves in between
    mid = s.imu_to_body(torch.tensor([100.0], dtype=torch.float64))
    assert not torch.allclose(mid, torch.eye(3, dtype=torch.float64))


def test_time_average_of_c_sb_over_a_cycle_vanishes():
    t = torch.arange(0.0, 1248.0, 0.01, dtype=torch.float64) + 0.005
    mean = scheme().imu_to_body(t).mean(0)
    assert mean.abs().max() < 1e-3


def test_single_axis_leaves_the_rotation_axis_unmodulated():
    s = RotationScheme.from_table("single", ["Z+", "Z+", "Z-", "Z-"], 10.0, 60.0)
    t = torch.arange(0.0, s.cycle_s, 0.01, dtype=torch.float64) + 0.005
    mean = s.imu_to_body(t).mean(0)
    assert mean[:2, :2].abs().max() < 1e-3
    assert abs(float(mean[2, 2]) - 1.0) < 1e-12


def test_flip_is_at_the_configured_rate_then_stops():
    s = scheme()
    outer, inner = s.encoder_angles(torch.tensor([9.0, 18.0, 50.0, 78.0 + 9.0], dtype=torch.float64))
    assert torch.allclose(inner[:3], torch.tensor([math.pi / 2, math.pi, math.pi], dtype=torch.float64))
    assert abs(float(outer[3]) + math.pi / 2) < 1e-12  # X- half way


def test_before_start_the_imu_rests_at_zero():
    outer, inner = scheme().encoder_angles(torch.tensor([-50.0], dtype=torch.float64))
    assert float(outer) == 0.0 and float(inner) == 0.0


def test_no_rotation_is_identity():
    s = RotationScheme.from_table("none", [], 10.0, 60.0)
    c = s.imu_to_body(torch.tensor([0.0, 1e5], dtype=torch.float64))
    assert torch.equal(c, torch.eye(3, dtype=torch.float64).expand(2, 3, 3))


@pytest.mark.parametrize("seq,match", [(["Q+"], r"rotation.sequence\[0\]"), (["Y+"], "not a gimbal axis")])
def test_bad_tables_name_the_entry(seq, match):
    with pytest.raises(ValueError, match=match):
        scheme(seq)
