# drinsgen: the default run is a small, complete dataset (README, Quick start, says how long
# it takes, the first run compiling the kernels and later ones).
# Every key can be overridden on the command line; see README.md.
defaults:
  - config_schema          # types and choices of every key (drinsgen/schema.py)
  - imu: paper
  - rotation: sixteen
  - trajectory: moored
  - faults: demo
  - realism: none         # error sources outside the paper's model (marine: all of them)
  - filter: rnstf
  - diagnosis: paper
  - observation: default
  - store: default
  - _self_
  - experiment: null
  - benchmark: null        # a named benchmark tier (paper, sweep, realistic), with split= and size=
  - split: null            # train | val | test
  - size: null             # mini | full | large
  - override hydra/help: drinsgen

task: generate           # generate (a dataset shard) | observability (paper Fig. 1)
dataset_name: default
n_trajectories: 96        # trajectories in this shard
duration_h: 3.0           # navigation time after the 6 h fine alignment
seed: 0                   # with the config, fixes every trajectory bit for bit
shard: 0                  # shard s holds trajectories [s*n_trajectories, (s+1)*n_trajectories)
batch_size: 512           # trajectories simulated at once (speed only, never the data)
device: cpu               # cpu | cuda | cuda:N
backend: auto             # auto | compiled (Numba CPU kernels) | torch (eager references; the GPU path)
dtype: float64            # filter arithmetic: float64 | float32
fidelity: error_state     # error_state (linear error model) | strapdown (two full mechanisations)
threads: 0                # torch and kernel threads; 0 = all cores, divided among parallel jobs
progress: auto            # auto (only on a terminal) | on | off
output_dir: ${hydra:runtime.cwd}/datasets/${dataset_name}

# Every section's fields (imu, filter, sim, initial, detection, …) default to their
# settings dataclass's (drinsgen/schema.py derives them); the groups above and the command
# line give only what differs. detectors (default none): more detectors in the same pass,
# e.g. detectors=[kf_bayes,chi2,cusum,glr].

hydra:
  job:
    chdir: false
    config:
      override_dirname:   # ${hydra:job.override_dirname} names a sweep job's data, not its run
        exclude_keys: [output_dir, shard, batch_size, threads, progress]
  run:
    # inside the dataset, never the current folder: a run leaves there its .hydra/ (config,
    # overrides; the last run's) and app.log (every run's, appended); drinseval passes over
    # this record (drinsgen.io.data.shard_paths), the shards carry their own config
    dir: ${output_dir}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
