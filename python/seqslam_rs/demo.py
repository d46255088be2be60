"""A synthetic route, generated on the spot, for ``seqslam-rs demo``.

No download and no data files: :func:`make_demo` draws a deterministic (for a seed) 1-D
"world" and films it twice.

The world is a side view of a street, a panorama ``RENDER_HEIGHT`` pixels high and as long
as the route: sky with slow clouds, a skyline of buildings of random widths, heights and
albedos with a fine grid of windows, trees (soft blobs) in front, a ground band with kerb
marks, and a slow albedo variation along the route. So there is structure at several
scales, from the 2-pixel window frames to the 100-pixel buildings and the
1000-pixel brightness drift.

A camera moving sideways along the street films it:

* **reference** (a bright day): ``n_frames`` frames, one every ``STEP`` world pixels, with
  the soft-edged shadows that the buildings across the street cast on the lower part of
  the scene (a local illumination change that only patch normalisation undoes) and mild
  sensor noise;
* **query** (a dim evening, at a different speed): the same route at a speed that varies
  smoothly between ``0.9`` and ``1.1`` times the reference speed (so the velocity search
  of SeqSLAM matters), filmed with a global drop of the light, a gamma (contrast) change,
  spatially varying light (pools of light under street lamps, a vertical fall-off in
  every frame), a focus blur (3 x 3 box filter), a motion blur (three shots while the
  camera moves, averaged by :class:`seqslam_rs.camera.LongExposure`), then the shot and
  read noise of a camera in the dark (:class:`seqslam_rs.camera.DarkCamera`).

With the default 300 frames the paper preset finds 0.84-0.96 of the route within +-2
frames (seeds 0-15), the best single frame 0.72-0.83, one whole-frame patch instead of
8 x 8 patches 0.19-0.80 and a single velocity 0.77-0.88.

Frames are rendered at ``RENDER_SIZE`` (128 x 64) grey uint8, twice the 64 x 32 that
SeqSLAM compares: the loaders' area resize bins the sensor noise like a real
low-resolution readout. The ground truth is exact: query ``j`` was taken at route position
``p`` (in reference frames); its correct reference is ``round(p)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .camera import DarkCamera, LongExposure

__all__ = ["DemoRoute", "make_demo", "RENDER_SIZE", "STEP"]

#: (width, height) of the rendered frames, pixels.
RENDER_SIZE: tuple[int, int] = (128, 64)
#: World pixels between consecutive reference frames (a sixth of the 128-pixel rendered
#: frame: neighbouring frames overlap, as along a real route).
STEP: float = 20.0
RENDER_HEIGHT = RENDER_SIZE[1]
_MOTION_BLUR = 3  # shots averaged into one query frame (motion blur)
_BLUR_PX = 2.0  # world pixels the camera moves between two shots
SHADOW = 0.5  # daylight factor in the cast shadows of the reference
LAMP_AMBIENT = 0.25  # evening light away from the lamps (1 = daylight)
LAMP_SIGMA = 30.0  # half-width of a pool of lamp light, world pixels
LAMP_GAMMA = 1.3  # evening contrast change: radiance = albedo ** gamma
NIGHT_EXPOSURE = 0.15  # light the evening camera collects, relative to the day


@dataclass
class DemoRoute:
    """The two traversals of the synthetic route.

    Attributes:
        reference: uint8 ``[N, 64, 128]`` day frames (0-based, in traverse order).
        query: uint8 ``[M, 64, 128]`` evening frames.
        truth: int64 ``[M]``: the correct reference frame of each query frame
            (``round`` of its true route position), ``-1`` where the query is beyond the
            reference traverse.
        positions: float64 ``[M]``: the true route position of each query frame, in
            reference frames.
        speed: float64 ``[M]``: the query's speed, reference frames per query frame.
        seed: the seed the route was drawn with.
    """

    reference: np.ndarray
    query: np.ndarray
    truth: np.ndarray
    positions: np.ndarray
    speed: np.ndarray
    seed: int

    def truth_pairs(self) -> np.ndarray:
        """int64 ``[K, 2]`` of ``(query, reference)`` rows for the queries with a truth."""
        q = np.flatnonzero(self.truth >= 0)
        return np.column_stack([q, self.truth[q]]).astype(np.int64)


def _smooth_noise(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """1-D noise of ``n`` samples, smooth over ``scale`` samples, zero mean, unit std."""
    k = max(3, int(scale * 6) | 1)
    x = rng.standard_normal(n + k)
    g = np.exp(-0.5 * ((np.arange(k) - k // 2) / scale) ** 2)
    y = np.convolve(x, g / g.sum(), mode="same")[k // 2 : k // 2 + n]
    return (y - y.mean()) / (y.std() + 1e-12)


def _world(rng: np.random.Generator, width: int) -> np.ndarray:
    """The route panorama: float32 ``[RENDER_HEIGHT, width]`` albedo in 0..1."""
    h = RENDER_HEIGHT
    ys = np.arange(h, dtype=np.float32)[:, None]
    horizon = int(h * 0.78)  # the ground starts here

    # Sky: a vertical gradient and slow clouds.
    clouds = _smooth_noise(rng, width, 60.0).astype(np.float32)[None, :]
    world = (0.75 + 0.15 * (ys / h) + 0.05 * clouds * (1.0 - ys / h)).astype(np.float32)

    # Buildings: a skyline of rectangles with window grids.
    x = int(rng.integers(0, 20))
    while x < width:
        w = int(rng.integers(18, 90))
        gap = int(rng.integers(0, 12)) if rng.random() < 0.5 else 0
        top = int(rng.integers(int(h * 0.08), int(h * 0.6)))
        albedo = float(rng.uniform(0.15, 0.65))
        x1 = min(width, x + w)
        world[top:horizon, x:x1] = albedo
        # window grid: period px/py, lit/unlit at random
        px, py = int(rng.integers(5, 10)), int(rng.integers(5, 9))
        ww, wh = max(2, px // 2), max(2, py // 2)
        contrast = float(rng.uniform(0.1, 0.3)) * (1 if rng.random() < 0.6 else -1)
        for wy in range(top + 3, horizon - wh - 2, py):
            for wx in range(x + 3, x1 - ww - 2, px):
                if rng.random() < 0.75:
                    world[wy : wy + wh, wx : wx + ww] = np.clip(albedo + contrast, 0.0, 1.0)
        # a door now and then
        if rng.random() < 0.4 and x1 - x > 20:
            dx = int(rng.integers(x + 4, x1 - 12))
            world[horizon - 12 : horizon, dx : dx + 7] = albedo * 0.4
        x = x1 + gap

    # Trees: soft dark blobs standing in front of the buildings.
    n_trees = int(width / 55)
    cx = rng.uniform(0, width, n_trees)
    for c in cx:
        r = float(rng.uniform(5, 16))
        cy = float(rng.uniform(h * 0.35, horizon - r * 0.5))
        x0, x1 = max(0, int(c - 2 * r)), min(width, int(c + 2 * r) + 1)
        y0, y1 = max(0, int(cy - 2 * r)), min(h, int(cy + 2 * r) + 1)
        xx = np.arange(x0, x1, dtype=np.float32)[None, :]
        yy = np.arange(y0, y1, dtype=np.float32)[:, None]
        blob = np.exp(-(((xx - c) ** 2 + (yy - cy) ** 2) / (2 * (r * 0.6) ** 2)))
        shade = float(rng.uniform(0.05, 0.35))
        patch = world[y0:y1, x0:x1]
        world[y0:y1, x0:x1] = patch * (1 - blob) + shade * blob
        # trunk
        tx = int(c)
        if 0 <= tx < width - 2:
            world[int(cy) : horizon, tx : tx + 2] = shade * 0.8

    # Ground: grey band with kerb marks and slow texture.
    kerb = (np.arange(width) % int(rng.integers(24, 40)) < 8).astype(np.float32)
    ground_tex = _smooth_noise(rng, width, 6.0).astype(np.float32)
    world[horizon:, :] = 0.45 + 0.08 * ground_tex[None, :]
    world[horizon : horizon + 3, :] = 0.55 + 0.3 * kerb[None, :]

    # Slow brightness drift along the route (large scale).
    drift = 1.0 + 0.15 * _smooth_noise(rng, width, 400.0).astype(np.float32)
    world *= drift[None, :]
    return np.clip(world, 0.0, 1.0).astype(np.float32)


def _sun_shadows(rng: np.random.Generator, width: int) -> np.ndarray:
    """float32 ``[RENDER_HEIGHT, width]`` daylight factor: the shadows that the buildings
    across the street cast on the lower part of the scene (factor ``SHADOW``), soft-edged."""
    h = RENDER_HEIGHT
    light = np.ones((h, width), np.float32)
    x = 0
    while x < width:
        w = int(rng.integers(30, 160))
        if rng.random() < 0.6:
            top = int(rng.integers(int(h * 0.15), int(h * 0.9)))
            light[top:, x : x + w] = SHADOW
        x += w
    return cv2.GaussianBlur(light, (0, 0), 2.0)


def _street_lamps(rng: np.random.Generator, width: int) -> np.ndarray:
    """float32 ``[RENDER_HEIGHT, width]`` evening light: a dim ambient level, pools of light
    under street lamps along the route and a fall-off towards the top of the frame."""
    h = RENDER_HEIGHT
    xs = np.arange(width, dtype=np.float32)
    light = np.full(width, LAMP_AMBIENT, np.float32)
    spacing = float(rng.uniform(100, 160))
    for c in np.arange(float(rng.uniform(0, spacing)), width, spacing):
        light += float(rng.uniform(0.6, 1.0)) * np.exp(-0.5 * ((xs - c) / LAMP_SIGMA) ** 2)
    falloff = 0.45 + 0.55 * (np.arange(h, dtype=np.float32) / h) ** 0.7
    return (falloff[:, None] * light[None, :]).astype(np.float32)


def _film(world: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """float32 ``[len(positions), 64, 128]`` views whose left edges are at ``positions``
    (world pixels, sub-pixel: bilinear)."""
    rw, rh = RENDER_SIZE
    out = np.empty((len(positions), rh, rw), np.float32)
    for i, x in enumerate(positions):
        centre = (float(x) + (rw - 1) / 2.0, (rh - 1) / 2.0)
        out[i] = cv2.getRectSubPix(world, (rw, rh), centre)
    return out


def make_demo(n_frames: int = 300, seed: int = 0) -> DemoRoute:
    """Draws the synthetic route and films its two traversals (deterministic for ``seed``).

    Args:
        n_frames: reference frames (>= 30); the query has as many.
        seed: any non-negative integer.

    Returns:
        A :class:`DemoRoute`.
    """
    if isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 30:
        raise ValueError(f"frames: expected an integer >= 30, got {n_frames!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    rng = np.random.default_rng([seed, 0x5E05])
    rw, rh = RENDER_SIZE

    # Query speed: 0.9 .. 1.1 reference frames per query frame, varying smoothly.
    m = n_frames
    phase = float(rng.uniform(0, 2 * math.pi))
    period = float(rng.uniform(0.45, 0.7)) * n_frames
    t = np.arange(m, dtype=np.float64)
    speed = 1.0 + 0.1 * np.sin(2 * math.pi * t / period + phase)
    start = float(rng.uniform(0.0, 1.0))
    positions = start + np.concatenate([[0.0], np.cumsum(speed[:-1])])  # reference frames

    length = STEP * (max(n_frames, float(positions[-1]) + 1) + 2) + rw + 4 * _BLUR_PX
    world = _world(rng, int(math.ceil(length)))

    # Reference: a bright day, with the shadows the sun casts and a little sensor noise.
    ref_x = STEP * np.arange(n_frames, dtype=np.float64)
    sun = _film(_sun_shadows(rng, world.shape[1]), ref_x)
    day = _film(world, ref_x) * sun
    day_cam = DarkCamera(exposure=1.0, full_well=20000.0, read_noise=1.5, seed=seed)
    reference = np.stack([day_cam(f * 235.0 + 10.0) for f in day])

    # Query: the evening. Every frame is a 3-shot exposure while the camera moves
    # _BLUR_PX world pixels per shot (motion blur), the shots interleaved so that
    # LongExposure's duty cycle (k = period = 3) averages the shots of each frame.
    shots = np.arange(_MOTION_BLUR, dtype=np.float64) - (_MOTION_BLUR - 1) / 2.0
    dense = (STEP * positions[:, None] + _BLUR_PX * shots[None, :]).ravel()
    lamps = _film(_street_lamps(rng, world.shape[1]), dense)
    radiance = (_film(world, dense) ** LAMP_GAMMA) * lamps  # gamma: a contrast change
    radiance = np.stack([cv2.blur(f, (3, 3)) for f in radiance])  # focus blur
    exposures = np.stack(list(LongExposure(_MOTION_BLUR, period=_MOTION_BLUR).stream(radiance)))
    night_cam = DarkCamera(
        exposure=NIGHT_EXPOSURE, gain=4.0, full_well=6000.0, read_noise=2.5, seed=seed + 1
    )
    query = np.stack([night_cam(f * 255.0) for f in exposures])

    truth = np.rint(positions).astype(np.int64)
    truth[(positions < -0.5) | (positions > n_frames - 0.5)] = -1
    return DemoRoute(
        reference=reference,
        query=query,
        truth=truth,
        positions=positions,
        speed=speed,
        seed=seed,
    )
