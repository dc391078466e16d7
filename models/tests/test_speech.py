"""The procedural speech layer (speech.py): text, phonemes, visemes, closures on the rig, blinks."""

from __future__ import annotations

import numpy as np
import pytest

from facedit_models import speech
from facedit_models.arkit import CHANNEL_INDEX, CHANNELS, ROTATIONS
from facedit_models.data import PROCEDURAL, REAL, Take

ALL_PHONES = set(speech._KLATT_MS) | {"sil"}


def _upper_face_take(fps: float = 60.0, seconds: float = 20.0) -> Take:
    """A stand-in 'real' take: constant brows, moving gaze, head rotation, one blink every 2 s."""
    n = int(seconds * fps)
    t = np.arange(n) / fps
    w = np.zeros((n, len(CHANNELS)))
    w[:, CHANNEL_INDEX["browInnerUp"]] = 0.7
    w[:, CHANNEL_INDEX["eyeLookUpLeft"]] = 0.5 + 0.3 * np.sin(t)
    w[:, CHANNEL_INDEX["mouthSmileLeft"]] = 0.4  # lower face of real takes only feeds the rest pose
    r = np.zeros((n, len(ROTATIONS)))
    r[:, 0] = 0.2
    return Take("test/upper", REAL, fps, w.astype(np.float32), r.astype(np.float32))


def test_text_to_phonemes():
    assert speech.word_to_phonemes("mother") == ("M", "AH1", "DH", "ER0")
    assert speech.word_to_phonemes("Bubble")[0] == "B"
    for word in ("zorblat", "shimmering", "quickest", "tame", "ought"):  # letter-to-sound rules
        phones = speech.letters_to_phonemes(word)
        assert phones and {p.rstrip("012") for p in phones} <= ALL_PHONES, (word, phones)
    for phones in speech.LEXICON.values():
        assert {p.rstrip("012") for p in phones} <= ALL_PHONES, phones


def test_every_phoneme_has_a_viseme():
    assert ALL_PHONES <= set(speech.VISEMES)
    for targets in speech.VISEMES.values():
        for t in targets:
            assert t.min() >= 0.0 and t.max() <= 1.0


def test_plan_phones_is_contiguous_and_speech_like():
    rng = np.random.default_rng(0)
    phones, sentences = speech.plan_phones(rng, 30.0, rate=1.0)
    assert phones[0].symbol == "sil" and phones[-1].symbol == "sil"
    ends = [p.start + p.duration for p in phones]
    np.testing.assert_allclose([p.start for p in phones[1:]], ends[:-1])
    assert ends[-1] >= 30.0 and sentences
    speech_phones = [p for p in phones if p.symbol != "sil"]
    rate = len(speech_phones) / sum(p.duration for p in speech_phones)
    assert 9.0 < rate < 18.0  # connected English: ~12-14 phones per second
    assert all(p.duration >= speech.MIN_BILABIAL_S for p in phones if p.symbol in speech.BILABIALS)


def test_close_lips_reaches_the_closed_gap(rig):
    w = np.zeros((3, len(CHANNELS)))
    w[:, CHANNEL_INDEX["jawOpen"]] = [0.05, 0.3, 0.3]
    w[2, CHANNEL_INDEX["mouthSmileLeft"]] = w[2, CHANNEL_INDEX["mouthRollLower"]] = 0.4
    closed = speech.close_lips(w, np.ones(3), rig, closed_gap_cm=0.05)
    np.testing.assert_allclose(rig.controls(closed)[:, 0], 0.05, atol=0.015)
    untouched = speech.close_lips(w, np.zeros(3), rig)
    np.testing.assert_array_equal(untouched, w)


def test_bilabials_close_the_lips_on_the_rig(rig):
    takes = speech.generate_corpus(60.0, seed=3, real_takes=[_upper_face_take()], rig=rig)
    gaps, opens = [], []
    for take in takes:
        liv = rig.controls(take.weights)[:, 0]
        frames = np.rint(np.asarray(take.meta["bilabial_times"]) * take.fps).astype(int)
        gaps.append(liv[frames])
        opens.append(liv)
    gaps = np.concatenate(gaps)
    assert gaps.size > 30
    assert gaps.max() < 0.15, np.sort(gaps)[-5:]   # every M/B/P closes (neutral gap is 0.33 cm)
    assert np.quantile(np.concatenate(opens), 0.9) > 0.8  # and the vowels open


def test_corpus_is_deterministic_tagged_and_sized(rig):
    real = [_upper_face_take()]
    a = speech.generate_corpus(75.0, seed=11, real_takes=real, rig=rig)
    b = speech.generate_corpus(75.0, seed=11, real_takes=real, rig=rig)
    c = speech.generate_corpus(75.0, seed=12, real_takes=real, rig=rig)
    assert [t.id for t in a] == [t.id for t in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.weights, y.weights)
        np.testing.assert_array_equal(x.rotations, y.rotations)
    assert not np.array_equal(a[0].weights, c[0].weights)
    assert abs(sum(t.seconds for t in a) - 75.0) < 0.2
    for t in a:
        assert t.kind == PROCEDURAL and t.id.startswith("procedural/") and t.source == speech.GENERATOR
        assert speech.MIN_TAKE_S - 0.05 <= t.seconds <= speech.MAX_TAKE_S + 0.05
        assert t.weights.shape == (t.frames, len(CHANNELS)) and t.weights.dtype == np.float32
        assert t.weights.min() >= 0.0 and t.weights.max() <= 1.0 and t.fps == 30.0


def test_upper_face_and_head_come_from_real_takes(rig):
    take = speech.generate_corpus(12.0, seed=0, real_takes=[_upper_face_take()], rig=rig)[0]
    np.testing.assert_allclose(take.weights[:, CHANNEL_INDEX["browInnerUp"]], 0.7, atol=1e-5)
    np.testing.assert_allclose(take.rotations[:, 0], 0.2, atol=1e-5)
    assert take.weights[:, CHANNEL_INDEX["eyeLookUpLeft"]].std() > 0.1
    # Blinks are synthesised on top of the lid baseline.
    assert take.weights[:, CHANNEL_INDEX["eyeBlinkLeft"]].max() > 0.3
    alone = speech.generate_corpus(12.0, seed=0, real_takes=[], rig=rig)[0]
    assert alone.weights[:, CHANNEL_INDEX["browInnerUp"]].max() == 0.0


def _blink_curve(fps: float, closing: float, opening: float, interval_s: float, seconds: float) -> Take:
    """Blinks with a known shape (closing/opening half-widths in 30-fps frames) every interval_s."""
    n = int(seconds * fps)
    t = np.arange(n) / fps
    b = np.full(n, 0.05)
    for t0 in np.arange(1.0, seconds - 1.0, interval_s):
        b = np.maximum(b, 0.05 + 0.85 * speech.blink_pulse(t, t0, closing / 30.0, opening / 30.0))
    w = np.zeros((n, len(CHANNELS)), dtype=np.float32)
    w[:, CHANNEL_INDEX["eyeBlinkLeft"]] = w[:, CHANNEL_INDEX["eyeBlinkRight"]] = b
    return Take("test/blinks", REAL, fps, w)


@pytest.mark.parametrize("fps", [30.0, 59.88])
def test_blink_stats_recover_a_known_duration(fps):
    stats = speech.fit_blink_stats([_blink_curve(fps, 2.0, 3.5, 2.5, 40.0)])
    assert stats.count >= 14
    assert stats.duration_frames == pytest.approx(5.5, abs=0.4)   # at 30 fps whatever the take's fps
    assert stats.closing_frames == pytest.approx(2.0, abs=0.3)
    assert stats.opening_frames == pytest.approx(3.5, abs=0.3)
    assert stats.interval_mean_s == pytest.approx(2.5, abs=0.05)
    assert stats.peak_mean == pytest.approx(0.9, abs=0.05)


def test_synthesised_blinks_follow_the_stats():
    stats = speech.BlinkStats(duration_frames=6.0, closing_frames=2.5, opening_frames=3.5,
                              interval_mean_s=3.0, interval_std_s=1.0, peak_mean=0.9, peak_std=0.02)
    pulse, peaks, times = speech.synth_blinks(np.random.default_rng(0), 30 * 300, 30.0, stats)
    assert np.mean(np.diff(times)) == pytest.approx(3.0, rel=0.15)
    assert pulse.max() <= 1.0 and peaks.max() <= 1.0
    refit = speech.fit_blink_stats([_take_from_blink(0.05 + (peaks - 0.05) * pulse)])
    assert refit.duration_frames == pytest.approx(6.0, abs=0.8)
    assert refit.peak_mean == pytest.approx(0.9, abs=0.03)


def _take_from_blink(curve: np.ndarray) -> Take:
    w = np.zeros((curve.size, len(CHANNELS)), dtype=np.float32)
    w[:, CHANNEL_INDEX["eyeBlinkLeft"]] = w[:, CHANNEL_INDEX["eyeBlinkRight"]] = curve
    return Take("test/synth", REAL, 30.0, w)


def test_describe_reports_per_kind(rig):
    takes = speech.generate_corpus(20.0, seed=1, real_takes=[], rig=rig)
    real = _upper_face_take(30.0)
    desc = speech.describe(takes + [real], rig)
    assert set(desc) == {PROCEDURAL, REAL}
    p = desc[PROCEDURAL]
    assert p["seconds"] == pytest.approx(20.0, abs=0.1)
    assert p["closures_per_s@0.15"] > 0.3 and desc[REAL]["closures_per_s@0.15"] == 0.0
    assert p["opening_quantiles_cm"][0.05] < p["opening_quantiles_cm"][0.95]
    assert "procedural-speech" in speech.format_description(desc)


@pytest.mark.parametrize("seconds", [5.0, 10.0, 45.0, 50.0, 75.0, 600.0])
def test_take_lengths_sum_and_bounds(seconds):
    for seed in range(50):
        lengths = speech.take_lengths(np.random.default_rng(seed), seconds)
        assert sum(lengths) == pytest.approx(seconds)
        if seconds >= speech.MIN_TAKE_S:
            assert all(speech.MIN_TAKE_S - 1e-9 <= d <= speech.MAX_TAKE_S + 1e-9 for d in lengths)


def test_other_frame_rates(rig):
    take = speech.generate_corpus(12.0, seed=2, real_takes=[_upper_face_take(30.0)], rig=rig, fps=59.88)[0]
    assert take.fps == 59.88 and take.frames == round(12.0 * 59.88)
    liv = rig.controls(take.weights)[:, 0]
    frames = np.rint(np.asarray(take.meta["bilabial_times"]) * take.fps).astype(int)
    assert frames.size and liv[frames].max() < 0.15


def test_transfer_probe_ranks_matching_material_first(rig):
    real = speech.generate_corpus(20.0, seed=4, real_takes=[], rig=rig)
    same = [Take(f"test/same{i}", REAL, 30.0, t.weights) for i, t in enumerate(speech.generate_corpus(20.0, 5, [], rig))]
    # A 'generated' kind whose mouth mix is wrong: the same controls made with other channels.
    wrong = []
    for t in same:
        w = t.weights.copy()
        w[:, CHANNEL_INDEX["mouthLowerDownLeft"]], w[:, CHANNEL_INDEX["mouthSmileLeft"]] = (
            w[:, CHANNEL_INDEX["mouthSmileLeft"]], w[:, CHANNEL_INDEX["mouthLowerDownLeft"]].copy())
        wrong.append(Take(t.id + "~wrong", PROCEDURAL, 30.0, w))
    scores = speech.describe_transfer(same + wrong, real, rig)
    assert set(scores) == {REAL, PROCEDURAL}
    assert scores[REAL] < scores[PROCEDURAL]


def test_blinks_carry_the_trackers_gaze_coupling():
    # A real segment whose blink comes with the tracker's look-down spike: both are taken out...
    take = _blink_curve(30.0, 2.0, 3.0, 4.0, 12.0)
    w = take.weights.astype(np.float64)
    w[:, CHANNEL_INDEX["eyeLookDownLeft"]] = 0.1 + 0.3 * (w[:, CHANNEL_INDEX["eyeBlinkLeft"]] - 0.05)
    w[:, CHANNEL_INDEX["eyeWideLeft"]] = 0.2
    clean = speech.remove_blinks(w, 30.0)
    assert clean[:, CHANNEL_INDEX["eyeBlinkLeft"]].max() < 0.2
    np.testing.assert_allclose(clean[:, CHANNEL_INDEX["eyeLookDownLeft"]], 0.1, atol=0.02)
    # ...and the synthesised blinks put the coupling back, at their own times.
    stats = speech.BlinkStats(peak_mean=0.9, peak_std=0.0, interval_mean_s=2.0, interval_std_s=0.5)
    out, times = speech._with_blinks(np.random.default_rng(0), w.copy(), 30.0, stats, from_real=True)
    apex = np.rint(np.asarray(times[:3]) * 30.0).astype(int)
    assert (out[apex, CHANNEL_INDEX["eyeBlinkLeft"]] > 0.8).all()
    assert (out[apex, CHANNEL_INDEX["eyeLookDownLeft"]] > 0.3).all()
    assert (out[apex, CHANNEL_INDEX["eyeWideLeft"]] < 0.02).all()
