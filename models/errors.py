"""The user-error type: what the command line turns into one line and exit status 2.

A :class:`UserError` is raised for anything the user can fix by changing
their input (a file, a key, a value, a path). Every other exception is a bug
and reaches the user as a traceback with exit status 1.
"""

from __future__ import annotations


class UserError(ValueError):
    """Bad input, with a one-line message naming the file, the key and the problem.

    It subclasses :class:`ValueError` so that Python callers who catch
    ``ValueError`` keep working.
    """
