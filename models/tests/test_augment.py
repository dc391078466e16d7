"""Mirroring and time warps of takes (augment.py): synthetic takes, plus the rig where present."""

from __future__ import annotations

import numpy as np
import pytest

from facedit_models import augment
from facedit_models.arkit import CHANNEL_INDEX, CHANNELS, CONTROLS, ROTATIONS, mirror_name
from facedit_models.data import MIRRORED, REAL, WARPED, Take


def _synthetic_take(frames: int = 300, seed: int = 0) -> Take:
    """A smooth random take with distinct left and right values (so a swap is visible)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / 30.0
    w = 0.5 + 0.45 * np.sin(2 * np.pi * rng.uniform(0.2, 3.0, 52) * t + rng.uniform(0, 6, 52))
    r = 0.3 * np.sin(2 * np.pi * rng.uniform(0.1, 1.0, 9) * t)
    return Take("test/synthetic", REAL, 30.0, w.astype(np.float32), r.astype(np.float32))


def test_mirror_twice_is_identity():
    take = _synthetic_take()
    twice = augment.mirror(augment.mirror(take))
    np.testing.assert_array_equal(twice.weights, take.weights)
    np.testing.assert_array_equal(twice.rotations, take.rotations)


def test_mirror_swaps_sided_channels_and_tags():
    take = _synthetic_take()
    m = augment.mirror(take)
    assert m.kind == MIRRORED and m.id == "test/synthetic~mirror" and take.kind == REAL
    w, mw = take.weights, m.weights
    for a, b in [("eyeBlinkLeft", "eyeBlinkRight"), ("mouthLeft", "mouthRight"), ("jawLeft", "jawRight"),
                 ("eyeLookInLeft", "eyeLookInRight"), ("eyeLookOutLeft", "eyeLookOutRight"),
                 ("mouthSmileLeft", "mouthSmileRight")]:
        np.testing.assert_array_equal(mw[:, CHANNEL_INDEX[a]], w[:, CHANNEL_INDEX[b]])
        np.testing.assert_array_equal(mw[:, CHANNEL_INDEX[b]], w[:, CHANNEL_INDEX[a]])
    for unsided in ("jawOpen", "mouthFunnel", "browInnerUp", "tongueOut"):
        np.testing.assert_array_equal(mw[:, CHANNEL_INDEX[unsided]], w[:, CHANNEL_INDEX[unsided]])


def test_mirror_rotations():
    take = _synthetic_take()
    m = augment.mirror(take)
    r, mr = take.rotations, m.rotations
    col = ROTATIONS.index
    np.testing.assert_array_equal(mr[:, col("HeadYaw")], -r[:, col("HeadYaw")])
    np.testing.assert_array_equal(mr[:, col("HeadRoll")], -r[:, col("HeadRoll")])
    np.testing.assert_array_equal(mr[:, col("HeadPitch")], r[:, col("HeadPitch")])
    np.testing.assert_array_equal(mr[:, col("LeftEyeYaw")], -r[:, col("RightEyeYaw")])
    np.testing.assert_array_equal(mr[:, col("LeftEyePitch")], r[:, col("RightEyePitch")])
    assert augment.mirror(Take("x", REAL, 30.0, take.weights)).rotations is None


def test_mirror_swaps_left_right_controls_on_rig(rig):
    take = _synthetic_take(60)
    take.weights *= 0.5  # keep the pose moderate
    c, cm = rig.controls(take.weights), rig.controls(augment.mirror(take).weights)
    perm = [CONTROLS.index(mirror_name(n)) for n in CONTROLS]
    assert perm != list(range(len(CONTROLS)))
    np.testing.assert_allclose(cm, c[:, perm], atol=1e-3)  # the rig is left/right symmetric


@pytest.mark.parametrize("seed", range(5))
def test_warp_keeps_range_and_length_bounds(seed):
    take = _synthetic_take(600, seed)
    take.weights[:100, CHANNEL_INDEX["jawOpen"]] = 1.0  # saturated values must stay <= 1 after jitter
    rng = np.random.default_rng(seed)
    w = augment.warp(take, rng)
    assert w.kind == WARPED and w.id.startswith("test/synthetic~warp")
    assert w.weights.shape[1] == len(CHANNELS) and w.rotations.shape == (w.frames, len(ROTATIONS))
    assert take.frames / augment.MAX_RATE - 2 <= w.frames <= take.frames / augment.MIN_RATE + 2
    assert w.weights.min() >= 0.0 and w.weights.max() <= 1.0
    assert w.weights.dtype == take.weights.dtype
    # Local rate stays inside the bounds (positions step by 0.8-1.25 source frames).
    steps = np.diff(augment.warp_positions(np.random.default_rng(seed), take.frames, take.fps))
    assert steps.min() >= augment.MIN_RATE - 1e-9 and steps.max() <= augment.MAX_RATE + 1e-9


def test_warp_is_deterministic_and_leaves_gaze_unscaled():
    take = _synthetic_take(300)
    a, b = augment.warp(take, np.random.default_rng(7)), augment.warp(take, np.random.default_rng(7))
    np.testing.assert_array_equal(a.weights, b.weights)
    # Gaze is only resampled: its values stay within the source's range per channel.
    for name in ("eyeLookInLeft", "eyeLookUpRight"):
        src, out = take.weights[:, CHANNEL_INDEX[name]], a.weights[:, CHANNEL_INDEX[name]]
        assert src.min() - 1e-6 <= out.min() and out.max() <= src.max() + 1e-6


def test_warp_carries_the_tracking_gap_mask():
    take = _synthetic_take(300)
    valid = np.ones(take.frames, dtype=bool)
    valid[100:120] = False
    take.meta["valid"] = valid
    w = augment.warp(take, np.random.default_rng(3))
    assert w.meta["valid"].shape == (w.frames,)
    assert 10 <= (~w.meta["valid"]).sum() <= 30
    assert augment.mirror(take).meta["valid"] is valid
