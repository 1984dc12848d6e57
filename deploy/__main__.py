"""``python -m deploy ...`` is ``cpt ...``."""

import sys

from deploy.cli import main

if sys.argv[1:2] == ["up"]:
    # The supervisor has stopped and reaped every child and closed its session when main
    # returns: end without Python's teardown (0.2 s more at every stop of a deployment).
    from services.runtime import exit_process

    exit_process(main())
sys.exit(main())
