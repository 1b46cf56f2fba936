"""Inertial-sensor faults and fault scenarios.

A fault changes one sensor from its onset τ on.  The paper's (eq. 20) are additive bias
changes:

* ``step``: θ_k(i) = θ_{k-1}(i) + D·δ(k - τ), i.e. a bias jump of D at τ;
* ``ramp``: the bias grows linearly from τ and reaches D after ``ramp_s``.

The benchmark adds kinds the paper's model does not describe (applied by
:mod:`drinsgen.truth.unmodelled`; ``magnitude`` is in the unit of :data:`MAGNITUDE_UNITS`):

* ``sf_step``: the sensor's scale factor changes by D (ppm): an error D·u(t) that is seen
  only while the sensor's input u (the rate on a gyro's axis, the specific force on an
  accelerometer's) is large, i.e. during the gimbal flips for a gyro;
* ``noise``: the sensor's white-noise density grows D times (D ≥ 1);
* ``intermittent``: a bias D that switches on and off, with exponentially distributed
  dwells of means ``on_s`` and ``off_s``, on first at τ;
* ``spikes``: bursts of a bias D lasting ``spike_s``, at Poisson times of mean spacing
  ``spike_interval_s``, the first at τ;
* ``random_walk``: a bias that random-walks from τ on, b(t) = D·W((t − τ)/1 h), W a standard
  Wiener process: its 1-σ after one hour is D (a drift whose rate keeps changing).

A scenario assigns to each trajectory either no fault or one fault.  ``paper_mc`` is the
Monte Carlo design of the paper's Table 2: every sensor × three magnitude classes,
onset uniform in a window (24–48 h).  With ``assignment: balanced`` trajectory ``i`` gets
sensor ``i mod n_sensors`` and class ``(i div n_sensors) mod n_classes``, so any 36·k
consecutive trajectories hold every (sensor, class) pair k times; ``random`` draws both.
Onsets are put on the filter grid (a multiple of ``dt_s``), so the truth bias changes
exactly at the labelled time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from .limits import require_positive
from .sensors import N_SENSORS, NO_FAULT, SENSOR_NAMES, is_gyro, sensor_index
from .streams import generator
from .units import DPH, UG

#: the kinds the truth kernel applies as a bias change (paper eq. 20)
BIAS_CHANGE_KINDS = ("step", "ramp")
#: the kinds applied by :mod:`drinsgen.truth.unmodelled`
UNMODELLED_KINDS = ("sf_step", "noise", "intermittent", "spikes", "random_walk")
KINDS = BIAS_CHANGE_KINDS + UNMODELLED_KINDS
#: kinds whose magnitude is a bias (deg/h, µg), comparable across kinds on one axis
BIAS_UNIT_KINDS = ("step", "ramp", "intermittent", "spikes", "random_walk")
#: unit of ``magnitude`` per kind: (gyro, accelerometer)
MAGNITUDE_UNITS = {"step": ("deg/h", "ug"), "ramp": ("deg/h", "ug"),
                   "sf_step": ("ppm", "ppm"), "noise": ("x density", "x density"),
                   "intermittent": ("deg/h", "ug"), "spikes": ("deg/h", "ug"),
                   "random_walk": ("deg/h at 1 h", "ug at 1 h")}
MODES = ("none", "single", "cases", "paper_mc", "sweep")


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
    # parameters of the unmodelled kinds
    on_s: float = 900.0  # intermittent: mean on dwell
    off_s: float = 2700.0  # intermittent: mean off dwell
    spike_s: float = 10.0  # spikes: length of a burst
    spike_interval_s: float = 1800.0  # spikes: mean spacing of the bursts
    # sweep: kind from ``kinds``, magnitude log-uniform in the kind's range, sign random,
    # sensor uniform over ``sensors``, onset uniform in ``onset_window_h``, a fault-free
    # share 1 - fault_fraction
    kinds: tuple[str, ...] = KINDS
    gyro_range_dph: tuple[float, float] = (0.005, 0.3)
    acc_range_ug: tuple[float, float] = (50.0, 3000.0)
    sf_range_ppm: tuple[float, float] = (10.0, 3000.0)
    noise_factor_range: tuple[float, float] = (2.0, 30.0)

    def validate(self, duration_s: float) -> None:
        """Check the fields; ``ValueError`` names the offending ``faults.*`` field.

        Parameters
        ----------
        duration_s : float
            Length of the run (s): every onset and the onset window must lie inside it.
        """
        # mode, kind(s), sign and assignment are choices: the schema's enums check them
        for key in ("ramp_s", "on_s", "off_s", "spike_s", "spike_interval_s"):
            require_positive(f"faults.{key}", getattr(self, key))
        if self.kind == "noise" and self.mode in ("single", "cases"):
            bad = [self.magnitude] if self.mode == "single" else [c["magnitude"] for c in self.cases]
            if any(float(m) < 1.0 for m in bad):
                raise ValueError("faults.magnitude: a noise fault multiplies the white-noise "
                                 f"density; allowed: >= 1, got {min(float(m) for m in bad)}")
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
        if self.mode == "sweep":
            if not self.kinds:
                raise ValueError(f"faults.kinds: empty; allowed: a list among {', '.join(KINDS)}")
            for key in ("gyro_range_dph", "acc_range_ug", "sf_range_ppm", "noise_factor_range"):
                lo, hi = getattr(self, key)
                floor = 1.0 if key == "noise_factor_range" else 0.0
                if not floor < lo <= hi:
                    raise ValueError(f"faults.{key}: [{lo}, {hi}]; allowed: {floor:g} < low <= high")
        if self.mode in ("paper_mc", "sweep"):
            if not self.sensors:
                raise ValueError("faults.sensors: empty; allowed: a list of sensor names "
                                 f"among {', '.join(SENSOR_NAMES)}")
            for k, name in enumerate(self.sensors):
                sensor_index(name, f"faults.sensors[{k}]")
        if self.mode == "paper_mc":
            if len(self.gyro_classes_dph) != len(self.acc_classes_ug) or not self.gyro_classes_dph:
                raise ValueError("faults.gyro_classes_dph / faults.acc_classes_ug: need the "
                                 "same, non-zero number of magnitude classes")
        if self.mode in ("paper_mc", "sweep"):
            lo, hi = self.onset_window_h
            if not 0.0 <= lo <= hi or hi * 3600.0 >= duration_s:
                raise ValueError(
                    f"faults.onset_window_h: [{lo}, {hi}] h must satisfy 0 <= start <= end "
                    f"< duration ({duration_s / 3600.0:g} h)")
            if not 0.0 <= self.fault_fraction <= 1.0:
                raise ValueError(f"faults.fault_fraction: {self.fault_fraction}; allowed: 0..1")

    @property
    def n_classes(self) -> int:
        """Number of magnitude classes of the ``paper_mc`` design."""
        return len(self.gyro_classes_dph)


@dataclass
class FaultLabels:
    """Per-trajectory fault labels, shapes (B,).

    ``kind`` is the design's kind (``"mixed"`` for a sweep); ``kinds`` (B,) each run's
    (``"none"`` for a fault-free run).  The parameters of the kinds (``ramp_s``, ``on_s``,
    ``off_s``, ``spike_s``, ``spike_interval_s``) are the design's."""

    sensor: np.ndarray  # int, -1 = none
    onset_s: np.ndarray  # float64, NaN = none
    magnitude: np.ndarray  # float64 in the kind's unit (MAGNITUDE_UNITS), NaN = none
    magnitude_class: np.ndarray  # int, 1-based class, 0 = none or not a class design
    kind: str = "step"
    ramp_s: float = 0.0
    magnitude_si: np.ndarray = field(default=None)
    kinds: np.ndarray = field(default=None)
    on_s: float = 900.0
    off_s: float = 2700.0
    spike_s: float = 10.0
    spike_interval_s: float = 1800.0

    def __post_init__(self):
        if self.kinds is None:
            self.kinds = np.where(self.sensor >= 0, self.kind, "none").astype(object)
        if self.magnitude_si is None:
            bias = np.isin(self.kinds, BIAS_UNIT_KINDS)
            scale = np.where(bias, np.where(self.sensor < 6, DPH, UG), 1.0)
            self.magnitude_si = np.where(self.sensor >= 0, self.magnitude * scale, 0.0)

    def subset(self, sl) -> "FaultLabels":
        """The labels of runs ``sl`` (a slice or index array)."""
        return dataclasses.replace(self, sensor=self.sensor[sl], onset_s=self.onset_s[sl],
                                   magnitude=self.magnitude[sl],
                                   magnitude_class=self.magnitude_class[sl],
                                   magnitude_si=self.magnitude_si[sl], kinds=self.kinds[sl])

    @property
    def kind_code(self) -> np.ndarray:
        """(B,) int64: each run's kind as its index in :data:`KINDS` (−1: none)."""
        return np.array([KINDS.index(k) if k in KINDS else -1 for k in self.kinds], np.int64)

    def parameters(self) -> dict:
        """The kinds' parameters (s), as stored with ``/labels/fault_kind``."""
        return {"ramp_s": self.ramp_s, "on_s": self.on_s, "off_s": self.off_s,
                "spike_s": self.spike_s, "spike_interval_s": self.spike_interval_s}


def _log_uniform(u: float, lo: float, hi: float) -> float:
    return math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))


def draw_labels(scenario: FaultScenario, seed: int, indices, dt_s: float) -> FaultLabels:
    """Fault labels for trajectories ``indices`` (global indices, so shards agree).

    Parameters
    ----------
    scenario : FaultScenario
        The fault design.
    seed : int
        The dataset seed (``paper_mc`` and ``sweep`` draw from each trajectory's
        ``"scenario"`` stream).
    indices : sequence of int, length B
        Global trajectory indices.
    dt_s : float
        Filter step (s): onsets are rounded up to a multiple of it.

    Returns
    -------
    FaultLabels: (B,) arrays; magnitudes in the kind's unit (:data:`MAGNITUDE_UNITS`).
    """
    n = len(indices)
    sensor = np.full(n, NO_FAULT, dtype=np.int64)
    onset = np.full(n, np.nan)
    magnitude = np.full(n, np.nan)
    klass = np.zeros(n, dtype=np.int64)
    kinds = np.full(n, "none", dtype=object)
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
    elif scenario.mode in ("paper_mc", "sweep"):
        chosen = [sensor_index(s) for s in scenario.sensors]
        lo, hi = (x * 3600.0 for x in scenario.onset_window_h)
        for b, i in enumerate(indices):
            rng = generator(seed, i, "scenario")
            u_fault, u_sensor, u_class, u_onset, u_sign = rng.random(5)
            if u_fault >= scenario.fault_fraction:
                continue
            sgn = -1.0 if ((scenario.sign == "random" or scenario.mode == "sweep")
                           and u_sign < 0.5) else 1.0
            if scenario.mode == "sweep":
                u_kind, u_mag = rng.random(2)  # after the five: the design's draws stay
                s = chosen[int(u_sensor * len(chosen))]
                kind = scenario.kinds[int(u_kind * len(scenario.kinds))]
                rng_key = {"sf_step": "sf_range_ppm", "noise": "noise_factor_range"}.get(
                    kind, "gyro_range_dph" if is_gyro(s) else "acc_range_ug")
                value = _log_uniform(u_mag, *getattr(scenario, rng_key))
                kinds[b] = kind
                magnitude[b] = value if kind == "noise" else sgn * value
            else:
                if scenario.assignment == "balanced":
                    s = chosen[i % len(chosen)]
                    c = (i // len(chosen)) % scenario.n_classes
                else:
                    s = chosen[int(u_sensor * len(chosen))]
                    c = int(u_class * scenario.n_classes)
                klass[b] = c + 1
                mags = scenario.gyro_classes_dph if is_gyro(s) else scenario.acc_classes_ug
                magnitude[b] = sgn * mags[c]
            sensor[b] = s
            onset[b] = min(np.ceil((lo + u_onset * (hi - lo)) / dt_s) * dt_s, hi)
    if scenario.mode != "sweep":
        kinds[sensor >= 0] = scenario.kind
    return FaultLabels(sensor, onset, magnitude, klass,
                       "mixed" if scenario.mode == "sweep" else scenario.kind,
                       scenario.ramp_s, kinds=kinds, on_s=scenario.on_s, off_s=scenario.off_s,
                       spike_s=scenario.spike_s, spike_interval_s=scenario.spike_interval_s)


def fault_bias(labels: FaultLabels, t_s: torch.Tensor) -> torch.Tensor:
    """Additive bias of every sensor at times ``t_s`` from the bias-change kinds (paper
    eq. 20); the other kinds are :mod:`drinsgen.truth.unmodelled`'s.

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
    m/s² (accelerometers); zero for a fault-free trajectory, a fault of another kind and
    before the onset.
    """
    dev, dt = t_s.device, t_s.dtype
    code = labels.kind_code
    sensor = torch.as_tensor(np.where(code >= len(BIAS_CHANGE_KINDS), NO_FAULT, labels.sensor), device=dev)
    ramp = torch.as_tensor(code == KINDS.index("ramp"), device=dev).unsqueeze(1)
    onset = torch.as_tensor(np.nan_to_num(labels.onset_s, nan=np.inf), dtype=dt, device=dev)
    mag = torch.as_tensor(labels.magnitude_si, dtype=dt, device=dev)
    since = t_s.unsqueeze(0) - onset.unsqueeze(1)  # (B, T)
    shape = torch.where(ramp, (since / labels.ramp_s).clamp(0.0, 1.0), (since >= 0).to(dt))
    value = mag.unsqueeze(1) * shape
    out = torch.zeros(len(sensor), t_s.shape[0], N_SENSORS, dtype=dt, device=dev)
    faulty = torch.nonzero(sensor >= 0).flatten()
    out[faulty, :, sensor[faulty]] = value[faulty]  # (faulty, T): each its own sensor
    return out


__all__ = ["KINDS", "BIAS_UNIT_KINDS", "MAGNITUDE_UNITS", "MODES", "FaultScenario", "FaultLabels",
           "draw_labels", "fault_bias"]
