"""User-facing errors.

Every problem a user can fix (a missing file, a wrong shape, a corrupt dataset) is raised as a
:class:`RedsdfError` whose message is one line naming the problem and the fix. The CLI prints
that line and exits with a non-zero status instead of showing a traceback.
"""

from __future__ import annotations

from typing import Sequence


class RedsdfError(ValueError):
    """A problem with the user's input, described in one line with the fix.

    Library messages name settings by their parameter names (``max_minutes``,
    ``far_field="links"``, ``kinematics=False``); ``params`` lists the names a message uses, so
    a front end can put its own spelling in their place (the CLI prints its flags:
    ``--max-minutes``, ``--far-field links``, ``--no-kinematics``).
    """

    def __init__(self, message: str, params: Sequence[str] = ()):
        super().__init__(message)
        self.params = tuple(params)


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal (SIGINT, SIGTERM), with one line on what survived and how to go on.

    A :class:`KeyboardInterrupt`, so code that handles Ctrl-C handles a SIGTERM the same way;
    ``status`` is the exit status a shell gives that signal (130 for SIGINT, 143 for SIGTERM), and
    ``params`` names the parameters ``message`` uses, as for :class:`RedsdfError`.
    """

    def __init__(self, signum: int, message: str = "", params: Sequence[str] = ()):
        super().__init__(message)
        self.signum, self.params = signum, tuple(params)
        self.status = 128 + signum
