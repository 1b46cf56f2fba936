# SLURM through submitit: one job per shard. Set partition/account for your cluster.
defaults:
  - submitit_slurm
  - _self_
timeout_min: 240
cpus_per_task: 2
mem_gb: 8
tasks_per_node: 1
nodes: 1
