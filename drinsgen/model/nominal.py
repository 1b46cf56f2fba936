"""What the integrated navigation computer knows: the nominal model of both systems.

The navigation output (here the nominal trajectory), the encoder angles and the calibrated
mounting give, per step, the transition matrices Φ_k of the joint 30-state error model
(shared by every trajectory of a batch): the truth propagates with them and the filter
predicts with them.  Nothing here depends on a trajectory's sensors, faults or noise.

Time grid: step k spans [t_k, t_k+1) with t_k = k·dt.  A chunk of n steps starting at k0
yields samples at t_{k0+1} … t_{k0+n}: Φ_k maps the state at t_k to t_{k+1}, and z is
observed at t_{k+1}.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, replace

import torch

from . import error_model
from .batched import matmul
from .faults import FaultScenario
from .scenario import Scenario, system_mounting

#: a run's first steps are formed three times: by the unseen-sum check (its first 2 h), by
#: Λ's calibration (``filter.calibration_h``, 3 h by default) and by the run itself; for the
#: chunks that start within this horizon, what Φ is formed from (A and the two step-mean
#: C_s^n, 0.24 MB per 300-step chunk) is kept for another nominal model of the same motion
KEPT_HORIZON_S = 3 * 3600.0
#: the most chunks kept (a chunk of 300 steps: 3 h is 36)
KEPT_CHUNKS = 64
_KEPT: OrderedDict = OrderedDict()
_KEPT_LOCK = threading.Lock()  # threads of one process may form chunks at once


def forget_kept_chunks() -> None:
    """Drop every kept chunk (:data:`KEPT_HORIZON_S`): the next model forms its first hours
    again (a benchmark timing a run's whole nominal model starts here)."""
    with _KEPT_LOCK:
        _KEPT.clear()


@dataclass
class NominalChunk:
    """Shared, truth-free quantities for one chunk of n steps."""

    k0: int
    t_s: torch.Tensor  # (n,) sample times t_{k0+1} … t_{k0+n}
    phi: torch.Tensor  # (n, 30, 30) float64, Φ_k from t_k to t_{k+1}


class NominalModel:
    """The navigation computer's model of the scenario: the Φ_k of every chunk.

    Parameters
    ----------
    scenario : Scenario
        The scenario (motion, rotation, mounting, offsets, time grid, observation noise).
    device : torch.device or str, default "cpu"
        Where the chunks' tensors are made.
    transitions : callable, optional
        ``transitions(a, c_mean, dt_s)`` → Φ (n, 30, 30) from A (n, 9, 9) and the step-mean
        C_s^n (2, n, 3, 3): the run's implementation (``Implementation.transitions``, chosen
        once, :mod:`drinsgen.implementation`); by default the eager reference,
        :func:`~drinsgen.model.error_model.joint_transitions`.  Both give the same bits.
    """

    def __init__(self, scenario: Scenario, device="cpu", transitions=None):
        self.s = scenario
        self.device = torch.device(device)
        self.transitions = error_model.joint_transitions if transitions is None else transitions
        self.mount = [system_mounting(scenario, k) for k in (0, 1)]
        # Φ_k depends on neither the run's length nor its faults: the key of the chunks kept
        self._key = (replace(scenario, duration_s=0.0, faults=FaultScenario()), str(self.device))
        try:
            hash(self._key)
        except TypeError:  # a scenario built by hand with a list in it: nothing kept
            self._key = None
        #: (9,) float64 σ of the observation noise in SI, the square root of R's diagonal:
        #: the navigation computer's knowledge of its own observation (the truth draws its
        #: noise with the same σ)
        self.obs_sigma_si = scenario.observation.sigma_si(math.radians(scenario.motion.latitude_deg))

    def imu_to_nav(self, t_s: torch.Tensor, system: int, nav=None) -> torch.Tensor:
        """C_s^n(t) = C_b^n(t) C_{s0}^b C_s^{s0}(t - offset) for system 0 or 1.

        Parameters
        ----------
        t_s : (T,) float64
            Times since the start of navigation (s).
        system : {0, 1}
            0 for system 1, 1 for system 2 (its start offset and mounting apply).
        nav : dict, optional
            :meth:`ShipMotion.sample` at ``t_s``, if already computed.

        Returns
        -------
        (T, 3, 3) float64: C_s^n.
        """
        if nav is None:
            nav = self.s.motion.sample(t_s)
        c_sb = self.s.rotation.imu_to_body(t_s - self.s.offsets_s[system])
        return matmul(matmul(nav["c_bn"], self.mount[system].to(t_s.device)), c_sb)

    def chunk(self, k0: int, n: int) -> NominalChunk:
        """Steps k0 … k0 + n − 1, with C_s^n averaged over each step by the midpoint rule
        (``substeps`` points) and the navigation matrix at its middle.

        Parameters
        ----------
        k0 : int
            Index of the first step.
        n : int
            Number of steps.

        Returns
        -------
        NominalChunk: sample times t_{k0+1} … t_{k0+n} (n,) (s) and transition matrices
        Φ_k (n, 30, 30), float64 SI, new tensors at every call.
        """
        key = (self._key, k0, n)
        keep = self._key is not None and k0 * self.s.dt_s < KEPT_HORIZON_S
        inputs = None
        if keep:
            with _KEPT_LOCK:
                inputs = _KEPT.get(key)
        if inputs is None:
            inputs = self._step_inputs(k0, n)
            if keep:
                with _KEPT_LOCK:
                    _KEPT[key] = inputs
                    while len(_KEPT) > KEPT_CHUNKS:
                        _KEPT.popitem(last=False)
        t_s, a, c_mean = inputs
        return NominalChunk(k0, t_s.clone(), self.transitions(a, c_mean, self.s.dt_s))

    def _step_inputs(self, k0: int, n: int):
        """What Φ_k of steps k0 … k0 + n − 1 is formed from: the sample times t_{k0+1} …
        t_{k0+n} (n,), the navigation matrix A (n, 9, 9) at each step's middle and each
        system's step-mean C_s^n (2, n, 3, 3), from the ship's motion (the costly part)."""
        s, dev = self.s, self.device
        dt = s.dt_s
        k = torch.arange(k0, k0 + n, dtype=torch.float64, device=dev)
        t_start = k * dt
        # midpoint-rule sub-samples for the step mean of C_s^n
        frac = (torch.arange(s.substeps, dtype=torch.float64, device=dev) + 0.5) / s.substeps
        t_sub = (t_start.unsqueeze(1) + frac.unsqueeze(0) * dt).reshape(-1)
        nav_sub = s.motion.sample(t_sub)
        c_mean = torch.stack([self.imu_to_nav(t_sub, a, nav_sub).reshape(n, s.substeps, 3, 3).mean(1)
                              for a in (0, 1)])
        nav_mid = s.motion.navigation(t_start + 0.5 * dt)  # A needs no attitude
        a = error_model.navigation_matrix(nav_mid, s.vertical_damping_period_s)
        return t_start + dt, a, c_mean

    def chunks(self, max_steps: int | None = None, multiple_of: int = 1):
        """The chunks of the run, of ``chunk_steps`` steps (or ``max_steps`` if fewer).

        Parameters
        ----------
        max_steps : int, optional
            Upper bound on the steps per chunk.
        multiple_of : int, default 1
            Every chunk but the last is a whole multiple of this many steps (rounded down,
            and at least one multiple, even beyond ``max_steps``).

        Yields
        ------
        NominalChunk: consecutive chunks covering steps 0 … ``n_steps`` − 1 (the last may
        be shorter).
        """
        steps = self.s.chunk_steps if max_steps is None else max(1, min(self.s.chunk_steps, max_steps))
        steps = max(multiple_of, steps // multiple_of * multiple_of)
        k0 = 0
        while k0 < self.s.n_steps:
            n = min(steps, self.s.n_steps - k0)
            yield self.chunk(k0, n)
            k0 += n


__all__ = ["KEPT_HORIZON_S", "KEPT_CHUNKS", "forget_kept_chunks", "NominalChunk", "NominalModel"]
