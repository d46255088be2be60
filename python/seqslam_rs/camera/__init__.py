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

from .exposure import DarkCamera, LongExposure, exposure_frames, long_exposure, period_frames
from .preprocess import INTERPOLATIONS, LUMA_WEIGHTS, Preprocess, to_grey
from .rates import frame_rate, velocity_ratio

__all__ = [
    "frame_rate",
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
