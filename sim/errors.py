"""The project's one error base class.

Every error the project raises on purpose derives from :class:`PucksError`, so a caller (the
command lines among them) can catch exactly the project's own errors and let programming errors
keep their tracebacks. Most subclasses also derive from a builtin (``ValueError`` for bad input,
``RuntimeError`` for a failed run-time operation) where callers already rely on that.
"""

from __future__ import annotations


class PucksError(Exception):
    """Base class of every error the project raises deliberately."""
