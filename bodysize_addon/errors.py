"""The one exception type a user of bodysize sees for bad input.

Every problem caused by the caller's data (a missing or wrong file, a bad
number, an unknown measurement key) is raised as :class:`BodysizeError`, a
``ValueError`` subclass whose message is one line naming the problem.  The CLI
prints that line and exits with status 2; Blender operators report it.
"""


class BodysizeError(ValueError):
    """Bad input: a one-line message that names the problem."""


class Cancelled(BodysizeError):
    """A long operation (training) stopped because its ``cancel`` callback said so."""
