# Hydra's default job logging without its file handler: for the commands that keep no log
# file (drinseval, drinsgen-detect), so that a run writes nothing Hydra's own in the
# current folder
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]

disable_existing_loggers: false
