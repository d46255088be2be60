"""Loading traverses: folders of images, videos and arrays -> tiny grey frames.

A *traverse* is one recording of a route: an ordered sequence of frames. The loaders
here decode each frame, run it through a :class:`~seqslam_rs.camera.Preprocess`
pipeline (grey -> crop -> resize -> optional exposure normalisation -> uint8) and keep
only the small result, so a traverse of thousands of full-resolution images needs only
``N * Ry * Rx`` bytes.

* :func:`load_folder` - a folder, a glob pattern or an explicit list of image files;
* :func:`load_video` - a video file (OpenCV ``VideoCapture``), optionally through a chain
  of simulated camera effects;
* :func:`load_traverse` - dispatches on the kind of source (array, folder/glob/list,
  video file).

Frame indices are 0-based positions in the returned :class:`Traverse` (after
subsampling); :attr:`Traverse.names` maps them back to the source files or video frame
numbers.
"""

from __future__ import annotations

import glob as _glob
import math
import os
import re
import threading
import warnings
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Union

import cv2
import numpy as np
from tqdm.auto import tqdm  # type: ignore[import-untyped]

from .camera import Preprocess
from .imagesize import image_size
from .params import check_int

__all__ = [
    "IMAGE_EXTENSIONS",
    "VIDEO_EXTENSIONS",
    "Traverse",
    "natural_sort_key",
    "list_images",
    "read_image",
    "load_folder",
    "load_video",
    "load_traverse",
    "iter_frames",
    "MAX_IMAGE_PIXELS",
]

#: Largest image :func:`read_image` decodes by default, pixels (width x height): a larger
#: one (e.g. a decompression bomb: a few KB of PNG that decode to gigabytes) is refused
#: before it is decoded. Pass ``max_pixels`` to raise it.
MAX_IMAGE_PIXELS = 2**27

#: Image file extensions recognised in folders and glob results (case-insensitive).
IMAGE_EXTENSIONS: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Video file extensions that :func:`load_traverse` sends to :func:`load_video`.
VIDEO_EXTENSIONS: tuple[str, ...] = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg")

PathLike = Union[str, "os.PathLike[str]"]
_GLOB_CHARS = re.compile(r"[*?\[]")


# ---------------------------------------------------------------------------------------
# Traverse
# ---------------------------------------------------------------------------------------


@dataclass
class Traverse:
    """One loaded traverse.

    Attributes
    ----------
    frames : numpy.ndarray
        uint8 ``[N, Ry, Rx]``: frame ``i`` (0-based, in traverse order) is the
        preprocessed image of ``names[i]``.
    timestamps : numpy.ndarray or None
        float64 ``[N]`` seconds from the start of the recording (videos), or ``None``
        (folders, arrays without timestamps).
    names : list
        ``[N]`` source of each frame: the file name (folders: the name inside the folder;
        globs and explicit lists: the path as matched/given), or the 0-based frame number
        in the video / input array (int).
    source : str
        Description of where the traverse came from (path, pattern or ``"array"``).
    skipped : list of (name, reason)
        Files that could not be read and were skipped (``skip_bad=True``).
    """

    frames: np.ndarray
    timestamps: np.ndarray | None = None
    names: list[str | int] = field(default_factory=list)
    source: str = ""
    skipped: list[tuple[str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        f = np.asarray(self.frames)
        if f.ndim != 3 or f.dtype != np.uint8:
            raise ValueError(f"Traverse.frames must be uint8 [N, Ry, Rx], got {f.dtype} {f.shape}")
        self.frames = f
        n = f.shape[0]
        if self.timestamps is not None:
            t = np.asarray(self.timestamps, dtype=np.float64)
            if t.shape != (n,):
                raise ValueError(f"Traverse.timestamps must have shape ({n},), got {t.shape}")
            self.timestamps = t
        if not self.names:
            self.names = list(range(n))
        elif len(self.names) != n:
            raise ValueError(f"Traverse.names has {len(self.names)} entries for {n} frames")
        self.names = list(self.names)

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """Frame size ``(Rx, Ry)`` = (width, height)."""
        return (int(self.frames.shape[2]), int(self.frames.shape[1]))


# ---------------------------------------------------------------------------------------
# Listing and decoding
# ---------------------------------------------------------------------------------------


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

    Parameters
    ----------
    source
        * a folder: its files (not sub-folders) whose extension is one of
          :data:`IMAGE_EXTENSIONS` (case-insensitive), in natural order of file name
          (:func:`natural_sort_key`);
        * a glob pattern (``*``, ``?``, ``[...]``; ``**`` recurses): the matching files
          with an image extension, in natural order of path;
        * a single existing file: that one file;
        * a list/tuple of paths: used in the GIVEN order (not sorted), all extensions.

    Returns
    -------
    (paths, names, description)
        Paths to open, the name recorded for each in :attr:`Traverse.names` (file name
        for a folder, path otherwise) and a description of the source.

    Raises
    ------
    FileNotFoundError
        The folder (or a listed file) does not exist.
    ValueError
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
        matches = [
            m for m in _glob.glob(s, recursive=True) if os.path.isfile(m) and _is_image_name(m)
        ]
        if not matches:
            raise ValueError(
                f"no images match the pattern {s} (looked for extensions {_exts_text()}, any case)"
            )
        matches.sort(key=natural_sort_key)
        return matches, list(matches), s
    raise FileNotFoundError(f"image folder not found: {s}")


def read_image(path: PathLike, max_pixels: int | None = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Decode one image file, keeping its depth and channels, in RGB order.

    The bytes are read with ``numpy.fromfile`` and decoded with ``cv2.imdecode`` (so
    paths with non-ASCII characters work on every platform) using
    ``cv2.IMREAD_UNCHANGED``; the EXIF orientation of JPEGs is therefore not applied.
    ``max_pixels`` (default :data:`MAX_IMAGE_PIXELS`; ``None`` = no limit) refuses larger
    images from their header (PNG, JPEG, BMP, TIFF), before anything is decoded.

    Returns
    -------
    numpy.ndarray
        ``[H, W]`` grey, ``[H, W, 3]`` RGB or ``[H, W, 4]`` RGBA (OpenCV's BGR/BGRA
        reversed), dtype uint8 or uint16 (16-bit PNG/TIFF) or float32 (float TIFF), as
        stored in the file.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        The file is empty, corrupt, not a supported image or larger than ``max_pixels``
        (message names the file).
    """
    return _decode(_read_bytes(path), os.fspath(path), max_pixels)


def _read_bytes(path: PathLike) -> np.ndarray:
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"image file not found: {p}")
    try:
        buf = np.fromfile(p, dtype=np.uint8)
    except OSError as e:
        raise ValueError(f"cannot read image file {p}: {e}") from e
    if buf.size == 0:
        raise ValueError(f"image file is empty: {p}")
    return buf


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


def _decode(buf: np.ndarray, p: str, max_pixels: int | None) -> np.ndarray:
    _pixels(buf, p, max_pixels)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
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
        buf = _read_bytes(path)
        # Unknown sizes count as a full budget's worth: they decode alone.
        n = _pixels(buf, path, max_pixels) or budget.limit
    except (ValueError, OSError) as e:
        return False, str(e), None
    budget.acquire(n)
    try:
        try:
            img = _decode(buf, path, None)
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


def _check_every(every) -> int:
    if isinstance(every, (bool, np.bool_)) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every!r}")
    return int(every)


def _check_preprocess(preprocess) -> Preprocess:
    if preprocess is None:
        return Preprocess()
    if not callable(preprocess) or not hasattr(preprocess, "size"):
        raise ValueError(f"preprocess must be a seqslam_rs.camera.Preprocess, got {preprocess!r}")
    return preprocess


# ---------------------------------------------------------------------------------------
# Folder
# ---------------------------------------------------------------------------------------


def load_folder(
    source: PathLike | Sequence[PathLike],
    preprocess: Preprocess | None = None,
    every: int = 1,
    skip_bad: bool = False,
    progress: bool = True,
    n_workers: int | None = None,
    max_pixels: int | None = MAX_IMAGE_PIXELS,
) -> Traverse:
    """Load a traverse from image files.

    Parameters
    ----------
    source : folder, glob pattern, file, or list of files
        See :func:`list_images`: folders and globs are sorted naturally
        (``img2 < img10``), explicit lists keep their order. Extensions
        :data:`IMAGE_EXTENSIONS`, case-insensitive.
    preprocess : Preprocess, optional
        Pipeline applied to every image (default ``Preprocess()``: 64x32, area).
    every : int
        Keep every ``every``-th file of the sorted list (files 0, every, 2*every, ...;
        the others are not even read). Default 1.
    skip_bad : bool
        If False (default) an unreadable/corrupt file raises ``ValueError`` naming it.
        If True it is skipped with a ``warnings.warn`` and recorded in
        :attr:`Traverse.skipped`; the following frames move up (the frame index is then
        not the file position: use :attr:`Traverse.names`).
    progress : bool
        Show a tqdm progress bar (default True).
    n_workers : int, optional
        Decoding threads (default ``os.cpu_count()``). OpenCV releases the GIL while
        decoding and resizing, so threads use all cores.
    max_pixels : int or None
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

    Returns
    -------
    Traverse
        ``frames`` uint8 ``[N, Ry, Rx]``, ``timestamps`` None, ``names`` the files.

    Raises
    ------
    FileNotFoundError
        Missing folder or listed file.
    ValueError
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
    finally:
        for f in pending:
            f.cancel()
        executor.shutdown(wait=True)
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


# ---------------------------------------------------------------------------------------
# Effects chain and frame selection
# ---------------------------------------------------------------------------------------


def _reset_effects(effects: Sequence[Any]) -> None:
    for e in effects:
        r = getattr(e, "reset", None)
        if callable(r):
            r()


def _apply_chain(frame: np.ndarray, effects: Sequence[Any]) -> np.ndarray | None:
    x = frame
    for e in effects:
        push = getattr(e, "push", None)
        x = push(x) if callable(push) else e(x)
        if x is None:
            return None
    return x


def _check_effects(effects, effects_size):
    if effects is None:
        effects = []
    else:
        effects = list(effects)
        for e in effects:
            if not (callable(getattr(e, "push", None)) or callable(e)):
                raise ValueError(
                    f"effects must be LongExposure/DarkCamera-like objects (with push() or "
                    f"__call__), got {e!r}"
                )
    if effects_size is not None:
        if len(effects_size) != 2 or any(
            isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1
            for v in effects_size
        ):
            raise ValueError(
                f"effects_size must be (width, height) positive integers, got {effects_size!r}"
            )
        effects_size = (int(effects_size[0]), int(effects_size[1]))
    return effects, effects_size


def _select_nearest(items: Iterable[tuple], fps: float) -> Iterator[tuple]:
    """Yield the items (index, time, payload) nearest to the target times
    ``t0 + m / fps`` (``t0`` = time of the first item, ``m = 0, 1, ...`` up to the last
    item's time); ties go to the earlier item; an item is yielded at most once."""
    period = 1.0 / fps
    prev = None
    prev_emitted = False
    t0 = None
    m = 0
    for item in items:
        t = item[1]
        if t0 is None:
            t0 = t
        cur_emitted = False
        while True:
            target = t0 + m * period
            if t < target:
                break
            if prev is not None and (target - prev[1]) <= (t - target):
                if not prev_emitted:
                    prev_emitted = True
                    yield prev
            elif not cur_emitted:
                cur_emitted = True
                yield item
            m += 1
        prev, prev_emitted = item, cur_emitted


def _bgr_to_rgb(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 3 and frame.shape[2] == 3:
        return frame[:, :, ::-1]
    if frame.ndim == 3 and frame.shape[2] == 4:
        return frame[:, :, [2, 1, 0, 3]]
    return frame


# ---------------------------------------------------------------------------------------
# Video
# ---------------------------------------------------------------------------------------


def load_video(
    path: PathLike,
    preprocess: Preprocess | None = None,
    every: int = 1,
    fps: float | None = None,
    progress: bool = True,
    effects: Sequence[Any] | None = None,
    effects_size: tuple[int, int] | None = None,
) -> Traverse:
    """Load a traverse from a video file with ``cv2.VideoCapture``.

    Parameters
    ----------
    path : str or Path
        The video file (any format the OpenCV build's FFmpeg backend reads).
    preprocess : Preprocess, optional
        Pipeline for every kept frame (default ``Preprocess()``). OpenCV decodes BGR;
        frames are passed to it in RGB order.
    every : int
        Keep every ``every``-th frame (0, every, 2*every, ... of the decoded stream, or
        of the effect outputs when ``effects`` are given). Default 1.
    fps : float, optional
        Target frame rate instead of ``every``: for the target times
        ``t0 + m / fps`` (``m = 0, 1, ...``, up to the last frame's time) the frame with
        the nearest timestamp is kept (ties to the earlier frame, each frame at most
        once). Must not exceed the native frame rate. Cannot be combined with
        ``every != 1``.
    progress : bool
        Show a tqdm progress bar (default True).
    effects : sequence, optional
        Simulated camera effects applied in order to EVERY decoded frame (before the
        ``every``/``fps`` selection, because a long exposure integrates consecutive
        native frames), e.g. ``[LongExposure.from_ms(1000, 25), DarkCamera(seed=0)]``.
        An effect with a ``push(frame) -> frame | None`` method (LongExposure) may hold
        frames back; other effects are called ``effect(frame) -> frame``. Effects with a
        ``reset()`` method are reset at the start, so a load is reproducible.
    effects_size : (width, height), optional
        Working resolution for the effects. Pipeline with effects::

            decode (BGR) -> RGB -> grey float32 -> crop (original pixels)
              -> [resize to effects_size with INTER_AREA, if given]
              -> effects, in order, on the grey frame (8-bit scale)
              -> resize to preprocess.size -> exposure normalisation -> uint8

        Without ``effects_size`` the effects run at the full (cropped) resolution,
        which is the most faithful (the final area resize then bins the sensor noise
        like a real low-resolution readout) but slowest; a moderate working size such
        as (320, 180) is a good compromise.

    Returns
    -------
    Traverse
        ``frames`` uint8 ``[N, Ry, Rx]``; ``timestamps`` float64 seconds:
        ``frame_number / native_fps`` (``CAP_PROP_FPS``), or ``CAP_PROP_POS_MSEC / 1000``
        if the container reports no frame rate; ``names`` the 0-based native frame
        numbers (int). With effects, an output that a LongExposure completes on frame
        ``i`` gets the name and timestamp of frame ``i`` (the END of its exposure).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        The file cannot be opened as a video, no frame can be decoded, or the effects
        produce no frame (messages name the file); bad ``every``/``fps``.
    """
    pre = _check_preprocess(preprocess)
    every = _check_every(every)
    effects, effects_size = _check_effects(effects, effects_size)
    p = os.fspath(os.path.expanduser(os.fspath(path)))
    if not os.path.isfile(p):
        raise FileNotFoundError(f"video file not found: {p}")
    if fps is not None:
        if every != 1:
            raise ValueError("give either every or fps for load_video, not both")
        try:
            fps = float(fps)
        except (TypeError, ValueError):
            raise ValueError(f"fps must be a positive number, got {fps!r}") from None
        if not math.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be a positive number, got {fps!r}")

    cap = cv2.VideoCapture(p)
    if not cap.isOpened():
        cap.release()
        raise ValueError(f"cannot open video file {p} (not a video, or a codec OpenCV cannot read)")
    bar = None
    try:
        native = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        native_ok = math.isfinite(native) and 0.0 < native < 10000.0
        if fps is not None and native_ok and fps > native * (1 + 1e-9):
            raise ValueError(
                f"fps={fps} exceeds the native frame rate {native:g} of video {p}; frames "
                "cannot be duplicated"
            )
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        total = int(count) if count and math.isfinite(count) and count > 0 else None
        bar = tqdm(
            total=total,
            desc=f"decoding {os.path.basename(p)}",
            unit="frame",
            disable=not progress,
            leave=False,
        )
        decoded = 0

        retrieve_all = bool(effects) or fps is not None

        def decode() -> Iterator[tuple]:
            nonlocal decoded
            i = 0
            while True:
                if retrieve_all or i % every == 0:
                    ok, frame = cap.read()
                    if ok and frame is None:
                        ok = False
                else:
                    ok, frame = cap.grab(), None
                if not ok:
                    return
                if native_ok:
                    t = i / native
                else:
                    t = float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
                decoded += 1
                bar.update(1)
                yield i, t, frame
                i += 1

        items: Iterator[tuple] = decode()
        if effects:
            _reset_effects(effects)

            def chain(src: Iterator[tuple]) -> Iterator[tuple]:
                for i, t, frame in src:
                    g = pre.crop_grey(_bgr_to_rgb(frame))
                    if effects_size is not None and (g.shape[1], g.shape[0]) != effects_size:
                        g = cv2.resize(g, effects_size, interpolation=cv2.INTER_AREA)
                    out = _apply_chain(g, effects)
                    if out is not None:
                        yield i, t, out

            items = chain(items)
        if fps is not None:
            items = _select_nearest(items, fps)
        elif every != 1:
            items = (it for j, it in enumerate(items) if j % every == 0)

        frames: list[np.ndarray] = []
        names: list[str | int] = []
        times: list[float] = []
        for i, t, payload in items:
            if effects:
                frames.append(pre.finish(payload))
            else:
                frames.append(pre(_bgr_to_rgb(payload)))
            names.append(int(i))
            times.append(float(t))
    finally:
        cap.release()
        if bar is not None:
            bar.close()
    if decoded == 0:
        raise ValueError(f"no frame could be decoded from video file {p}")
    if not frames:
        raise ValueError(
            f"the effects produced no frame from the {decoded} frames of video file {p} "
            "(exposure longer than the video?)"
        )
    return Traverse(
        frames=np.stack(frames),
        timestamps=np.asarray(times, dtype=np.float64),
        names=names,
        source=p,
        skipped=[],
    )


# ---------------------------------------------------------------------------------------
# Arrays and dispatch
# ---------------------------------------------------------------------------------------


def _load_array(
    frames,
    preprocess: Preprocess | None = None,
    every: int = 1,
    timestamps=None,
    effects: Sequence[Any] | None = None,
    effects_size: tuple[int, int] | None = None,
    progress: bool = False,
) -> Traverse:
    pre = _check_preprocess(preprocess)
    every = _check_every(every)
    effects, effects_size = _check_effects(effects, effects_size)
    if isinstance(frames, np.ndarray):
        arr = frames
        if arr.ndim not in (3, 4) or (arr.ndim == 4 and arr.shape[3] not in (1, 3, 4)):
            raise ValueError(
                "a frame array must be [N, H, W] (grey) or [N, H, W, 3|4] (RGB/RGBA), "
                f"got shape {arr.shape}"
            )
        n = arr.shape[0]
        seq: Any = arr
    else:
        seq = list(frames)
        n = len(seq)
    if n == 0:
        raise ValueError("the frame array is empty")
    t = None
    if timestamps is not None:
        t = np.asarray(timestamps, dtype=np.float64)
        if t.shape != (n,):
            raise ValueError(f"timestamps must have shape ({n},) for {n} frames, got {t.shape}")
    if effects:
        _reset_effects(effects)
    out: list[np.ndarray] = []
    names: list[str | int] = []
    times: list[float] = []
    j = 0
    for i in tqdm(range(n), desc="preprocessing", unit="frame", disable=not progress, leave=False):
        if effects:
            g = pre.crop_grey(seq[i])
            if effects_size is not None and (g.shape[1], g.shape[0]) != effects_size:
                g = cv2.resize(g, effects_size, interpolation=cv2.INTER_AREA)
            done = _apply_chain(g, effects)
            if done is None:
                continue
            g = done
            keep = j % every == 0
            j += 1
            if keep:
                out.append(pre.finish(g))
            else:
                continue
        else:
            if i % every:
                continue
            out.append(pre(seq[i]))
        names.append(i)
        if t is not None:
            times.append(float(t[i]))
    if not out:
        raise ValueError(f"the effects produced no frame from the {n} input frames")
    return Traverse(
        frames=np.stack(out),
        timestamps=np.asarray(times) if t is not None else None,
        names=names,
        source="array",
        skipped=[],
    )


def load_traverse(source, preprocess: Preprocess | None = None, **kw) -> Traverse:
    """Load a traverse from any supported source.

    Dispatch:

    * a numpy array ``[N, H, W]`` (grey) or ``[N, H, W, 3|4]`` (RGB/RGBA order), or a
      list of such frames: every frame goes through ``preprocess``. Keywords: ``every``,
      ``timestamps`` (float seconds ``[N]``), ``effects``, ``effects_size`` (as in
      :func:`load_video`), ``progress`` (default False). ``names`` are the 0-based
      input indices. A 3-D array is always N grey frames, never one colour image.
    * a folder, glob pattern, list/tuple of paths, or one image file ->
      :func:`load_folder` (keywords ``every``, ``skip_bad``, ``progress``,
      ``n_workers``);
    * a file with a video extension (:data:`VIDEO_EXTENSIONS`, case-insensitive) ->
      :func:`load_video` (keywords ``every``, ``fps``, ``progress``, ``effects``,
      ``effects_size``).

    Raises ``FileNotFoundError`` for a missing path and ``ValueError`` for a file that
    is neither an image nor a video (the message lists the extensions).
    """
    if isinstance(source, np.ndarray):
        return _load_array(source, preprocess, **kw)
    if isinstance(source, (list, tuple)):
        if source and all(isinstance(s, np.ndarray) for s in source):
            return _load_array(source, preprocess, **kw)
        return load_folder(source, preprocess, **kw)
    if not isinstance(source, (str, os.PathLike)):
        raise ValueError(
            f"cannot load a traverse from {type(source).__name__}: give a frame array, a "
            "folder, a glob pattern, a list of image files or a video file"
        )
    s = os.path.expanduser(os.fspath(source))
    if os.path.isdir(s):
        return load_folder(s, preprocess, **kw)
    if os.path.isfile(s):
        ext = os.path.splitext(s)[1].lower()
        if ext in VIDEO_EXTENSIONS:
            return load_video(s, preprocess, **kw)
        if ext in IMAGE_EXTENSIONS:
            return load_folder([s], preprocess, **kw)
        raise ValueError(
            f"{s} is neither an image ({_exts_text()}) nor a video "
            f"({', '.join(VIDEO_EXTENSIONS)}) file"
        )
    if _GLOB_CHARS.search(s):
        return load_folder(s, preprocess, **kw)
    raise FileNotFoundError(f"no such folder or file: {s}")


def iter_frames(
    source: PathLike, preprocess: Preprocess | None = None, every: int = 1,
    start: int = 0, stop: int | None = None,
) -> Iterator[tuple[str, float | None, np.ndarray]]:
    """Stream a traverse one frame at a time, for online use: decode, preprocess, yield,
    drop. Yields ``(name, timestamp_s_or_None, uint8 [Ry, Rx])`` for every ``every``-th
    image of a folder / glob (natural order) or frame of a video file, from the
    ``start``-th of those (0-based) to before the ``stop``-th (video frames before
    ``start`` are skipped without being decoded into images).

    Raises the errors of :func:`read_image`, or ``ValueError`` for a video that cannot be
    opened (both name the file).
    """
    pre = _check_preprocess(preprocess)
    every = _check_every(every)
    for name, value in (("start", start), ("stop", stop)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer))
                                  or value < 0):
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    p = os.fspath(source)
    if os.path.isfile(p) and os.path.splitext(p)[1].lower() in VIDEO_EXTENSIONS:
        cap = cv2.VideoCapture(p)
        if not cap.isOpened():
            raise ValueError(f"cannot open video file {p}")
        native = cap.get(cv2.CAP_PROP_FPS) or 0.0
        try:
            i = k = 0
            while stop is None or k < stop:
                kept = i % every == 0
                if kept and k >= start:
                    ok, frame = cap.read()
                else:
                    ok, frame = cap.grab(), None
                if not ok:
                    break
                if frame is not None:
                    t = i / native if native > 0 else None
                    yield str(i), t, pre(_bgr_to_rgb(frame))
                k += kept
                i += 1
        finally:
            cap.release()
        return
    paths, names, _ = list_images(source)
    for path, name in list(zip(paths, names))[::every][start:stop]:
        yield name, None, pre(read_image(path))
