"""``python -m coopmanip``: the ``coopmanip`` command line."""

import sys

from coopmanip.cli import main

sys.exit(main())
