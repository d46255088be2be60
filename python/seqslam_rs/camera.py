"""Camera-style preprocessing and simulated camera effects.

Everything here works on plain numpy arrays and needs only numpy and OpenCV.

The preprocessing pipeline (:class:`Preprocess`) turns one recorded frame into the
tiny grey image that SeqSLAM compares. It is one fixed, documented chain::

    RGB / grey / RGBA, uint8 / uint16 / float        (any frame, H x W [x C])
      -> to_grey          float32 [H, W], 8-bit scale (0..255)
      -> crop             (x0, y0, x1, y1) in ORIGINAL pixels, before any resize
      -> resize           to size = (Rx, Ry) = (width, height), default (64, 32)
      -> exposure_normalise (optional) per-frame gain so the frame mean is 128
      -> round + clip     uint8 [Ry, Rx]

:meth:`Preprocess.crop_grey` runs the first two steps and :meth:`Preprocess.finish`
the last three, so that simulated camera effects (:class:`LongExposure`,
:class:`DarkCamera`) can be applied in between, on the grey frame at full (or a
moderate working) resolution; see :func:`seqslam_rs.io.load_video`.

The simulated effects follow the idea of Milford, Turner and Corke, "Long exposure
localization in darkness using consumer cameras" (ICRA 2013): a long exposure is
simulated by averaging consecutive video frames (a moving-average temporal blur), and
a dark scene by scaling the light and adding the noise of a real sensor.

Array conventions: frames are ``[H, W]`` (rows = image y, columns = image x); stacks of
frames are ``[N, H, W]`` with the frame index first (0-based). Colour images are in RGB
channel order. OpenCV decodes images and video in BGR order; the loaders in
:mod:`seqslam_rs.io` convert to RGB before calling anything here.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = [
    "frame_rate",
    "MAX_FRAME_PIXELS",
    "parse_frame_size",
    "LUMA_WEIGHTS",
    "INTERPOLATIONS",
    "to_grey",
    "Preprocess",
    "exposure_frames",
    "period_frames",
    "LongExposure",
    "long_exposure",
    "DarkCamera",
    "velocity_ratio",
]

#: Luma weights (R, G, B) used by :func:`to_grey`. The SeqSLAM paper calls them
#: "Rec. 709" but these are ITU-R BT.601's luma coefficients (Rec. 709 would be
#: 0.2126, 0.7152, 0.0722); MATLAB's ``rgb2gray`` uses exactly these values, so
#: grey images match OpenSeqSLAM's. They sum to 0.9999, so pure white (255, 255, 255)
#: maps to 254.97 (255 after rounding).
LUMA_WEIGHTS: tuple[float, float, float] = (0.2989, 0.5870, 0.1140)

#: Interpolation names accepted by :class:`Preprocess` and their OpenCV flags.
INTERPOLATIONS = {
    "area": cv2.INTER_AREA,  # pixel-area averaging: the right choice for big reductions
    "lanczos": cv2.INTER_LANCZOS4,  # 8x8 Lanczos; the closest to OpenSeqSLAM's lanczos3
    "linear": cv2.INTER_LINEAR,  # bilinear (aliases strongly when shrinking a lot)
}

ArrayLike = np.ndarray | Sequence


def _round_half_up(x: float) -> int:
    return int(math.floor(x + 0.5))


def _check_positive_finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# ---------------------------------------------------------------------------------------
# Grey conversion
# ---------------------------------------------------------------------------------------


def to_grey(img: ArrayLike) -> np.ndarray:
    """Convert one image to a float32 grey image in the 8-bit scale.

    ``I = 0.2989 R + 0.5870 G + 0.1140 B`` (:data:`LUMA_WEIGHTS`). The paper calls these
    Rec. 709 weights, but they are Rec. 601's luma weights, the ones MATLAB's
    ``rgb2gray`` (and hence OpenSeqSLAM) uses.

    Parameters
    ----------
    img : array
        * ``[H, W]`` or ``[H, W, 1]``: already grey, only rescaled;
        * ``[H, W, 3]``: colour in **RGB** channel order (OpenCV gives BGR: the loaders
          of :mod:`seqslam_rs.io` reverse the channels before calling this);
        * ``[H, W, 4]``: RGBA, the alpha channel is dropped (not composited).

        dtype ``uint8`` (kept as is), ``uint16`` (scaled to 8 bit: divided by 257, so
        65535 -> 255) or floating point (assumed to be in the 8-bit scale 0..255 already
        and not rescaled; multiply images in 0..1 by 255 first). Other dtypes (bool,
        signed integers) raise ``ValueError``.

    Returns
    -------
    numpy.ndarray
        float32 ``[H, W]``, values in 0..255 for integer input (not rounded).
    """
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        pass
    elif a.ndim == 3 and a.shape[2] in (3, 4):
        pass
    else:
        raise ValueError(
            f"image must be [H, W], [H, W, 1], [H, W, 3] (RGB) or [H, W, 4] (RGBA); "
            f"got shape {a.shape}"
        )
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"image is empty (shape {a.shape})")
    if a.dtype == np.uint8:
        scale = 1.0
    elif a.dtype == np.uint16:
        scale = 255.0 / 65535.0
    elif np.issubdtype(a.dtype, np.floating):
        scale = 1.0
    else:
        raise ValueError(
            f"unsupported image dtype {a.dtype}: expected uint8, uint16 or floating point"
        )
    if a.ndim == 2:
        out = a.astype(np.float32, copy=True)
    else:
        wr, wg, wb = LUMA_WEIGHTS
        out = a[:, :, 0].astype(np.float32)
        out *= np.float32(wr)
        out += np.float32(wg) * a[:, :, 1].astype(np.float32)
        out += np.float32(wb) * a[:, :, 2].astype(np.float32)
    if scale != 1.0:
        out *= np.float32(scale)
    return out


# ---------------------------------------------------------------------------------------
# Preprocess
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Preprocess:
    """The frame preprocessing pipeline: grey -> crop -> resize -> (normalise) -> uint8.

    Parameters
    ----------
    size : (int, int)
        Output ``(width Rx, height Ry)`` in pixels, default ``(64, 32)``. Note the
        order: OpenCV style width first; the output array is ``[Ry, Rx]``.
    crop : (int, int, int, int) or None
        Rectangle ``(x0, y0, x1, y1)`` in pixels of the ORIGINAL image, 0-based,
        half-open (columns ``x0 <= x < x1``, rows ``y0 <= y < y1``), applied BEFORE the
        resize (as OpenSeqSLAM2 does). An OpenSeqSLAM2 (MATLAB, 1-based inclusive)
        crop ``[x0 y0 x1 y1]`` is ``(x0 - 1, y0 - 1, x1, y1)`` here. ``None`` (default):
        no crop. A crop that does not fit inside an image raises ``ValueError`` when
        that image is processed.
    interpolation : {"area", "lanczos", "linear"}
        ``"area"`` (``cv2.INTER_AREA``, default: averages all source pixels, no
        aliasing), ``"lanczos"`` (``cv2.INTER_LANCZOS4``, the OpenSeqSLAM-like option;
        MATLAB's ``imresize`` lanczos3 additionally antialiases, so values differ
        slightly), ``"linear"`` (``cv2.INTER_LINEAR``). If the (cropped) image already
        has the output size, no resampling is done.
    exposure_normalise : bool
        Per-frame exposure normalisation, default ``False``. When on, the resized float
        frame is multiplied by ``128 / mean(frame)`` (a per-frame gain, like a camera's
        auto-exposure, not an additive offset) so its mean is 128 before rounding;
        pixels pushed above 255 saturate, so the final mean can be a little lower. A
        frame whose mean is 0 (all black) is left unchanged.

    Calling the object, ``pre(img)``, runs the whole pipeline on one image (see
    :func:`to_grey` for the accepted shapes and dtypes) and returns uint8 ``[Ry, Rx]``
    (rounded half to even, clipped to 0..255).
    """

    size: tuple[int, int] = (64, 32)
    crop: tuple[int, int, int, int] | None = None
    interpolation: str = "area"
    exposure_normalise: bool = False

    def __post_init__(self) -> None:
        size = self.size
        if isinstance(size, (str, bytes)) or not hasattr(size, "__len__") or len(size) != 2:
            raise ValueError(f"size must be (width, height), got {size!r}")
        w, h = size
        try:
            w = _check_int("size width", w, 1)
            h = _check_int("size height", h, 1)
        except ValueError as e:
            raise ValueError(
                f"size must be two positive integers (width, height), got {size!r}"
            ) from e
        object.__setattr__(self, "size", (w, h))

        crop = self.crop
        if crop is not None:
            if isinstance(crop, (str, bytes)) or not hasattr(crop, "__len__") or len(crop) != 4:
                raise ValueError(f"crop must be (x0, y0, x1, y1) or None, got {crop!r}")
            try:
                x0, y0, x1, y1 = (_check_int("crop", v, 0) for v in crop)
            except ValueError:
                raise ValueError(
                    f"crop must be four non-negative integers (x0, y0, x1, y1), got {crop!r}"
                ) from None
            if not (x1 > x0 and y1 > y0):
                raise ValueError(
                    f"crop (x0, y0, x1, y1) = {crop!r} must have x1 > x0 and y1 > y0 "
                    "(half-open pixel rectangle)"
                )
            object.__setattr__(self, "crop", (x0, y0, x1, y1))

        if not isinstance(self.interpolation, str) or self.interpolation not in INTERPOLATIONS:
            raise ValueError(
                f"interpolation must be one of {sorted(INTERPOLATIONS)}, got {self.interpolation!r}"
            )
        if not isinstance(self.exposure_normalise, (bool, np.bool_)):
            raise ValueError(
                f"exposure_normalise must be True or False, got {self.exposure_normalise!r}"
            )
        object.__setattr__(self, "exposure_normalise", bool(self.exposure_normalise))

    @property
    def shape(self) -> tuple[int, int]:
        """Output array shape ``(Ry, Rx)`` = ``(height, width)``."""
        return (self.size[1], self.size[0])

    def crop_grey(self, img: ArrayLike) -> np.ndarray:
        """First half of the pipeline: :func:`to_grey`, then the crop.

        Returns float32 ``[y1 - y0, x1 - x0]`` (or ``[H, W]`` without a crop) in the
        8-bit scale. Raises ``ValueError`` if the crop does not fit inside the image.
        """
        g = to_grey(img)
        if self.crop is not None:
            x0, y0, x1, y1 = self.crop
            h, w = g.shape
            if x1 > w or y1 > h:
                raise ValueError(
                    f"crop (x0, y0, x1, y1) = {self.crop} does not fit inside an image of "
                    f"width {w} and height {h}"
                )
            g = g[y0:y1, x0:x1]
        return g

    def finish(self, grey: ArrayLike) -> np.ndarray:
        """Second half of the pipeline: resize, optional exposure normalisation, uint8.

        Parameters
        ----------
        grey : array
            One grey frame ``[h, w]`` in the 8-bit scale, any real dtype (e.g. the output
            of :meth:`crop_grey`, of :class:`LongExposure` or of :class:`DarkCamera`).

        Returns
        -------
        numpy.ndarray
            uint8 ``[Ry, Rx]``.
        """
        g = np.asarray(grey)
        if g.ndim != 2:
            raise ValueError(f"finish() expects one grey frame [h, w], got shape {g.shape}")
        g = g.astype(np.float32, copy=False)
        rx, ry = self.size
        if g.shape != (ry, rx):
            g = cv2.resize(g, (rx, ry), interpolation=INTERPOLATIONS[self.interpolation])
        if self.exposure_normalise:
            m = float(g.mean(dtype=np.float64))
            if m > 0:
                g = g * np.float32(128.0 / m)
        return np.clip(np.rint(g), 0, 255).astype(np.uint8)

    def __call__(self, img: ArrayLike) -> np.ndarray:
        """Run the whole pipeline on one image; returns uint8 ``[Ry, Rx]``."""
        return self.finish(self.crop_grey(img))


# ---------------------------------------------------------------------------------------
# Long exposure
# ---------------------------------------------------------------------------------------


def exposure_frames(exposure_ms: float, fps: float) -> int:
    """Number of consecutive video frames that simulate one exposure.

    ``k = round(exposure_ms * fps / 1000)`` (rounded half up), at least 1: an exposure
    shorter than half a frame period still captures one frame. Example: 1000 ms at
    25 fps -> 25 frames; 630 ms at 25 fps -> 15.75 -> 16 frames (640 ms).

    Parameters
    ----------
    exposure_ms : float
        Exposure time in milliseconds (> 0).
    fps : float
        Frame rate of the source video in frames per second (> 0).
    """
    e = _check_positive_finite("exposure_ms", exposure_ms)
    f = _check_positive_finite("fps", fps)
    return max(1, _round_half_up(e * f / 1000.0))


def period_frames(period_ms: float, fps: float) -> int:
    """Number of video frames in one duty-cycle period: ``round(period_ms * fps / 1000)``
    (half up), at least 1. Example: 1000 ms at 25 fps -> 25 frames."""
    p = _check_positive_finite("period_ms", period_ms)
    f = _check_positive_finite("fps", fps)
    return max(1, _round_half_up(p * f / 1000.0))


class LongExposure:
    """Streaming long-exposure simulator: the mean of ``k`` consecutive frames.

    Output number ``j`` (0-based) is the mean of input frames ``j*period ..
    j*period + k - 1`` (0-based input indices, counted from the first :meth:`push`
    since construction or :meth:`reset`).

    * ``period = 1`` (default): a moving average, output ``i`` = mean of frames
      ``i .. i+k-1``; ``n`` frames give ``n - k + 1`` outputs (0 if ``n < k``).
    * ``period >= k``: a duty cycle, one exposure of ``k`` frames starting every
      ``period`` frames; the ``period - k`` frames in between are not captured (the
      camera is busy reading out). ``n`` frames give ``floor((n - k) / period) + 1``
      outputs (0 if ``n < k``).
    * ``1 < period < k``: overlapping exposures every ``period`` frames (same count
      formula).

    Frames can have any shape (grey ``[H, W]`` or colour ``[H, W, C]``) and any real
    dtype, but every pushed frame must have the same shape. Outputs are float32 in the
    scale of the input (a static scene gives back the scene exactly for integer-valued
    input: sums are kept in float64, exact for integers).

    A running sum is kept, so each push costs O(pixels) whatever ``k``; with
    ``period < k`` the last ``k`` frames are held in memory (as given, e.g. uint8),
    with ``period >= k`` only the running sum.

    Note that averaging ``k`` frames of a lit video only reproduces the blur of a long
    exposure; the ``k`` times larger amount of light it collects is modelled by
    :class:`DarkCamera`'s ``exposure`` factor (see there).

    Parameters
    ----------
    k : int
        Frames per exposure (>= 1); see :func:`exposure_frames` to convert milliseconds.
    period : int
        Frames from the start of one exposure to the start of the next (>= 1).
    """

    def __init__(self, k: int, period: int = 1) -> None:
        self.k = _check_int("k", k, 1)
        self.period = _check_int("period", period, 1)
        self.reset()

    @classmethod
    def from_ms(
        cls, exposure_ms: float, fps: float, period_ms: float | None = None
    ) -> LongExposure:
        """Build from times: ``k = exposure_frames(exposure_ms, fps)``; with
        ``period_ms`` one exposure starts every ``period_frames(period_ms, fps)`` frames
        (a duty cycle; must be at least the exposure), otherwise a moving average.

        Example: ``LongExposure.from_ms(630, 25, period_ms=1000)`` -> ``k = 16`` frames
        exposed out of every 25 (rounding turns 630 ms / 370 ms into 640 ms / 360 ms).
        """
        k = exposure_frames(exposure_ms, fps)
        if period_ms is None:
            return cls(k, 1)
        p = period_frames(period_ms, fps)
        if p < k:
            raise ValueError(
                f"period_ms={period_ms} ({p} frames at {fps} fps) is shorter than the "
                f"exposure exposure_ms={exposure_ms} ({k} frames): a duty cycle needs "
                "period >= exposure"
            )
        return cls(k, p)

    def reset(self) -> None:
        """Forget all pushed frames (start a new recording)."""
        self._count = 0
        self._sum: np.ndarray | None = None
        self._shape: tuple[int, ...] | None = None
        self._window: deque = deque()
        self._since_resum = 0

    @staticmethod
    def n_outputs(n: int, k: int, period: int = 1) -> int:
        """Number of outputs that ``n`` input frames give: ``floor((n - k)/period) + 1``
        if ``n >= k``, else 0."""
        if n < k:
            return 0
        return (n - k) // period + 1

    def push(self, frame: ArrayLike) -> np.ndarray | None:
        """Add the next frame; return the finished exposure (float32, the frame's
        shape) when this frame completes one, else ``None``."""
        f = np.asarray(frame)
        if self._shape is None:
            self._shape = f.shape
        elif f.shape != self._shape:
            raise ValueError(
                f"LongExposure: frame {self._count} has shape {f.shape}, but earlier frames "
                f"have shape {self._shape}"
            )
        i = self._count
        self._count += 1
        k, p = self.k, self.period
        if p >= k:
            pos = i % p
            if pos >= k:
                return None  # between exposures: not captured
            if pos == 0:
                self._sum = f.astype(np.float64, copy=True)
            else:
                self._sum += f
            if pos == k - 1:
                out = (self._sum / k).astype(np.float32)
                self._sum = None
                return out
            return None
        # overlapping windows: keep the last k frames and a running sum
        self._window.append(np.array(f, copy=True))
        if self._sum is None:
            self._sum = f.astype(np.float64, copy=True)
        else:
            self._sum += f
        if len(self._window) > k:
            self._sum -= self._window.popleft()
        self._since_resum += 1
        if self._since_resum >= 1024 and not np.issubdtype(f.dtype, np.integer):
            # bound floating-point drift of the running sum for float input
            self._sum = np.sum([w.astype(np.float64) for w in self._window], axis=0)
            self._since_resum = 0
        start = i - k + 1
        if start >= 0 and start % p == 0:
            return (self._sum / k).astype(np.float32)
        return None

    def stream(self, frames: Iterable[ArrayLike]) -> Iterator[np.ndarray]:
        """Generator: push every frame of ``frames`` (any iterable, e.g. a video
        reader) and yield each finished exposure. Does not reset first."""
        for f in frames:
            out = self.push(f)
            if out is not None:
                yield out


def long_exposure(
    frames: np.ndarray | Iterable[ArrayLike],
    k: int | None = None,
    duty_cycle: tuple[float, float, float] | None = None,
) -> np.ndarray:
    """Simulate long exposures by averaging consecutive frames (moving-average blur).

    Parameters
    ----------
    frames : array ``[N, H, W]`` / ``[N, H, W, C]`` or any iterable of equal-shape frames
        Consecutive frames of one recording (index 0 first). Iterables (e.g. a generator
        reading a video) are consumed in a streaming way: only the running sum (and, for
        a moving average, the last ``k`` frames) is held besides the outputs.
    k : int, optional
        Frames per exposure. Required without ``duty_cycle``.
    duty_cycle : (exposure_ms, period_ms, fps), optional
        One exposure of ``exposure_ms`` every ``period_ms`` milliseconds, for a source
        recorded at ``fps`` frames per second: ``k = exposure_frames(exposure_ms, fps)``
        frames are averaged, starting every ``period_frames(period_ms, fps)`` frames.
        E.g. ``(630, 1000, 30)``: 19 frames averaged out of every 30, the remaining
        370 ms (11 frames) are not captured. If ``k`` is also given it must equal the
        derived value.

    Returns
    -------
    numpy.ndarray
        float32 ``[M, H, W(, C)]``: without a duty cycle output ``i`` is the mean of
        frames ``i .. i+k-1`` and ``M = N - k + 1``; with a duty cycle output ``j`` is the
        mean of frames ``j*P .. j*P + k - 1`` and ``M = floor((N - k) / P) + 1``
        (``M = 0`` when ``N < k``).
    """
    if duty_cycle is not None:
        if len(duty_cycle) != 3:
            raise ValueError(
                f"duty_cycle must be (exposure_ms, period_ms, fps), got {duty_cycle!r}"
            )
        exposure_ms, period_ms, fps = duty_cycle
        le = LongExposure.from_ms(exposure_ms, fps, period_ms)
        if k is not None and _check_int("k", k, 1) != le.k:
            raise ValueError(
                f"k={k} disagrees with duty_cycle exposure {exposure_ms} ms at {fps} fps "
                f"({le.k} frames); pass only one of them"
            )
    else:
        if k is None:
            raise ValueError("long_exposure needs k (frames per exposure) or duty_cycle")
        le = LongExposure(k)
    outs = list(le.stream(frames))
    if outs:
        return np.stack(outs)
    shape: tuple[int, ...] = ()
    if isinstance(frames, np.ndarray) and frames.ndim >= 1:
        shape = frames.shape[1:]
    elif le._shape is not None:
        shape = le._shape
    return np.zeros((0,) + tuple(shape), dtype=np.float32)


# ---------------------------------------------------------------------------------------
# Dark camera
# ---------------------------------------------------------------------------------------


@dataclass
class DarkCamera:
    """Simulated consumer camera in the dark: light scaling, sensor noise, gain, 8 bit.

    The input frame is taken as the scene radiance in the 8-bit scale: ``x`` in 0..255,
    where 255 is the brightest value of the well-exposed (daylight) recording. For
    every pixel (independently, per channel for colour frames):

    1. collected electrons: ``lam = exposure * (x / 255) * full_well``;
    2. shot noise: ``e ~ Poisson(lam)`` (electrons);
    3. gain and read noise: ``v = gain * (255 / full_well) * e + n``,
       ``n ~ Normal(0, read_noise**2)`` (``read_noise`` in output DN, i.e. the noise
       floor of the final image, after the gain);
    4. 8-bit output: ``clip(round_half_even(v), 0, 255)`` as uint8 (quantisation adds
       about 1/12 DN^2 of variance; clipping saturates highlights and the black floor);
    5. optional headlight: pixels inside an ellipse in the lower centre are set to 255
       (the over-exposed road lit by the vehicle's own headlights).

    Before clipping and quantisation::

        mean(v)     = gain * exposure * x
        variance(v) = gain**2 * exposure * x * 255 / full_well + read_noise**2

    so brightness scales with ``gain * exposure`` and the shot-noise SNR with
    ``sqrt(exposure * x * full_well / 255)``. A night scene at 1/20 of daylight with a
    high gain is e.g. ``DarkCamera(exposure=0.05, gain=16)``. A long exposure of ``k``
    frames (:class:`LongExposure`) collects ``k`` times the light of one frame: model it
    by multiplying ``exposure`` by ``k`` (and lowering ``gain`` by ``k`` for the same
    brightness, which improves the SNR by ``sqrt(k)``).

    Parameters
    ----------
    exposure : float
        Scene light scaling factor (>= 0): fraction of daylight light collected
        (darkness x exposure-time ratio). Default 1.
    full_well : float
        Electrons collected for a scene value of 255 at ``exposure = 1`` (> 0); the
        photon-count scale: larger means less shot noise. Default 10000.
    read_noise : float
        Standard deviation of the Gaussian read noise in output DN (>= 0). Default 2.
    gain : float
        Amplification (> 0), 1 = unity (``full_well`` electrons -> 255 DN). Default 1.
    headlight : bool
        Saturate the headlight ellipse (default False).
    headlight_ellipse : (cx, cy, ax, ay)
        Ellipse centre and semi-axes as fractions of the frame width (cx, ax) and height
        (cy, ay); default ``(0.5, 0.92, 0.3, 0.12)``: lower centre.
    seed : int or None
        Seed of the noise generator (``numpy.random.default_rng``). With a seed, the
        sequence of outputs for the same sequence of inputs is reproducible;
        :meth:`reset` restarts it. ``None``: fresh entropy.

    Calling the object, ``cam(frame)``, takes one frame of any shape, uint8 or float in
    the 8-bit scale (0..255; negative values are treated as 0), and returns uint8 of the
    same shape. The headlight ellipse uses the first two axes as (height, width).
    """

    exposure: float = 1.0
    full_well: float = 10000.0
    read_noise: float = 2.0
    gain: float = 1.0
    headlight: bool = False
    headlight_ellipse: tuple[float, float, float, float] = (0.5, 0.92, 0.3, 0.12)
    seed: int | None = None
    _rng: np.random.Generator = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        e = float(self.exposure)
        if not math.isfinite(e) or e < 0:
            raise ValueError(f"exposure must be a finite number >= 0, got {self.exposure!r}")
        self.exposure = e
        self.full_well = _check_positive_finite("full_well", self.full_well)
        r = float(self.read_noise)
        if not math.isfinite(r) or r < 0:
            raise ValueError(f"read_noise must be a finite number >= 0, got {self.read_noise!r}")
        self.read_noise = r
        self.gain = _check_positive_finite("gain", self.gain)
        if len(self.headlight_ellipse) != 4:
            raise ValueError(
                f"headlight_ellipse must be (cx, cy, ax, ay), got {self.headlight_ellipse!r}"
            )
        cx, cy, ax, ay = (float(v) for v in self.headlight_ellipse)
        if not (ax > 0 and ay > 0):
            raise ValueError(
                f"headlight_ellipse semi-axes must be > 0, got {self.headlight_ellipse!r}"
            )
        self.headlight_ellipse = (cx, cy, ax, ay)
        self.headlight = bool(self.headlight)
        self.reset()

    def reset(self) -> None:
        """Restart the noise generator from ``seed``."""
        self._rng = np.random.default_rng(self.seed)

    def headlight_mask(self, height: int, width: int) -> np.ndarray:
        """bool ``[height, width]``: True inside the headlight ellipse (pixel centres)."""
        cx, cy, ax, ay = self.headlight_ellipse
        ys = (np.arange(height) + 0.5) / height
        xs = (np.arange(width) + 0.5) / width
        return ((xs[None, :] - cx) / ax) ** 2 + ((ys[:, None] - cy) / ay) ** 2 <= 1.0

    def __call__(self, frame: ArrayLike) -> np.ndarray:
        """Simulate one frame (see the class docstring); returns uint8, same shape."""
        x = np.asarray(frame, dtype=np.float64)
        if x.ndim < 2:
            raise ValueError(
                f"DarkCamera expects an image [H, W] or [H, W, C], got shape {x.shape}"
            )
        x = np.clip(x, 0.0, None)
        lam = x * (self.exposure * self.full_well / 255.0)
        electrons = self._rng.poisson(lam).astype(np.float64)
        v = electrons * (self.gain * 255.0 / self.full_well)
        if self.read_noise > 0:
            v += self._rng.normal(0.0, self.read_noise, size=v.shape)
        out = np.clip(np.rint(v), 0, 255).astype(np.uint8)
        if self.headlight:
            m = self.headlight_mask(x.shape[0], x.shape[1])
            out[m] = 255
        return out


# ---------------------------------------------------------------------------------------
# Velocity
# ---------------------------------------------------------------------------------------


def _mean_spacing(name: str, value) -> float:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        return _check_positive_finite(name, float(a))
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a number or a 1-D array of spacings, got shape {a.shape}")
    return _check_positive_finite(f"mean of {name}", float(a.mean()))


#: Largest frame size accepted by :func:`parse_frame_size`, pixels (SeqSLAM compares tiny
#: frames; this bounds the memory a typo such as 64000x32 would take).
MAX_FRAME_PIXELS = 1 << 20


def parse_frame_size(value: str | Sequence[int], name: str = "size") -> tuple[int, int]:
    """``"64x32"`` (width x height, pixels) or ``(64, 32)`` -> ``(64, 32)``; a
    :class:`~seqslam_rs.errors.UsageError` naming ``name`` for anything else, a
    non-positive side or more than :data:`MAX_FRAME_PIXELS` pixels."""
    from .errors import UsageError

    try:
        if isinstance(value, str):
            w, h = (int(p) for p in value.lower().replace("×", "x").split("x"))
        else:
            w, h = (int(v) for v in value)
    except (TypeError, ValueError):
        raise UsageError(f"{name}: expected WIDTHxHEIGHT in pixels such as 64x32, got {value!r}") from None
    if w < 1 or h < 1:
        raise UsageError(f"{name}: expected a positive width and height, got {value!r}")
    if w * h > MAX_FRAME_PIXELS:
        raise UsageError(f"{name}: expected at most {MAX_FRAME_PIXELS} pixels (SeqSLAM compares tiny "
                         f"frames, e.g. 64x32), got {value!r}")
    return (w, h)


def frame_rate(timestamps) -> float | None:
    """Frames per second of a traverse from its frame timestamps (seconds, ``[N]``):
    ``1 / mean(diff(timestamps))``; None without timestamps, with fewer than 2, or when
    they are not finite and strictly increasing (e.g. folders of images)."""
    t = None if timestamps is None else np.asarray(timestamps, np.float64)
    if t is None or t.ndim != 1 or len(t) < 2 or not np.isfinite(t).all() or not (np.diff(t) > 0).all():
        return None
    return float(1.0 / np.mean(np.diff(t)))


def velocity_ratio(
    fps_reference: float | None = None,
    fps_query: float | None = None,
    spacing_reference=None,
    spacing_query=None,
) -> float:
    """Average relative velocity ``V_av`` (paper section IV.F).

    ``V_av`` is the expected number of REFERENCE frames advanced per QUERY frame, i.e.
    the slope of the true trajectory in the ``[reference, query]`` difference matrix
    (reference index ~ ``V_av`` * query index). SeqSLAM searches velocities around it.

    Give exactly one pair:

    * frame rates (both traverses at the same speed):
      ``V_av = fps_reference / fps_query``. Example: reference recorded at 15 fps, query
      at 30 fps -> each query frame spans 1/30 s, in which the reference advances
      15/30 = 0.5 frames: ``velocity_ratio(fps_reference=15, fps_query=30) == 0.5``.
    * mean frame spacings (distance travelled per frame, any length unit, the same for
      both; a number or a 1-D array of per-frame spacings whose mean is used):
      ``V_av = spacing_query / spacing_reference``. Example: reference frames every
      2 m, query frames every 1 m -> 0.5 reference frames per query frame.

    Returns
    -------
    float
        ``V_av`` > 0.
    """
    fps_given = fps_reference is not None or fps_query is not None
    sp_given = spacing_reference is not None or spacing_query is not None
    if fps_given and sp_given:
        raise ValueError(
            "velocity_ratio: give either (fps_reference, fps_query) or "
            "(spacing_reference, spacing_query), not both"
        )
    if fps_given:
        if fps_reference is None or fps_query is None:
            raise ValueError("velocity_ratio needs both fps_reference and fps_query")
        fr = _check_positive_finite("fps_reference", fps_reference)
        fq = _check_positive_finite("fps_query", fps_query)
        return fr / fq
    if sp_given:
        if spacing_reference is None or spacing_query is None:
            raise ValueError("velocity_ratio needs both spacing_reference and spacing_query")
        sr = _mean_spacing("spacing_reference", spacing_reference)
        sq = _mean_spacing("spacing_query", spacing_query)
        return sq / sr
    raise ValueError(
        "velocity_ratio needs (fps_reference, fps_query) or (spacing_reference, spacing_query)"
    )
