"""Which errors are the user's: each is printed as one line `error: ...` and exits 2; anything else is a bug
and keeps its traceback.

User errors are the classes raised where input enters: a preset, flag or config key (ConfigError), a
checkpoint file (CheckpointError), a URDF file (UrdfError), a goal set (GoalSetError), a learning rate the
learner diverged at (LearnerDiverged), and the operating system refusing a file (OSError: not found, not
writable, disk full). A plain ValueError or TypeError from inside gbtorch is a bug, never exit 2.
"""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


class ConfigError(ValueError):
    """A preset, flag or config value that cannot be used, with a message naming the key and the fix."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not fit, with a message naming the problem."""


def user_errors() -> tuple:
    """The exception classes that are the user's doing (module docstring)."""
    from .babbling.goals import GoalSetError
    from .babbling.online import LearnerDiverged
    from .plants.urdf import UrdfError

    return ConfigError, CheckpointError, UrdfError, GoalSetError, LearnerDiverged, OSError


def message(e: BaseException) -> str:
    """The one line for a user error (an OSError from the system as `reason: file`)."""
    if isinstance(e, OSError) and e.strerror:
        return f"{e.strerror}: {e.filename or ''}".rstrip(": ")
    return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__


def is_ours(category, filename) -> bool:
    """Whether a warning is one of gbtorch's own: a UserWarning (what `warnings.warn` issues) from a file of
    this package. A RuntimeWarning from NumPy arithmetic is attributed to the gbtorch line that did the
    arithmetic, so the file alone does not tell; the category does."""
    try:
        return issubclass(category, UserWarning) and Path(filename).resolve().is_relative_to(PACKAGE)
    except (TypeError, ValueError, OSError):
        return False


def _warning_line(msg, category, filename, lineno, file=None, line=None):
    """gbtorch's own warnings as one line `warning: ...` on stderr (no source path and code line); anyone
    else's (a NumPy RuntimeWarning, a library's deprecation) keeps Python's form with its file and line, so it
    is not mistaken for one of ours."""
    text = f"warning: {msg}\n" if is_ours(category, filename) else warnings.formatwarning(msg, category, filename, lineno, line)
    print(text, end="", file=sys.stderr if file is None else file, flush=True)


def guarded(command, argv) -> int:
    """Run a command's `command(argv) -> exit status` with one-line warnings; a user error is one line
    `error: ...` on stderr and status 2, anything else propagates with its traceback."""
    with warnings.catch_warnings():
        warnings.showwarning = _warning_line
        try:
            return command(argv)
        except user_errors() as e:
            print(f"error: {message(e)}", file=sys.stderr)
            return 2
