"""The nominal model's Φ_k by its compiled kernel: the eager reference's bits, and the door a
run goes through."""

import numpy as np
import pytest
import torch
from conftest import run_config, stages

import drinsgen.estimation.filter as filter_module
import drinsgen.model.nominal as nominal_module
from drinsgen.estimation.transition import joint_transitions_compiled
from drinsgen.kernels.transition import form_transitions
from drinsgen.model.error_model import joint_transitions
from drinsgen.model.nominal import NominalModel


def _bits(t):
    return t.contiguous().view(torch.int64)


@pytest.mark.parametrize("tier", ["paper", "sweep", "realistic"])
def test_the_kernel_forms_the_references_bits_on_each_tiers_motion(tier, one_thread):
    """Φ of the first chunk (the level's first flips, the cruise's first sway) and of a chunk
    at 30 h, bit for bit, −0 included: A and the step-mean C_s^n as the tier's nominal model
    forms them."""
    sc = run_config(f"benchmark={tier}", "split=val", "size=mini").scenario
    model = NominalModel(sc)
    for k0 in (0, 30 * 3600):
        _, a, c_mean = model._step_inputs(k0, 300)
        ref = joint_transitions(a, c_mean, sc.dt_s)
        assert torch.equal(_bits(joint_transitions_compiled(a, c_mean, sc.dt_s)), _bits(ref))


def test_the_kernel_forms_the_references_bits_for_any_input():
    """Random A and C_s^n at the scale of the model's (rates of 10⁻⁹–10⁻³), half of A's
    elements exact zeros of either sign and some of C̄'s too (−C̄ then holds −0, and a sum of
    signed zeros decides the sign of Φ's element), at steps of 0.1, 1 and 10 s: the same
    bits, every element written (the kernel's output starts as NaN)."""
    g = torch.Generator().manual_seed(7)
    n = 4096
    a = torch.randn(n, 9, 9, generator=g, dtype=torch.float64) * 10.0 ** torch.randint(
        -9, -2, (n, 9, 9), generator=g).double()
    c = torch.randn(2, n, 3, 3, generator=g, dtype=torch.float64)
    zero = torch.rand(n, 9, 9, generator=g) < 0.5
    a[zero] = torch.where(torch.rand(int(zero.sum()), generator=g) < 0.5, 0.0, -0.0).double()
    c[0, :, 1, 1], c[1, :, 2, 0], c[1, :, 0, 2] = 0.0, -0.0, 0.0
    for dt_s in (0.1, 1.0, 10.0):
        got = np.full((n, 30, 30), np.nan)
        form_transitions(a.numpy(), c.numpy(), dt_s, got)
        assert torch.equal(_bits(torch.from_numpy(got)), _bits(joint_transitions(a, c, dt_s)))
        assert torch.equal(_bits(joint_transitions_compiled(a, c, dt_s)), _bits(torch.from_numpy(got)))
    with pytest.raises(TypeError, match="float64"):
        joint_transitions_compiled(a.float(), c, 1.0)


def test_a_run_forms_its_nominal_model_through_the_implementation_it_chose(monkeypatch, tmp_path):
    """The compiled backend hands the kernel to the nominal model, the eager one the
    reference; every chunk a shard forms is formed through the run's choice: the unseen-sum
    check's (its first 0.2 h), Λ's calibration's (0.3 h, fault-free) and the run's (0.2 h,
    its faults), and the observability analysis's."""
    assert stages("compiled").transitions is joint_transitions_compiled
    assert stages("torch").transitions is joint_transitions
    from drinsgen.observability import observability_degree
    from drinsgen.pipeline import run_shard
    formed = []
    real = nominal_module.NominalModel.chunk

    def spy(self, k0, n):
        formed.append((self.s.duration_s, self.s.faults.mode, self.transitions))
        return real(self, k0, n)
    monkeypatch.setattr(nominal_module.NominalModel, "chunk", spy)
    monkeypatch.setattr(filter_module, "_UNSEEN", {})  # the check runs, not its earlier answer
    rc = run_config("n_trajectories=2", "duration_h=0.2", "filter.calibration_h=0.3",
                    "filter.calibration_skip_h=0.1", "filter.calibration_trajectories=2",
                    "faults.onset_window_h=[0.05,0.1]", output_dir=str(tmp_path))
    run_shard(rc)
    # the check's and the run's models (0.2 h, the run's faults), Λ's (0.3 h, fault-free)
    assert {(d, m) for d, m, _ in formed} == {(720.0, rc.scenario.faults.mode), (1080.0, "none")}
    assert rc.scenario.faults.mode != "none"
    assert all(t is joint_transitions_compiled for *_, t in formed), formed
    formed.clear()
    observability_degree(rc, (3, 4, 5, 6, 7, 8))
    assert formed and all(t is joint_transitions_compiled for *_, t in formed), formed
