"""Tests for seqslam_rs.camera: grey conversion, preprocessing, simulated camera effects."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seqslam_rs.camera import (
    LUMA_WEIGHTS,
    DarkCamera,
    LongExposure,
    Preprocess,
    exposure_frames,
    long_exposure,
    period_frames,
    to_grey,
    velocity_ratio,
)

# ---------------------------------------------------------------------------------------
# to_grey
# ---------------------------------------------------------------------------------------


def test_luma_weights_are_rec601():
    assert LUMA_WEIGHTS == (0.2989, 0.5870, 0.1140)


@pytest.mark.parametrize("channel", [0, 1, 2])
def test_to_grey_weights_rgb_order(channel):
    img = np.zeros((2, 3, 3), np.uint8)
    img[..., channel] = 200
    g = to_grey(img)
    assert g.dtype == np.float32 and g.shape == (2, 3)
    np.testing.assert_allclose(g, 200 * LUMA_WEIGHTS[channel], rtol=1e-6)


def test_to_grey_grey_passthrough_and_single_channel():
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    np.testing.assert_array_equal(to_grey(img), img.astype(np.float32))
    np.testing.assert_array_equal(to_grey(img[..., None]), img.astype(np.float32))


def test_to_grey_rgba_drops_alpha():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5, 6, 3), dtype=np.uint8)
    alpha = rng.integers(0, 256, (5, 6, 1), dtype=np.uint8)
    rgba = np.concatenate([rgb, alpha], axis=2)
    np.testing.assert_array_equal(to_grey(rgba), to_grey(rgb))


def test_to_grey_uint16_scaled_to_8_bit():
    img = np.array([[0, 257 * 100, 65535]], np.uint16)
    np.testing.assert_allclose(to_grey(img), [[0, 100, 255]], atol=1e-4)
    rgb16 = np.full((2, 2, 3), 65535, np.uint16)
    np.testing.assert_allclose(to_grey(rgb16), 255 * sum(LUMA_WEIGHTS), rtol=1e-5)


def test_to_grey_float_is_already_8_bit_scale():
    img = np.array([[0.0, 12.5, 255.0]], np.float64)
    out = to_grey(img)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, img.astype(np.float32))


def test_to_grey_white_rounds_to_255():
    white = np.full((1, 1, 3), 255, np.uint8)
    assert np.rint(to_grey(white))[0, 0] == 255


@pytest.mark.parametrize(
    "img",
    [
        np.zeros((3,), np.uint8),
        np.zeros((2, 2, 2), np.uint8),
        np.zeros((2, 2, 3, 1), np.uint8),
        np.zeros((0, 4), np.uint8),
    ],
)
def test_to_grey_bad_shapes(img):
    with pytest.raises(ValueError, match="shape|empty"):
        to_grey(img)


@pytest.mark.parametrize("dtype", [np.int16, np.int32, bool])
def test_to_grey_bad_dtypes(dtype):
    with pytest.raises(ValueError, match="dtype"):
        to_grey(np.zeros((2, 2), dtype))


# ---------------------------------------------------------------------------------------
# Preprocess
# ---------------------------------------------------------------------------------------


def test_preprocess_default_shape_and_dtype():
    pre = Preprocess()
    assert pre.size == (64, 32) and pre.shape == (32, 64) and pre.interpolation == "area"
    out = pre(np.random.default_rng(1).integers(0, 256, (240, 320, 3), dtype=np.uint8))
    assert out.shape == (32, 64) and out.dtype == np.uint8


def test_preprocess_is_frozen():
    pre = Preprocess()
    with pytest.raises(dataclasses.FrozenInstanceError):
        pre.size = (10, 10)  # type: ignore[misc]


def test_preprocess_same_size_is_exact_passthrough():
    img = np.random.default_rng(2).integers(0, 256, (32, 64), dtype=np.uint8)
    for interp in ("area", "lanczos", "linear"):
        np.testing.assert_array_equal(Preprocess(interpolation=interp)(img), img)


def test_preprocess_crop_is_applied_before_resize():
    img = np.zeros((100, 200), np.uint8)
    img[:, 100:] = 200  # right half bright
    img[:50, 150:] = 40  # top-right quarter dark
    pre = Preprocess(size=(8, 4), crop=(100, 50, 200, 100))  # bottom-right quarter
    np.testing.assert_array_equal(pre(img), np.full((4, 8), 200, np.uint8))
    # crop in original pixels: the same rectangle on a double-size image is different
    big = np.zeros((200, 400), np.uint8)
    assert pre(big).max() == 0


def test_preprocess_crop_grey_and_finish_compose():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (90, 120, 3), dtype=np.uint8)
    pre = Preprocess(size=(16, 8), crop=(10, 5, 110, 85), interpolation="lanczos")
    g = pre.crop_grey(img)
    assert g.shape == (80, 100) and g.dtype == np.float32
    np.testing.assert_array_equal(pre.finish(g), pre(img))


def test_preprocess_crop_outside_image():
    pre = Preprocess(crop=(0, 0, 300, 10))
    with pytest.raises(ValueError, match="crop"):
        pre(np.zeros((100, 200), np.uint8))


def test_preprocess_interpolations_differ():
    rng = np.random.default_rng(4)
    img = rng.integers(0, 256, (97, 131), dtype=np.uint8)
    outs = {m: Preprocess(interpolation=m)(img) for m in ("area", "lanczos", "linear")}
    assert not np.array_equal(outs["area"], outs["lanczos"])
    assert not np.array_equal(outs["area"], outs["linear"])
    # area averaging of a flat image stays flat; lanczos may ring only at edges of content
    flat = np.full((97, 131), 77, np.uint8)
    for m in outs:
        np.testing.assert_array_equal(Preprocess(interpolation=m)(flat), 77)


def test_preprocess_exposure_normalise():
    rng = np.random.default_rng(5)
    dim = rng.integers(10, 40, (64, 128), dtype=np.uint8)
    out = Preprocess(exposure_normalise=True)(dim)
    assert abs(out.mean() - 128) < 1.0
    plain = Preprocess()(dim)
    assert plain.mean() < 40
    black = np.zeros((64, 128), np.uint8)
    np.testing.assert_array_equal(Preprocess(exposure_normalise=True)(black), 0)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"size": (0, 32)}, "size"),
        ({"size": (64,)}, "size"),
        ({"size": (64.5, 32)}, "size"),
        ({"size": "64x32"}, "size"),
        ({"crop": (0, 0, 10)}, "crop"),
        ({"crop": (5, 0, 5, 10)}, "crop"),
        ({"crop": (-1, 0, 5, 10)}, "crop"),
        ({"interpolation": "cubic"}, "interpolation"),
        ({"exposure_normalise": "yes"}, "exposure_normalise"),
    ],
)
def test_preprocess_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Preprocess(**kwargs)


# ---------------------------------------------------------------------------------------
# Long exposure
# ---------------------------------------------------------------------------------------


def test_exposure_frames():
    assert exposure_frames(1000, 25) == 25
    assert exposure_frames(630, 25) == 16  # 15.75 -> 16
    assert exposure_frames(630, 30) == 19  # 18.9 -> 19
    assert exposure_frames(20, 25) == 1  # 0.5 -> 1 (half up)
    assert exposure_frames(1, 25) == 1  # at least one frame
    assert period_frames(1000, 25) == 25
    with pytest.raises(ValueError, match="exposure_ms"):
        exposure_frames(0, 25)
    with pytest.raises(ValueError, match="fps"):
        exposure_frames(100, -1)


def test_long_exposure_static_scene_equals_scene():
    scene = np.random.default_rng(6).integers(0, 256, (12, 16), dtype=np.uint8)
    frames = np.repeat(scene[None], 40, axis=0)
    out = long_exposure(frames, 25)
    assert out.shape == (16, 12, 16) and out.dtype == np.float32
    np.testing.assert_array_equal(out, np.broadcast_to(scene.astype(np.float32), out.shape))


def test_long_exposure_moving_average_definition():
    frames = np.arange(10, dtype=np.float64)[:, None, None] * np.ones((1, 2, 3))
    out = long_exposure(frames, 4)
    assert out.shape == (7, 2, 3)
    np.testing.assert_allclose(out[:, 0, 0], [1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5])


def test_long_exposure_too_few_frames():
    out = long_exposure(np.zeros((3, 4, 5), np.uint8), 4)
    assert out.shape == (0, 4, 5)
    assert long_exposure(iter([]), 2).shape[0] == 0


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 30),
    k=st.integers(1, 8),
    period=st.integers(1, 12),
    seed=st.integers(0, 2**31 - 1),
)
def test_long_exposure_streaming_matches_naive(n, k, period, seed):
    frames = np.random.default_rng(seed).integers(0, 256, (n, 3, 4), dtype=np.uint8)
    le = LongExposure(k, period)
    outs = [o for f in frames if (o := le.push(f)) is not None]
    expected = [
        frames[s : s + k].astype(np.float64).mean(axis=0) for s in range(0, n - k + 1, period)
    ]
    assert len(outs) == len(expected) == LongExposure.n_outputs(n, k, period)
    for o, e in zip(outs, expected, strict=False):
        np.testing.assert_allclose(o, e, rtol=0, atol=1e-4)


def test_long_exposure_iterator_input_and_stream():
    frames = [np.full((2, 2), i, np.uint8) for i in range(6)]
    gen = (f for f in frames)
    out = long_exposure(gen, 3)
    np.testing.assert_allclose(out[:, 0, 0], [1, 2, 3, 4])
    le = LongExposure(2)
    assert [float(o[0, 0]) for o in le.stream(iter(frames))] == [0.5, 1.5, 2.5, 3.5, 4.5]
    le.reset()
    assert le.push(frames[0]) is None


@pytest.mark.parametrize(
    "exposure_ms, period_ms, fps, n, k, p",
    [
        (630, 1000, 25, 100, 16, 25),  # 630 ms every second at 25 fps
        (630, 1000, 30, 95, 19, 30),  # 19 frames exposed, 11 (370 ms) not captured
        (1000, 1000, 25, 60, 25, 25),  # continuous one-second exposures
        (200, 500, 10, 7, 2, 5),
    ],
)
def test_duty_cycle_frame_counts(exposure_ms, period_ms, fps, n, k, p):
    frames = np.arange(n, dtype=np.float64)[:, None, None] * np.ones((1, 2, 2))
    out = long_exposure(frames, duty_cycle=(exposure_ms, period_ms, fps))
    expected_m = (n - k) // p + 1
    assert out.shape[0] == expected_m
    for j in range(expected_m):
        assert out[j, 0, 0] == pytest.approx(np.mean(np.arange(j * p, j * p + k)))
    le = LongExposure.from_ms(exposure_ms, fps, period_ms)
    assert (le.k, le.period) == (k, p)


def test_duty_cycle_370ms_uncaptured():
    le = LongExposure.from_ms(630, 100, period_ms=1000)  # 100 fps: exact frame counts
    assert le.k == 63 and le.period == 100  # 37 frames = 370 ms not captured


def test_long_exposure_errors():
    with pytest.raises(ValueError, match="k"):
        LongExposure(0)
    with pytest.raises(ValueError, match="period"):
        LongExposure(3, 0)
    with pytest.raises(ValueError, match="shorter"):
        LongExposure.from_ms(1000, 25, period_ms=500)
    with pytest.raises(ValueError, match="disagrees"):
        long_exposure(np.zeros((30, 2, 2)), 3, duty_cycle=(630, 1000, 25))
    with pytest.raises(ValueError, match="needs k"):
        long_exposure(np.zeros((30, 2, 2)))
    le = LongExposure(2)
    le.push(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="shape"):
        le.push(np.zeros((3, 2)))


# ---------------------------------------------------------------------------------------
# Dark camera
# ---------------------------------------------------------------------------------------


def test_dark_camera_noise_follows_model():
    x, exposure, gain, fw, rn = 100.0, 0.3, 2.5, 3000.0, 1.5
    cam = DarkCamera(exposure=exposure, gain=gain, full_well=fw, read_noise=rn, seed=11)
    out = cam(np.full((400, 500), x, np.float32)).astype(np.float64)
    mean_model = gain * exposure * x
    var_model = gain**2 * exposure * x * 255.0 / fw + rn**2 + 1.0 / 12.0  # + quantisation
    assert out.mean() == pytest.approx(mean_model, abs=0.05)
    assert out.var() == pytest.approx(var_model, rel=0.03)


def test_dark_camera_pure_shot_noise_is_poisson():
    # full_well = 255 and gain 1: one electron = one DN, no read noise -> Poisson(exposure*x)
    cam = DarkCamera(exposure=0.5, gain=1.0, full_well=255.0, read_noise=0.0, seed=3)
    samples = np.stack([cam(np.full((100, 100), 40, np.uint8)) for _ in range(10)]).astype(float)
    assert samples.mean() == pytest.approx(20.0, abs=0.1)
    assert samples.var() == pytest.approx(20.0, rel=0.03)
    assert np.all(samples == np.round(samples))


def test_dark_camera_deterministic_with_seed():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (3, 20, 30), dtype=np.uint8)
    a, b = DarkCamera(exposure=0.1, gain=8, seed=42), DarkCamera(exposure=0.1, gain=8, seed=42)
    outs_a = [a(f) for f in frames]
    outs_b = [b(f) for f in frames]
    for x, y in zip(outs_a, outs_b, strict=False):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(outs_a[0], outs_a[1]) or not np.array_equal(frames[0], frames[1])
    c = DarkCamera(exposure=0.1, gain=8, seed=43)
    assert not np.array_equal(c(frames[0]), outs_a[0])
    a.reset()
    np.testing.assert_array_equal(a(frames[0]), outs_a[0])


def test_dark_camera_clipping_and_dtype():
    cam = DarkCamera(exposure=1.0, gain=10.0, seed=0)
    out = cam(np.full((10, 10), 200, np.uint8))
    assert out.dtype == np.uint8 and np.all(out == 255)
    black = DarkCamera(read_noise=3.0, seed=0)(np.zeros((50, 50)))
    assert black.min() == 0 and black.mean() < 2  # negative read noise clipped at 0


def test_dark_camera_headlight_region():
    cam = DarkCamera(exposure=0.01, gain=1.0, read_noise=0.0, headlight=True, seed=0)
    out = cam(np.full((90, 160), 100, np.uint8))
    mask = cam.headlight_mask(90, 160)
    assert np.all(out[mask] == 255)
    assert np.all(out[~mask] < 10)
    ys, xs = np.nonzero(mask)
    assert ys.min() > 45  # lower half
    assert abs(xs.mean() - 79.5) < 1.0  # centred


def test_dark_camera_colour_frames_keep_shape():
    out = DarkCamera(seed=0)(np.full((8, 9, 3), 50, np.uint8))
    assert out.shape == (8, 9, 3) and out.dtype == np.uint8


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"exposure": -1}, "exposure"),
        ({"full_well": 0}, "full_well"),
        ({"read_noise": -0.5}, "read_noise"),
        ({"gain": 0}, "gain"),
        ({"headlight_ellipse": (0.5, 0.5, 0, 0.1)}, "headlight_ellipse"),
    ],
)
def test_dark_camera_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        DarkCamera(**kwargs)


# ---------------------------------------------------------------------------------------
# Velocity ratio
# ---------------------------------------------------------------------------------------


def test_velocity_ratio_from_fps_direction():
    # reference at 15 fps, query at 30 fps, same speed: reference advances 0.5 per query frame
    assert velocity_ratio(fps_reference=15, fps_query=30) == 0.5
    assert velocity_ratio(fps_reference=30, fps_query=15) == 2.0


def test_velocity_ratio_from_spacings():
    # reference frames every 2 m, query every 1 m -> 0.5 reference frames per query frame
    assert velocity_ratio(spacing_reference=2.0, spacing_query=1.0) == 0.5
    assert velocity_ratio(spacing_reference=[1.0, 3.0], spacing_query=np.array([4.0])) == 2.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"fps_reference": 10},
        {"spacing_query": 1.0},
        {"fps_reference": 10, "fps_query": 10, "spacing_reference": 1, "spacing_query": 1},
        {"fps_reference": 0, "fps_query": 10},
        {"spacing_reference": [], "spacing_query": 1},
    ],
)
def test_velocity_ratio_errors(kwargs):
    with pytest.raises(ValueError):
        velocity_ratio(**kwargs)
