"""How the project reads and writes its files and output folders.

:func:`open_regular` is the one way it opens a file it reads whole (maps, results,
summaries): a FIFO, device or directory is refused at once instead of blocking the open or
the read. :func:`atomic_write` writes a file, and :func:`fresh_dir`, :func:`clean_stale`
and :func:`replace_dir` commit an output folder, so that an error, Ctrl-C or a killed
process never leaves a partial file or folder, nor loses the previous one.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import stat
from collections.abc import Callable
from pathlib import Path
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


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None], overwrite: bool = True) -> Path:
    """Writes a file atomically: ``write(f)`` fills a new temporary file beside ``path``
    (created with the mode ``open`` would give it), which then replaces ``path``; on any
    error the temporary file is removed and ``path`` is left as it was. With
    ``overwrite=False`` the file is committed by ``link()``, which fails with
    ``FileExistsError`` if ``path`` exists by then (two writers cannot both succeed)."""
    path = Path(path)
    for _ in range(100):
        tmp = path.parent / f".tmp-{os.getpid()}-{secrets.token_hex(4)}{path.suffix}"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    else:
        raise FileExistsError(f"cannot create a temporary file beside {path}")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)
            tmp.unlink()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def fresh_dir(parent: Path, prefix: str) -> Path:
    """A new empty folder ``parent/prefix<pid>-<random>`` with the default permissions
    (umask), unlike ``tempfile.mkdtemp``'s 0700: it becomes the user's output folder."""
    for _ in range(100):
        path = parent / f"{prefix}{os.getpid()}-{secrets.token_hex(4)}"
        try:
            os.mkdir(path)
        except FileExistsError:
            continue
        return path
    raise FileExistsError(f"cannot create a temporary folder in {parent}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def clean_stale(out: Path) -> None:
    """Removes the ``.OUT.tmp-*`` and ``.OUT.old-*`` folders beside ``out`` left by dead
    processes; a previous output that such a process had moved aside (``.old-``) while
    ``out`` is missing is put back first, so a killed commit never loses it."""
    pattern = re.compile(rf"^\.{re.escape(out.name)}\.(tmp|old)-(\d+)-[0-9a-f]+$")
    try:
        entries = sorted(os.listdir(out.parent))
    except OSError:
        return
    for name in entries:
        m = pattern.match(name)
        if not m or int(m[2]) == os.getpid() or _pid_alive(int(m[2])):
            continue
        path = out.parent / name
        if m[1] == "old" and not os.path.lexists(out):
            os.rename(path, out)
        else:
            shutil.rmtree(path, ignore_errors=True)


def replace_dir(tmp: Path, out: Path) -> None:
    """Renames the finished folder ``tmp`` to ``out``; an existing ``out`` is moved aside
    first and removed only once ``tmp`` is in place. Whatever interrupts it (an error,
    Ctrl-C, the KeyboardInterrupt of SIGTERM, at any point between the renames), the
    previous ``out`` is put back unless the new one is in place: ``out`` is never missing."""
    if not os.path.lexists(out):
        os.rename(tmp, out)
        return
    old = fresh_dir(out.parent, f".{out.name}.old-")
    os.rmdir(old)
    try:
        os.rename(out, old)
        os.rename(tmp, out)
    except BaseException:
        # By state, not by a flag: the interruption may come right after a rename returned.
        if not os.path.lexists(out) and os.path.lexists(old):
            os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
