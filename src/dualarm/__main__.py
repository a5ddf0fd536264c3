"""``python -m dualarm``: the same command line as ``dualarm``."""

import sys

from dualarm.cli import main

sys.exit(main())
