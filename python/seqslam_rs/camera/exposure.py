"""Simulated cameras: long exposures (moving averages of consecutive frames) and the gain
and noise of a dark, high-ISO camera."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from .preprocess import ArrayLike, _check_int, _check_positive_finite, _round_half_up


def exposure_frames(exposure_ms: float, fps: float) -> int:
    """Number of consecutive video frames that simulate one exposure.

    ``k = round(exposure_ms * fps / 1000)`` (rounded half up), at least 1: an exposure
    shorter than half a frame period still captures one frame. Example: 1000 ms at
    25 fps -> 25 frames; 630 ms at 25 fps -> 15.75 -> 16 frames (640 ms).

    Args:
        exposure_ms (float):
            Exposure time in milliseconds (> 0).
        fps (float):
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

    Args:
        k (int):
            Frames per exposure (>= 1); see :func:`exposure_frames` to convert milliseconds.
        period (int):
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

    Args:
        frames (array ``[N, H, W]`` / ``[N, H, W, C]`` or any iterable of equal-shape frames):
            Consecutive frames of one recording (index 0 first). Iterables (e.g. a generator
            reading a video) are consumed in a streaming way: only the running sum (and, for
            a moving average, the last ``k`` frames) is held besides the outputs.
        k (int, optional):
            Frames per exposure. Required without ``duty_cycle``.
        duty_cycle ((exposure_ms, period_ms, fps), optional):
            One exposure of ``exposure_ms`` every ``period_ms`` milliseconds, for a source
            recorded at ``fps`` frames per second: ``k = exposure_frames(exposure_ms, fps)``
            frames are averaged, starting every ``period_frames(period_ms, fps)`` frames.
            E.g. ``(630, 1000, 30)``: 19 frames averaged out of every 30, the remaining
            370 ms (11 frames) are not captured. If ``k`` is also given it must equal the
            derived value.

    Returns:
        numpy.ndarray:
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

    Args:
        exposure (float):
            Scene light scaling factor (>= 0): fraction of daylight light collected
            (darkness x exposure-time ratio). Default 1.
        full_well (float):
            Electrons collected for a scene value of 255 at ``exposure = 1`` (> 0); the
            photon-count scale: larger means less shot noise. Default 10000.
        read_noise (float):
            Standard deviation of the Gaussian read noise in output DN (>= 0). Default 2.
        gain (float):
            Amplification (> 0), 1 = unity (``full_well`` electrons -> 255 DN). Default 1.
        headlight (bool):
            Saturate the headlight ellipse (default False).
        headlight_ellipse ((cx, cy, ax, ay)):
            Ellipse centre and semi-axes as fractions of the frame width (cx, ax) and height
            (cy, ay); default ``(0.5, 0.92, 0.3, 0.12)``: lower centre.
        seed (int or None):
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
