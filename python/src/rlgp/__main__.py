"""``python -m rlgp``: see :mod:`rlgp.cli`."""

import sys

from rlgp.cli import main

sys.exit(main())
