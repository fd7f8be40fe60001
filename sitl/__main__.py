"""``python -m sitl``: the built-in SITL."""

import sys

from sitl.cli import main

sys.exit(main())
