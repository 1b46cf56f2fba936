"""A learned sequence model on the raw observations: a small causal temporal convolutional
network (TCN: dilated causal 1-D convolutions with residual connections, Bai, Kolter and
Koltun 2018, after WaveNet's, van den Oord et al. 2016), trained on a ``train`` split, its
threshold set on a ``val`` split at a stated false-alarm rate, run causally over any
dataset stored the same way through the :class:`~drinsgen.detection.base.Detector`
interface (``drinsgen-detect detector=sequence``).

Input per bin j of ``bin_s`` (:mod:`.observations`): x_j = asinh(Δm_j / c) (9,), the change
of the interval means of z in units of its white-noise σ, divided by c, the spread of Δm
over the training split's fault-free bins, and compressed by asinh so that the large
excursions of the unmodelled error sources do not dominate.  The network

    h⁰ = W_in x,   hˡ = hˡ⁻¹ + ReLU(Σ_{i<K} W_{l,i} hˡ⁻¹_{j − i·2ˡ}),   l = 0 … L−1,
    logits_j = W_out h^L_j   (13: none, then the 12 sensors)

sees bins j − R + 1 … j only (receptive field R = 1 + (K − 1)(2^L − 1) bins; 127 bins,
2.1 h at the defaults), with the bins before the first taken as x = 0.  Its statistic is
the log-odds of a fault, ℓ_j = log Σ_{i≥1} exp(logits_{j,i}) − logits_{j,0}, normalised as
s_j = exp(ℓ_j − ℓ*) (alarm iff ℓ_j > ℓ*), held from the end of bin j to the end of the
next; it blames argmax_{i≥1} logits_{j,i} − 1.  ℓ* is the lowest level at which the
rising edges of ℓ > ℓ* on the validation split's fault-free stretches (fault-free runs,
and faulty runs before their onset) come at most ``false_alarm_per_h`` per hour
(:func:`~drinsgen.detection.observations.threshold_for_rate`).

Training: cross-entropy per bin (class 0 before the labelled onset and in fault-free runs,
1 + sensor from it on), "none" and the faults weighted half each
(:func:`~drinsgen.detection.learned.class_weights`), Adam on random crops of ``crop_bins``
bins with their R − 1 bins of context; seeded (``seed``), with
``torch.use_deterministic_algorithms``, so the same seed on the same machine and thread
count gives the same weights.  It uses CUDA where ``torch.cuda.is_available()`` (chosen
once, logged), else the CPU.  The training time depends on ``steps``, ``crops_per_step``
and ``crop_bins``, not on the split's size: on the `paper` tier's ``train`` ``full`` split
(160 runs × 72 h, z at 1 s: 691 200 bins) the defaults trained in 108 s, 128 s with
reading and binning z, on the shared 2-core development machine (19 373 parameters, an
84 kB model file; 2026-12-22).

The model file (``torch.save``; read back with ``torch.load(weights_only=True)``, no
pickled code) holds the state dict and plain metadata: the format, the architecture, the
storage the features depend on (z's interval, ``reduce``, ``dt_s``, σ of z), the training
and validation datasets' names and config hashes, the seed, the training time, the
parameter count and the file's size.  :func:`load_sequence` refuses a dataset stored
otherwise.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import io
import logging
import os
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from .. import __version__
from ..io.data import Dataset
from ..model.sensors import N_SENSORS
from .base import DetectorInput, DetectorMeta
from .learned import class_weights
from .observations import (bin_samples, check_stored, dataset_changes, held, input_bins, stored_like,
                           threshold_for_rate, z_interval_s)
from .offline import OBSERVATION_AXIS

log = logging.getLogger("drinsgen")

FORMAT = "drinsgen-sequence/1"
N_CLASSES = 1 + N_SENSORS


@dataclass(frozen=True)
class SequenceSettings:
    """Settings of the sequence detector (``sequence`` in ``conf/detect.yaml``), all fixed
    when it is trained.

    ``bin_s`` (s) the interval of the means of z; ``channels``, ``levels`` (dilations 1,
    2, …, 2^(levels−1)) and ``kernel`` the network; ``crop_bins``, ``crops_per_step``,
    ``steps`` and ``learning_rate`` the training; ``false_alarm_per_h`` the rate its
    threshold is set at on the validation split; ``seed``."""

    bin_s: float = 60.0
    channels: int = 32
    levels: int = 6
    kernel: int = 3
    crop_bins: int = 256
    crops_per_step: int = 16
    steps: int = 300
    learning_rate: float = 3e-3
    false_alarm_per_h: float = 0.01
    seed: int = 0

    def validate(self, z_every_s: float) -> None:
        """Refuse a setting outside its range, naming it (``sequence.<key>: value; allowed: …``).

        Parameters
        ----------
        z_every_s : float
            The stored interval of the training data's z (s): ``bin_s`` must be a whole
            multiple of it.
        """
        bin_samples(self.bin_s, z_every_s, "sequence.bin_s")
        for key, least in (("channels", 1), ("levels", 1), ("crop_bins", 1), ("crops_per_step", 1),
                           ("steps", 1), ("kernel", 2)):
            value = getattr(self, key)
            if isinstance(value, bool) or not float(value).is_integer() or value < least:
                raise ValueError(f"sequence.{key}: {value}; allowed: an integer >= {least}")
        if not self.learning_rate > 0:
            raise ValueError(f"sequence.learning_rate: {self.learning_rate}; allowed: > 0")
        if not self.false_alarm_per_h > 0:
            raise ValueError(f"sequence.false_alarm_per_h: {self.false_alarm_per_h}; allowed: > 0")


class CausalTCN(torch.nn.Module):
    """The network of the module docstring, on valid (unpadded) convolutions: an input of
    L + R − 1 bins gives the logits of its last L.

    Parameters
    ----------
    channels, levels, kernel : int
        Width C, depth L (dilations 2^l) and kernel size K.
    scale : (9,) float
        c, the spread of Δm on the training split's fault-free bins (σ of z).
    """

    def __init__(self, channels: int, levels: int, kernel: int, scale):
        super().__init__()
        self.dilations = [2 ** i for i in range(levels)]
        self.kernel = kernel
        self.register_buffer("scale", torch.as_tensor(np.asarray(scale, dtype=np.float32)))
        self.inp = torch.nn.Conv1d(9, channels, 1)
        self.convs = torch.nn.ModuleList(torch.nn.Conv1d(channels, channels, kernel, dilation=d)
                                         for d in self.dilations)
        self.out = torch.nn.Conv1d(channels, N_CLASSES, 1)

    @property
    def receptive_field(self) -> int:
        """R, bins seen by one output."""
        return 1 + (self.kernel - 1) * sum(self.dilations)

    def features(self, dm: torch.Tensor) -> torch.Tensor:
        """Δm (…, 9) in σ → x = asinh(Δm / c) (…, 9) float32."""
        return torch.asinh(dm.to(self.scale.dtype) / self.scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, L + R − 1, 9) → logits (B, L, 13)."""
        h = self.inp(x.transpose(1, 2))
        K = self.kernel
        for conv, d in zip(self.convs, self.dilations):
            # the dilated convolution as one product with its K taps side by side: the same
            # sums as conv1d, whose dilated backward pass on the CPU is several times slower
            n = h.shape[-1] - (K - 1) * d
            taps = torch.cat([h[..., i * d:i * d + n] for i in range(K)], 1)  # (B, K·C, n)
            w = conv.weight.permute(0, 2, 1).reshape(conv.out_channels, -1)
            h = h[..., (K - 1) * d:] + torch.relu(torch.matmul(w, taps) + conv.bias[:, None])
        return self.out(h).transpose(1, 2)


def log_odds(logits: torch.Tensor) -> torch.Tensor:
    """ℓ = log Σ_{i≥1} exp(logits_i) − logits_0 (…,), the log-odds of a fault."""
    return torch.logsumexp(logits[..., 1:], -1) - logits[..., 0]


def pick_device() -> torch.device:
    """CUDA where available, else the CPU (chosen once per training or detector, logged)."""
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    log.info("sequence: on %s", device)
    return device


class SequenceDetector:
    """A trained :class:`CausalTCN` as a :class:`~drinsgen.detection.base.Detector` on z.

    Parameters
    ----------
    net : CausalTCN
        Trained.
    metadata : dict
        What :func:`fit_sequence` recorded (``storage``, ``settings``, ``decision``, …).
    device : torch.device, optional
        Where the network runs (default :func:`pick_device`).
    """

    name = "sequence"
    isolates = True
    time_axis = OBSERVATION_AXIS

    def __init__(self, net: CausalTCN, metadata: dict, device=None):
        self.device = pick_device() if device is None else torch.device(device)
        self.net = net.to(self.device).eval()
        self.metadata = metadata
        self.threshold = float(metadata["decision"]["log_odds_threshold"])
        st, dec, tr = metadata["settings"], metadata["decision"], metadata["training"]
        self.description = (f"causal TCN ({metadata['parameters']} parameters, receptive field "
                            f"{net.receptive_field} bins) on the {st['bin_s']:g} s means of z, "
                            f"trained on {tr['name']} ({tr['config_hash']}); alarm at the "
                            f"log-odds of a fault over {self.threshold:.3g}, set at "
                            f"{dec['false_alarm_per_h']:g} false alarms per hour on "
                            f"{dec['name']}")

    def reset(self, meta: DetectorMeta) -> None:
        B, R = meta.n_trajectories, self.net.receptive_field
        self.bins = input_bins(self.metadata["storage"], self.metadata["settings"]["bin_s"], meta.dt_s,
                               "sequence", "trained")
        self.hist = torch.zeros(B, R - 1, 9, dtype=self.net.scale.dtype, device=self.device)
        self.carried = (torch.zeros(B, dtype=torch.float64), torch.full((B,), -1),
                        torch.zeros(B, dtype=torch.bool))

    def update(self, chunk: DetectorInput):
        dm, last = self.bins.update(chunk.z)
        n = chunk.z.shape[1]
        if dm.shape[1]:
            with torch.no_grad():
                x = torch.cat([self.hist, self.net.features(dm.to(self.device))], 1)
                logits = self.net(x).to(torch.float64).cpu()
            self.hist = x[:, x.shape[1] - self.hist.shape[1]:]
        else:  # no bin completed in this chunk: every sample holds the last one's values
            logits = torch.zeros(dm.shape[0], 0, N_CLASSES, dtype=torch.float64)
        excess = log_odds(logits) - self.threshold
        statistic = torch.exp(torch.clamp(excess, max=50.0))  # > 1 iff ℓ > ℓ*
        sensor = torch.argmax(logits[..., 1:], -1)
        s, c0 = held(statistic, last, n, self.carried[0])
        who, c1 = held(sensor, last, n, self.carried[1])
        on, c2 = held(excess > 0, last, n, self.carried[2])
        self.carried = (c0, c1, c2)
        return s, who, on


@contextlib.contextmanager
def deterministic(seed: int):
    """Seeded, deterministic algorithms inside; the global settings restored after."""
    was = torch.are_deterministic_algorithms_enabled()
    # cuBLAS is deterministic only with a fixed workspace (read when its handle is made)
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            yield
    finally:
        torch.use_deterministic_algorithms(was)


def _targets(ds: Dataset, t_end: np.ndarray) -> np.ndarray:
    """(R, J) class per bin: 1 + sensor from the labelled onset on, else 0."""
    sensor = ds.labels["fault_sensor"].astype(np.int64)
    onset = np.where(sensor >= 0, np.nan_to_num(ds.labels["fault_time_s"].astype(np.float64),
                                                nan=np.inf), np.inf)
    return np.where(t_end[None, :] >= onset[:, None], sensor[:, None] + 1, 0)


def _train(net: CausalTCN, x: torch.Tensor, y: torch.Tensor, settings: SequenceSettings,
           device: torch.device) -> float:
    """Adam on random crops of the padded inputs x (N, J + R − 1, 9) against y (N, J);
    returns the final mean loss of the last 20 steps."""
    N, J = y.shape
    L, R = min(settings.crop_bins, J), net.receptive_field
    flat = y.reshape(-1).cpu().numpy()
    table = np.zeros(N_CLASSES)
    table[flat] = class_weights(flat)  # every row of a class has its class's weight
    weight = torch.as_tensor(table, dtype=torch.float32, device=device)
    opt = torch.optim.Adam(net.parameters(), lr=settings.learning_rate)
    gen = torch.Generator().manual_seed(settings.seed)
    offsets = torch.arange(L + R - 1, device=device)
    losses = []
    for _ in range(settings.steps):
        # the crops drawn on the CPU: the same on every device
        runs = torch.randint(N, (settings.crops_per_step,), generator=gen).to(device)
        start = torch.randint(J - L + 1, (settings.crops_per_step,), generator=gen).to(device)
        cols = start[:, None] + offsets[None, :]
        xb = x[runs[:, None], cols]
        yb = y[runs[:, None], cols[:, R - 1:] - (R - 1)]
        logits = net(xb)
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, N_CLASSES), yb.reshape(-1),
                                                 weight=weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return float(np.mean(losses[-20:]))


def sequence_log_odds(net: CausalTCN, dm: np.ndarray, device, batch: int = 64) -> np.ndarray:
    """ℓ (R, J) float64 of whole runs' Δm (R, J, 9), each from its start (x = 0 before)."""
    out = []
    with torch.no_grad():
        for i in range(0, len(dm), batch):
            x = net.features(torch.from_numpy(dm[i:i + batch]).to(device))
            x = torch.nn.functional.pad(x, (0, 0, net.receptive_field - 1, 0))
            out.append(log_odds(net(x)).to(torch.float64).cpu().numpy())
    return np.concatenate(out)


def fit_sequence(train: Dataset, val: Dataset, settings: SequenceSettings = SequenceSettings(),
                 batch: int = 256, device=None) -> tuple[CausalTCN, dict]:
    """Train the sequence detector on ``train``, set its threshold on ``val``.

    Parameters
    ----------
    train, val : Dataset
        Stored alike (:func:`~drinsgen.detection.observations.check_stored`); their labels
        are the targets and the fault-free stretches.
    settings : SequenceSettings
    batch : int
        Trajectories read at once (memory only).
    device : str or torch.device, optional
        Default :func:`pick_device`.

    Returns
    -------
    (CausalTCN, metadata); :func:`save_sequence` writes them, :class:`SequenceDetector`
    applies them.
    """
    every = z_interval_s(train)
    settings.validate(every)
    check_stored(stored_like(train), val, "val")
    device = pick_device() if device is None else torch.device(device)
    dm, t_end = dataset_changes(train, settings.bin_s, batch)
    if dm.shape[1] < 2:
        raise ValueError(f"dataset: {train.name} holds {dm.shape[1]} bins of sequence.bin_s "
                         f"({settings.bin_s:g} s) per run; allowed: runs of at least two")
    y = _targets(train, t_end)
    if not (y > 0).any() or not (y == 0).any():
        what = "faulty" if not (y > 0).any() else "fault-free"
        raise ValueError(f"dataset: {train.name} has no {what} bins to learn from; allowed: a "
                         "training dataset with faults and fault-free stretches")
    scale = dm[y == 0].std(0).astype(np.float64) + 1e-6
    started = time.perf_counter()
    with deterministic(settings.seed):
        net = CausalTCN(settings.channels, settings.levels, settings.kernel, scale).to(device)
        x = net.features(torch.from_numpy(dm).to(device))
        x = torch.nn.functional.pad(x, (0, 0, net.receptive_field - 1, 0))
        final_loss = _train(net, x, torch.from_numpy(y).to(device), settings, device)
    training_s = time.perf_counter() - started
    net.eval()
    dm_v, t_v = dataset_changes(val, settings.bin_s, batch)
    sensor_v = val.labels["fault_sensor"]
    end = np.where(sensor_v >= 0, np.nan_to_num(val.labels["fault_time_s"].astype(np.float64),
                                                nan=np.inf), np.inf)
    cut = threshold_for_rate(sequence_log_odds(net, dm_v, device), t_v, end,
                             settings.false_alarm_per_h)
    metadata = {
        "format": FORMAT,
        "architecture": {"channels": settings.channels, "levels": settings.levels,
                         "kernel": settings.kernel, "receptive_field_bins": net.receptive_field},
        "settings": asdict(settings),
        "storage": stored_like(train),
        "decision": {"log_odds_threshold": cut["threshold"], "false_alarm_per_h": cut["false_alarm_per_h"],
                     "false_alarms": cut["false_alarms"], "hours": cut["hours"], "name": val.name,
                     "config_hash": str(val.attrs["config_hash"])},
        "training": {"name": train.name, "config_hash": str(train.attrs["config_hash"]),
                     "n_runs": int(train.n_runs), "n_bins": int(y.size),
                     "class_counts": {str(int(c)): int((y == c).sum()) for c in np.unique(y)},
                     "seed": settings.seed, "training_s": round(training_s, 3),
                     "device": str(device), "threads": torch.get_num_threads(),
                     "final_loss": final_loss},
        "parameters": int(sum(p.numel() for p in net.parameters())),
        "torch_version": str(torch.__version__), "drinsgen_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    return net.cpu(), metadata


def save_sequence(path: str, net: CausalTCN, metadata: dict) -> str:
    """Write the state dict and the metadata to ``path`` with ``torch.save`` (atomically);
    ``file_bytes``, the file's own size, is set in the file and in ``metadata``."""
    state = {k: v.detach().cpu() for k, v in net.state_dict().items()}
    meta = {**metadata, "file_bytes": 2 ** 31 - 1}  # the same pickled width as the final size
    for _ in range(3):
        buf = io.BytesIO()
        torch.save({"format": FORMAT, "state_dict": state, "metadata": meta}, buf)
        if meta["file_bytes"] == buf.tell():
            break
        meta = {**meta, "file_bytes": buf.tell()}
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = f"{path}.{os.getpid()}.partial"
    with open(tmp, "wb") as f:
        f.write(buf.getvalue())
    os.replace(tmp, path)
    metadata["file_bytes"] = meta["file_bytes"]
    return path


def load_sequence(path: str, ds: Dataset | None = None, device=None) -> SequenceDetector:
    """The sequence detector saved in ``path`` (``torch.load(weights_only=True)``), checked
    against dataset ``ds`` when given (refused if stored otherwise than the training one)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"model: {path}: no such file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a truncated or foreign file: say which
        raise ValueError(f"model: {path}: not a drinsgen sequence-detector file "
                         f"({type(e).__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ValueError(f"model: {path}: not a drinsgen sequence-detector file (format {FORMAT})")
    meta = blob["metadata"]
    if ds is not None:
        check_stored(meta["storage"], ds, f"model {path}")
    arch = meta["architecture"]
    net = CausalTCN(arch["channels"], arch["levels"], arch["kernel"], np.ones(9))
    net.load_state_dict(blob["state_dict"])
    return SequenceDetector(net, meta, device)


__all__ = ["SequenceSettings", "SequenceDetector", "CausalTCN", "fit_sequence", "save_sequence",
           "load_sequence", "sequence_log_odds", "log_odds", "pick_device", "deterministic",
           "FORMAT"]
