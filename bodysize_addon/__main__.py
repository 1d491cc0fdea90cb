"""``python -m bodysize_addon``: the command line (see :mod:`.cli`)."""

import sys

from .threads import BODY_COMMANDS, command_of, one_blas_thread

if command_of(sys.argv) in BODY_COMMANDS:
    one_blas_thread()  # before numpy loads (.cli imports it)

from .cli import main  # noqa: E402

sys.exit(main())
