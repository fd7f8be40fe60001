"""``python -m pvtol_mav`` is the ``pvtol-mav`` command."""

import sys

from pvtol_mav.cli import main

sys.exit(main())
