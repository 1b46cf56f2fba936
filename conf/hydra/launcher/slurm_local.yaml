# The same launcher run as local processes (submitit_local): to test a SLURM sweep here.
defaults:
  - submitit_local
  - _self_
timeout_min: 60
cpus_per_task: 1
