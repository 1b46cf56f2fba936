"""Reading drinsgen datasets: one shard file, a folder of shards, or a run/multirun folder
(whose jobs' ``.hydra/config.yaml`` name the ``output_dir`` their shards went to).

    >>> ds = open_dataset("datasets/paper_table2")       # doctest: +SKIP
    >>> ds.n_runs, ds.labels["fault_sensor"][:5]
    >>> z = ds.series("observations/z")                   # (B, Tz, 9) on ds.times("observations/z")
    >>> z / ds.observation_sigma                          # in units of its noise σ
    >>> for run in ds.trajectories(): ...                 # one dict per trajectory
    >>> torch_ds = TrajectoryDataset(ds)                  # for learning detectors

A folder may hold shards of several configurations (the jobs of a sweep);
:func:`open_datasets` returns one :class:`Dataset` per configuration, and
:func:`open_dataset` insists there is exactly one.  :func:`write_virtual_index` joins the
shards of a dataset into a single HDF5 file of virtual datasets (no data copied).
"""

from __future__ import annotations

import glob
import os
import re
from dataclasses import dataclass, field

import h5py
import numpy as np
import torch
import yaml

from .definitions import DetectorRecord, concatenate_records
from .storage import SCHEMA, read_detector, shard_filename

#: every stored (B, T, …) series, each on its own time axis (the path of its (T,) times):
#: the filter's outputs every ``store.every_s`` on ``/time_s``, the raw observations z every
#: ``store.z_every_s`` on ``/observations/time_s`` (the same times only when the two are equal)
TIME_AXES = {"residuals": "time_s", "innovation/variance": "time_s", "innovation/nis": "time_s",
             "estimates/theta": "time_s", "diagnosis/d": "time_s", "diagnosis/fading": "time_s",
             "truth/x": "time_s", "observations/z": "observations/time_s"}
#: what :meth:`Dataset.series`, :meth:`Dataset.iter_chunks` and :meth:`Dataset.trajectories` serve
SERIES = tuple(TIME_AXES)
STREAMS = SERIES  # the name iter_chunks' callers knew
#: trajectories × stored samples per block that :meth:`Dataset.iter_chunks` reads by default
#: (with the seven filter arrays, 53 float32 values per sample-row: about 110 MB a block)
BLOCK_SAMPLE_ROWS = 1 << 19
PER_RUN = ("labels", "verdicts", "scores")


class DatasetError(ValueError):
    """A file that is not a complete drinsgen shard of a supported schema."""


def _check_shard(path: str) -> dict:
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path}: not a readable HDF5 file (truncated or foreign): {e}") from None
    with f:
        schema = f.attrs.get("schema")
        if schema is None:
            raise DatasetError(f"{path}: not a drinsgen shard (no 'schema' attribute)")
        if schema != SCHEMA:
            raise DatasetError(f"{path}: schema {schema!r} is not supported; this drinsgen reads {SCHEMA!r}")
        if not f.attrs.get("complete", False):
            raise DatasetError(f"{path}: shard is incomplete (its writer did not finish)")
        for name in ("time_s", "labels/fault_sensor", "verdicts/alarm", "scores/pre"):
            if name not in f:
                raise DatasetError(f"{path}: shard is missing {name!r}")
        return {"path": path, "config_hash": f.attrs["config_hash"], "shard": int(f.attrs["shard"]),
                "first": int(f.attrs["first_trajectory"]), "n": int(f.attrs["n_trajectories"]),
                "T": int(f["time_s"].shape[0])}


_INTERPOLATION = re.compile(r"\$\{([^${}]+)\}")


def _lookup(tree: dict, dotted: str):
    node = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(dotted)
        node = node[part]
    return node


def job_output_dir(job_dir: str) -> str | None:
    """The ``output_dir`` a drinsgen Hydra job (a run or multirun job folder holding
    ``.hydra/config.yaml``) wrote its shard to, resolved as the job resolved it:
    ``${hydra:runtime.cwd}`` and the like from ``.hydra/hydra.yaml``, other ``${key}`` from
    the config, a relative path against the job's working directory.  None for a job that
    writes no shard (another task, or not a drinsgen job: e.g. drinseval's own folder).

    Parameters
    ----------
    job_dir : str
        The job folder (the one holding ``.hydra/``).

    Returns
    -------
    str or None: the normalised output folder.

    Raises ``DatasetError`` for an interpolation it cannot resolve.
    """
    hydra_dir = os.path.join(job_dir, ".hydra")
    with open(os.path.join(hydra_dir, "config.yaml")) as f:
        cfg = yaml.safe_load(f) or {}
    if not isinstance(cfg, dict) or cfg.get("task", "generate") != "generate" \
            or "output_dir" not in cfg or "n_trajectories" not in cfg:
        return None
    hydra_cfg = {}
    if os.path.exists(os.path.join(hydra_dir, "hydra.yaml")):
        with open(os.path.join(hydra_dir, "hydra.yaml")) as f:
            hydra_cfg = (yaml.safe_load(f) or {}).get("hydra", {})

    def resolve(text: str, depth: int = 0) -> str:
        def one(match):
            key = match.group(1).strip()
            try:
                value = _lookup(hydra_cfg, key[len("hydra:"):]) if key.startswith("hydra:") else _lookup(cfg, key)
            except KeyError:
                raise DatasetError(f"{job_dir}: cannot resolve ${{{key}}} in its output_dir "
                                   f"{cfg['output_dir']!r} (.hydra/config.yaml)") from None
            return resolve(str(value), depth + 1) if depth < 10 else str(value)
        return _INTERPOLATION.sub(one, text)

    out = resolve(str(cfg["output_dir"]))
    if not os.path.isabs(out):
        out = os.path.join(str(_lookup(hydra_cfg, "runtime.cwd")) if "runtime" in hydra_cfg else job_dir, out)
    return os.path.normpath(out)


def _job_shards(path: str) -> list[str]:
    """The shards that the Hydra jobs under ``path`` wrote elsewhere (a multirun writes its
    shards to each job's ``output_dir``, not under ``multirun/DATE/TIME``)."""
    found = []
    for cfg_path in sorted(glob.glob(os.path.join(path, "**", ".hydra", "config.yaml"), recursive=True)):
        job_dir = os.path.dirname(os.path.dirname(cfg_path))
        out = job_output_dir(job_dir)
        if out is None or os.path.realpath(out) == os.path.realpath(job_dir):
            # a run's own record inside its dataset folder (hydra.run.dir is output_dir):
            # the folder's shards are found as files, and a run that failed names none
            continue
        with open(cfg_path) as f:
            shard = int((yaml.safe_load(f) or {}).get("shard", 0))
        expected = os.path.join(out, shard_filename(shard))
        if not os.path.isfile(expected):
            raise FileNotFoundError(
                f"{job_dir}: this job's output_dir {out} (from .hydra/config.yaml) holds no shard "
                f"{shard_filename(shard)}; did the job fail, or was its dataset moved?")
        found.append(expected)
    return found


def shard_paths(path: str) -> list[str]:
    """The shard files under ``path``: a file; or a folder searched recursively, together
    with the shards its Hydra job folders (``*/.hydra/config.yaml``: a run or multirun
    folder) name through their ``output_dir``.

    Parameters
    ----------
    path : str
        A shard file, or a folder (dataset, run or multirun).

    Returns
    -------
    list of str: the shard paths, sorted, each file once.

    Raises ``FileNotFoundError`` if ``path`` holds none, or a job's shard is missing.
    """
    if os.path.isfile(path):
        return [path]
    if not os.path.isdir(path):
        raise FileNotFoundError(f"{path}: no such file or folder; allowed: a shard file, a dataset "
                                "folder or a multirun folder")
    found = glob.glob(os.path.join(path, "**", "shard-*.h5"), recursive=True) + _job_shards(path)
    unique = {os.path.realpath(p): p for p in found}
    if not unique:
        raise no_shards_error(path)
    return sorted(unique.values())


def no_shards_error(path: str) -> FileNotFoundError:
    """The error for a folder without a complete shard: naming the incomplete ones
    (``shard-*.h5.partial``, a job still writing or one that was killed) if that is all
    there is.

    Parameters
    ----------
    path : str
        The folder searched (recursively).
    """
    partial = sorted(glob.glob(os.path.join(path, "**", "shard-*.h5.partial"), recursive=True))
    if partial:
        more = f" and {len(partial) - 1} more" if len(partial) > 1 else ""
        return FileNotFoundError(
            f"{path}: found only an incomplete shard, {partial[0]}{more} (its writer has not "
            "finished: a job still running, or one that was stopped); allowed: a complete "
            "shard-*.h5, made by running the job again")
    return FileNotFoundError(f"{path}: no drinsgen shard files (shard-*.h5) in this folder, "
                             "and no drinsgen job folder (.hydra/config.yaml) that names one")


@dataclass
class Block:
    """One block of :meth:`Dataset.iter_chunks`: b trajectories × t stored samples.

    Attributes
    ----------
    runs : (b,) int64
        Global run positions (rows of :attr:`Dataset.labels`).
    start : int
        Position of the block's first sample on its time axis (``time_axis``).
    time_s : (t,) float64
        The block's sample times (s since navigation start), from that axis.
    arrays : dict of str to (b, t, …) float32
        The requested arrays, as stored.
    first, last : bool
        Whether this is the first (``start == 0``) or the last time block of these runs.
    time_axis : str
        The stored times the block's samples are on: ``"time_s"`` (the filter's series) or
        ``"observations/time_s"`` (``observations/z``); see :data:`TIME_AXES`.
    """

    runs: np.ndarray
    start: int
    time_s: np.ndarray
    arrays: dict
    first: bool
    last: bool
    time_axis: str = "time_s"


@dataclass
class Dataset:
    """The shards of one configuration, ordered by trajectory index."""

    shards: list[dict]
    attrs: dict = field(default_factory=dict)

    @property
    def paths(self) -> list[str]:
        return [s["path"] for s in self.shards]

    @property
    def n_runs(self) -> int:
        return sum(s["n"] for s in self.shards)

    @property
    def config(self) -> dict:
        return yaml.safe_load(self.attrs["config"])

    @property
    def name(self) -> str:
        return str(self.config.get("dataset_name", os.path.basename(os.path.dirname(self.paths[0]))))

    def _concat(self, group: str) -> dict[str, np.ndarray]:
        out: dict[str, list] = {}
        for p in self.paths:
            with h5py.File(p, "r") as f:
                for k, v in f[group].items():
                    out.setdefault(k, []).append(v[...])
        return {k: np.concatenate(v) for k, v in out.items()}

    @property
    def labels(self) -> dict[str, np.ndarray]:
        return self._concat("labels")

    @property
    def verdicts(self) -> dict[str, np.ndarray]:
        return self._concat("verdicts")

    @property
    def scores(self) -> dict[str, np.ndarray]:
        return self._concat("scores")

    @property
    def detector_names(self) -> list[str]:
        """Names of the detectors stored under ``/detectors`` (those of the first shard; every
        shard of a configuration holds the same)."""
        with h5py.File(self.paths[0], "r") as f:
            return sorted(f["detectors"].keys()) if "detectors" in f else []

    def detector(self, name: str) -> DetectorRecord:
        """One stored detector's record over every run of the dataset (shards concatenated).

        Parameters
        ----------
        name : str
            One of :attr:`detector_names`.

        Returns
        -------
        DetectorRecord: (B,) verdicts with normalised (B,) scores, and the (B, G) operating
        curve if stored.
        """
        names = self.detector_names
        if name not in names:
            raise KeyError(f"detector {name!r}: not in {self.name}; stored: {', '.join(names) or 'none'}")
        parts = []
        for p in self.paths:
            with h5py.File(p, "r") as f:
                if f"detectors/{name}" not in f:
                    raise DatasetError(f"{p}: no detectors/{name}, which the first shard has")
                parts.append(read_detector(f[f"detectors/{name}"]))
        return concatenate_records(parts)

    @property
    def thresholds(self) -> np.ndarray:
        with h5py.File(self.paths[0], "r") as f:
            return np.asarray(f["scores"].attrs["thresholds"])

    @property
    def time_s(self) -> np.ndarray:
        """(T,) float64: the sample times (s) of the filter's series (``/time_s``)."""
        return self.times("residuals")

    def times(self, name: str) -> np.ndarray:
        """The sample times of series ``name``: ``/observations/time_s`` (every
        ``store.z_every_s``) for ``observations/z``, ``/time_s`` (every ``store.every_s``)
        for the others.

        Parameters
        ----------
        name : str
            One of :data:`SERIES`.

        Returns
        -------
        (T,) float64: s since the start of navigation.
        """
        axis = _axis(name)
        with h5py.File(self.paths[0], "r") as f:
            if axis not in f:
                raise KeyError(f"{self.paths[0]}: no {axis!r} (a shard older than the observations?)")
            return f[axis][...]

    @property
    def observation_sigma(self) -> np.ndarray:
        """(9,) float64: the white-noise σ of each component of ``observations/z`` (rad, m/s,
        rad, m; the order of its ``components`` attribute), from the dataset's config: what
        the filter's R assumes (:func:`observation_sigma`)."""
        return observation_sigma(self.config)

    def series(self, name: str, runs=None) -> np.ndarray:
        """A (B, T, …) array (``residuals``, ``observations/z``, ``estimates/theta``, …) for
        the global run positions ``runs`` (all if None), on its own time axis
        (:meth:`times`).

        Parameters
        ----------
        name : str
            One of :data:`SERIES`.
        runs : (B,) int, optional
            Global run positions in [0, ``n_runs``), any order, repeats allowed.

        Returns
        -------
        (B, T, …) as stored (float32), in the order of ``runs``: ``residuals`` and
        ``innovation/variance`` (B, T, 9) SI (SI²), ``innovation/nis`` (B, T),
        ``estimates/theta`` and ``diagnosis/d`` (B, T, 12) (deg/h, µg), ``diagnosis/fading``
        (B, T), ``truth/x`` (B, T, 30) SI, all on :attr:`time_s`; ``observations/z``
        (B, Tz, 9) SI (rad, m/s, rad, m) on ``times("observations/z")``.
        """
        _axis(name)
        runs = np.arange(self.n_runs) if runs is None else np.asarray(runs, dtype=np.int64)
        if runs.size and (runs.min() < 0 or runs.max() >= self.n_runs):
            raise IndexError(f"runs must lie in [0, {self.n_runs})")
        order = np.argsort(runs, kind="stable")
        wanted = runs[order]
        parts, offset = [], 0
        for s in self.shards:
            local = wanted[(wanted >= offset) & (wanted < offset + s["n"])] - offset
            if len(local):
                with h5py.File(s["path"], "r") as f:
                    if name not in f:
                        raise KeyError(f"{s['path']}: no {name!r} (store.truth=false?)")
                    uniq, inverse = np.unique(local, return_inverse=True)
                    parts.append(f[name][uniq][inverse])
            offset += s["n"]
        out = np.concatenate(parts)
        result = np.empty_like(out)
        result[order] = out
        return result

    def iter_chunks(self, names, batch: int = 256, samples: int | None = None, runs=None):
        """Stream stored arrays block by block: per block of ``batch`` trajectories, its
        stored samples in blocks of ``samples``, each read from the files on its own.

        Memory is bounded by the block (``batch`` × ``samples`` × the named arrays), not by
        the dataset: a block reads only its hyperslab of each shard it spans (a block of
        trajectories may straddle shards).  The time blocks of one trajectory block come
        in order, so a causal detector can run over them with its state carried on.

        Parameters
        ----------
        names : sequence of str
            Arrays of :data:`SERIES` (``residuals``, ``innovation/nis``, ``observations/z``,
            …), all on one time axis (:data:`TIME_AXES`): ``observations/z`` is on
            ``/observations/time_s``, which differs from the others' ``/time_s`` when
            ``store.z_every_s != store.every_s``; a call with names on both is refused
            unless the two axes hold the same times.
        batch : int
            Trajectories per block (the last one may be smaller).
        samples : int, optional
            Stored samples per block (the last one may be smaller); default
            :data:`BLOCK_SAMPLE_ROWS` // ``batch``.
        runs : slice or (R,) int, optional
            Global run positions to stream, ascending (default all); blocks are formed over
            them in that order.

        Yields
        ------
        Block
            ``runs`` (b,) global run positions, ``start`` the first stored sample of the
            block on its axis, ``time_s`` (t,) its times (s), ``time_axis`` which axis
            that is, ``arrays`` the named (b, t, …) float32 arrays as stored (units as in
            :meth:`series`), ``first``/``last`` whether it is the first/last time block
            of its trajectories.
        """
        names = list(names)
        axes = {}
        for name in names:
            axes.setdefault(_axis(name), []).append(name)
        axis = next(iter(axes), "time_s")
        time_s = self.times(axes[axis][0]) if names else self.time_s
        for other in list(axes)[1:]:
            t_other = self.times(axes[other][0])
            if not np.array_equal(t_other, time_s):
                raise ValueError(
                    f"names: {', '.join(axes[axis])} on /{axis} ({len(time_s)} samples) and "
                    f"{', '.join(axes[other])} on /{other} ({len(t_other)} samples): different "
                    "time axes (store.z_every_s != store.every_s); allowed: names of one axis "
                    "per call (one iter_chunks for observations/z, another for the rest)")
        if not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ValueError(f"batch: {batch!r}; allowed: an integer >= 1")
        if samples is None:
            samples = max(1, BLOCK_SAMPLE_ROWS // batch)
        if not isinstance(samples, (int, np.integer)) or samples < 1:
            raise ValueError(f"samples: {samples!r}; allowed: an integer >= 1")
        if runs is None or isinstance(runs, slice):
            positions = np.arange(self.n_runs)[runs or slice(None)]
        else:
            positions = np.asarray(runs, dtype=np.int64).reshape(-1)
        if positions.size and (positions.min() < 0 or positions.max() >= self.n_runs
                               or np.any(np.diff(positions) <= 0)):
            raise IndexError(f"runs must be ascending positions in [0, {self.n_runs})")
        T = len(time_s)
        starts = np.cumsum([0] + [s["n"] for s in self.shards])
        files = {}
        try:
            for s in self.shards:
                # a chunk cache of 16 MiB holds a block's time row of chunks of one array, so
                # consecutive time blocks do not decompress a chunk twice
                f = h5py.File(s["path"], "r", rdcc_nbytes=16 << 20)
                files[s["path"]] = f
                for name in names:
                    if name not in f:
                        raise KeyError(f"{s['path']}: no {name!r}"
                                       + (" (store.truth=false?)" if name == "truth/x" else ""))
                    if f[name].shape[1] != T:
                        raise DatasetError(f"{s['path']}: {name!r} holds {f[name].shape[1]} samples, "
                                           f"not the {T} of /{axis} (a shard of another layout?)")
            for b0 in range(0, len(positions), batch):
                block_runs = positions[b0:b0 + batch]
                shard_of = np.searchsorted(starts, block_runs, side="right") - 1
                for t0 in range(0, T, samples):
                    t1 = min(T, t0 + samples)
                    arrays = {}
                    for name in names:
                        parts = []
                        for k in np.unique(shard_of):
                            local = block_runs[shard_of == k] - starts[k]
                            ds = files[self.shards[k]["path"]][name]
                            if local[-1] - local[0] + 1 == len(local):  # contiguous: one hyperslab
                                parts.append(ds[int(local[0]):int(local[-1]) + 1, t0:t1])
                            else:
                                parts.append(ds[local, t0:t1])
                        arrays[name] = np.concatenate(parts) if len(parts) > 1 else parts[0]
                    yield Block(block_runs, t0, time_s[t0:t1], arrays, t0 == 0, t1 == T, axis)
        finally:
            for f in files.values():
                f.close()

    def trajectories(self):
        """Iterate over runs: one dict per run, of numpy values.

        Yields
        ------
        dict
            ``labels/<k>`` and ``verdicts/<k>`` (scalars), every stored series of
            :data:`SERIES` as (T, …) (``observations/z`` (Tz, 9)), ``time_s`` (T,) and
            ``observations/time_s`` (Tz,) their times (s; shared by every run), and ``run``
            (the run's position in the dataset).
        """
        offset = 0
        for s in self.shards:
            with h5py.File(s["path"], "r") as f:
                names = [n for n in SERIES if n in f]
                axes = {a: f[a][...] for a in set(TIME_AXES.values()) if a in f}
                for b in range(s["n"]):
                    run = {f"labels/{k}": v[b] for k, v in f["labels"].items()}
                    run.update({f"verdicts/{k}": v[b] for k, v in f["verdicts"].items()})
                    run.update({n: f[n][b] for n in names})
                    run.update(axes)
                    run["run"] = offset + b
                    yield run
            offset += s["n"]


def _axis(name: str) -> str:
    """The time axis of series ``name`` (:data:`TIME_AXES`); ``KeyError`` naming the allowed."""
    if name not in TIME_AXES:
        raise KeyError(f"{name!r}: not a stored series; allowed: {', '.join(SERIES)}")
    return TIME_AXES[name]


def observation_sigma(config: dict) -> np.ndarray:
    """The white-noise σ of each component of the observations z that a dataset's filter
    assumes (the square root of R's diagonal, as the generator's nominal model forms it).

    Parameters
    ----------
    config : dict
        A dataset's stored config (:attr:`Dataset.config`): its ``observation`` section
        (keys left out take :class:`~drinsgen.model.observation.ObservationNoise`'s
        defaults) and ``trajectory.latitude_deg``, at which the horizontal position σ (m)
        becomes the latitude and longitude differences' (rad).

    Returns
    -------
    (9,) float64: σ in SI, in the order of ``/observations/z``'s ``components`` (attitude
    differences rad, velocity m/s, latitude and longitude rad, the two heights m).
    """
    from ..model.observation import ObservationNoise
    from ..model.trajectory import ShipMotion
    obs = {k: v for k, v in (config.get("observation") or {}).items()
           if k in ObservationNoise.__dataclass_fields__}
    lat = (config.get("trajectory") or {}).get("latitude_deg",
                                              ShipMotion.__dataclass_fields__["latitude_deg"].default)
    return ObservationNoise(**obs).sigma_si(np.radians(float(lat))).numpy()


def open_datasets(path: str) -> list[Dataset]:
    """One :class:`Dataset` per configuration found under ``path``.

    Parameters
    ----------
    path : str
        A shard file or a folder (see :func:`shard_paths`).

    Returns
    -------
    list of Dataset: one per ``config_hash``, shards ordered by first trajectory.

    Raises ``DatasetError`` for an invalid or incomplete shard, or a shard given twice.
    """
    groups: dict[str, list[dict]] = {}
    for p in shard_paths(path):
        info = _check_shard(p)
        groups.setdefault(info["config_hash"], []).append(info)
    out = []
    for shards in groups.values():
        shards.sort(key=lambda s: s["first"])
        seen = set()
        for s in shards:
            if s["shard"] in seen:
                raise DatasetError(f"{s['path']}: shard {s['shard']} appears twice for the same configuration")
            seen.add(s["shard"])
        with h5py.File(shards[0]["path"], "r") as f:
            attrs = dict(f.attrs)
        out.append(Dataset(shards, attrs))
    return out


def open_dataset(path: str) -> Dataset:
    """The one :class:`Dataset` under ``path``.

    Parameters
    ----------
    path : str
        A shard file or a folder (see :func:`shard_paths`).

    Returns
    -------
    Dataset. Raises ``DatasetError`` if ``path`` holds shards of more than one configuration.
    """
    found = open_datasets(path)
    if len(found) != 1:
        raise DatasetError(f"{path}: holds {len(found)} configurations; use open_datasets() "
                           "or point at one of their folders")
    return found[0]


def write_virtual_index(ds: Dataset, out_path: str) -> str:
    """One HDF5 file whose (B, T, …) arrays are virtual datasets over the shards, plus the
    concatenated per-run groups; the shards stay where they are (relative paths).

    Parameters
    ----------
    ds : Dataset
        The dataset to index.
    out_path : str
        The index file to write (overwritten).

    Returns
    -------
    str: ``out_path``.
    """
    base = os.path.dirname(os.path.abspath(out_path))
    with h5py.File(out_path, "w") as out:
        out.attrs.update({k: v for k, v in ds.attrs.items() if k not in ("shard", "first_trajectory")})
        out.attrs["n_trajectories"] = ds.n_runs
        out.attrs["shards"] = [os.path.relpath(p, base) for p in ds.paths]
        out.create_dataset("time_s", data=ds.time_s)
        with h5py.File(ds.paths[0], "r") as f0:
            if "observations/time_s" in f0:  # observations/z's own axis
                out.create_dataset("observations/time_s", data=f0["observations/time_s"][...])
        for group in PER_RUN:
            g = out.create_group(group)
            for k, v in ds._concat(group).items():
                g.create_dataset(k, data=v)
        with h5py.File(ds.paths[0], "r") as f0:
            names = [(n, f0[n].shape[1:], f0[n].dtype, dict(f0[n].attrs)) for n in SERIES if n in f0]
        for name, tail, dtype, attrs in names:
            layout = h5py.VirtualLayout(shape=(ds.n_runs,) + tail, dtype=dtype)
            offset = 0
            for s in ds.shards:
                layout[offset:offset + s["n"]] = h5py.VirtualSource(
                    os.path.relpath(s["path"], base), name, shape=(s["n"],) + tail)
                offset += s["n"]
            out.create_virtual_dataset(name, layout, fillvalue=np.nan)
            out[name].attrs.update(attrs)
    return out_path


class TrajectoryDataset(torch.utils.data.Dataset):
    """A ``torch.utils.data.Dataset`` of runs for learning detectors.

    Item ``i``: ``{"residuals": (T, 9), "theta": (T, 12), "d": (T, 12), "fading": (T,),
    "fault_sensor": int (-1 none), "fault_time_s": float (NaN none), "fault_magnitude": float,
    "fault_kind": str, "time_s": (T,)}``: the series as float32 tensors, the labels as
    Python values (``fault_kind`` ``"step"`` in shards that store none).  Files are opened
    lazily in each worker.

    Parameters
    ----------
    dataset : Dataset or str
        An open dataset, or its path: a shard file or a folder of one configuration's
        shards (:func:`open_dataset`).
    """

    def __init__(self, dataset: Dataset | str):
        self.ds = open_dataset(dataset) if isinstance(dataset, str) else dataset
        self._index = [(s["path"], b) for s in self.ds.shards for b in range(s["n"])]
        self._files: dict[str, h5py.File] = {}
        self._time = torch.as_tensor(self.ds.time_s, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self._index)

    def _file(self, path):
        if path not in self._files:
            self._files[path] = h5py.File(path, "r")
        return self._files[path]

    def __getitem__(self, i):
        path, b = self._index[i]
        f = self._file(path)
        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
        return {"residuals": t(f["residuals"][b]), "theta": t(f["estimates/theta"][b]),
                "d": t(f["diagnosis/d"][b]), "fading": t(f["diagnosis/fading"][b]),
                "fault_sensor": int(f["labels/fault_sensor"][b]),
                "fault_time_s": float(f["labels/fault_time_s"][b]),
                "fault_magnitude": float(f["labels/fault_magnitude"][b]),
                "fault_kind": f["labels/fault_kind"][b].decode() if "labels/fault_kind" in f else "step",
                "time_s": self._time}

    def __getstate__(self):  # h5py handles do not pickle: reopen in the worker
        state = self.__dict__.copy()
        state["_files"] = {}
        return state


#: the HDF5 chunk cache of each file a :class:`WindowDataset` opens
WINDOW_CACHE_BYTES = 256 << 20


class WindowDataset(torch.utils.data.Dataset):
    """Fixed-length windows over every run of a dataset, for sequence models.

    Item ``i``: ``{"x": (W, C) float32, "fault": 0. or 1., "sensor": int, "run": int,
    "end_s": float}``: the inputs over the window (stacked along C; by default the raw
    observations z, each component divided by its observation-noise σ from the dataset's
    config: radians, m/s, and metres made comparable), whether the run's fault is active at the window's end
    (onset ≤ end), the faulty sensor then (else −1), the run's index in the dataset and the
    window's end time (s).  Windows of ``window_s`` start every ``stride_s`` (default: one
    window length) from the first sample; the labels are targets, never inputs.

    Parameters
    ----------
    dataset : Dataset or str
        The dataset (or its path).
    inputs : tuple of str
        Stored (B, T, …) arrays on one time grid: ``observations/z`` (at ``z_every_s``) or
        any of ``residuals``, ``innovation/variance``, ``innovation/nis``,
        ``estimates/theta``, ``diagnosis/d``, ``diagnosis/fading`` (at ``every_s``).
    window_s, stride_s : float
        Window length and spacing (s), whole multiples of the inputs' sample interval.
    """

    def __init__(self, dataset: Dataset | str, inputs=("observations/z",), window_s: float = 600.0,
                 stride_s: float | None = None):
        self.ds = open_dataset(dataset) if isinstance(dataset, str) else dataset
        self.inputs = tuple(inputs)
        grids = {TIME_AXES.get(name, "time_s") for name in self.inputs}
        if len(grids) != 1:
            raise ValueError(f"inputs: {', '.join(self.inputs)} are on different time grids; allowed: "
                             "observations/z alone, or series stored every store.every_s")
        with h5py.File(self.ds.paths[0], "r") as f:
            self.time_s = f[grids.pop()][...]
            missing = [n for n in self.inputs if n not in f]
            if missing:
                raise ValueError(f"inputs: {missing[0]!r} is not in {self.ds.paths[0]}")
        dt = float(self.time_s[1] - self.time_s[0]) if len(self.time_s) > 1 else 1.0
        self.length = int(round(window_s / dt))
        self.stride = int(round((stride_s or window_s) / dt))
        if self.length < 1 or self.length > len(self.time_s) or self.stride < 1:
            raise ValueError(f"window_s: {window_s} s with samples every {dt:g} s over "
                             f"{self.time_s[-1]:g} s; allowed: one sample up to the whole run")
        self.scale = {}
        if "observations/z" in self.inputs:
            self.scale["observations/z"] = self.ds.observation_sigma
        starts = np.arange(0, len(self.time_s) - self.length + 1, self.stride)
        self._index = [(s["path"], b, run0 + b, k) for run0, s in zip(
            np.cumsum([0] + [s["n"] for s in self.ds.shards])[:-1], self.ds.shards)
            for b in range(s["n"]) for k in starts]
        lab = self.ds.labels
        self.onset = np.where(lab["fault_sensor"] >= 0, lab["fault_time_s"], np.inf)
        self.sensor = lab["fault_sensor"].astype(int)
        self._files: dict[str, h5py.File] = {}

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, i):
        path, b, run, k = self._index[i]
        if path not in self._files:
            # a chunk holds 64 runs × 256 samples: a cache of a shard's observations lets
            # each chunk be decompressed once however the windows are visited
            self._files[path] = h5py.File(path, "r", rdcc_nbytes=WINDOW_CACHE_BYTES, rdcc_nslots=100_003)
        f = self._files[path]
        parts = []
        for name in self.inputs:
            a = np.asarray(f[name][b, k:k + self.length], dtype=np.float64)
            a = a.reshape(self.length, -1)
            if name in self.scale:
                a = a / self.scale[name]
            parts.append(a)
        end = float(self.time_s[k + self.length - 1])
        active = self.onset[run] <= end
        return {"x": torch.as_tensor(np.concatenate(parts, 1), dtype=torch.float32),
                "fault": torch.tensor(float(active)), "sensor": int(self.sensor[run]) if active else -1,
                "run": run, "end_s": end}

    def __getstate__(self):  # h5py handles do not pickle: reopen in the worker
        state = self.__dict__.copy()
        state["_files"] = {}
        return state


__all__ = ["TIME_AXES", "SERIES", "STREAMS", "BLOCK_SAMPLE_ROWS", "PER_RUN", "DatasetError",
           "job_output_dir", "shard_paths", "no_shards_error", "Block", "Dataset",
           "observation_sigma", "open_datasets", "open_dataset", "write_virtual_index",
           "TrajectoryDataset", "WINDOW_CACHE_BYTES", "WindowDataset"]
