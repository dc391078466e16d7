"""FACEGOOD speech mapped onto ARKit (facegood.py): shapes, range, tags, closures, the gain fit."""

from __future__ import annotations

import numpy as np
import pytest

from facedit_models import facegood, speech
from facedit_models.arkit import CHANNEL_INDEX, CHANNELS
from facedit_models.data import FACEGOOD, REAL, Take


@pytest.fixture(scope="module")
def fg_root(data_root):
    if not (data_root / facegood.FOLDER / "names.npy").exists():
        pytest.skip("FACEGOOD data not present")
    return data_root


@pytest.fixture(scope="module")
def fg_takes(fg_root, rig):
    return facegood.load_takes(fg_root, rig)


def test_load_takes_shapes_range_and_tags(fg_takes):
    assert len(fg_takes) == 7
    assert sum(t.seconds for t in fg_takes) == pytest.approx(655.8, abs=0.5)
    for t in fg_takes:
        assert t.kind == FACEGOOD and t.id.startswith("facegood/") and t.fps == 30.0
        assert t.license == "MIT" and "FACEGOOD/FACEGOOD-Audio2Face@e6d41b6e" in t.source
        assert t.weights.shape == (t.frames, len(CHANNELS)) and t.weights.dtype == np.float32
        assert t.weights.min() >= 0.0 and t.weights.max() <= 1.0 and t.rotations is None
        upper = [CHANNEL_INDEX[c] for c in CHANNELS if c.startswith(("eye", "brow"))]
        assert not t.weights[:, upper].any()  # mouth only: eyes and brows left to the trainer


def test_mapping_keeps_the_speech_timing(fg_root, rig, fg_takes):
    names, raw = facegood.read_raw(fg_root)
    x = raw[0][1]
    jaw = fg_takes[0].weights[:, CHANNEL_INDEX["jawOpen"]]
    fg_open = x[:, names.index("mouth_stretch_c")] + x[:, names.index("mouth_oh_c")]
    assert np.corrcoef(jaw, fg_open)[0, 1] > 0.9
    desc = speech.describe(fg_takes, rig)[FACEGOOD]
    assert desc["closures_per_s@0.15"] > 0.5        # the lips really meet on our rig
    assert desc["opening_quantiles_cm"][0.95] > 1.0  # and open wide in between
    assert desc["opening_peaks_per_s"] > 0.8


def test_name_mapping_channel_by_channel(fg_root, rig):
    names, _ = facegood.read_raw(fg_root)
    cases = {"mouth_press_l": "mouthPressLeft", "mouth_suck_dl": "mouthRollLower", "mouth_pucker_r": "mouthPucker",
             "mouth_lowerLipDepress_r": "mouthLowerDownRight", "mouth_upperLipRaise_l": "mouthUpperUpLeft",
             "mouth_lipStretch_r": "mouthStretchRight", "mouth_lipCornerPull_l": "mouthSmileLeft",
             "mouth_stretch_c": "jawOpen", "mouth_funnel_ul": "mouthFunnel"}
    m = facegood._mapping_matrix(names, facegood.NAME_ONLY_GAINS)
    for fg, ark in cases.items():
        row = m[names.index(fg)]
        assert row[CHANNEL_INDEX[ark]] > 0, fg
        assert np.argmax(row) == CHANNEL_INDEX[ark], fg
    oh = m[names.index("mouth_oh_c")]
    assert oh[CHANNEL_INDEX["jawOpen"]] > 0 and oh[CHANNEL_INDEX["mouthFunnel"]] > 0
    # A neutral FACEGOOD frame is a lip contact on our rig; a wide-open one is not.
    raw = np.zeros((2, len(names)))
    raw[1, names.index("mouth_stretch_c")] = 0.6
    gaps = rig.controls(facegood.map_weights(raw, names, rig))[:, 0]
    assert gaps[0] < 0.15 < 1.0 < gaps[1]


def test_gain_fit_recovers_a_known_jaw_gain(fg_root, rig):
    names, raw = facegood.read_raw(fg_root)
    frames = [raw[0][1][:800]]
    # "Real" takes made from FACEGOOD itself with the jaw at 0.6: the fit must move towards it.
    target = dict(facegood.NAME_ONLY_GAINS, jaw=0.6, oh=0.6)
    fake_real = [Take("test/fake", REAL, 30.0, facegood.map_weights(frames[0], names, rig, target).astype(np.float32))]
    loss = facegood.gain_loss(frames, names, fake_real, rig, max_frames=800)
    assert loss(target) < loss(facegood.NAME_ONLY_GAINS)
    gains, objective = facegood.fit_gains(frames, names, fake_real, rig, max_frames=800, maxiter=30,
                                          groups=("jaw", "oh"), transfer_weight=0.0)
    assert objective < 1.0  # the name mapping scores 1 (plus the prior)
    assert gains["jaw"] == pytest.approx(0.6, abs=0.15) and gains["funnel"] == 1.0


def test_transfer_loss_prefers_the_true_mapping(fg_root, rig):
    names, raw = facegood.read_raw(fg_root)
    frames = [raw[1][1][:600]]
    target = dict(facegood.NAME_ONLY_GAINS, lower=2.5, funnel=0.5)
    fake_real = [Take("test/fake", REAL, 30.0, facegood.map_weights(frames[0], names, rig, target).astype(np.float32))]
    loss = facegood.transfer_loss(frames, names, fake_real, rig, frames_per_take=600)
    assert loss(target) < 0.75 * loss(facegood.NAME_ONLY_GAINS)


def test_upper_face_can_be_filled_from_real_takes(fg_takes):
    n = 600
    w = np.zeros((n, len(CHANNELS)), dtype=np.float32)
    w[:, CHANNEL_INDEX["browInnerUp"]] = 0.6
    real = Take("test/real", REAL, 30.0, w, np.full((n, 9), 0.1, dtype=np.float32))
    filled = speech.with_real_upper_face(fg_takes[0], [real], seed=0)
    assert filled.kind == FACEGOOD and filled.id == fg_takes[0].id
    np.testing.assert_allclose(filled.weights[:, CHANNEL_INDEX["browInnerUp"]], 0.6, atol=1e-6)
    np.testing.assert_allclose(filled.rotations, 0.1, atol=1e-6)
    mouth = [CHANNEL_INDEX[c] for c in CHANNELS if c.startswith(("jaw", "mouth"))]
    np.testing.assert_array_equal(filled.weights[:, mouth], fg_takes[0].weights[:, mouth])
    assert filled.weights[:, CHANNEL_INDEX["eyeBlinkLeft"]].max() > 0.3  # blinks were added
