"""``python -m sb3_uduc.experiments.cartpole``: the same command line as ``python -m sb3_uduc cartpole``."""

from __future__ import annotations

import sys

from sb3_uduc.experiments.cartpole.cli import main

if __name__ == "__main__":
    sys.exit(main())
