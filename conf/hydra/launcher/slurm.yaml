# SLURM through submitit: one sbatch job array per sweep, one array task per shard.
#
#   drinsgen -m experiment=paper_table2 n_trajectories=1000 shard='range(0,64)' \
#       hydra/launcher=slurm hydra.launcher.partition=compute
#
# Override for your cluster (README, "Running on a real SLURM cluster"):
#   hydra.launcher.partition=…  hydra.launcher.account=…  hydra.launcher.qos=…
#   hydra.launcher.timeout_min=…  hydra.launcher.cpus_per_task=…  hydra.launcher.mem_gb=…
#   hydra.launcher.array_parallelism=…  'hydra.launcher.setup=["module load hdf5"]'
#   +hydra.launcher.additional_parameters.mail-type=END   (any other sbatch option)
# Logs: ${hydra.sweep.dir}/.submitit/<array id>_<task>/ (submitit's stdout/stderr per task)
# and ${hydra.sweep.dir}/<job num>/app.log (the drinsgen log of that shard).
# The job runs the python that submitted it (sys.executable) in the directory it was
# submitted from, so a virtual environment needs no activation on the compute node.
defaults:
  - submitit_slurm
  - _self_
name: drinsgen
partition: null
account: null
# Per shard. README/docs/performance.md: paper_table2, 360 × 72 h (9.3e7 trajectory-steps),
# took 97 s on 2 cores in float64 (0.81e6 trajectory-steps/s at B = 1000), so a shard of
# 1000 trajectories × 72 h takes about 5 min on 2 cores; 30 min leaves room for slower
# cores, the residual-normalisation calibration and a first job that compiles the kernels.
timeout_min: 30
# Threads per job: drinsgen uses SLURM_CPUS_PER_TASK (threads=0) rather than the node's cores.
cpus_per_task: 2
# Peak RSS: 0.4 GB at start + 0.26 MB per trajectory of the batch (docs/performance.md:
# 655 MB at B = 1000 in float64); 0.92 GB measured in a job that compiled the kernels first
# (docs/cluster.md).
mem_gb: 2
tasks_per_node: 1
nodes: 1
# At most this many shards of a sweep run at once (sbatch --array=0-N%K).
array_parallelism: 64
