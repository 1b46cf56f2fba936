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


def test_the_reference_point_senses_the_motions_specific_force(one_thread):
    """At the reference point the IMU's f^s is :meth:`ShipMotion.sample`'s own f^n rotated
    into the IMU axes, bit for bit (the motion computes it without the IMU's kernel), and
    its ω_is^s minus the gimbal rate, in body axes, is ω_nb^b plus Earth's and the transport
    rate to rounding."""
    from drinsgen.model import earth
    from drinsgen.model.batched import matmul, matvec
    sc = run_config("trajectory=cruise", "duration_h=1", "faults=none").scenario
    t = torch.linspace(100.0, 700.0, 4001, dtype=torch.float64)
    mounting = torch.eye(3, dtype=torch.float64)
    w, f = rates_and_forces(sc.motion, sc.rotation, 120.0, mounting, t)
    nav = sc.motion.sample(t)
    c_sb = matmul(mounting, sc.rotation.imu_to_body(t - 120.0))
    c_ns = matmul(nav["c_bn"], c_sb).transpose(-1, -2)
    assert torch.equal(f, matvec(c_ns, nav["f"]))
    w_ib_b = matvec(c_sb, w - sc.rotation.rate_in_imu(t - 120.0))
    w_in_b = matvec(nav["c_bn"].transpose(-1, -2),
                    earth.earth_rate_enu(nav["lat"]) + earth.transport_rate_enu(nav["lat"], nav["h"], nav["v"]))
    torch.testing.assert_close(w_ib_b, nav["w_nb_b"] + w_in_b, rtol=0, atol=1e-15)


def test_a_vanishing_lever_arm_gives_the_reference_points_samples(one_thread):
    """The lever-arm point (its own L, h, v, v̇ and frame rotation θ̇, from numerical
    derivatives of its position) at 1 nm from the reference point senses what the
    reference point does, to the rounding of v̇, a second difference of positions in rad
    (5·10⁻⁷ m/s² measured, 0.05 µg); a zero lever arm is the reference point itself, bit
    for bit."""
    sc = run_config("trajectory=cruise", "duration_h=1", "faults=none").scenario
    t = torch.linspace(100.0, 700.0, 601, dtype=torch.float64)
    mounting = torch.eye(3, dtype=torch.float64)
    w, f = rates_and_forces(sc.motion, sc.rotation, 120.0, mounting, t)
    w0, f0 = rates_and_forces(sc.motion, sc.rotation, 120.0, mounting, t, torch.zeros(3, dtype=torch.float64))
    assert torch.equal(w, w0) and torch.equal(f, f0)
    w1, f1 = rates_and_forces(sc.motion, sc.rotation, 120.0, mounting, t,
                              torch.tensor([1e-9, -1e-9, 1e-9], dtype=torch.float64))
    torch.testing.assert_close(w1, w, rtol=0, atol=1e-13)
    torch.testing.assert_close(f1, f, rtol=0, atol=2e-6)
    # and a lever arm of metres is felt: the sway's lever-arm accelerations are mm/s² or more
    w2, f2 = rates_and_forces(sc.motion, sc.rotation, 120.0, mounting, t,
                              torch.tensor([5.0, 20.0, -3.0], dtype=torch.float64))
    assert float((f2 - f).abs().max()) > 1e-3
