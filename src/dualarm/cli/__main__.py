"""``python -m dualarm.cli``."""

import sys

from dualarm.cli import main

sys.exit(main())
