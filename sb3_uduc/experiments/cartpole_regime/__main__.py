"""``python -m sb3_uduc.experiments.cartpole_regime`` = ``python -m sb3_uduc cartpole-regime``."""

import sys

from sb3_uduc.experiments.cartpole_regime.cli import main

sys.exit(main())
