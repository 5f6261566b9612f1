"""User-facing errors.

Every problem a user can fix (a missing file, a wrong shape, a corrupt dataset) is raised as a
:class:`RedsdfError` whose message is one line naming the problem and the fix. The CLI prints
that line and exits with a non-zero status instead of showing a traceback.
"""


class RedsdfError(ValueError):
    """A problem with the user's input, described in one line with the fix."""
