"""``python -m potentials.collect``."""

import sys

from potentials.collect.cli import main

sys.exit(main())
