"""The exceptions of seqslam_rs, one class per kind of failure.

Every class subclasses the built-in exception a caller would catch anyway, so
``except ValueError`` (bad input), ``except MemoryError`` and ``except KeyboardInterrupt``
keep working; tests and callers that need to tell kinds apart check the class, never the
message text.

* :class:`UsageError` (a ``ValueError``): an argument, option, parameter or input file that
  cannot be used; the message names it and says what was expected. The command line maps
  it to exit status 2 (:mod:`seqslam_rs.cli`).
"""

from __future__ import annotations

__all__ = ["UsageError"]


class UsageError(ValueError):
    """Bad usage: an invalid argument, option, parameter or input path (exit status 2 on
    the command line). The message names what was wrong and what was expected."""
