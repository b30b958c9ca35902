"""``python -m flatdisc_console``: the console script."""

import sys

from . import main

sys.exit(main())
