# `drinseval --help` (selected in evaluate.yaml). No $APP_CONFIG_GROUPS: the config
# directory is shared with drinsgen, whose groups do not apply here.
app_name: drinseval
header: |
  drinseval: score a drinsgen dataset (detection, false alarms, isolation, delay, ROC, Table 2).

  Usage: drinseval dataset=PATH [predictions=FILE|[A,B]] [output_dir=DIR] [figures=false] [traces=summary|per_run]
footer: |
  A bad value or a missing dataset stops with one line (HYDRA_FULL_ERROR=1: traceback).
  Hydra's own flags: drinseval --hydra-help
template: |
  ${hydra.help.header}
  == Options ==
    dataset=PATH        a shard file, a dataset folder or a multirun folder (required);
                        a folder of several configurations (a sweep) is scored per
                        configuration plus one comparison table and ROC plot
    output_dir=DIR      where metrics.json, report.md and figures/*.png go
                        (default: evaluation/<date_time> under the current directory)
    figures=true|false  write the PNG figures
    traces=summary|per_run   diagnosis-function traces: a few runs in one figure, or one PNG per fault run
    predictions=FILE    a predictions file of your own detector (.h5, .hdf5, .npz, .csv;
                        schema in datasets/README.md), or a list [A,B]: ranked in the
                        leaderboard beside the dataset's detectors
    fa_target_per_hour=R   r*: the false-alarm rate (per hour) at which the leaderboard
                        reads detection within H, on time-matched windows (default 0.01)
    horizon_h=H         H: a detection is an alarm raised within H hours after the onset;
                        the windows' length (default 4)

  == Examples ==
    drinseval dataset=datasets/default output_dir=evaluation/default
    drinseval dataset=datasets/paper_table2 output_dir=evaluation/paper_table2
    drinseval dataset=datasets/paper_fig5 traces=per_run
    drinseval dataset=datasets/default predictions=evaluation/my_detector.h5

  ${hydra.help.footer}
