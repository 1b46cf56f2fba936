# drinseval / python -m evaluate: score a drinsgen dataset.
dataset: ???                # a shard file, a dataset folder or a multirun folder
output_dir: ${hydra:runtime.cwd}/evaluation/${now:%Y-%m-%d_%H-%M-%S}
figures: true

hydra:
  job:
    chdir: false
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
