"""``python -m bodysize_build``: the same command line as ``python -m bodysize_addon``."""

import sys

from bodysize_addon.cli import main

sys.exit(main())
