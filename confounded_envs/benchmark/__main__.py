"""``python -m confounded_envs.benchmark run|summarize ...``: see ``--help``."""

import sys

from confounded_envs.benchmark.cli import main

if __name__ == "__main__":
    sys.exit(main())
