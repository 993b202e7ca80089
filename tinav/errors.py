"""The one kind of error a user's input causes: a bad file, field, flag, value or action.

Its message names what was wrong in one line. The command lines print it as ``error: <message>``
and exit 2 (``tinav.cli.boundary``); anything else is a bug and keeps its traceback. It is a
``ValueError``, so code written against gymnasium's conventions still catches it.
"""

from __future__ import annotations


class InputError(ValueError):
    """A bad input: the message names the file, field, flag or action and says why."""
