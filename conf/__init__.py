"""The Hydra configuration tree of drinsgen, installed as the package ``drinsgen.conf``.

One config group per concern (imu, rotation, trajectory, faults, filter, diagnosis,
observation, store), ``experiment/`` presets, and ``config.yaml`` / ``evaluate.yaml`` as the
primary configs of ``drinsgen`` and ``drinseval``.
"""

import os

#: the directory of the configuration tree, for ``hydra.main`` and ``initialize_config_dir``
CONFIG_DIR = os.path.dirname(os.path.abspath(__file__))
