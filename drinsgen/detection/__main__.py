"""``python -m drinsgen.detection``: the ``drinsgen-detect`` command."""

from .app import main

main()
