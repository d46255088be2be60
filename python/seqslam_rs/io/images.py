"""Folders and glob patterns of images: listing in natural order, bounded decoding, loading."""

from __future__ import annotations

import glob as _glob
import os
import re
import threading
import warnings
from collections import deque
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
from tqdm.auto import tqdm  # type: ignore[import-untyped]

from ..camera import Preprocess
from ..imagesize import image_size
from ..params import check_int
from .traverse import _GLOB_CHARS, PathLike, Traverse, _check_every, _check_preprocess

#: Largest image :func:`read_image` decodes by default, pixels (width x height): a larger
#: one (e.g. a decompression bomb: a few KB of PNG that decode to gigabytes) is refused
#: before it is decoded. Pass ``max_pixels`` to raise it.
MAX_IMAGE_PIXELS = 2**27


#: Image file extensions recognised in folders and glob results (case-insensitive).
IMAGE_EXTENSIONS: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def natural_sort_key(name: str) -> tuple:
    """Sort key that orders embedded numbers by value: ``img2 < img10``.

    The string is split into text and digit runs; text compares case-insensitively,
    digits by integer value; the full string breaks ties (so ``img01`` and ``img1``
    keep a deterministic order).
    """
    parts = re.split(r"(\d+)", name)
    key = tuple(int(p) if i % 2 else p.casefold() for i, p in enumerate(parts))
    return key + (name,)


def _is_image_name(name: str) -> bool:
    return os.path.splitext(name)[1].lower() in IMAGE_EXTENSIONS


def _exts_text() -> str:
    return ", ".join(IMAGE_EXTENSIONS)


def list_images(source: PathLike | Sequence[PathLike]) -> tuple[list[str], list[str], str]:
    """Resolve a folder, glob pattern or explicit list into image files.

    Args:
        source:
            * a folder: its files (not sub-folders) whose extension is one of
              :data:`IMAGE_EXTENSIONS` (case-insensitive), in natural order of file name
              (:func:`natural_sort_key`);
            * a glob pattern (``*``, ``?``, ``[...]``; ``**`` recurses): the matching files
              with an image extension, in natural order of path;
            * a single existing file: that one file;
            * a list/tuple of paths: used in the GIVEN order (not sorted), all extensions.

    Returns:
        (paths, names, description):
            Paths to open, the name recorded for each in :attr:`Traverse.names` (file name
            for a folder, path otherwise) and a description of the source.

    Raises:
        FileNotFoundError:
            The folder (or a listed file) does not exist.
        ValueError:
            The folder or pattern holds no image with one of the extensions; empty list.
    """
    if isinstance(source, (list, tuple)):
        if len(source) == 0:
            raise ValueError("the list of image files is empty")
        paths = []
        for s in source:
            p = os.fspath(os.path.expanduser(os.fspath(s)))
            if not os.path.isfile(p):
                raise FileNotFoundError(f"image file not found: {p}")
            paths.append(p)
        return paths, list(paths), f"list of {len(paths)} files"

    s = os.path.expanduser(os.fspath(source))  # type: ignore[arg-type]
    if os.path.isdir(s):
        names = [
            n for n in os.listdir(s) if _is_image_name(n) and os.path.isfile(os.path.join(s, n))
        ]
        if not names:
            raise ValueError(
                f"no images in folder {s} (looked for extensions {_exts_text()}, any case)"
            )
        names.sort(key=natural_sort_key)
        return [os.path.join(s, n) for n in names], names, s
    if os.path.isfile(s):
        return [s], [s], s
    if _GLOB_CHARS.search(s):
        found = _walk_glob(s) if "**" in s else _glob.glob(s)
        matches = [m for m in found if os.path.isfile(m) and _is_image_name(m)]
        if not matches:
            raise ValueError(
                f"no images match the pattern {s} (looked for extensions {_exts_text()}, any case)"
            )
        matches.sort(key=natural_sort_key)
        return matches, list(matches), s
    raise FileNotFoundError(f"image folder not found: {s}")


#: Most directory entries a ``**`` pattern may visit (a bound on the walk).
MAX_GLOB_ENTRIES = 10_000_000


def _walk_glob(pattern: str) -> list[str]:
    """The paths matching ``pattern`` with ``**`` (any number of directories): a walk that
    never follows a link to a directory, so a link to a parent cannot list a file again and
    again or never finish, bounded by :data:`MAX_GLOB_ENTRIES`. Components match as
    ``glob`` matches them (``fnmatch``, names starting with ``.`` only by a pattern that
    starts with ``.``)."""
    import fnmatch

    parts = pattern.split(os.sep)
    fixed = 0
    while fixed < len(parts) and not _GLOB_CHARS.search(parts[fixed]):
        fixed += 1
    base = os.sep.join(parts[:fixed]) or ("." if not pattern.startswith(os.sep) else os.sep)
    rest = parts[fixed:]

    def match(names: list[str], pats: list[str]) -> bool:
        if not pats:
            return not names
        if pats[0] == "**":
            return any(match(names[k:], pats[1:]) for k in range(len(names) + 1)
                       if not any(n.startswith(".") for n in names[:k]))
        if not names or (names[0].startswith(".") and not pats[0].startswith(".")):
            return False
        return fnmatch.fnmatchcase(names[0], pats[0]) and match(names[1:], pats[1:])

    out, seen = [], 0
    for root, dirs, files in os.walk(base, followlinks=False):
        seen += len(dirs) + len(files)
        if seen > MAX_GLOB_ENTRIES:
            raise ValueError(f"the pattern {pattern} visits more than {MAX_GLOB_ENTRIES} entries")
        rel = os.path.relpath(root, base)
        prefix = [] if rel == "." else rel.split(os.sep)
        for f in files:
            if match(prefix + [f], rest):
                path = os.path.join(root, f)
                # As glob names them: "sub/a.png" for "**/*.png", not "./sub/a.png".
                out.append(path if base != "." or pattern.startswith(".") else os.path.normpath(path))
    return out


def read_image(path: PathLike, max_pixels: int | None = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Decode one image file, keeping its depth and channels, in RGB order.

    The bytes are read with ``numpy.fromfile`` and decoded with ``cv2.imdecode`` (so
    paths with non-ASCII characters work on every platform) using
    ``cv2.IMREAD_UNCHANGED``; the EXIF orientation of JPEGs is therefore not applied.
    ``max_pixels`` (default :data:`MAX_IMAGE_PIXELS`; ``None`` = no limit) refuses larger
    images from their header (PNG, JPEG, BMP, TIFF), before anything is decoded; a file
    whose header gives no size (another format, whatever its name) is refused too unless
    ``max_pixels`` is ``None``.

    Returns:
        numpy.ndarray:
            ``[H, W]`` grey, ``[H, W, 3]`` RGB or ``[H, W, 4]`` RGBA (OpenCV's BGR/BGRA
            reversed), dtype uint8 or uint16 (16-bit PNG/TIFF) or float32 (float TIFF), as
            stored in the file.

    Raises:
        FileNotFoundError:
            The file does not exist.
        ValueError:
            The file is empty, corrupt, not a supported image, larger than ``max_pixels``
            or a float image with NaN or inf pixels (message names the file).
    """
    buf, _ = _read_checked(path, max_pixels)
    return _decode(buf, os.fspath(path))


#: Bytes read first, for the header (the whole file when it is smaller).
_HEAD_BYTES = 1 << 22
#: Most file bytes per pixel of an image (uncompressed float64 RGBA is 32).
_MAX_BYTES_PER_PIXEL = 32


def _read_checked(path: PathLike, max_pixels: int | None) -> tuple[np.ndarray, int | None]:
    """The bytes of an image file and its pixel count (``None`` if its header gives none),
    read only after the header was checked: the size against ``max_pixels`` (an unknown
    size is refused unless ``max_pixels`` is None), and the file's length against the most
    an image of that size can take (a huge file behind a small header is not read)."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"image file not found: {p}")
    try:
        with open(p, "rb") as f:
            head = f.read(_HEAD_BYTES)
            length = os.fstat(f.fileno()).st_size
            if not head:
                raise ValueError(f"image file is empty: {p}")
            n = _pixels(np.frombuffer(head, np.uint8), p, max_pixels)
            if n is None and max_pixels is not None:
                # A format whose size the header parser does not know (WebP or PGM named
                # .png, a BigTIFF) would be decoded without the limit: OpenCV has no
                # per-call one.
                raise ValueError(
                    f"cannot decode image file {p}: its size cannot be read from its header (not "
                    "a PNG, JPEG, BMP or TIFF, or a damaged header), so max_pixels cannot be "
                    "checked; max_pixels=None decodes it without that check"
                )
            if n is not None and length > _MAX_BYTES_PER_PIXEL * n + _HEAD_BYTES:
                raise ValueError(
                    f"image file {p} is {length} bytes, more than an image of {n} pixels can "
                    "take (damaged, or not an image)"
                )
            rest = f.read() if length > len(head) else b""
    except OSError as e:
        raise ValueError(f"cannot read image file {p}: {e}") from e
    return np.frombuffer(head + rest if rest else head, np.uint8), n


def _pixels(buf: np.ndarray, p: str, max_pixels: int | None) -> int | None:
    """The image's pixel count from its header (``None`` if unknown), checked against
    ``max_pixels``."""
    size = image_size(memoryview(buf))
    if size is None:
        return None
    n = size[0] * size[1]
    if max_pixels is not None and n > max_pixels:
        raise ValueError(
            f"image file {p} is {size[0]}x{size[1]} = {n} pixels, more than max_pixels = "
            f"{max_pixels} (a decompression bomb?); pass a larger max_pixels to decode it"
        )
    return n


def _decode(buf: np.ndarray, p: str) -> np.ndarray:
    """Decodes checked bytes (:func:`_read_checked`); every decoder error names the file."""
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error as e:
        raise ValueError(f"cannot decode image file {p} ({str(e).strip().splitlines()[-1]:.200})") from None
    if img is None or img.size == 0:
        raise ValueError(f"cannot decode image file {p} (corrupt or not a supported image)")
    if img.ndim == 3:
        c = img.shape[2]
        if c == 1:
            img = img[:, :, 0]
        elif c == 3:
            img = img[:, :, ::-1]
        elif c == 4:
            img = img[:, :, [2, 1, 0, 3]]
        else:
            raise ValueError(f"image file {p} has an unsupported number of channels ({c})")
    if img.dtype.kind == "f" and not np.isfinite(img).all():
        # A float TIFF with NaN or inf pixels would become a garbage frame.
        raise ValueError(f"image file {p} has non-finite (NaN or inf) pixels")
    return img


class _PixelBudget:
    """Bounds the pixels decoded at once across worker threads: a decode waits until its
    pixels fit (one image alone always proceeds), so memory stays bounded for any image
    size, not only the number of files in flight."""

    def __init__(self, limit: int) -> None:
        self.limit, self.used = limit, 0
        self.cond = threading.Condition()

    def acquire(self, n: int) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.used == 0 or self.used + n <= self.limit)
            self.used += n

    def release(self, n: int) -> None:
        with self.cond:
            self.used -= n
            self.cond.notify_all()


def _decode_one(path: str, preprocess: Preprocess, max_pixels: int | None, budget: _PixelBudget):
    """Worker: (True, small uint8 frame, original (H, W)) or (False, reason, None)."""
    try:
        buf, known = _read_checked(path, max_pixels)
        # Unknown sizes (max_pixels=None) count as a full budget's worth: they decode alone.
        n = known or budget.limit
    except (ValueError, OSError) as e:
        return False, str(e), None
    budget.acquire(n)
    try:
        try:
            img = _decode(buf, path)
        except (ValueError, OSError) as e:
            return False, str(e), None
        shape = img.shape[:2]
        try:
            small = preprocess(img)
        except ValueError as e:
            # not a bad file: a configuration problem (e.g. crop outside the image)
            raise ValueError(f"{path}: {e}") from e
        return True, small, shape
    finally:
        budget.release(n)


def load_folder(
    source: PathLike | Sequence[PathLike],
    preprocess: Preprocess | None = None,
    every: int = 1,
    skip_bad: bool = False,
    progress: bool = False,
    n_workers: int | None = None,
    max_pixels: int | None = MAX_IMAGE_PIXELS,
) -> Traverse:
    """Load a traverse from image files.

    Args:
        source (folder, glob pattern, file, or list of files):
            See :func:`list_images`: folders and globs are sorted naturally
            (``img2 < img10``), explicit lists keep their order. Extensions
            :data:`IMAGE_EXTENSIONS`, case-insensitive.
        preprocess (Preprocess, optional):
            Pipeline applied to every image (default ``Preprocess()``: 64x32, area).
        every (int):
            Keep every ``every``-th file of the sorted list (files 0, every, 2*every, ...;
            the others are not even read). Default 1.
        skip_bad (bool):
            If False (default) an unreadable/corrupt file raises ``ValueError`` naming it.
            If True it is skipped with a ``warnings.warn`` and recorded in
            :attr:`Traverse.skipped`; the following frames move up (the frame index is then
            not the file position: use :attr:`Traverse.names`).
        progress (bool):
            Show a tqdm progress bar over the files (default False, as everywhere
            in the Python API; the CLI draws bars unless ``--quiet``).
        n_workers (int, optional):
            Decoding threads (default ``os.cpu_count()``). OpenCV releases the GIL while
            decoding and resizing, so threads use all cores.
        max_pixels (int or None):
            Largest image decoded, pixels (default :data:`MAX_IMAGE_PIXELS`; ``None`` = no
            limit): a larger one is a bad file (``ValueError``, or skipped with ``skip_bad``).

    Decoding is streaming: each worker reads, decodes and preprocesses one file, and only
    the small frame is kept; at most ``4 * n_workers`` files are in flight at a time, and
    the images being decoded at once hold at most ``max(MAX_IMAGE_PIXELS, largest image)``
    pixels together (sizes read from the file headers), so
    memory does not grow with the image size. Results are assembled in file order.

    Images whose size differs from the first one are resized to the preprocess size
    like every other image; one ``UserWarning`` names the first differing file. A crop
    that does not fit inside an image raises ``ValueError`` naming the file (even with
    ``skip_bad``).

    Returns:
        Traverse:
            ``frames`` uint8 ``[N, Ry, Rx]``, ``timestamps`` None, ``names`` the files.

    Raises:
        FileNotFoundError:
            Missing folder or listed file.
        ValueError:
            No images found (message names the path and the extensions looked for), a
            corrupt image (without ``skip_bad``), or no readable image at all.
    """
    pre = _check_preprocess(preprocess)
    every = _check_every(every)
    if n_workers is None:
        n_workers = os.cpu_count() or 1
    if (
        isinstance(n_workers, (bool, np.bool_))
        or not isinstance(n_workers, (int, np.integer))
        or n_workers < 1
    ):
        raise ValueError(f"n_workers must be an integer >= 1 or None, got {n_workers!r}")
    n_workers = int(n_workers)
    if max_pixels is not None:
        max_pixels = check_int("max_pixels", max_pixels, 1)

    paths, names, desc = list_images(source)
    paths = paths[::every]
    names = names[::every]
    n = len(paths)
    ry, rx = pre.shape
    frames = np.empty((n, ry, rx), dtype=np.uint8)
    kept_names: list[str | int] = []
    skipped: list[tuple[str, str]] = []
    first_shape: tuple[int, int] | None = None
    first_name: str | None = None
    warned_size = False
    window = 4 * n_workers

    label = os.path.basename(desc.rstrip("/" + os.sep)) or desc
    bar = tqdm(total=n, desc=f"loading {label}", unit="img", disable=not progress, leave=False)
    executor = ThreadPoolExecutor(max_workers=n_workers)
    budget = _PixelBudget(MAX_IMAGE_PIXELS)
    pending: deque = deque()
    completed = False
    try:
        next_index = 0

        def fill() -> None:
            nonlocal next_index
            while next_index < n and len(pending) < window:
                pending.append(
                    executor.submit(_decode_one, paths[next_index], pre, max_pixels, budget)
                )
                next_index += 1

        fill()
        k = 0  # frames kept
        i = 0  # files consumed
        while pending:
            fut = pending.popleft()
            ok, value, shape = fut.result()
            fill()
            name = names[i]
            i += 1
            bar.update(1)
            if not ok:
                if not skip_bad:
                    raise ValueError(value)
                warnings.warn(f"skipping unreadable image: {value}", stacklevel=2)
                skipped.append((name, value))
                continue
            if first_shape is None:
                first_shape, first_name = shape, name
            elif shape != first_shape and not warned_size:
                warned_size = True
                warnings.warn(
                    f"image sizes differ: {name} is {shape[1]}x{shape[0]} but {first_name} is "
                    f"{first_shape[1]}x{first_shape[0]} (width x height); every image is "
                    f"resized to {rx}x{ry} anyway",
                    stacklevel=2,
                )
            frames[k] = value
            kept_names.append(name)
            k += 1
        completed = True
    finally:
        for f in pending:
            f.cancel()
        # After Ctrl-C or an error, return at once: a decode in flight cannot be interrupted;
        # it finishes in its thread and its result is dropped.
        executor.shutdown(wait=completed, cancel_futures=True)
        bar.close()
    if k == 0:
        raise ValueError(f"none of the {n} image files in {desc} could be read")
    return Traverse(
        frames=frames[:k].copy() if k < n else frames,
        timestamps=None,
        names=kept_names,
        source=desc,
        skipped=skipped,
    )
