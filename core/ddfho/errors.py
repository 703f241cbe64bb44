"""User-facing errors.

Every problem a user can fix (bad input file, wrong tensor shape, missing bone, ...)
is raised as :class:`DdfhoError` with a one-line message that names the problem and
the fix. The command line prints that line instead of a traceback.
"""


class DdfhoError(ValueError):
    """A problem with the user's input, with a one-line message naming the fix."""
