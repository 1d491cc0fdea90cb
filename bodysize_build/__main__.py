"""``python -m bodysize_build``: the same command line as ``python -m bodysize_addon``."""

import sys

from bodysize_addon.threads import BODY_COMMANDS, command_of, one_blas_thread

if command_of(sys.argv) in BODY_COMMANDS:
    one_blas_thread()  # before numpy loads, as ``python -m bodysize_addon`` does

from bodysize_addon.cli import main  # noqa: E402

sys.exit(main())
