"""Data extension by transformation of real takes: left/right mirroring and time warps.

Both functions return new `Take`s tagged with their own kind (MIRRORED, WARPED), so generated
material stays apart from the real takes in every report. They never touch the source take.

- `mirror`: the performance as if seen in a mirror. Sided channels swap (`arkit.mirror_name`:
  eyeBlinkLeft <-> eyeBlinkRight, mouthLeft <-> mouthRight, jawLeft <-> jawRight, and the gaze
  channels per eye: eyeLookInLeft <-> eyeLookInRight, which is right because "in" means "towards
  the nose" on either side). Head yaw and roll change sign, pitch does not; eye rotations swap eyes
  and their yaw and roll change sign.
- `warp`: a smooth, locally varying change of speaking rate (0.8x to 1.25x) plus amplitude jitter
  per channel group, values kept in [0, 1].
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .arkit import CHANNEL_INDEX, CHANNELS, EYE_LOOK, ROTATIONS, mirror_name
from .data import MIRRORED, WARPED, Take

# Column permutations: output column k reads input column _W_PERM[k].
_W_PERM = np.asarray([CHANNEL_INDEX[mirror_name(c)] for c in CHANNELS])
_R_PERM = np.asarray([ROTATIONS.index(mirror_name(r)) for r in ROTATIONS])
# Rotations whose sign flips in a mirror: yaw and roll (about axes in the mirror plane's normal).
_R_SIGN = np.asarray([-1.0 if r.endswith(("Yaw", "Roll")) else 1.0 for r in ROTATIONS])

MIN_RATE, MAX_RATE = 0.8, 1.25

# Channel groups that share one amplitude gain in `warp` (left and right together, so the jitter
# does not invent asymmetry). Gaze (eyeLook*) and tongueOut are pass-through: never jittered.
JITTER_GROUPS: dict[str, tuple[str, ...]] = {
    "jaw": ("jawOpen", "jawForward", "jawLeft", "jawRight"),
    "lip_closure": ("mouthClose", "mouthPressLeft", "mouthPressRight", "mouthRollLower", "mouthRollUpper"),
    "rounding": ("mouthFunnel", "mouthPucker"),
    "lip_open": ("mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight",
                 "mouthShrugLower", "mouthShrugUpper"),
    "spread": ("mouthStretchLeft", "mouthStretchRight", "mouthDimpleLeft", "mouthDimpleRight",
               "mouthLeft", "mouthRight"),
    "smile": ("mouthSmileLeft", "mouthSmileRight", "cheekSquintLeft", "cheekSquintRight"),
    "frown": ("mouthFrownLeft", "mouthFrownRight", "noseSneerLeft", "noseSneerRight", "cheekPuff"),
    "lids": ("eyeBlinkLeft", "eyeBlinkRight", "eyeSquintLeft", "eyeSquintRight",
             "eyeWideLeft", "eyeWideRight"),
    "brows": ("browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight"),
}
JITTER_RANGE = (0.85, 1.15)
# The mouth-closure channels get a gentler jitter: a closure that loses 15% no longer closes.
CLOSURE_JITTER_RANGE = (0.95, 1.1)


def mirror(take: Take) -> Take:
    """The left/right mirror image of a take (kind MIRRORED, id suffixed `~mirror`)."""
    weights = np.asarray(take.weights)[:, _W_PERM].copy()
    rotations = None
    if take.rotations is not None:
        rotations = (np.asarray(take.rotations)[:, _R_PERM] * _R_SIGN).astype(np.asarray(take.rotations).dtype)
    meta = dict(take.meta, augment="mirror", parent=take.id, parent_kind=take.kind)
    return replace(take, id=f"{take.id}~mirror", kind=MIRRORED, weights=weights, rotations=rotations, meta=meta)


def _smooth_noise(rng: np.random.Generator, n: int, knot_frames: float) -> np.ndarray:
    """Zero-mean, unit-scale noise that varies smoothly over about `knot_frames` frames."""
    knots = max(2, int(np.ceil(n / knot_frames)) + 2)
    values = rng.standard_normal(knots)
    x = np.linspace(0.0, knots - 1.0, n)
    # Cubic-Hermite-like smoothing: linear interpolation of knots, then a moving average of one knot.
    curve = np.interp(x, np.arange(knots), values)
    width = max(1, int(knot_frames))
    kernel = np.hanning(2 * width + 1)
    curve = np.convolve(np.pad(curve, width, mode="edge"), kernel / kernel.sum(), mode="valid")
    return curve / (np.std(curve) + 1e-9) if n > 1 else curve


def warp_positions(rng: np.random.Generator, n_src: int, fps: float) -> np.ndarray:
    """Source frame positions (fractional) of each output frame of a smooth random time warp.

    The rate (source frames per output frame) is a global rate drawn log-uniformly in
    [MIN_RATE, MAX_RATE] times a local variation over ~1.5 s, clipped to that range.
    """
    global_log = rng.uniform(np.log(MIN_RATE), np.log(MAX_RATE))
    n_guess = int(np.ceil(n_src / MIN_RATE)) + 2
    local = 0.12 * _smooth_noise(rng, n_guess, knot_frames=1.5 * fps)
    rate = np.clip(np.exp(global_log + local), MIN_RATE, MAX_RATE)
    pos = np.concatenate([[0.0], np.cumsum(rate)])
    return pos[pos <= n_src - 1]


def _resample_rows(x: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Linear interpolation of the rows of x (T, C) at fractional frame positions."""
    i0 = np.floor(pos).astype(int)
    i1 = np.minimum(i0 + 1, x.shape[0] - 1)
    f = (pos - i0)[:, None]
    return (1.0 - f) * x[i0] + f * x[i1]


def _jitter_gains(rng: np.random.Generator) -> np.ndarray:
    gains = np.ones(len(CHANNELS))
    for group, names in JITTER_GROUPS.items():
        lo, hi = CLOSURE_JITTER_RANGE if group == "lip_closure" else JITTER_RANGE
        gains[[CHANNEL_INDEX[n] for n in names]] = rng.uniform(lo, hi)
    return gains


def warp(take: Take, rng: np.random.Generator) -> Take:
    """A time-warped, amplitude-jittered copy of a take (kind WARPED, id suffixed `~warp<k>`).

    Length changes by the rate (between n/1.25 and n/0.8 frames); rotations follow the same warp;
    weights stay in [0, 1]. Gaze channels are warped in time but never scaled.
    """
    w = np.asarray(take.weights, dtype=np.float64)
    pos = warp_positions(rng, w.shape[0], take.fps)
    gains = _jitter_gains(rng)
    # A slow common drift of the gains (+-5%) so the jitter is not a constant scale.
    drift = 1.0 + 0.05 * _smooth_noise(rng, len(pos), knot_frames=3.0 * take.fps)
    gains_t = gains[None, :] * drift[:, None]  # (T, 52)
    gains_t[:, [CHANNEL_INDEX[c] for c in EYE_LOOK + ("tongueOut",)]] = 1.0
    weights = np.clip(_resample_rows(w, pos) * gains_t, 0.0, 1.0).astype(np.asarray(take.weights).dtype)
    rotations = None
    if take.rotations is not None:
        rot = np.asarray(take.rotations)
        rotations = _resample_rows(rot.astype(np.float64), pos).astype(rot.dtype)
    tag = int(rng.integers(0, 1_000_000))
    meta = dict(take.meta)
    if "valid" in meta:  # the tracking-gap mask (data.resample) follows the warp: both neighbours valid
        valid = np.asarray(meta["valid"], dtype=bool)
        i0 = np.floor(pos).astype(int)
        meta["valid"] = valid[i0] & valid[np.minimum(i0 + 1, len(valid) - 1)]
    meta = dict(meta, augment="warp", parent=take.id, parent_kind=take.kind,
                mean_rate=float(pos[-1] / max(len(pos) - 1, 1)),
                gains={g: float(gains[CHANNEL_INDEX[n[0]]]) for g, n in JITTER_GROUPS.items()})
    return replace(take, id=f"{take.id}~warp{tag:06d}", kind=WARPED, weights=weights, rotations=rotations, meta=meta)
