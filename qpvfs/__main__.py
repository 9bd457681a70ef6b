"""``python -m qpvfs``: the ``qpvfs`` command."""

import sys

from qpvfs.cli import main

sys.exit(main())
