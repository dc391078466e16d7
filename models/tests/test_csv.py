"""Live Link Face CSV parsing on small CSV strings built here (no data files)."""

import numpy as np
import pytest

from facedit_models.arkit import CHANNELS, ROTATIONS
from facedit_models.data import parse_livelink_csv, resample


def pascal(n):
    return n[0].upper() + n[1:]


def make_csv(times_s, values, tc_rate=60.0, count_col="BlendShapeCount", case=pascal, order=None,
             rot=True, scale=1.0):
    """values: (T, 52) in canonical order; one row per time."""
    names = [case(c) for c in CHANNELS]
    idx = list(range(52)) if order is None else order
    head = ["Timecode", count_col] + [names[i] for i in idx] + (list(ROTATIONS) if rot else [])
    lines = [",".join(head)]
    for t, v in zip(times_s, values):
        s = 3600 * 10 + t
        whole = int(np.floor(s))
        frames = (s - whole) * tc_rate
        ff = int(np.floor(frames + 1e-9))
        frac = frames - ff
        tc = f"{whole // 3600:02d}:{whole // 60 % 60:02d}:{whole % 60:02d}:{ff:02d}.{int(round(frac * 1000)):03d}"
        row = [tc, "61"] + [f"{v[i] * scale:.6f}" for i in idx] + (["0.1"] * 9 if rot else [])
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


def ramp(T):
    v = np.zeros((T, 52))
    v[:, CHANNELS.index("jawOpen")] = np.linspace(0, 1, T)
    return v


def test_30fps_on_60_timecode_and_dropped_frames():
    t = np.arange(60) / 30.0
    keep = np.ones(60, bool)
    keep[[10, 11, 30]] = False                       # dropped frames
    v = ramp(60)
    take = parse_livelink_csv(make_csv(t[keep], v[keep]))
    assert take.meta["timecode_rate"] == 60.0
    assert abs(take.fps - 30.0) < 1e-3
    assert take.frames == 60
    j = take.weights[:, CHANNELS.index("jawOpen")]
    np.testing.assert_allclose(j, v[:, CHANNELS.index("jawOpen")], atol=1e-4)  # gaps filled by time
    assert take.rotations.shape == (60, 9)
    np.testing.assert_allclose(take.rotations, 0.1, atol=1e-6)


def test_59_88_fps_with_fractional_timecodes_and_resample():
    fps = 59.88
    t = np.arange(240) / fps
    take = parse_livelink_csv(make_csv(t, ramp(240)))
    assert abs(take.fps - fps) < 0.02
    r = resample(take, 30.0)
    assert r.fps == 30.0
    assert abs(r.frames - int(t[-1] * 30) - 1) <= 1
    np.testing.assert_allclose(r.weights[:, CHANNELS.index("jawOpen")], np.arange(r.frames) / 30 / t[-1], atol=2e-3)


def test_duplicate_rows_are_dropped():
    t = np.arange(30) / 30.0
    t = np.insert(t, 5, t[5])
    take = parse_livelink_csv(make_csv(t, ramp(31)))
    assert take.meta["dropped_duplicates"] == 1
    assert take.frames == 30


@pytest.mark.parametrize("case", [pascal, lambda n: n, str.lower, str.upper])
@pytest.mark.parametrize("count_col", ["BlendShapeCount", "BlendshapeCount"])
def test_names_by_header_any_case_any_order(case, count_col):
    rng = np.random.default_rng(0)
    v = rng.uniform(0, 1, (20, 52))
    order = list(rng.permutation(52))                # e.g. JawRight before JawLeft
    take = parse_livelink_csv(make_csv(np.arange(20) / 30, v, case=case, count_col=count_col, order=order))
    np.testing.assert_allclose(take.weights, v, atol=1e-5)


def test_0_100_scale_and_clamping():
    v = ramp(20)
    v[3, 0] = 1.05
    take = parse_livelink_csv(make_csv(np.arange(20) / 30, v, scale=100.0))
    assert take.meta["scale"] == 100.0
    assert take.meta["clamped"] == 1
    assert take.weights.max() <= 1.0
    np.testing.assert_allclose(take.weights[-1, CHANNELS.index("jawOpen")], 1.0, atol=1e-5)


def test_clamp_count_on_unit_scale_and_no_rotations():
    v = ramp(20)
    v[2, 5] = 1.076
    v[4, 6] = -0.01
    take = parse_livelink_csv(make_csv(np.arange(20) / 30, v, rot=False))
    assert take.meta["scale"] == 1.0 and take.meta["clamped"] == 2
    assert take.rotations is None
    assert 0.0 <= take.weights.min() and take.weights.max() <= 1.0


def test_tracking_gap_marks_invalid_frames():
    t = np.concatenate([np.arange(30), np.arange(60, 90)]) / 30.0   # a 1 s hole
    take = parse_livelink_csv(make_csv(t, ramp(60)))
    assert take.frames == 90
    valid = take.meta["valid"]
    assert valid[:30].all() and valid[60:].all() and not valid[40:50].any()
