"""Inertial-sensor faults and fault scenarios.

A fault is an additive change of one sensor's bias from its onset τ on (paper eq. 20):

* ``step``: θ_k(i) = θ_{k-1}(i) + D·δ(k - τ), i.e. a bias jump of D at τ;
* ``ramp``: the bias grows linearly from τ and reaches D after ``ramp_s``.

A scenario assigns to each trajectory either no fault or one fault.  ``paper_mc`` is the
Monte Carlo design of the paper's Table 2: every sensor × three magnitude classes,
onset uniform in a window (24–48 h).  With ``assignment: balanced`` trajectory ``i`` gets
sensor ``i mod n_sensors`` and class ``(i div n_sensors) mod n_classes``, so any 36·k
consecutive trajectories hold every (sensor, class) pair k times; ``random`` draws both.
Onsets are put on the filter grid (a multiple of ``dt_s``), so the truth bias changes
exactly at the labelled time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from .sensors import N_SENSORS, NO_FAULT, SENSOR_NAMES, is_gyro, sensor_index
from .streams import generator
from .units import DPH, UG

KINDS = ("step", "ramp")
MODES = ("none", "single", "cases", "paper_mc")


@dataclass(frozen=True)
class FaultScenario:
    mode: str = "none"
    kind: str = "step"
    ramp_s: float = 600.0
    # single
    sensor: str = "gyro1_x"
    onset_s: float = 86400.0
    magnitude: float = 0.2  # deg/h for a gyro, µg for an accelerometer
    # cases: trajectory i gets cases[i mod len(cases)], each {sensor, magnitude, onset_s}
    cases: tuple = ()
    # paper_mc
    sensors: tuple[str, ...] = SENSOR_NAMES
    gyro_classes_dph: tuple[float, ...] = (0.1, 0.2, 0.3)
    acc_classes_ug: tuple[float, ...] = (1000.0, 2000.0, 3000.0)
    onset_window_h: tuple[float, float] = (24.0, 48.0)
    fault_fraction: float = 1.0
    assignment: str = "balanced"
    sign: str = "positive"

    def validate(self, duration_s: float) -> None:
        """Check the fields; ``ValueError`` names the offending ``faults.*`` field.

        Parameters
        ----------
        duration_s : float
            Length of the run (s): every onset and the onset window must lie inside it.
        """
        if self.mode not in MODES:
            raise ValueError(f"faults.mode: {self.mode!r}; allowed: {', '.join(MODES)}")
        if self.kind not in KINDS:
            raise ValueError(f"faults.kind: {self.kind!r}; allowed: {', '.join(KINDS)}")
        if self.kind == "ramp" and self.ramp_s <= 0:
            raise ValueError(f"faults.ramp_s: must be > 0, got {self.ramp_s}")
        if self.sign not in ("positive", "random"):
            raise ValueError(f"faults.sign: {self.sign!r}; allowed: positive, random")
        if self.mode == "single":
            sensor_index(self.sensor, "faults.sensor")
            if not 0.0 <= self.onset_s < duration_s:
                raise ValueError(
                    f"faults.onset_s: {self.onset_s} s is outside the run; allowed: "
                    f"0 <= onset_s < duration ({duration_s:g} s)")
        if self.mode == "cases":
            if not self.cases:
                raise ValueError("faults.cases: empty; allowed: a list of {sensor, magnitude, onset_s}")
            for k, case in enumerate(self.cases):
                extra = set(case) - {"sensor", "magnitude", "onset_s"}
                if extra or not {"sensor", "magnitude", "onset_s"} <= set(case):
                    raise ValueError(f"faults.cases[{k}]: needs exactly the keys sensor, magnitude, "
                                     f"onset_s; got {sorted(case)}")
                sensor_index(case["sensor"], f"faults.cases[{k}].sensor")
                if not 0.0 <= float(case["onset_s"]) < duration_s:
                    raise ValueError(f"faults.cases[{k}].onset_s: {case['onset_s']} s is outside "
                                     f"the run; allowed: 0 <= onset_s < duration ({duration_s:g} s)")
        if self.mode == "paper_mc":
            if not self.sensors:
                raise ValueError("faults.sensors: empty; allowed: a list of sensor names "
                                 f"among {', '.join(SENSOR_NAMES)}")
            for k, name in enumerate(self.sensors):
                sensor_index(name, f"faults.sensors[{k}]")
            if len(self.gyro_classes_dph) != len(self.acc_classes_ug) or not self.gyro_classes_dph:
                raise ValueError("faults.gyro_classes_dph / faults.acc_classes_ug: need the "
                                 "same, non-zero number of magnitude classes")
            lo, hi = self.onset_window_h
            if not 0.0 <= lo <= hi or hi * 3600.0 >= duration_s:
                raise ValueError(
                    f"faults.onset_window_h: [{lo}, {hi}] h must satisfy 0 <= start <= end "
                    f"< duration ({duration_s / 3600.0:g} h)")
            if not 0.0 <= self.fault_fraction <= 1.0:
                raise ValueError(f"faults.fault_fraction: {self.fault_fraction}; allowed: 0..1")
            if self.assignment not in ("balanced", "random"):
                raise ValueError(f"faults.assignment: {self.assignment!r}; allowed: balanced, random")

    @property
    def n_classes(self) -> int:
        """Number of magnitude classes of the ``paper_mc`` design."""
        return len(self.gyro_classes_dph)


@dataclass
class FaultLabels:
    """Per-trajectory fault labels, shapes (B,)."""

    sensor: np.ndarray  # int, -1 = none
    onset_s: np.ndarray  # float64, NaN = none
    magnitude: np.ndarray  # float64 in deg/h or µg, NaN = none
    magnitude_class: np.ndarray  # int, 1-based class, 0 = none or not a class design
    kind: str = "step"
    ramp_s: float = 0.0
    magnitude_si: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.magnitude_si is None:
            scale = np.where(self.sensor < 6, DPH, UG)
            self.magnitude_si = np.where(self.sensor >= 0, self.magnitude * scale, 0.0)


def draw_labels(scenario: FaultScenario, seed: int, indices, dt_s: float) -> FaultLabels:
    """Fault labels for trajectories ``indices`` (global indices, so shards agree).

    Parameters
    ----------
    scenario : FaultScenario
        The fault design.
    seed : int
        The dataset seed (``paper_mc`` draws from each trajectory's ``"scenario"`` stream).
    indices : sequence of int, length B
        Global trajectory indices.
    dt_s : float
        Filter step (s): onsets are rounded up to a multiple of it.

    Returns
    -------
    FaultLabels: (B,) arrays; magnitudes in deg/h (gyros) and µg (accelerometers).
    """
    n = len(indices)
    sensor = np.full(n, NO_FAULT, dtype=np.int64)
    onset = np.full(n, np.nan)
    magnitude = np.full(n, np.nan)
    klass = np.zeros(n, dtype=np.int64)
    if scenario.mode == "single":
        sensor[:] = sensor_index(scenario.sensor)
        onset[:] = np.ceil(scenario.onset_s / dt_s - 1e-9) * dt_s
        magnitude[:] = scenario.magnitude
    elif scenario.mode == "cases":
        for b, i in enumerate(indices):
            case = scenario.cases[i % len(scenario.cases)]
            sensor[b] = sensor_index(case["sensor"])
            onset[b] = np.ceil(float(case["onset_s"]) / dt_s - 1e-9) * dt_s
            magnitude[b] = float(case["magnitude"])
    elif scenario.mode == "paper_mc":
        chosen = [sensor_index(s) for s in scenario.sensors]
        lo, hi = (x * 3600.0 for x in scenario.onset_window_h)
        for b, i in enumerate(indices):
            rng = generator(seed, i, "scenario")
            u_fault, u_sensor, u_class, u_onset, u_sign = rng.random(5)
            if u_fault >= scenario.fault_fraction:
                continue
            if scenario.assignment == "balanced":
                s = chosen[i % len(chosen)]
                c = (i // len(chosen)) % scenario.n_classes
            else:
                s = chosen[int(u_sensor * len(chosen))]
                c = int(u_class * scenario.n_classes)
            sensor[b] = s
            klass[b] = c + 1
            mags = scenario.gyro_classes_dph if is_gyro(s) else scenario.acc_classes_ug
            sgn = -1.0 if (scenario.sign == "random" and u_sign < 0.5) else 1.0
            magnitude[b] = sgn * mags[c]
            onset[b] = min(np.ceil((lo + u_onset * (hi - lo)) / dt_s) * dt_s, hi)
    return FaultLabels(sensor, onset, magnitude, klass, scenario.kind,
                       scenario.ramp_s if scenario.kind == "ramp" else 0.0)


def fault_bias(labels: FaultLabels, t_s: torch.Tensor) -> torch.Tensor:
    """Additive bias of every sensor at times ``t_s`` (paper eq. 20).

    A step is active for ``t >= onset``; a ramp is ``D·clip((t - onset)/ramp_s, 0, 1)``.

    Parameters
    ----------
    labels : FaultLabels
        The B trajectories' faults (``magnitude_si`` gives D).
    t_s : (T,) float
        Times since the start of navigation (s).

    Returns
    -------
    (B, T, 12) in ``t_s.dtype``: the fault bias per sensor (sensor order), rad/s (gyros) and
    m/s² (accelerometers); zero for a fault-free trajectory and before the onset.
    """
    dev, dt = t_s.device, t_s.dtype
    sensor = torch.as_tensor(labels.sensor, device=dev)
    onset = torch.as_tensor(np.nan_to_num(labels.onset_s, nan=np.inf), dtype=dt, device=dev)
    mag = torch.as_tensor(labels.magnitude_si, dtype=dt, device=dev)
    since = t_s.unsqueeze(0) - onset.unsqueeze(1)  # (B, T)
    if labels.kind == "ramp":
        shape = (since / labels.ramp_s).clamp(0.0, 1.0)
    else:
        shape = (since >= 0).to(dt)
    value = mag.unsqueeze(1) * shape
    out = torch.zeros(len(sensor), t_s.shape[0], N_SENSORS, dtype=dt, device=dev)
    faulty = torch.nonzero(sensor >= 0).flatten()
    out[faulty, :, sensor[faulty]] = value[faulty]  # (faulty, T): each its own sensor
    return out
