"""``python -m sb3_uduc.train`` (the same as ``python -m sb3_uduc train``)."""

from sb3_uduc.train.driver import main

raise SystemExit(main())
