"""The truth: what really happens to both systems, which the filter never sees.

Two fidelities behind one door, :func:`make_truth`:

* ``error_state`` (:mod:`.error_state`): the joint 30-state linear error model propagated
  with the nominal transition matrices, sensor errors and faults injected;
* ``strapdown`` (:mod:`.strapdown`): ideal IMU increments along the true motion
  (:mod:`.imu_samples`) with the same sensor errors drive two full nonlinear
  mechanisations (:mod:`.mechanisation`), and the navigation computer forms the
  observation from their outputs.

Both return, chunk by chunk, the true joint error state (B, n, 30) and the observation
(B, n, 9) in SI, from the same per-trajectory random draws (:mod:`.noise`,
:mod:`drinsgen.model.streams`).
"""

from __future__ import annotations

from ..model.faults import FaultLabels
from ..model.scenario import Scenario
from ..model.streams import DATASET
from .error_state import TruthSimulator
from .steps import COMPILED, REFERENCE, TruthSteps


def make_truth(scenario: Scenario, indices, namespace: int = DATASET, device="cpu",
               labels: FaultLabels | None = None, *, steps: TruthSteps):
    """The truth simulator of the scenario's fidelity (``error_state`` or ``strapdown``)
    for the trajectories ``indices`` (global indices), its stages run by ``steps``
    (:class:`~drinsgen.truth.steps.TruthSteps`, the run's choice).

    Parameters
    ----------
    scenario : Scenario
        The scenario; ``scenario.fidelity`` picks the simulator.
    indices : sequence of int
        The B trajectories' global indices (their random streams).
    namespace : int
        The random namespace (:data:`~drinsgen.model.streams.DATASET`, or the calibration's;
        labels drawn outside the dataset's namespace are fault-free).
    device : str or torch.device
        Where the tensors live.
    labels : FaultLabels, optional
        The trajectories' fault labels; drawn from the scenario's fault design when None.
    steps : TruthSteps
        The implementation of each stage (keyword only).

    Returns
    -------
    TruthSimulator or StrapdownTruthSimulator
    """
    if scenario.fidelity == "strapdown":
        from .strapdown import StrapdownTruthSimulator
        return StrapdownTruthSimulator(scenario, indices, namespace, device, labels, steps=steps)
    return TruthSimulator(scenario, indices, namespace, device, labels, steps=steps)


__all__ = ["make_truth", "TruthSimulator", "TruthSteps", "REFERENCE", "COMPILED"]
