"""The batched filters: structure vs reference, consistency with the truth, numerics."""


import numpy as np
import pytest
import torch
from conftest import run_config, stages

from drinsgen.estimation.filter import StrongTrackingFilter
from drinsgen.estimation.filter_kernel import navigation_blocks
from drinsgen.model.nominal import NominalModel
from drinsgen.truth.error_state import TruthSimulator

WEIGHTS = [1.0] * 9


def make(rc, B, backend="auto", dtype=torch.float64, variant=None, indices=None):
    from dataclasses import replace
    settings = replace(rc.filter, variant=variant) if variant else rc.filter
    indices = list(range(B)) if indices is None else list(indices)
    B = len(indices)
    impl = stages(backend, settings.form, dtype)
    # the observations from the compiled truth whatever filter is tested
    truth = TruthSimulator(rc.scenario, indices, steps=stages().truth)
    filt = StrongTrackingFilter(settings, NominalModel(rc.scenario), B, dtype, weights=WEIGHTS,
                                form_type=impl.filter)
    return truth, filt


def _kernel_against_reference(rc, B, variant=None):
    """The compiled kernel and the eager reference on the same observations, chunk by chunk:
    estimates, fading factors, S's diagonal, NIS and the final P.  Returns both filters and
    the largest fading factor."""
    nominal = NominalModel(rc.scenario)
    truth, fast = make(rc, B, "compiled", variant=variant)
    _, ref = make(rc, B, "torch", variant=variant)
    max_fading = 1.0
    for chunk in nominal.chunks():
        _, z = truth.step_chunk(chunk)
        a, b = fast.run(chunk.phi, z), ref.run(chunk.phi, z)
        # rounding differs (operation order, fused multiply-adds) and strong fading amplifies
        # it: compare each sensor's estimates on that sensor's scale
        column = b.theta.abs().amax((0, 1))
        assert float(((a.theta - b.theta).abs() / column).max()) < 1e-8
        assert torch.allclose(a.fading, b.fading, rtol=1e-7)
        assert torch.allclose(a.innovation_var, b.innovation_var, rtol=1e-7)
        assert torch.allclose(a.nis, b.nis, rtol=1e-6, atol=1e-9)
        max_fading = max(max_fading, float(a.fading.max()))
    sd = torch.diagonal(ref.P, dim1=-2, dim2=-1).sqrt()
    assert float(((fast.P - ref.P).abs() / (sd.unsqueeze(-1) * sd.unsqueeze(-2))).max()) < 1e-7
    return fast, ref, max_fading


@pytest.mark.parametrize("variant", ["kf", "stf", "rnstf"])
def test_fast_steps_equal_the_dense_reference(variant):
    """The covariance kernel (the square-root kernel: the unseen-sum test below, in both
    forms; its eager reference costs 20 s a run here)."""
    rc = run_config("duration_h=0.3", "faults=single", "faults.onset_s=300", "faults.sensor=acc2_x",
                    "faults.magnitude=2000")
    _, _, max_fading = _kernel_against_reference(rc, 11, variant)
    if variant == "rnstf":
        assert max_fading > 1.0  # the fault made the normalised filter fade


def test_compiled_blocks_are_the_transition_in_the_y_basis():
    """The blocks the compiled kernel gets (A, G₁, G₂ formed from Φ's own blocks) against
    T D⁻¹ Φ D Tᵀ formed densely: equal up to that product's rounding, with the blocks
    that vanish in exact arithmetic (A₋, the bias rows) exactly zero or the identity."""
    rc = run_config("duration_h=0.1", "faults=none")
    chunk = next(iter(NominalModel(rc.scenario).chunks()))
    _, filt = make(rc, 2, "compiled")
    a, g, ptr, col = navigation_blocks(filt, chunk.phi)
    u = np.zeros((a.shape[0], 18, 30))
    u[:, :9, :9] = u[:, 9:, 9:18] = a
    u[:, :9, 18:24], u[:, :9, 24:] = g[..., 18:24], -g[..., 24:]
    u[:, 9:, 18:] = g[..., 18:]
    dense = filt.scaled_transition(chunk.phi).numpy()
    assert np.abs(u - dense[:, :18]).max() < 1e-14 * np.abs(dense[:, :18]).max()
    assert np.array_equal(dense[:, 18:, 18:], np.broadcast_to(np.eye(12), (a.shape[0], 12, 12)))
    assert np.abs(dense[:, :9, 9:18]).max() < 1e-15  # A₋: rounding in the dense product
    # the column lists hold every nonzero coefficient of the chunk, and only those
    for p, (block, first) in enumerate(((a, 0), (g[..., 18:24], 18), (g[..., 24:], 24))):
        for i in range(9):
            listed = col[(0, 2, 3)[p], ptr[p, i]:ptr[p, i + 1]].astype(int) - first
            assert sorted(listed) == list(np.nonzero((block[:, i] != 0).any(0))[0])
    assert np.array_equal(col[1], col[0] + 9)
    from drinsgen.bench import PAPER_PATTERN  # the flop count the benchmark reports
    assert tuple(map(tuple, np.diff(ptr.astype(int), axis=1))) == PAPER_PATTERN


def test_the_filters_of_a_pass_share_the_blocks_of_one_transition():
    """rnstf, kf and stf filter the same chunk: its blocks are formed once for its Φ, and
    again for another Φ tensor, even one with the same numbers (a new chunk), or for a
    filter in another dtype."""
    rc = run_config("duration_h=0.1", "faults=none")
    chunk = next(iter(NominalModel(rc.scenario).chunks()))
    _, rnstf = make(rc, 2, "compiled", variant="rnstf")
    _, kf = make(rc, 2, "compiled", variant="kf")
    _, single = make(rc, 2, "compiled", dtype=torch.float32, variant="kf")
    blocks = navigation_blocks(rnstf, chunk.phi)
    assert navigation_blocks(kf, chunk.phi) is blocks
    assert navigation_blocks(single, chunk.phi)[0].dtype == np.float32
    again = navigation_blocks(kf, chunk.phi.clone())
    assert again is not blocks
    assert all(np.array_equal(x, y) for x, y in zip(again, blocks))


def test_compiled_filter_refuses_a_transition_without_the_joint_structure():
    rc = run_config("duration_h=0.1", "faults=none")
    chunk = next(iter(NominalModel(rc.scenario).chunks()))
    _, filt = make(rc, 2, "compiled")
    coupled = chunk.phi.clone()
    coupled[:, 0, 15] = 1e-6  # system 2's attitude error driving system 1's
    with pytest.raises(ValueError, match="blkdiag"):
        navigation_blocks(filt, coupled)
    with pytest.raises(ValueError, match="blkdiag"):
        filt.run(coupled, torch.zeros(2, coupled.shape[0], 9))


def test_bias_estimates_are_consistent_with_their_covariance():
    """Fault-free, the KF's bias errors after 3 h lie within its own 3σ (a truth-based check)."""
    rc = run_config("duration_h=3", "faults=none", "sim.chunk_s=900")
    nominal = NominalModel(rc.scenario)
    truth, filt = make(rc, 16, variant="kf")
    for chunk in nominal.chunks():
        x, z = truth.step_chunk(chunk)
        out = filt.run(chunk.phi, z, keep_theta_var=True)
    from drinsgen.model.sensors import STATE_INDEX
    err = out.theta[:, -1] - x[:, -1, list(STATE_INDEX)]
    sigma = out.theta_var[:, -1].sqrt()
    ratio = (err.abs() / sigma).numpy()
    assert (ratio < 3).mean() > 0.95
    assert 0.5 < np.sqrt((ratio ** 2).mean()) < 1.5  # neither over- nor under-confident
    # and the estimates did converge: σ well below the initial 0.005 °/h, 20 µg
    from drinsgen.model.units import DPH, UG
    assert float(sigma[:, :6].max()) < 0.003 * DPH and float(sigma[:, 6:].max()) < 10 * UG


@pytest.mark.parametrize("backend", ["compiled", "torch"])
def test_normalised_innovation_is_chi2_with_nine_degrees_of_freedom(backend):
    """With the filter's model equal to the truth's (the error-state fidelity, fault-free), the
    KF's innovations are white with covariance S: γᵀS⁻¹γ ~ χ²(9), mean 9 and variance 18,
    and each γ_i² / S_ii has mean 1 (a textbook consistency test, independent of the code)."""
    rc = run_config("duration_h=1", "faults=none")
    nominal = NominalModel(rc.scenario)
    truth, filt = make(rc, 32, backend, variant="kf")
    nis, ratio = [], []
    for chunk in nominal.chunks():
        _, z = truth.step_chunk(chunk)
        out = filt.run(chunk.phi, z)
        nis.append(out.nis)
        ratio.append(out.residual ** 2 / out.innovation_var)
    nis, ratio = torch.cat(nis, 1)[:, 600:], torch.cat(ratio, 1)[:, 600:]
    # 32 × 3000 samples, correlated only through the filter's transient: the mean to ±2 %
    assert abs(float(nis.mean()) - 9.0) < 0.2
    assert abs(float(nis.var()) - 18.0) < 1.5
    assert float((ratio.mean((0, 1)) - 1.0).abs().max()) < 0.05


def test_truth_never_reaches_the_filter():
    """The filter's only inputs are Φ (nominal model) and z; the same z gives the same estimates
    whatever the truth's hidden faults were."""
    import inspect
    params = list(inspect.signature(StrongTrackingFilter.run).parameters)
    assert params[:3] == ["self", "phi_si", "z_si"]


@pytest.mark.slow
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_covariance_stays_symmetric_positive_definite_over_72h(dtype):
    """72 h with a fault at 24 h, each dtype in its default form (float64: P itself;
    float32: its square-root factor, P = U Uᵀ): the whole P, the unobservable common modes
    near their ceiling included, stays symmetric positive definite, with no variance reset."""
    rc = run_config("duration_h=72", "faults=single", "faults.onset_s=86400", "faults.sensor=gyro2_y",
                    "faults.magnitude=0.3", "sim.chunk_s=3600", f"dtype={dtype}")
    nominal = NominalModel(rc.scenario)
    truth, filt = make(rc, 2, dtype=rc.torch_dtype)
    assert filt.form.name == ("covariance" if dtype == "float64" else "square_root")
    for k, chunk in enumerate(nominal.chunks()):
        _, z = truth.step_chunk(chunk)
        out = filt.run(chunk.phi, z)
        assert bool(torch.isfinite(out.theta).all()) and bool(torch.isfinite(filt.P).all())
        if k % 6 == 5:
            assert torch.equal(filt.P, filt.P.transpose(-1, -2))
            assert float(torch.linalg.eigvalsh(filt.P.double()).min()) > 0.0, f"not SPD after {k + 1} h"
    assert int(filt.variance_resets.sum()) == 0
    # the fault was tracked to the end in either precision
    assert abs(float(out.theta[0, -1, 4]) / 0.3 / 4.8481368e-6 - 1.0) < 0.1


@pytest.mark.parametrize("backend,dtype", [("compiled", torch.float64),
                                           ("compiled", torch.float32),
                                           ("torch", torch.float64)])
def test_filter_is_bit_identical_across_batch_sizes(backend, dtype):
    """Trajectory 13 alone, in a batch of 20 and in a batch of 19 starting at 12: the compiled
    kernel puts it in lane 0, 13 and 1 of a 16-lane tile (in float64, lane 13 lies in the
    second SIMD register of a lane vector), in other trajectories' company, with the tile
    padded or not (its SIMD code must treat every lane alike: fused multiply-adds are asked
    for lane by lane, never left to the compiler, which fused some lanes and not others).
    Each dtype in its default form (float32: the square-root kernel).

    The eager PyTorch path is held to rounding only (1e-12 of each value's scale): its
    batched products go to MKL, whose result for one matrix depends on where that matrix
    lies in memory and on whether the batch has one member (on an AMD EPYC, f @ P @ fᵀ
    for the same P differs in its last bits between the batches [13] and [13, 0], whose
    copies of P are 64-byte aligned differently; MKL_CBWR does not remove it).  Datasets
    are bit for bit across batch sizes with the compiled backend, the CPU default."""
    name = "float32" if dtype == torch.float32 else "float64"
    rc = run_config("duration_h=0.2", "faults=paper_mc", "faults.onset_window_h=[0.05,0.1]",
                    f"dtype={name}")
    nominal = NominalModel(rc.scenario)
    sets = ([13], range(20), range(12, 31))
    runs = [make(rc, 0, backend, dtype=dtype, indices=s) for s in sets]
    for chunk in nominal.chunks():
        outs = []
        for (truth, filt), s in zip(runs, sets):
            _, z = truth.step_chunk(chunk)
            o = filt.run(chunk.phi, z)
            outs.append((o.theta[list(s).index(13)], o.fading[list(s).index(13)], o.fading))
        for theta, fading, _ in outs[1:]:
            if backend == "compiled":
                assert torch.equal(outs[0][0], theta) and torch.equal(outs[0][1], fading)
            else:
                scale = outs[0][0].abs().amax(0) + 1e-30
                assert float(((theta - outs[0][0]).abs() / scale).max()) <= 1e-12
                assert float((fading - outs[0][1]).abs().max()) <= 1e-12 * float(fading.max())
    assert bool((outs[2][2] > 1).any())  # the faults made some of them fade


@pytest.mark.parametrize("keep_theta_var", [False, True])
def test_a_plain_kalman_filter_shares_one_gain_across_the_batch_with_the_same_bits(
        monkeypatch, keep_theta_var):
    """With no fading, P_k, S_k and the gain are the Riccati recursion's, in which no
    observation appears, so the covariance kernel runs them in one tile and the other tiles
    update only their states.  Every output, the state and P at the end must be the bits of
    the kernel running every tile whole (40 trajectories: three tiles, the last padded)."""
    from drinsgen.kernels import filter_covariance as fc
    rc = run_config("duration_h=0.25", "faults=paper_mc", "faults.onset_window_h=[0.05,0.1]")
    decided = []

    def spy(model, state):
        decided.append(real(model, state))
        return decided[-1]

    real = fc.covariance_is_shared
    monkeypatch.setattr(fc, "covariance_is_shared", spy)
    runs = {}
    for share in (True, False):
        if not share:
            monkeypatch.setattr(fc, "covariance_is_shared", lambda model, state: False)
        truth, filt = make(rc, 40, "compiled", variant="kf")
        outs = []
        for chunk in NominalModel(rc.scenario).chunks():
            _, z = truth.step_chunk(chunk)
            o = filt.run(chunk.phi, z, keep_theta_var=keep_theta_var)
            outs.append([t.clone() for t in (o.theta, o.residual, o.fading, o.innovation_var,
                                             o.nis) + ((o.theta_var,) if keep_theta_var else ())])
        runs[share] = outs, filt.x.clone(), filt.P.clone(), filt.variance_resets.clone()
    assert decided == [True] * len(decided) and len(decided) == 3  # every chunk shared
    (shared, x1, P1, r1), (whole, x2, P2, r2) = runs[True], runs[False]
    for a, b in zip(shared, whole):
        for u, v in zip(a, b):
            assert torch.equal(u, v)
    assert torch.equal(x1, x2) and torch.equal(P1, P2) and torch.equal(r1, r2)
    assert not torch.equal(x1[0], x1[1])  # the trajectories' states are their own


def test_only_a_plain_kalman_filter_with_one_covariance_shares_its_gain():
    """The fading filters' P depends on their innovations, and a batch whose lanes differ in
    P has no common gain: neither may run shared, and asking for it is refused."""
    from drinsgen.kernels import filter_covariance as fc
    from drinsgen.kernels.filter import FilterState
    rc = run_config("duration_h=0.05", "faults=none")
    for variant, expected in (("kf", True), ("stf", False), ("rnstf", False)):
        _, filt = make(rc, 20, "compiled", variant=variant)
        model = filt.form.kernel_model(np.float64)
        P = np.broadcast_to(np.eye(30)[None, :, :, None], (2, 30, 30, 16)).copy()
        state = FilterState(np.zeros((2, 30, 16)), P, np.zeros((2, 9, 16)))
        assert fc.covariance_is_shared(model, state) is expected
        if variant == "kf":
            P[1, 4, 4, 7] *= 1.0 + 1e-15
            assert not fc.covariance_is_shared(model, state)
            with pytest.raises(ValueError, match="variant kf and one P"):
                fc.run_tiles(None, model, np.zeros((20, 1, 9)), state, True, None, shared=True)


def test_reading_the_state_between_chunks_changes_nothing():
    """The compiled kernel keeps x, P and V in its lane tiles from chunk to chunk; reading
    them converts the tiles back and the next chunk tiles them again: the same bits."""
    rc = run_config("duration_h=0.25", "faults=paper_mc", "faults.onset_window_h=[0.05,0.1]")
    nominal = NominalModel(rc.scenario)
    (truth, read), (_, untouched) = make(rc, 20, "compiled"), make(rc, 20, "compiled")
    for chunk in nominal.chunks():
        _, z = truth.step_chunk(chunk)
        a, b = read.run(chunk.phi, z), untouched.run(chunk.phi, z)
        assert torch.equal(a.theta, b.theta) and torch.equal(a.fading, b.fading)
        P, x = read.P.clone(), read.x.clone()
        assert P.shape == (20, 30, 30) and x.shape == (20, 30) and read.V.shape == (20, 9)
    assert torch.equal(read.P, untouched.P) and torch.equal(read.x, untouched.x)
    assert torch.equal(P, untouched.P) and torch.equal(x, untouched.x)


def test_a_chunk_outputs_survive_the_next_chunk():
    """The compiled path reuses its output arrays from chunk to chunk: what a chunk returned
    must not change when the next one runs."""
    rc = run_config("duration_h=0.25", "faults=paper_mc", "faults.onset_window_h=[0.05,0.1]")
    truth, filt = make(rc, 20, "compiled")
    kept = []
    for chunk in NominalModel(rc.scenario).chunks():
        _, z = truth.step_chunk(chunk)
        out = filt.run(chunk.phi, z, keep_theta_var=True)
        kept.append((out, [t.clone() for t in (out.theta, out.residual, out.fading, out.theta_var)]))
    assert len(kept) == 3
    for out, copies in kept:
        for now, then in zip((out.theta, out.residual, out.fading, out.theta_var), copies):
            assert torch.equal(now, then)


SYNCHRONOUS = ("rotation.offset_s=0", "faults=single", "faults.sensor=gyro1_z",
               "faults.magnitude=-0.3", "seed=47")


def test_unseen_bias_sums_are_found_with_synchronous_rotation_only():
    """The observability degree of each bias sum over 2 h: with the default 120 s offset
    every sum is well observable (nothing is left unfaded, so the data of the default
    configurations is unchanged); with synchronous rotation the three gyro sums get under
    10⁻³ of their prior information and the x accelerometer sum 0.11 of it (less than the
    prior had: unseen), the y and z accelerometer sums 31 and 1400 times it (seen)."""
    from drinsgen.estimation.filter import unseen_bias_sums
    default = run_config("faults=none", "duration_h=2")
    assert unseen_bias_sums(NominalModel(default.scenario), default.filter) == ()
    sync = run_config(*SYNCHRONOUS, "faults.onset_s=3600", "duration_h=2")
    assert unseen_bias_sums(NominalModel(sync.scenario), sync.filter) == (0, 1, 2, 3)


@pytest.mark.parametrize("form", ["covariance", "square_root"])
def test_kernels_equal_the_references_leaving_the_unseen_sums_unfaded(form):
    rc = run_config(*SYNCHRONOUS, "faults.onset_s=300", "duration_h=0.2", f"filter.form={form}")
    fast, ref, max_fading = _kernel_against_reference(rc, 5)
    assert fast.unseen == ref.unseen and {0, 1, 2, 3} <= set(fast.unseen)
    assert max_fading > 1.0


@pytest.mark.parametrize("form", ["covariance", "square_root"])
def test_estimates_of_the_unseen_sums_stay_at_their_prior(form, tmp_path):
    """Synchronous rotation, a −0.3 °/h step on gyro 1 z at 1.5 h: before the onset the
    common gyro drift (ε₁+ε₂)/2, which the observations hardly see, stays at its prior mean
    0 as in the plain Kalman filter (0.001 °/h there; 0.4-10 °/h when the fading multiplied
    its prior away), and after it the difference ε₁ − ε₂ takes the fault."""
    from drinsgen.pipeline import normalisation_for
    rc = run_config(*SYNCHRONOUS, "faults.onset_s=5400", "duration_h=3", f"filter.form={form}",
                    output_dir=str(tmp_path))
    nominal = NominalModel(rc.scenario)
    truth = TruthSimulator(rc.scenario, range(8), steps=rc.implementation.truth)
    filt = StrongTrackingFilter(rc.filter, nominal, 8, torch.float64, weights=normalisation_for(rc),
                                form_type=rc.implementation.filter)
    common, fading, dph = 0.0, 1.0, 4.8481368e-6
    for chunk in nominal.chunks():
        _, z = truth.step_chunk(chunk, keep_truth=False)
        out = filt.run(chunk.phi, z)
        before = chunk.t_s < 5400
        if bool(before.any()):
            drift = (out.theta[:, before, :3] + out.theta[:, before, 3:6]) / 2
            common = max(common, float(drift.abs().max()) / dph)
        fading = max(fading, float(out.fading.max()))
    assert fading > 10.0  # the filter did fade
    assert common < 0.01
    difference = (out.theta[:, -1, 2] - out.theta[:, -1, 5]) / dph
    assert float((difference + 0.3).abs().max()) < 0.06


def test_each_form_runs_its_unseen_sums_in_the_covariance_form_of_its_backend():
    """The unseen bias sums' recursion (a Kalman filter over 2 h) runs in the covariance
    form of the run's own backend: a compiled run must not fall back to the eager step
    (it once did, for 7 of a quick run's 15 s)."""
    from drinsgen.implementation import FILTER_FORMS
    for (backend, form), form_type in FILTER_FORMS.items():
        assert (form_type.name, form_type.backend) == (form, backend)
        assert (form_type.covariance_form.name, form_type.covariance_form.backend) == ("covariance", backend)
