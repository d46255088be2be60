"""The one way the project opens a file it reads whole (maps, results, summaries): a FIFO,
device or directory is refused at once instead of blocking the open or the read."""

from __future__ import annotations

import os
import stat
from typing import BinaryIO


def open_regular(path: str | os.PathLike, what: str) -> BinaryIO:
    """``path`` opened for binary reading if it is a regular file.

    Opened with ``O_NONBLOCK`` (opening a FIFO does not wait for a writer; a regular file
    ignores the flag) and checked with ``fstat`` on the descriptor that was opened.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: anything else (a FIFO, device or directory; a permission or I/O error),
            naming the file and ``what`` it should be (e.g. ``"map file"``).
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise
    except OSError as e:
        raise ValueError(f"{os.fspath(path)}: cannot open the {what} ({e.strerror or e})") from e
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ValueError(f"{os.fspath(path)}: not a {what} (expected a regular file)")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
