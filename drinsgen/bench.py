"""Benchmark: trajectory-steps per second of the generator, against the baselines a user
would otherwise pick, and against the machine's own GEMM roofline.

    python -m drinsgen.bench            # quick: B = 1, 100, 1000; a few minutes
    python -m drinsgen.bench --full     # adds B = 4000, longer runs, memory at 6 h vs 72 h
    python -m drinsgen.bench --json results.json
    python -m drinsgen.bench --forms --repeats 7 --threads 1   # steadier ratios, busy machine

One trajectory-step = one filter step of one trajectory.  Every measurement runs in a fresh
subprocess, so the peak resident memory it reports is its own; with ``--repeats N`` it is
timed N times there and the least time kept (a neighbour only ever adds time), and
``--threads T`` runs it on T threads.  Measured in one run:

* ``pipeline``: simulate + filter + diagnose + write HDF5 (``run_shard``), after a short
  run that loads the compiled kernels (its time is reported as ``warmup_seconds``);
  ``pipeline_serial``: the same with the truth made on the filters' thread instead of one
  chunk ahead in its own (``drinsgen.pipeline.TRUTH_AHEAD`` off);
* ``filter``: the filter alone, as the pipeline runs it (on the CPU: the compiled kernel of
  :mod:`drinsgen.kernels.filter`);
* ``truth``: the error-state truth alone (its compiled kernel: noise, sensor errors,
  propagation, observations), z only, as the pipeline runs it;
* ``dense``: the eager PyTorch reference step (``backend=torch``, the device path);
* ``filterpy``: ``filterpy.kalman.KalmanFilter``, 30 states and the same 9 observations,
  one trajectory at a time (``pip install -e .[bench]``);
* ``torchkf``: torch-kf's batched ``KalmanFilter`` (PyTorch, every trajectory at once), the
  same model, Φ_k given at each predict, one predict and one update a step (``pip install
  -e .[bench]``);
* ``nominal``: the nominal model alone (the ship's motion, A, the step-mean C_s^n and Φ_k
  of every chunk, as a run forms them: Φ by its compiled kernel), every chunk formed anew;
  its rate is per trajectory-step of the batch it serves (B × steps / seconds), so that it
  adds up with the stages above; ``nominal_reference``: the same with Φ by the eager
  reference (what ``backend=torch`` runs; the threads still as a compiled run's, PyTorch on
  one);
* ``writer``: the shard writer alone (:class:`drinsgen.io.storage.ShardWriter`, its chunks
  deflated by ISA-L), given the series of B trajectories as the pipeline gives them, a
  300 s chunk at a time (float32 noise of the observations' scales, drawn before the
  timing); ``writer_hdf5``: the same slices written into the same datasets, chunks and
  filters through HDF5's own deflate (zlib at level 4, what 0.10.0 wrote), its chunk cache
  holding a batch's time row of chunks; rates per trajectory-step of the series;
* ``gemm``: the machine's GEMM rate in the same dtype (a 1024² matrix product);
* ``strapdown``: the truth of ``fidelity=strapdown`` alone (ideal increments, two 100 Hz
  mechanisations, truth and observations), as trajectory-hours per minute.

Each mode instead runs one comparison, its measurements alternating (``--help``;
docs/performance.md): ``--baselines`` the headline (the pipeline against torch-kf and
filterpy); ``--tiers`` the tiers' own commands, whole (``--busy``: beside a busy core);
``--floor`` the ``realistic`` tier's filters and truth alone, added up for its full split;
``--nominal``, ``--storage`` and ``--ahead`` the nominal model, the shard writer and the
truth one chunk ahead, each against what it replaced; ``--forms``, ``--detectors`` and
``--realism`` the covariance's forms, the detectors' and the error sources' costs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

from .cli import comma_choices

#: nonzero columns per row of A, G₁ and G₂ (the blocks of Φ_y the kernel multiplies, see
#: :mod:`drinsgen.kernels.filter`) for the paper's moored ship, unions over a chunk
PAPER_PATTERN = ((6, 7, 7, 7, 6, 6, 4, 5, 4), (6, 5, 5, 6, 5, 3, 3, 2, 3), (6, 5, 5, 6, 5, 3, 3, 2, 3))


def step_flops(pattern=PAPER_PATTERN, m: int = 9) -> int:
    """Floating-point operations of one filter step of one trajectory as the compiled kernel
    does them (a fused multiply-add counts 2), from the nonzero columns per row of A, G₁ and
    G₂: x⁻ and each column of Y = U P, 2 (2 n_A + n_G₁ + n_G₂) + 4 per row pair;
    (Φ P Φᵀ)_nav, the upper triangle in the same form (a common-mode row reuses its pair's
    bias sums); λ's traces 14 per observation; H P⁻ 3·m·30 and S 3·m(m+1)/2; the Cholesky
    factor ≈ m³/3 + 2m; W = L⁻¹ H P⁻ 30·m(m−1) + 30·m; ν m²; x = x⁻ + Wᵀν 2·30·m;
    P⁻ − Wᵀ W (upper triangle) 2·465·m."""
    n_a, n_1, n_2 = pattern
    per_column = sum(2 * (2 * a + g1 + g2) + 4 for a, g1, g2 in zip(n_a, n_1, n_2))
    nav = 0
    for j in range(18):
        for i in range(min(j + 1, 9)):
            nav += 2 * (n_a[i] + n_1[i] + n_2[i]) + 3
            if j >= i + 9:
                nav += 2 * n_a[i] + 1
    return (31 * per_column + nav + 14 * m + 3 * m * 30 + 3 * m * (m + 1) // 2
            + m ** 3 // 3 + 2 * m + 30 * m * (m - 1) + 30 * m + m * m + 2 * 30 * m + 2 * 465 * m)


FLOPS_PER_STEP = step_flops()


#: benchmark variants (``KIND@VARIANT``): the unmodelled error sources on, with the paper's
#: faults (``marine``) or with the sweep of fault kinds (``realistic``); the filter's
#: covariance carried as P (``covariance``) or as its square-root factor (``square_root``);
#: the cruising ship's motion (``cruise``: a rhumb line with sway, for the strapdown truth);
#: the ``realistic`` tier's own sources, faults and motion, with each filter variant of its
#: pass (``realistic_tier``: rnstf, ``realistic_tier_stf``, ``realistic_tier_kf``; ``--floor``)
_REALISTIC_TIER = ("realism=marine", "faults=sweep", "trajectory=cruise")
VARIANTS = {"marine": ("realism=marine", "faults=paper_mc"),
            "realistic": ("realism=marine", "faults=sweep"),
            "realistic_tier": _REALISTIC_TIER,
            "realistic_tier_stf": _REALISTIC_TIER + ("filter.variant=stf",),
            "realistic_tier_kf": _REALISTIC_TIER + ("filter.variant=kf",),
            "covariance": ("realism=none", "faults=paper_mc", "filter.form=covariance"),
            "square_root": ("realism=none", "faults=paper_mc", "filter.form=square_root"),
            "cruise": ("realism=none", "faults=paper_mc", "trajectory=cruise"),
            # the realistic tier's storage: its observations at the filter rate
            "z_every_step": _REALISTIC_TIER + ("store.z_every_s=1.0",),
            "z_every_step_none": _REALISTIC_TIER + ("store.z_every_s=1.0", "store.compression=none")}
REALISM_VARIANTS = ("marine", "realistic")


def _overrides(B, dtype, duration_s, tmp, detectors=(), variant=None):
    chosen = VARIANTS[variant] if variant else ("realism=none", "faults=paper_mc")
    return [f"detectors=[{','.join(detectors)}]", f"n_trajectories={B}", f"batch_size={B}", f"dtype={dtype}",
            f"duration_h={duration_s / 3600.0}", *chosen,
            f"faults.onset_window_h=[{0.3 * duration_s / 3600.0},{0.5 * duration_s / 3600.0}]",
            "filter.normalisation=[1,1,1,1,1,1,1,1,1]", "progress=off", f"output_dir={tmp}",
            "sim.chunk_s=300"]


def _config(B, dtype, duration_s, tmp, detectors=(), variant=None):
    from hydra import compose, initialize_config_dir

    from .conf import CONFIG_DIR
    from .config import build_run_config
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        return build_run_config(compose("config", overrides=_overrides(B, dtype, duration_s, tmp,
                                                                       detectors, variant)))


def _peak_rss_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _timed(prepare, repeats: int) -> dict:
    """Time ``prepare()()`` ``repeats`` times: ``prepare`` builds a fresh run outside the
    timing and returns it.  The least wall time is the measurement (a busy machine only ever
    adds time); ``seconds_all`` keeps every one, ``cpu_seconds`` the least process time."""
    walls, cpus = [], []
    for _ in range(repeats):
        run = prepare()
        c0, t0 = time.process_time(), time.perf_counter()
        run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"seconds": min(walls), "seconds_all": walls, "cpu_seconds": min(cpus)}


def worker(kind: str, B: int, dtype: str, duration_s: float, repeats: int = 1, threads: int = 0) -> dict:
    """One measurement, in this process: ``kind`` (see the module docstring, with
    ``+detector`` and ``@variant`` suffixes) at batch ``B`` over ``duration_s`` of
    navigation, timed ``repeats`` times (:func:`_timed`) on ``threads`` threads (0: every
    core), shared as a run shares them (:func:`drinsgen.backend.set_threads`: the kernels get
    them, eager PyTorch one, except for the eager references ``dense``, ``filterpy`` and
    ``torchkf``)."""
    import math

    from .backend import set_threads

    # "pipeline+chi2+cusum": the pipeline with those detectors in the same pass;
    # "pipeline@realistic": with a variant of :data:`VARIANTS`
    kind, _, variant = kind.partition("@")
    kind, *detectors = kind.split("+")
    set_threads(threads or os.cpu_count() or 1,
                "torch" if kind in ("dense", "filterpy", "torchkf") else "compiled")
    with tempfile.TemporaryDirectory() as tmp:
        rc = _config(B, dtype, duration_s, tmp, detectors, variant or None)
        sc = rc.scenario
        steps = sc.n_steps
        if kind in ("pipeline", "pipeline_serial"):
            from . import pipeline
            pipeline.TRUTH_AHEAD = kind == "pipeline"  # pipeline_serial: on the filters' thread
            # the compiled kernels and the HDF5 library loaded outside the timing: a 72 h run
            # pays the ≈ 1 s once, a benchmark run of an hour would count it against every step
            with tempfile.TemporaryDirectory() as warm:
                t0 = time.perf_counter()
                pipeline.run_shard(_config(min(B, 16), dtype, 600.0, warm, variant=variant or None))
                warmup = time.perf_counter() - t0
            runs = iter(range(repeats))

            def prepare():  # a fresh folder each time: a complete shard would be skipped
                out = os.path.join(tmp, f"run-{next(runs)}")
                cfg = _config(B, dtype, duration_s, out, detectors, variant or None)
                return lambda: pipeline.run_shard(cfg)
            t = _timed(prepare, repeats)
            return {"rate": B * steps / t["seconds"], **t, "warmup_seconds": warmup,
                    "peak_rss_mb": _peak_rss_mb()}
        if kind in ("writer", "writer_hdf5"):
            return _writer_timed(rc, kind == "writer_hdf5", tmp, repeats)
        from .implementation import FILTER_FORMS
        from .model.nominal import NominalModel
        from .truth import COMPILED
        from .truth.error_state import TruthSimulator
        nominal = NominalModel(sc)
        if kind in ("nominal", "nominal_reference"):
            from .implementation import implementation
            from .model.nominal import forget_kept_chunks
            transitions = implementation("compiled" if kind == "nominal" else "torch").transitions
            NominalModel(sc, transitions=transitions).chunk(0, 2)  # compile / load the kernel

            def prepare():  # every chunk formed anew, none read from an earlier model
                forget_kept_chunks()
                model = NominalModel(sc, transitions=transitions)
                return lambda: [c.phi for c in model.chunks()]
            t = _timed(prepare, repeats)
            # one model serves the batch: its cost per trajectory-step of the run it serves
            return {"rate": B * steps / t["seconds"], **t, "peak_rss_mb": _peak_rss_mb()}
        if kind == "strapdown":
            from .truth.strapdown import StrapdownTruthSimulator
            chunks = list(nominal.chunks())
            StrapdownTruthSimulator(sc, range(B), steps=COMPILED).step_chunk(nominal.chunk(0, 2))  # compile / load

            def prepare():
                truth = StrapdownTruthSimulator(sc, range(B), steps=COMPILED)
                return lambda: [truth.step_chunk(c) for c in chunks]
            t = _timed(prepare, repeats)
            return {"rate": B * steps / t["seconds"], **t, "peak_rss_mb": _peak_rss_mb(),
                    "trajectory_hours_per_minute": B * sc.duration_s / 3600.0 / t["seconds"] * 60.0}
        if kind == "truth":
            chunks = list(nominal.chunks())
            TruthSimulator(sc, range(B), steps=COMPILED).step_chunk(nominal.chunk(0, 2))  # compile / load

            def prepare():
                truth = TruthSimulator(sc, range(B), steps=COMPILED)
                return lambda: [truth.step_chunk(c, keep_truth=False) for c in chunks]
            t = _timed(prepare, repeats)
            return {"rate": B * steps / t["seconds"], **t, "peak_rss_mb": _peak_rss_mb()}
        truth = TruthSimulator(sc, range(B), steps=COMPILED)
        chunks = [(c.phi, truth.step_chunk(c)[1]) for c in nominal.chunks()]
        if kind in ("filter", "dense"):
            from .estimation.filter import StrongTrackingFilter

            def make():
                return StrongTrackingFilter(rc.filter, nominal, B, rc.torch_dtype,
                                            weights=[1.0] * 9,
                                            form_type=FILTER_FORMS["compiled" if kind == "filter" else "torch",
                                                                   rc.filter.form])
            phi, z = chunks[0]
            make().run(phi[:2], z[:, :2])  # compile / load the kernel outside the timing

            def prepare():  # and filter the run from its start, as the pipeline does
                filt = make()
                return lambda: [filt.run(phi, z) for phi, z in chunks]
            t = _timed(prepare, repeats)
            return {"rate": B * steps / t["seconds"], **t, "peak_rss_mb": _peak_rss_mb()}
        if kind == "torchkf":
            import torch
            import torch_kf

            from .estimation.filter import initial_covariance_diag, process_noise_diag
            from .model.observation import selection_matrix
            opts = dict(dtype=rc.torch_dtype)
            H = selection_matrix().to(**opts)
            R = torch.diag(nominal.obs_sigma_si.to(**opts) ** 2)
            Q = torch.diag(torch.as_tensor(process_noise_diag(rc.filter, sc.imu, sc.dt_s), **opts))
            P0 = torch.diag(torch.as_tensor(
                initial_covariance_diag(rc.filter, math.radians(sc.motion.latitude_deg)), **opts))
            data = [(phi.to(**opts), z.to(**opts).unsqueeze(-1)) for phi, z in chunks]
            kf = torch_kf.KalmanFilter(torch.eye(30, **opts), H, Q, R)

            def prepare():
                state = torch_kf.GaussianState(torch.zeros(B, 30, 1, **opts), P0.expand(B, 30, 30).clone())

                def run():
                    s = state
                    for phi, z in data:
                        for k in range(phi.shape[0]):
                            s = kf.predict(s, process_matrix=phi[k])
                            s = kf.update(s, z[:, k])
                return run
            t = _timed(prepare, repeats)
            return {"rate": B * steps / t["seconds"], **t, "peak_rss_mb": _peak_rss_mb()}
        if kind == "filterpy":
            import numpy as np
            from filterpy.kalman import KalmanFilter

            from .estimation.filter import initial_covariance_diag, process_noise_diag
            from .model.observation import selection_matrix
            H = selection_matrix().numpy()
            R = np.diag(nominal.obs_sigma_si.numpy() ** 2)
            Q = np.diag(process_noise_diag(rc.filter, sc.imu, sc.dt_s))
            P0 = np.diag(initial_covariance_diag(rc.filter, math.radians(sc.motion.latitude_deg)))
            phis = [p.numpy() for p, _ in chunks]
            zs = [z[0].numpy() for _, z in chunks]

            def prepare():
                kf = KalmanFilter(dim_x=30, dim_z=9)
                kf.P, kf.Q, kf.R, kf.H = P0.copy(), Q, R, H

                def run():
                    for phi, z in zip(phis, zs):
                        for k in range(phi.shape[0]):
                            kf.predict(F=phi[k])
                            kf.update(z[k])
                return run
            t = _timed(prepare, repeats)
            return {"rate": steps / t["seconds"], **t, "peak_rss_mb": _peak_rss_mb()}
    raise ValueError(f"unknown benchmark kind {kind!r}")


def _writer_timed(rc, through_hdf5: bool, tmp: str, repeats: int) -> dict:
    """The ``writer`` and ``writer_hdf5`` measurements (see the module docstring)."""
    import h5py
    import numpy as np

    from .io.storage import ShardWriter
    from .model.faults import draw_labels
    from .model.observation import UNITS
    sc, store = rc.scenario, rc.store
    B, chunk_steps = rc.n_trajectories, int(round(300.0 / sc.dt_s))
    every = int(round(store.every_s / sc.dt_s))
    z_every = int(round((store.z_every_s or store.every_s) / sc.dt_s))
    T, Tz = sc.n_steps // every, sc.n_steps // z_every
    rng = np.random.default_rng(0)
    # the observations' scales (rad, m/s, m): their noise fills the low byte planes as z's does
    z_scale = np.array([1e-5 if u == "rad" else 1e-2 if u == "m/s" else 5.0 for u in UNITS],
                       dtype=np.float32)
    z = rng.standard_normal((B, chunk_steps // z_every, 9), dtype=np.float32) * z_scale
    per_chunk = chunk_steps // every
    series = {"residuals": 9, "innovation/variance": 9, "innovation/nis": 0, "estimates/theta": 12,
              "diagnosis/d": 12, "diagnosis/fading": 0}
    values = {n: rng.standard_normal((B, per_chunk) + ((m,) if m else ()), dtype=np.float32)
              for n, m in series.items()}
    labels = draw_labels(sc.faults, sc.seed, list(rc.indices), sc.dt_s)
    runs = iter(range(repeats))

    def prepare():
        path = os.path.join(tmp, f"writer-{next(runs)}.h5")
        writer = ShardWriter(path, rc, labels, np.arange(B), np.arange(1, T + 1) * store.every_s,
                             np.ones(9), z_time_s=np.arange(1, Tz + 1) * z_every * sc.dt_s)
        if not through_hdf5:
            def run():
                for k in range(sc.n_steps // chunk_steps):
                    writer.write(0, k * per_chunk, **values)
                    writer.write(0, k * z.shape[1], **{"observations/z": z})
                writer.wait()
                writer.f.close()
            return run
        # its layout only: the same shapes and chunks, HDF5's deflate at level 4
        layout = {n: (ds.shape, ds.chunks) for n, ds in writer.arrays.items()}
        writer.abort()
        rows = -(-B // layout["observations/z"][1][0]) + 1
        largest = max(4 * int(np.prod(c)) for _, c in layout.values())
        f = h5py.File(path, "w", rdcc_nbytes=rows * largest, rdcc_nslots=100003)
        arrays = {n: f.create_dataset(n, shape=shape, chunks=chunks, dtype=np.float32,
                                      compression="gzip", compression_opts=4, shuffle=True)
                  for n, (shape, chunks) in layout.items()}

        def run():
            for k in range(sc.n_steps // chunk_steps):
                for n, v in values.items():
                    arrays[n][:, k * per_chunk:(k + 1) * per_chunk] = v
                arrays["observations/z"][:, k * z.shape[1]:(k + 1) * z.shape[1]] = z
            f.close()
        return run
    t = _timed(prepare, repeats)
    size = os.path.getsize(os.path.join(tmp, "writer-0.h5" if through_hdf5 else "writer-0.h5.partial"))
    return {"rate": B * sc.n_steps / t["seconds"], **t, "bytes": size,
            "peak_rss_mb": _peak_rss_mb()}


def gemm_gflops(dtype: str, n: int = 1024, repeats: int = 10) -> float:
    import torch
    dt = {"float64": torch.float64, "float32": torch.float32}[dtype]
    a = torch.randn(n, n, dtype=dt)
    a @ a
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ a
    return 2 * n ** 3 * repeats / (time.perf_counter() - t0) / 1e9


#: ``--repeats`` and ``--threads`` as given to :func:`main`, passed on to every worker
WORKER_OPTIONS: list[str] = []


def _spawn(kind, B, dtype, duration_s) -> dict:
    out = subprocess.run([sys.executable, "-m", "drinsgen.bench", "--worker", kind, str(B), dtype,
                          str(duration_s), *WORKER_OPTIONS], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m drinsgen.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="add B = 4000, longer runs, the memory check")
    ap.add_argument("--batches", default=None, help="comma-separated batch sizes")
    ap.add_argument("--dtypes", default="float64,float32")
    ap.add_argument("--json", default="bench-results.json", help="where to write the results")
    ap.add_argument("--detectors", action="store_true",
                    help="only the cost of each built-in detector in the pass (B = 1000 or "
                         "--batches, float64 or --dtypes), against the pipeline without it, "
                         "alternating twice")
    ap.add_argument("--realism", action="store_true",
                    help="only the pipeline and the truth with every unmodelled error source on "
                         "(realism=marine, with the paper's faults and with faults=sweep), against "
                         "them off (B = 1000 or --batches, float64 or --dtypes), alternating twice")
    ap.add_argument("--forms", action="store_true",
                    help="only the filter alone and the pipeline with the covariance carried as "
                         "its square-root factor (filter.form=square_root) against as P itself "
                         "(B = 1000 or --batches, both dtypes or --dtypes), alternating twice")
    ap.add_argument("--baselines", action="store_true",
                    help="only the pipeline (B = 1000 or --batches, 30 min) against torch-kf's "
                         "batched filter (same B, 5 min) and filterpy (one trajectory, 5 min), "
                         "float64, alternating twice")
    ap.add_argument("--tiers", action="store_true",
                    help="only the commands drinsgen benchmark=TIER split=val size=mini (and "
                         "size=full with --full) for the three tiers, twice, from warm kernels")
    ap.add_argument("--floor", action="store_true",
                    help="only the realistic tier's stages alone (the three filters of its pass and "
                         "its truth, B = 160, 6 h of its configuration), in turn, twice, scaled "
                         "to its full split and added up")
    ap.add_argument("--nominal", action="store_true", help="only the nominal model alone (B = 160, "
                    "6 h) in the paper's moored and the realistic tier's cruising configuration, Φ "
                    "by its compiled kernel against by the eager reference, alternating twice")
    ap.add_argument("--storage", action="store_true", help="only the shard writer alone with the "
                    "realistic tier's storage (B = 160, 6 h, z at 1 s): its chunks deflated by "
                    "ISA-L, against HDF5's own deflate (zlib, level 4) and uncompressed, alternating twice")
    ap.add_argument("--ahead", action="store_true", help="only the pipeline in the realistic tier's "
                    "pass (B = 160, 6 h), its truth one chunk ahead against on the filters' thread")
    ap.add_argument("--only", default=",".join(TIERS), type=comma_choices(TIERS, "tiers"),
                    help=f"with --tiers: only these tiers, comma-separated (default: {','.join(TIERS)})")
    ap.add_argument("--busy", action="store_true",
                    help="with --tiers: each run also beside a busy loop holding one core, "
                         "alternately")
    ap.add_argument("--repeats", type=int, default=1,
                    help="time each measurement this many times in its process and report the "
                         "least time (on a busy machine, 5-9 make ratios steadier)")
    ap.add_argument("--threads", type=int, default=0,
                    help="threads per measurement (0: every core; 1 takes the other core's "
                         "neighbours out of the ratios)")
    ap.add_argument("--worker", nargs=4, metavar=("KIND", "B", "DTYPE", "DURATION_S"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.repeats < 1 or a.threads < 0:
        ap.error(f"--repeats must be >= 1 (got {a.repeats}) and --threads >= 0 (got {a.threads})")
    if a.worker:
        kind, B, dtype, dur = a.worker
        print(json.dumps(worker(kind, int(B), dtype, float(dur), a.repeats, a.threads)))
        return 0
    WORKER_OPTIONS[:] = ["--repeats", str(a.repeats), "--threads", str(a.threads)]
    import torch
    modes = {"tiers": tier_costs, "baselines": baseline_costs, "floor": floor_costs,
             "nominal": nominal_costs, "storage": storage_costs, "ahead": ahead_costs,
             "detectors": detector_costs, "realism": realism_costs, "forms": form_costs}
    for flag, run in modes.items():
        if getattr(a, flag):
            return run(a)
    batches = [int(b) for b in a.batches.split(",")] if a.batches else ([1, 100, 1000, 4000] if a.full else [1, 100, 1000])
    dtypes = a.dtypes.split(",")
    pipe_s = 3600.0 if a.full else 1800.0
    filt_s = 900.0 if a.full else 300.0
    from . import __version__
    from .kernels import compiler
    from .kernels.lanes import LANES
    results = {"machine": {"platform": platform.platform(), "processor": platform.processor(),
                           "cpus": os.cpu_count(), "torch": torch.__version__,
                           "torch_threads": torch.get_num_threads(),
                           "vectors_512_bit": compiler.WIDE_VECTORS},
               "drinsgen": __version__, "lanes": LANES,
               "flops_per_step": FLOPS_PER_STEP, "worker_options": list(WORKER_OPTIONS), "runs": []}
    kinds = (("pipeline", pipe_s), ("filter", filt_s), ("truth", filt_s), ("dense", filt_s))
    rows = []
    for dtype in dtypes:
        peak = gemm_gflops(dtype)
        results.setdefault("gemm_gflops", {})[dtype] = peak
        fp = _spawn("filterpy", 1, dtype, filt_s) if dtype == "float64" else None
        if fp:
            results["runs"].append({"kind": "filterpy", "B": 1, "dtype": dtype, **fp})
        for B in batches:
            rec = {"B": B, "dtype": dtype}
            for kind, dur in kinds:
                r = _spawn(kind, B, dtype, dur)
                results["runs"].append({"kind": kind, "B": B, "dtype": dtype, **r})
                rec[kind] = r
            rows.append(rec)
        results.setdefault("filterpy_rate", {})[dtype] = fp.get("rate") if fp else None
    results["strapdown"] = {B: _spawn("strapdown", B, "float64", filt_s)
                            for B in (b for b in batches if b >= 100)}
    if a.full:
        # peak memory against duration (same B): 6 h against 72 h
        results["memory_vs_duration"] = {
            f"{h}h": _spawn("pipeline", 100, "float64", h * 3600.0) for h in (6, 72)}
    fp_rate = results["filterpy_rate"].get("float64")
    print(f"machine: {results['machine']['cpus']} cores, torch {torch.__version__}; GEMM "
          + ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in results["gemm_gflops"].items())
          + (f"; filterpy {fp_rate:.0f} traj-steps/s" if fp_rate else "")
          + f"; {FLOPS_PER_STEP} flop per filter step")
    print(f"{'dtype':8s} {'B':>5s} {'pipeline/s':>11s} {'filter/s':>11s} {'truth/s':>12s} "
          f"{'dense/s':>10s} {'pipe/fpy':>8s} {'pipe/dense':>10s} {'filt/dense':>10s} "
          f"{'roofline':>8s} {'peak MB':>8s}")
    for rec in rows:
        p, f, st, d = (rec[k].get("rate") for k in ("pipeline", "filter", "truth", "dense"))
        gemm = results["gemm_gflops"][rec["dtype"]]
        ratio = lambda x, y: x / y if (x and y) else 0.0  # noqa: E731
        print(f"{rec['dtype']:8s} {rec['B']:5d} {p or 0:11.0f} {f or 0:11.0f} {st or 0:12.0f} "
              f"{d or 0:10.0f} {ratio(p, fp_rate):8.1f} {ratio(p, d):10.2f} {ratio(f, d):10.2f} "
              f"{ratio((f or 0) * FLOPS_PER_STEP, gemm * 1e9):8.1%} "
              f"{rec['pipeline'].get('peak_rss_mb', 0):8.0f}")
        for kind, _ in kinds:
            if "error" in rec[kind]:
                print(f"  {kind} failed: {rec[kind]['error']}")
    for B, r in results["strapdown"].items():
        if "error" in r:
            print(f"strapdown B={B} failed: {r['error']}")
        else:
            print(f"strapdown truth (two 100 Hz mechanisations) at B={B}: "
                  f"{r['trajectory_hours_per_minute']:.0f} trajectory-hours per minute")
    if "memory_vs_duration" in results:
        m = results["memory_vs_duration"]
        print("pipeline peak memory at B=100: " + ", ".join(
            f"{k}: {v.get('peak_rss_mb', 0):.0f} MB" for k, v in m.items()))
    return _written(a.json, results, also=[*results["strapdown"].values(),
                                           *results.get("memory_vs_duration", {}).values()])


def realism_costs(a) -> int:
    """Pipeline and truth rates with the unmodelled error sources on (:data:`VARIANTS`),
    against off, run alternately twice in one invocation."""
    B = int(a.batches.split(",")[0]) if a.batches else 1000
    duration_s = 1800.0
    out = {"B": B, "duration_s": duration_s, "runs": []}
    for dtype in (a.dtypes.split(",") if a.dtypes != "float64,float32" else ["float64"]):
        for repeat in range(2):
            for kind in ("pipeline", "truth"):
                base = _spawn(kind, B, dtype, duration_s)
                out["runs"].append({"kind": kind, "variant": None, "dtype": dtype, "repeat": repeat, **base})
                for variant in (REALISM_VARIANTS if kind == "pipeline" else ["marine"]):
                    r = _spawn(f"{kind}@{variant}", B, dtype, duration_s)
                    out["runs"].append({"kind": kind, "variant": variant, "dtype": dtype,
                                        "repeat": repeat, **r})
                    _compared(f"{dtype} B={B} run {repeat + 1}: {kind}", base, f"@{variant}", r)
    return _written(a.json, out)


def form_costs(a) -> int:
    """The filter alone and the pipeline in the square-root form against the covariance
    form, per dtype, run alternately twice in one invocation."""
    B = int(a.batches.split(",")[0]) if a.batches else 1000
    out = {"B": B, "runs": []}
    for repeat in range(2):
        for dtype in a.dtypes.split(","):
            for kind, duration_s in (("filter", 300.0), ("pipeline", 1800.0)):
                base = _spawn(f"{kind}@covariance", B, dtype, duration_s)
                r = _spawn(f"{kind}@square_root", B, dtype, duration_s)
                for form, res in (("covariance", base), ("square_root", r)):
                    out["runs"].append({"kind": kind, "form": form, "dtype": dtype,
                                        "repeat": repeat, "duration_s": duration_s, **res})
                _compared(f"{dtype} B={B} run {repeat + 1}: {kind} covariance", base,
                          "square_root", r, cost=True)
    return _written(a.json, out)


def _compared(what: str, base: dict, name: str, r: dict, cost: bool = False) -> None:
    """Print a variant's rate against its base run's (and, with ``cost``, the difference of
    their times per trajectory-step), or why one of them failed."""
    if "rate" not in r or "rate" not in base:
        print(f"{name} failed: {r.get('error') or base.get('error')}")
        return
    tail = f", {(1.0 / r['rate'] - 1.0 / base['rate']) * 1e9:.0f} ns per trajectory-step" if cost else ""
    print(f"{what} {base['rate']:.0f} traj-steps/s; {name}: {r['rate']:.0f} "
          f"({r['rate'] / base['rate']:.2f}×{tail})")


def _written(path: str, out: dict, also=()) -> int:
    """Write the results as standard JSON; 1 (after writing) if any measurement failed, in
    ``out["runs"]`` or among the records ``also`` (those kept outside it)."""
    out.setdefault("worker_options", list(WORKER_OPTIONS))
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1, allow_nan=False)
    print(f"results: {path}")
    failed = [r for r in [*out.get("runs", []), *also] if isinstance(r, dict) and "error" in r]
    if failed:
        print(f"{len(failed)} measurement(s) failed", file=sys.stderr)
        return 1
    return 0


#: the benchmark tiers (conf/benchmark/)
TIERS = ("paper", "sweep", "realistic")


def tier_run(tier: str, size: str, threads: int = 0, busy: bool = False, extra=()) -> dict:
    """One ``drinsgen benchmark=TIER split=val size=SIZE`` in a fresh folder, in a
    subprocess, timed whole (start, calibration of Λ, generation, HDF5); with ``busy`` beside
    a busy loop of its own on one core.  Returns the wall and CPU seconds of the command,
    the shards' ``generation_seconds``, trajectory-steps per second of the command and the
    load average before it."""
    import glob
    import resource

    import h5py
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "drinsgen.app", f"benchmark={tier}", "split=val",
               f"size={size}", f"output_dir={tmp}/data", "progress=off",
               f"hydra.run.dir={tmp}/hydra", *([f"threads={threads}"] if threads else []), *extra]
        load = os.getloadavg()
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        try:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            out = subprocess.run(cmd, capture_output=True, text=True, check=False)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
        finally:
            if hog is not None:
                hog.kill()
                hog.wait()
        if out.returncode != 0:
            return {"error": (out.stderr.strip().splitlines() or ["failed"])[-1]}
        steps, gen = 0, 0.0
        for path in glob.glob(f"{tmp}/data/shard-*.h5"):
            with h5py.File(path, "r") as f:
                steps += int(f.attrs["n_trajectories"]) * int(round(f.attrs["duration_s"] / f.attrs["dt_s"]))
                gen += float(f.attrs["generation_seconds"])
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {"tier": tier, "size": size, "busy": busy, "seconds": wall, "cpu_seconds": cpu,
            "generation_seconds": gen, "trajectory_steps": steps, "rate": steps / wall,
            "load_before": load}


def tier_costs(a) -> int:
    """The tiers' own commands (:func:`tier_run`), each twice (alternating idle and busy with
    ``--busy``), after a short run that loads or compiles the kernels."""
    out = {"threads": a.threads, "runs": []}
    # every kernel the tiers call, compiled or loaded (two runs, Λ given: seconds when warm)
    tier_run("realistic", "mini", a.threads,
             extra=("n_trajectories=2", f"filter.normalisation=[{','.join(['1'] * 9)}]"))
    for size in ["mini", "full"] if a.full else ["mini"]:
        for repeat in range(2):
            for tier in a.only:
                for busy in ((False, True) if a.busy else (False,)):
                    r = tier_run(tier, size, a.threads, busy)
                    out["runs"].append({"repeat": repeat, **r})
                    if "error" in r:
                        print(f"{tier} {size} failed: {r['error']}")
                        continue
                    print(f"{tier} val {size}{' busy' if busy else ''} run {repeat + 1}: "
                          f"{r['seconds']:.1f} s ({r['cpu_seconds']:.1f} s CPU, "
                          f"{r['rate']:.0f} traj-steps/s, load {r['load_before'][0]:.2f})")
    return _written(a.json, out)


#: the ``realistic`` tier's stages that ``--floor`` times alone: (name, worker kind)
TIER_STAGES = (("rnstf filter", "filter@realistic_tier"), ("stf filter", "filter@realistic_tier_stf"),
               ("kf filter", "filter@realistic_tier_kf"), ("truth", "truth@realistic_tier"))
#: the ``realistic`` tier's full split: 160 trajectories × 72 h at its 1 s filter step
TIER_FULL_STEPS = 160 * 72 * 3600


def floor_costs(a) -> int:
    """The ``realistic`` tier's stages alone (:data:`TIER_STAGES`: each filter its pass runs
    and its truth, as the pipeline runs them) at the tier's batch, B = 160, over 6 h of its
    configuration, each in a fresh subprocess, the four in turn, twice; each time scaled to
    the tier's full split (:data:`TIER_FULL_STEPS` trajectory-steps at the stage's rate) and
    the four added up.  That sum is the time of ``drinsgen benchmark=realistic split=val
    size=full`` on the machine's cores before its nominal model, diagnosers, detectors and
    writes, at the machine's speed of the moment: compared with the command's time in the
    same session it says how much of it the rest can still give."""
    B, duration_s = 160, 6 * 3600.0
    out = {"B": B, "duration_s": duration_s, "split_trajectory_steps": TIER_FULL_STEPS,
           "runs": [], "sums_s": []}
    for repeat in range(2):
        total = 0.0
        for name, kind in TIER_STAGES:
            load = os.getloadavg()
            r = _spawn(kind, B, "float64", duration_s)
            out["runs"].append({"repeat": repeat, "stage": name, "kind": kind, "load_before": load, **r})
            if "error" in r:
                print(f"{name} failed: {r['error']}")
                total = None  # no sum without every stage
                continue
            split_s = TIER_FULL_STEPS / r["rate"]
            total = None if total is None else total + split_s
            print(f"run {repeat + 1}: {name} {r['rate']:.0f} traj-steps/s, {split_s:.1f} s for "
                  f"realistic val full")
        out["sums_s"].append(total)
        if total is not None:
            print(f"run {repeat + 1}: the four stages alone, {total:.1f} s for realistic val full")
    return _written(a.json, out)


def nominal_costs(a) -> int:
    """The nominal model alone, as a run forms it (Φ_k by the compiled kernel, ``nominal``)
    against with Φ_k by the eager reference (``nominal_reference``), in the paper's moored
    configuration and in the ``realistic`` tier's cruise, B = 160 (the tier's batch, which
    one model serves) over 6 h, alternating twice; each also scaled to a 72 h run."""
    B, duration_s = 160, 6 * 3600.0
    out, scale = {"B": B, "duration_s": duration_s, "runs": []}, 72 * 3600.0 / duration_s
    for repeat in range(2):
        for variant in (None, "realistic_tier"):
            where, suffix = variant or "paper", f"@{variant}" if variant else ""
            base = _spawn(f"nominal_reference{suffix}", B, "float64", duration_s)
            r = _spawn(f"nominal{suffix}", B, "float64", duration_s)
            for kind, res in (("nominal_reference", base), ("nominal", r)):
                out["runs"].append({"kind": kind, "variant": where, "repeat": repeat, **res})
            _compared(f"B={B} run {repeat + 1}: {where} nominal model, Φ eager", base, "compiled", r)
            if "seconds" in r and "seconds" in base:
                print(f"  per 72 h: {base['seconds'] * scale:.2f} s eager, "
                      f"{r['seconds'] * scale:.2f} s compiled")
    return _written(a.json, out)


def storage_costs(a) -> int:
    """The shard writer alone with the ``realistic`` tier's storage (B = 160 over 6 h, z at
    1 s): ``writer`` (ISA-L's deflate, the default level) against ``writer_hdf5`` (HDF5's
    zlib at level 4) and against ``writer`` uncompressed, alternating twice; each also
    scaled to a 72 h run."""
    B, duration_s = 160, 6 * 3600.0
    out, scale = {"B": B, "duration_s": duration_s, "runs": []}, 72 * 3600.0 / duration_s
    for repeat in range(2):
        base = _spawn("writer_hdf5@z_every_step", B, "float64", duration_s)
        out["runs"].append({"kind": "writer_hdf5", "repeat": repeat, **base})
        for kind in ("writer@z_every_step", "writer@z_every_step_none"):
            r = _spawn(kind, B, "float64", duration_s)
            out["runs"].append({"kind": kind.replace("@z_every_step", "").replace("_none", " none"),
                                "repeat": repeat, **r})
            _compared(f"run {repeat + 1}: writer, HDF5's zlib 4", base, kind, r)
            if "seconds" in r and "seconds" in base:
                print(f"  per 72 h: {base['seconds'] * scale:.1f} s against {r['seconds'] * scale:.1f} s; "
                      f"the 6 h files {base['bytes'] / 1e6:.0f} MB and {r['bytes'] / 1e6:.0f} MB")
    return _written(a.json, out)


#: the ``realistic`` tier's pass: its detectors (so its three filters), sources, faults, motion, z at 1 s
TIER_PASS = "+kf_bayes+stf_bayes+chi2+cusum@z_every_step"


def ahead_costs(a) -> int:
    """The pipeline in the ``realistic`` tier's pass (:data:`TIER_PASS`, B = 160 over 6 h),
    its truth one chunk ahead (``pipeline``) against on the filters' thread
    (``pipeline_serial``), alternating twice, the first of a pair taking turns; per 72 h too."""
    B, duration_s = 160, 6 * 3600.0
    out, scale = {"B": B, "duration_s": duration_s, "runs": []}, 72 * 3600.0 / duration_s
    for repeat, order in enumerate((("pipeline_serial", "pipeline"), ("pipeline", "pipeline_serial"))):
        res = {kind: _spawn(kind + TIER_PASS, B, "float64", duration_s) for kind in order}
        out["runs"] += [{"kind": kind, "repeat": repeat, **res[kind]} for kind in order]
        base, r = res["pipeline_serial"], res["pipeline"]
        _compared(f"run {repeat + 1}: realistic pass, truth on the filters' thread", base,
                  "truth one chunk ahead", r)
        if "seconds" in r and "seconds" in base:
            print(f"  per 72 h: {base['seconds'] * scale:.1f} s against {r['seconds'] * scale:.1f} s")
    return _written(a.json, out)


def baseline_costs(a) -> int:
    """The pipeline against the filters a user would otherwise pick, torch-kf (batched, the
    same B) and filterpy (one trajectory at a time), float64, alternating twice in one
    invocation; the pipeline's rate over each of theirs."""
    B = int(a.batches.split(",")[0]) if a.batches else 1000
    out = {"B": B, "runs": []}
    for repeat in range(2):
        rates = {}
        for kind, b, duration_s in (("pipeline", B, 1800.0), ("torchkf", B, 300.0),
                                    ("filterpy", 1, 300.0)):
            r = _spawn(kind, b, "float64", duration_s)
            out["runs"].append({"kind": kind, "B": b, "repeat": repeat, "duration_s": duration_s, **r})
            if "error" in r:
                print(f"{kind} failed: {r['error']}")
            rates[kind] = r.get("rate")
        line = f"run {repeat + 1}: pipeline B={B} {rates['pipeline'] or 0:.0f} traj-steps/s"
        for kind in ("torchkf", "filterpy"):
            if rates[kind] and rates["pipeline"]:
                line += f"; {kind} {rates[kind]:.0f} ({rates['pipeline'] / rates[kind]:.1f}×)"
        print(line)
    return _written(a.json, out)


def detector_costs(a) -> int:
    """Pipeline rate with each built-in detector added, against none, run alternately twice;
    the cost of a detector is the difference of the times per trajectory-step."""
    from .detection.settings import IN_PASS
    B = int(a.batches.split(",")[0]) if a.batches else 1000
    duration_s = 1800.0
    out = {"B": B, "duration_s": duration_s, "runs": []}
    extra = [d for d in IN_PASS if d != "rnstf_bayes"]
    for dtype in (a.dtypes.split(",") if a.dtypes != "float64,float32" else ["float64"]):
        for repeat in range(2):
            base = _spawn("pipeline", B, dtype, duration_s)
            out["runs"].append({"detector": None, "dtype": dtype, **base})
            for d in extra:
                r = _spawn(f"pipeline+{d}", B, dtype, duration_s)
                out["runs"].append({"detector": d, "dtype": dtype, "repeat": repeat, **r})
                _compared(f"{dtype} B={B} run {repeat + 1}: pipeline", base, f"+{d}", r, cost=True)
    return _written(a.json, out)


__all__ = ["PAPER_PATTERN", "step_flops", "FLOPS_PER_STEP", "VARIANTS", "REALISM_VARIANTS",
           "worker", "gemm_gflops", "WORKER_OPTIONS", "main", "realism_costs", "form_costs",
           "baseline_costs", "detector_costs", "floor_costs", "nominal_costs", "storage_costs", "TIER_STAGES", "TIER_FULL_STEPS"]


if __name__ == "__main__":
    sys.exit(main())
