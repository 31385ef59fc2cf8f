"""``python -m rllib_sipo`` runs the ``rllib-sipo`` command (see :mod:`rllib_sipo.cli`)."""

import sys

from rllib_sipo.command import main

sys.exit(main())
