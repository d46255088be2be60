"""Camera-style preprocessing: grey conversion, crop and resize to the tiny frames SeqSLAM
compares."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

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


def to_grey(img: ArrayLike) -> np.ndarray:
    """Convert one image to a float32 grey image in the 8-bit scale.

    ``I = 0.2989 R + 0.5870 G + 0.1140 B`` (:data:`LUMA_WEIGHTS`). The paper calls these
    Rec. 709 weights, but they are Rec. 601's luma weights, the ones MATLAB's
    ``rgb2gray`` (and hence OpenSeqSLAM) uses.

    Args:
        img (array):
            * ``[H, W]`` or ``[H, W, 1]``: already grey, only rescaled;
            * ``[H, W, 3]``: colour in **RGB** channel order (OpenCV gives BGR: the loaders
              of :mod:`seqslam_rs.io` reverse the channels before calling this);
            * ``[H, W, 4]``: RGBA, the alpha channel is dropped (not composited).

            dtype ``uint8`` (kept as is), ``uint16`` (scaled to 8 bit: divided by 257, so
            65535 -> 255) or floating point (assumed to be in the 8-bit scale 0..255 already
            and not rescaled; multiply images in 0..1 by 255 first). Other dtypes (bool,
            signed integers) raise ``ValueError``.

    Returns:
        numpy.ndarray:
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


@dataclass(frozen=True)
class Preprocess:
    """The frame preprocessing pipeline: grey -> crop -> resize -> (normalise) -> uint8.

    Args:
        size ((int, int)):
            Output ``(width Rx, height Ry)`` in pixels, default ``(64, 32)``. Note the
            order: OpenCV style width first; the output array is ``[Ry, Rx]``.
        crop ((int, int, int, int) or None):
            Rectangle ``(x0, y0, x1, y1)`` in pixels of the ORIGINAL image, 0-based,
            half-open (columns ``x0 <= x < x1``, rows ``y0 <= y < y1``), applied BEFORE the
            resize (as OpenSeqSLAM2 does). An OpenSeqSLAM2 (MATLAB, 1-based inclusive)
            crop ``[x0 y0 x1 y1]`` is ``(x0 - 1, y0 - 1, x1, y1)`` here. ``None`` (default):
            no crop. A crop that does not fit inside an image raises ``ValueError`` when
            that image is processed.
        interpolation ({"area", "lanczos", "linear"}):
            ``"area"`` (``cv2.INTER_AREA``, default: averages all source pixels, no
            aliasing), ``"lanczos"`` (``cv2.INTER_LANCZOS4``, the OpenSeqSLAM-like option;
            MATLAB's ``imresize`` lanczos3 additionally antialiases, so values differ
            slightly), ``"linear"`` (``cv2.INTER_LINEAR``). If the (cropped) image already
            has the output size, no resampling is done.
        exposure_normalise (bool):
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

        Args:
            grey (array):
                One grey frame ``[h, w]`` in the 8-bit scale, any real dtype (e.g. the output
                of :meth:`crop_grey`, of :class:`LongExposure` or of :class:`DarkCamera`).

        Returns:
            numpy.ndarray:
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
