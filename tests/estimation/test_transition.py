"""The nominal model's Φ_k by its compiled kernel: the eager reference's bits, and the door a
run goes through."""

import pytest
import torch
from conftest import run_config, stages

import drinsgen.model.nominal as nominal_module
from drinsgen.estimation.transition import joint_transitions_compiled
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
    bits, and every element written (the output starts as NaN)."""
    g = torch.Generator().manual_seed(7)
    n = 4096
    a = torch.randn(n, 9, 9, generator=g, dtype=torch.float64) * 10.0 ** torch.randint(
        -9, -2, (n, 9, 9), generator=g).double()
    c = torch.randn(2, n, 3, 3, generator=g, dtype=torch.float64)
    zero = torch.rand(n, 9, 9, generator=g) < 0.5
    a[zero] = torch.where(torch.rand(int(zero.sum()), generator=g) < 0.5, 0.0, -0.0).double()
    c[0, :, 1, 1], c[1, :, 2, 0], c[1, :, 0, 2] = 0.0, -0.0, 0.0
    for dt_s in (0.1, 1.0, 10.0):
        got = joint_transitions_compiled(a, c, dt_s)
        assert not got.isnan().any()
        assert torch.equal(_bits(got), _bits(joint_transitions(a, c, dt_s)))
    with pytest.raises(TypeError, match="float64"):
        joint_transitions_compiled(a.float(), c, 1.0)


def test_a_run_forms_its_nominal_model_through_the_implementation_it_chose(monkeypatch, tmp_path):
    """The compiled backend hands the kernel to the nominal model, the eager one the
    reference; every chunk a shard forms (the unseen-sum check's, Λ's calibration's and the
    run's) is formed through the run's choice."""
    assert stages("compiled").transitions is joint_transitions_compiled
    assert stages("torch").transitions is joint_transitions
    from drinsgen.pipeline import run_shard
    formed = []
    real = nominal_module.NominalModel.chunk

    def spy(self, k0, n):
        formed.append(self.transitions)
        return real(self, k0, n)
    monkeypatch.setattr(nominal_module.NominalModel, "chunk", spy)
    run_shard(run_config("n_trajectories=2", "duration_h=0.2", "faults=none",
                         "filter.calibration_h=0.3", "filter.calibration_skip_h=0.1",
                         "filter.calibration_trajectories=2", output_dir=str(tmp_path)))
    assert formed and all(t is joint_transitions_compiled for t in formed), set(formed)
