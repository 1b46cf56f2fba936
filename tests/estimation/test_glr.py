"""The GLR jump test (drinsgen.estimation.glr) on a hand-built linear system with a Kalman
filter run by the test itself: two observed integrators driven by three random-constant
biases through a rotating coupling (a small analogue of a rotating INS), so that each
bias has its own signature in the innovations."""

import math

import numpy as np
import pytest
import torch
from scipy import stats

from drinsgen.estimation.glr import COMPILED, REFERENCE, JumpGlr, chi2_threshold

DT = 1.0
OMEGA = 2 * math.pi / 120.0  # the coupling turns once every 120 steps
S_STATES, M_OBS, P_DIR = 5, 2, 3
Q = torch.tensor([1e-4, 1e-4, 1e-8, 1e-8, 1e-8], dtype=torch.float64)  # per-step variances
R = torch.tensor([1e-2, 1e-2], dtype=torch.float64)
P0 = torch.tensor([1e-2, 1e-2, 1e-4, 1e-4, 1e-4], dtype=torch.float64)
H = torch.zeros(M_OBS, S_STATES, dtype=torch.float64)
H[0, 0] = H[1, 1] = 1.0
F = torch.zeros(S_STATES, P_DIR, dtype=torch.float64)  # bias i's jump direction
F[2, 0] = F[3, 1] = F[4, 2] = 1.0


def transitions(n: int) -> torch.Tensor:
    """(n, 5, 5) Φ_k: p_k = p_{k−1} + dt C_k b, b constant; C_k = [[cos, sin, 1], [−sin, cos, ½]]."""
    phi = torch.eye(S_STATES, dtype=torch.float64).repeat(n, 1, 1)
    a = OMEGA * torch.arange(n, dtype=torch.float64)
    phi[:, 0, 2], phi[:, 0, 3], phi[:, 0, 4] = DT * torch.cos(a), DT * torch.sin(a), DT
    phi[:, 1, 2], phi[:, 1, 3], phi[:, 1, 4] = -DT * torch.sin(a), DT * torch.cos(a), 0.5 * DT
    return phi


def kalman(phi, z):
    """The test's own Kalman filter (shared gains: the model is the batch's).  Returns the
    innovations (B, n, m), the gains (n, s, m) and the innovation covariances (n, m, m)."""
    B, n, _ = z.shape
    x = torch.zeros(B, S_STATES, dtype=torch.float64)
    P = torch.diag(P0)
    gam, gains, covs = torch.empty(B, n, M_OBS, dtype=torch.float64), [], []
    for k in range(n):
        x = x @ phi[k].T
        P = phi[k] @ P @ phi[k].T + torch.diag(Q)
        S = H @ P @ H.T + torch.diag(R)
        K = torch.linalg.solve(S, H @ P).T  # S symmetric: K = P Hᵀ S⁻¹
        g = z[:, k] - x @ H.T
        x = x + g @ K.T
        P = (torch.eye(S_STATES, dtype=torch.float64) - K @ H) @ P
        P = 0.5 * (P + P.T)
        gam[:, k] = g
        gains.append(K)
        covs.append(S)
    return gam, torch.stack(gains), torch.stack(covs)


def simulate(B, n, seed, jump=None, noise=True):
    """z (B, n, 2) of the truth x_k = Φ_k x_{k−1} + w_k; ``jump`` = (direction, size, step):
    x_θ += ν f_i right after the propagation into step θ."""
    g = torch.Generator().manual_seed(seed)
    phi = transitions(n)
    rnd = lambda *shape: torch.randn(*shape, generator=g, dtype=torch.float64)  # noqa: E731
    x = rnd(B, S_STATES) * P0.sqrt() if noise else torch.zeros(B, S_STATES, dtype=torch.float64)
    z = torch.empty(B, n, M_OBS, dtype=torch.float64)
    for k in range(n):
        x = x @ phi[k].T + (rnd(B, S_STATES) * Q.sqrt() if noise else 0.0)
        if jump is not None and k == jump[2]:
            x = x + jump[1] * F[:, jump[0]]
        z[:, k] = x @ H.T + (rnd(B, M_OBS) * R.sqrt() if noise else 0.0)
    return phi, z


def glr_run(phi, gamma, gains, covs, window, every=1, signatures=F, chunks=1, step=REFERENCE.bank):
    bank = JumpGlr(signatures, window, gamma.shape[0], onset_every=every, step=step)
    L = torch.linalg.cholesky(covs)
    outs = [bank.update(p, H, k, c, g) for p, k, c, g in
            zip(*(a.tensor_split(chunks, dim=a.dim() - 3) for a in (phi, gains, L)),
                gamma.tensor_split(chunks, dim=1))]  # split along time
    return [torch.cat([getattr(o, f) for o in outs], 1) for f in ("statistic", "direction",
                                                                  "onset_step", "size")]


def test_statistic_equals_the_sums_over_a_filtered_noise_free_jump():
    """For one onset θ, l(k; θ) and ν̂ against a brute-force evaluation of W&J's sums in which
    the signature G(k; θ) is not propagated but measured: the innovations of the same filter
    run on the noise-free response to a unit jump at θ (the filter is linear)."""
    n, theta = 300, 40
    phi, z = simulate(3, n, seed=1, jump=(1, 0.02, theta))
    gamma, gains, covs = kalman(phi, z)
    for i in range(P_DIR):
        _, z_unit = simulate(1, n, seed=0, jump=(i, 1.0, theta), noise=False)
        sig, _, _ = kalman(phi, z_unit)  # G(k; θ) (1, n, 2): zero before θ
        assert float(sig[0, :theta].abs().max()) == 0.0
        Si = torch.linalg.solve(covs, sig[0].unsqueeze(-1))  # S⁻¹ G (n, 2, 1)
        d = torch.cumsum((gamma.unsqueeze(-1) * Si).sum((-1, -2)), 1)
        c = torch.cumsum((sig[0].unsqueeze(-1) * Si).sum((-1, -2)), 0)
        # a bank of one hypothesis started at θ (the data from θ on: the GLR of onset θ reads
        # nothing before it), for direction i only
        stat, direction, onset, size = glr_run(phi[theta:], gamma[:, theta:], gains[theta:],
                                               covs[theta:], window=n, every=n,
                                               signatures=F[:, i:i + 1])
        informed = c[theta:] > 0
        ref = torch.where(informed, d[:, theta:] ** 2 / torch.where(informed, c[theta:], 1.0), 0.0)
        torch.testing.assert_close(stat, ref, rtol=1e-9, atol=1e-12)
        torch.testing.assert_close(size[:, informed], (d[:, theta:] / c[theta:])[:, informed],
                                   rtol=1e-9, atol=1e-12)
        assert (onset[:, informed] == 0).all() and (direction[:, informed] == 0).all()


@pytest.mark.parametrize("direction", [0, 1, 2])
def test_a_jump_is_recovered(direction):
    """A jump of known size, onset and direction among three: the maximising hypothesis
    names the direction, the onset within one step and the size within 5 %."""
    n, theta, size = 400, 200, 0.2
    phi, z = simulate(20, n, seed=10 + direction, jump=(direction, size, theta))
    gamma, gains, covs = kalman(phi, z)
    stat, who, onset, nu = glr_run(phi, gamma, gains, covs, window=250, chunks=3)
    k = -1  # the last step: 199 steps after the jump
    assert (who[:, k] == direction).all()
    assert (onset[:, k] - theta).abs().max() <= 1
    assert float((nu[:, k] / size - 1).abs().max()) < 0.05
    assert float(stat[:, k].min()) > chi2_threshold(0.01, DT, 3 * 250)


def test_shared_and_per_trajectory_gains_and_chunking_agree():
    n = 200
    phi, z = simulate(4, n, seed=3, jump=(2, 0.01, 77))
    gamma, gains, covs = kalman(phi, z)
    shared = glr_run(phi, gamma, gains, covs, window=60, every=3)
    each = glr_run(phi.expand(4, -1, -1, -1), gamma, gains.expand(4, -1, -1, -1),
                   covs.expand(4, -1, -1, -1), window=60, every=3, chunks=4)
    for a, b in zip(shared, each):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)
    # the onsets are on the grid of every third step, inside the 60-step window
    informed = shared[1] >= 0
    assert (shared[2][informed] % 3 == 0).all()
    k = torch.arange(n).expand(4, -1)
    assert ((k - shared[2])[informed] < 60).all() and ((k - shared[2])[informed] >= 0).all()


def test_the_compiled_bank_is_the_reference():
    """The CPU kernels against the eager bank, over chunks that end inside a slot's life and
    a window the slots wrap around several times: the same maximum, direction, onset and
    size, fault-free runs and a jump alike."""
    n = 300
    for seed, jump in ((11, None), (12, (1, 0.02, 130))):
        phi, z = simulate(6, n, seed=seed, jump=jump)
        gamma, gains, covs = kalman(phi, z)
        ref = glr_run(phi, gamma, gains, covs, window=60, every=4, chunks=3)
        out = glr_run(phi, gamma, gains, covs, window=60, every=4, chunks=5, step=COMPILED.bank)
        for name, a, b in zip(("statistic", "direction", "onset", "size"), ref, out):
            if a.dtype == torch.float64:
                torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-12, msg=name)
            else:
                assert torch.equal(a, b), name
        assert (ref[1] >= 0).any() and (ref[1] == -1).any()  # both cases seen


def test_no_jump_gives_chi2_1_for_a_fixed_onset():
    """Fault-free runs: l(k; θ) for one fixed θ and direction is χ²₁ (d ~ N(0, C))."""
    B, n, theta = 4000, 160, 20
    phi, z = simulate(B, n, seed=5)
    gamma, gains, covs = kalman(phi, z)
    for i in range(P_DIR):
        stat, _, _, _ = glr_run(phi[theta:], gamma[:, theta:], gains[theta:], covs[theta:],
                                window=n, every=n, signatures=F[:, i:i + 1])
        for k in (5, 60, n - theta - 1):
            sample = stat[:, k].numpy()
            assert stats.kstest(sample, stats.chi2(1).cdf).pvalue > 1e-3
            assert abs(sample.mean() - 1.0) < 4 * math.sqrt(2.0 / B)


def test_no_jump_false_alarm_rate_of_the_maximum():
    """The maximum over the window's onsets and the directions, at a 4σ threshold (l > 16),
    exceeds it at least as often as one fixed hypothesis does and at most the union bound,
    and the rate-matched threshold of chi2_threshold keeps fault-free runs quiet."""
    B, n, window = 400, 400, 50
    phi, z = simulate(B, n, seed=7)
    gamma, gains, covs = kalman(phi, z)
    stat, _, _, _ = glr_run(phi, gamma, gains, covs, window=window, chunks=2)
    hyp = P_DIR * window
    p_one = stats.chi2(1).sf(16.0)  # 6.3e-5
    rate = float((stat[:, window:] > 16.0).double().mean())  # once the window is full
    assert p_one <= rate <= hyp * p_one
    # nominal 36 false alarms per hour at dt = 1 s: per step ≤ 0.01; the bound holds
    h = chi2_threshold(36.0, DT, hyp)
    assert float((stat > h).double().mean()) <= 0.01


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="window_steps"):
        JumpGlr(F, 0, 2)
    with pytest.raises(ValueError, match="signatures"):
        JumpGlr(F[:, 0], 10, 2)
    bank = JumpGlr(F, 10, 2)
    phi = transitions(3)
    with pytest.raises(ValueError, match="trajectories"):
        bank.update(phi, H, torch.zeros(3, 5, 2), torch.eye(2).expand(3, 2, 2),
                    torch.zeros(3, 3, 2))
    with pytest.raises(ValueError, match="false_alarm_per_h"):
        chi2_threshold(0.0, 1.0, 10)


@pytest.mark.parametrize("rate, hypotheses", [(0.01, 750), (36.0, 40), (1.0, 12 * 64)])
def test_the_threshold_is_the_chi_square_quantile_of_the_union_bound(rate, hypotheses):
    """h = F⁻¹_{χ²₁}(1 − α) at α = rate · dt / 3600 / hypotheses: scipy.stats' to the bit (the
    datasets record it), and P(χ²₁ > h) = α."""
    from scipy.stats import chi2
    alpha = rate * DT / 3600.0 / hypotheses
    h = chi2_threshold(rate, DT, hypotheses)
    assert h == chi2.isf(alpha, 1)
    assert chi2.sf(h, 1) == pytest.approx(alpha, rel=1e-9)


def test_kalman_gains_are_the_kf_filters_own():
    """The 30-state gain recursion against the kf filter itself (eager reference, float64):
    the same P after a chunk, and the innovations it whitens with L_k give the filter's own
    normalised innovation squared γᵀ S⁻¹ γ."""
    from conftest import run_config

    from drinsgen.estimation.filter import StrongTrackingFilter
    from drinsgen.estimation.glr import KalmanGains, bias_signatures
    from drinsgen.model.nominal import NominalModel
    rc = run_config("duration_h=0.2", "faults=none")
    nominal = NominalModel(rc.scenario)
    from dataclasses import replace
    kf = StrongTrackingFilter(replace(rc.filter, variant="kf", form="covariance"), nominal, 3,
                              torch.float64)
    gains = KalmanGains(rc.filter, nominal)
    g = torch.Generator().manual_seed(2)
    for chunk in list(nominal.chunks(max_steps=150))[:2]:
        z = torch.randn(3, chunk.phi.shape[0], 9, generator=g, dtype=torch.float64) * kf.dz
        out = kf.run(chunk.phi, z)
        phi, K, L = gains.run(chunk.phi)
        white = torch.linalg.solve_triangular(L, (out.residual / kf.dz).unsqueeze(-1), upper=False)
        torch.testing.assert_close((white ** 2).sum((-1, -2)), out.nis, rtol=1e-9, atol=0)
        torch.testing.assert_close(torch.diagonal(L @ L.transpose(-1, -2), dim1=-2, dim2=-1)
                                   .expand(3, -1, -1), out.innovation_var / kf.dz ** 2, rtol=1e-9, atol=0)
    torch.testing.assert_close(gains.P, kf.P[0], rtol=1e-9, atol=1e-12)
    # the compiled recursion gives the same gains, factors and P
    ref, fast = KalmanGains(rc.filter, nominal), KalmanGains(rc.filter, nominal, step=COMPILED.gains)
    for chunk in list(nominal.chunks(max_steps=150))[:2]:
        for a, b in zip(ref.run(chunk.phi), fast.run(chunk.phi)):
            torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-15)
    torch.testing.assert_close(fast.P, ref.P, rtol=1e-9, atol=1e-15)
    # each sensor's direction is the unit vector of its bias state, where the filter reads θ̂
    f = bias_signatures(kf)
    assert (f.sum(0) == 1).all() and (f.argmax(0) == kf.theta_index).all()


# a 1000 µg step is located to the step 6 min after its onset; a 0.2 °/h step, ten times
# weaker in l, to a few steps (0-3 s measured; to the step 15 min after its onset)
@pytest.mark.parametrize("steps", [REFERENCE, COMPILED], ids=["reference", "compiled"])
@pytest.mark.parametrize("sensor, magnitude, index, onset_steps",
                         [("acc1_y", 1000.0, 7, 1), ("gyro2_z", 0.2, 5, 5)])
def test_a_sensor_step_of_the_30_state_model_is_recovered(sensor, magnitude, index, onset_steps, steps):
    """The joint model's truth with one bias step, its kf filter and the shared gains: the
    bank names the sensor, the onset and the size (°/h, µg) within 5 %."""
    from dataclasses import replace

    from conftest import run_config

    from drinsgen.estimation.filter import StrongTrackingFilter
    from drinsgen.estimation.glr import KalmanGains, bias_signatures
    from drinsgen.model.faults import draw_labels
    from drinsgen.model.nominal import NominalModel
    from drinsgen.truth import make_truth
    rc = run_config("faults=single", f"faults.sensor={sensor}", "faults.onset_s=900",
                    f"faults.magnitude={magnitude}", "duration_h=0.35")
    sc, B = rc.scenario, 2
    nominal = NominalModel(sc)
    labels = draw_labels(sc.faults, sc.seed, range(B), sc.dt_s)
    truth = make_truth(sc, range(B), labels=labels, steps=rc.implementation.truth)
    kf = StrongTrackingFilter(replace(rc.filter, variant="kf", form="covariance"), nominal, B,
                              torch.float64)
    gains = KalmanGains(rc.filter, nominal, step=steps.gains)
    bank = JumpGlr(bias_signatures(kf), 400, B, step=steps.bank)  # the onset stays inside the window
    for chunk in nominal.chunks():
        _, z = truth.step_chunk(chunk)
        phi, K, L = gains.run(chunk.phi)
        out = bank.update(phi, gains.h, K, L, kf.run(chunk.phi, z).residual / kf.dz)
    unit = 1e-3 if sensor.startswith("gyro") else 1.0  # the scaled bias state: 0.001 °/h, 1 µg
    assert (labels.sensor == index).all()
    assert (out.direction[:, -1] == index).all()
    assert ((out.onset_step[:, -1] - 900).abs() <= onset_steps).all()
    assert float((out.size[:, -1] * unit / magnitude - 1).abs().max()) < 0.05
