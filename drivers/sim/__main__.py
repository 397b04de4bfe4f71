"""``python -m drivers.sim``: the simulated drives process (see :mod:`drivers.sim.cli`)."""

import sys

from .cli import main

sys.exit(main())
