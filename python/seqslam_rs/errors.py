"""The exceptions of seqslam_rs, one class per kind of failure.

Every class subclasses the built-in exception a caller would catch anyway, so
``except ValueError`` (bad input), ``except MemoryError`` and ``except KeyboardInterrupt``
keep working; tests and callers that need to tell kinds apart check the class, never the
message text.

* :class:`UsageError` (a ``ValueError``): an argument, option, parameter or input file that
  cannot be used; the message names it and says what was expected. The command line maps
  it to exit status 2 (:mod:`seqslam_rs.cli`). Its kinds: :class:`InvalidParameter`,
  :class:`ShapeError`, :class:`SequenceTooShort`, :class:`UnsupportedInstructionSet`.
* :class:`OutOfMemory` (a ``MemoryError``): a buffer sized by the input could not be
  allocated.
* :class:`Interrupted` (a ``KeyboardInterrupt``).

One warning class: :class:`PerformanceWarning` (a ``UserWarning``), for a run that works
but is slower than another setting would be.

The core's error kinds map to these classes in one place (``error_of_kind`` in the
bindings); :class:`~seqslam_rs.Params` raises :class:`InvalidParameter`.
"""

from __future__ import annotations

__all__ = [
    "UsageError",
    "InvalidParameter",
    "ShapeError",
    "SequenceTooShort",
    "UnsupportedInstructionSet",
    "OutOfMemory",
    "Interrupted",
    "PerformanceWarning",
]


class UsageError(ValueError):
    """Bad usage: an invalid argument, option, parameter or input path (exit status 2 on
    the command line). The message names what was wrong and what was expected."""


class InvalidParameter(UsageError):
    """A parameter or argument value outside what it accepts (e.g. ``ds=1``, a NaN in a
    difference matrix)."""


class ShapeError(UsageError):
    """An array of the wrong shape, or arrays that do not fit together (templates of
    different lengths, an empty traverse)."""


class SequenceTooShort(UsageError):
    """A traverse too short for one full sequence of ``ds`` frames at the searched speeds."""


class UnsupportedInstructionSet(UsageError):
    """The requested SIMD level (``simd=``, ``$SEQSLAM_RS_SIMD``) is not available on this
    CPU."""


class OutOfMemory(MemoryError):
    """A buffer whose size comes from the input could not be allocated; the message names
    the argument and the size."""


class Interrupted(KeyboardInterrupt):
    """A long call stopped by Ctrl-C."""


class PerformanceWarning(UserWarning):
    """A setting that gives a correct result more slowly than another would (for example
    the candidate search on a map too small for it to pay); the message names the setting
    and the faster one."""
