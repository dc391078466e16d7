"""FACEGOOD continuous speech (116-shape FACS rig, Mandarin, 30 fps) mapped onto ARKit mouth channels.

This is the only substantial real speech available (~11 min), but on another rig: its value is the
timing of real speech (openings, closures, rounding), not its shapes. The mapping:

1. **By name** (`NAME_MAP`), as the data README says: press -> mouthPress, suck -> mouthRoll,
   funnel -> mouthFunnel, pucker -> mouthPucker, lowerLipDepress -> mouthLowerDown, upperLipRaise
   -> mouthUpperUp, lipStretch -> mouthStretch, lipCornerPull -> mouthSmile, stretch_c -> jawOpen,
   oh_c -> jawOpen with funnel, oo_c -> pucker with funnel, and the rarely moving rest (chin raise,
   dimple, corner depress, jaw thrust/sideways, cheek, nose). Each row belongs to a gain group.
2. **Closures**: the FACEGOOD neutral has the lips together, ours is 0.33 cm apart. Where the
   FACEGOOD mouth is at rest (no opening channel active) the closure strength kappa goes to 1 and
   `speech.close_lips` closes the lips on our rig to `CLOSED_GAP_CM`, so the real timing of
   closures survives the mapping.
3. **Rest pose**: a captured face at rest is never all zeros; `REST_POSE` (measured on the train
   takes) is added, as the procedural speech adds a real take's rest.
4. **Refinement** (`fit_gains`): one gain per group, fitted on real ARKit TRAIN takes (never test)
   to two objectives, each relative to the name mapping: `gain_loss`, the distributions of the
   mouth controls measured on our rig (inner-lip opening and width, lip corners, protrusions) as
   changes from each side's own rest; and `transfer_loss`, how well a ridge probe trained on the
   mapped frames alone predicts real takes' lower-face weights from their controls (the controls
   do not say which channels make a shape; this does). `DEFAULT_GAINS` holds the fit, with its
   held-out check on the val split.

Eyes, brows, gaze and head rotation are left neutral (zeros, rotations None): use these takes for
the lower-face region only, or fill the rest with `speech.with_real_upper_face` (real train
segments + fitted blinks). Kind FACEGOOD, license MIT.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import optimize

from .arkit import CHANNEL_INDEX, CHANNELS, mirror_name
from .data import FACEGOOD, Take
from .rig import Rig
from .speech import JAW_CLOSE_COUPLING, _resample, close_lips, closure_strength, probe_transfer, suppress_openers

SOURCE = "FACEGOOD/FACEGOOD-Audio2Face@e6d41b6e (code/train/bs_value)"
LICENSE = "MIT"
FOLDER = Path("other-rigs") / "facegood"
FPS = 30.0
CLOSED_GAP_CM = 0.08

# (FACEGOOD name, ARKit channel, share, gain group). A channel fed by several rows gets the sum of
# share * gain * value, so the four funnel corners each give a quarter of mouthFunnel.
NAME_MAP: tuple[tuple[str, str, float, str], ...] = (
    ("mouth_stretch_c", "jawOpen", 1.0, "jaw"),
    ("tooth_d_d", "jawOpen", 0.5, "jaw"),
    ("mouth_oh_c", "jawOpen", 0.6, "oh"),
    ("mouth_oh_c", "mouthFunnel", 0.5, "oh"),
    ("mouth_oo_c", "mouthPucker", 0.7, "pucker"),
    ("mouth_oo_c", "mouthFunnel", 0.3, "funnel"),
    *((f"mouth_funnel_{p}", "mouthFunnel", 0.25, "funnel") for p in ("ul", "ur", "dl", "dr")),
    ("mouth_pucker_l", "mouthPucker", 0.5, "pucker"), ("mouth_pucker_r", "mouthPucker", 0.5, "pucker"),
    ("mouth_lowerLipDepress_l", "mouthLowerDownLeft", 1.0, "lower"),
    ("mouth_lowerLipDepress_r", "mouthLowerDownRight", 1.0, "lower"),
    ("mouth_upperLipRaise_l", "mouthUpperUpLeft", 1.0, "upper"),
    ("mouth_upperLipRaise_r", "mouthUpperUpRight", 1.0, "upper"),
    ("mouth_lipStretch_l", "mouthStretchLeft", 1.0, "stretch"),
    ("mouth_lipStretch_r", "mouthStretchRight", 1.0, "stretch"),
    ("mouth_lipStretchOpen_l", "mouthStretchLeft", 1.0, "stretch"),
    ("mouth_lipStretchOpen_r", "mouthStretchRight", 1.0, "stretch"),
    ("mouth_lipCornerPull_l", "mouthSmileLeft", 1.0, "smile"),
    ("mouth_lipCornerPull_r", "mouthSmileRight", 1.0, "smile"),
    ("mouth_lipCornerPullOpen_l", "mouthSmileLeft", 1.0, "smile"),
    ("mouth_lipCornerPullOpen_r", "mouthSmileRight", 1.0, "smile"),
    ("mouth_press_l", "mouthPressLeft", 1.0, "press"), ("mouth_press_r", "mouthPressRight", 1.0, "press"),
    ("mouth_pressFix_c", "mouthPressLeft", 0.5, "press"), ("mouth_pressFix_c", "mouthPressRight", 0.5, "press"),
    ("mouth_suck_ul", "mouthRollUpper", 0.5, "roll"), ("mouth_suck_ur", "mouthRollUpper", 0.5, "roll"),
    ("mouth_suck_dl", "mouthRollLower", 0.5, "roll"), ("mouth_suck_dr", "mouthRollLower", 0.5, "roll"),
    ("mouth_chinRaise_d", "mouthShrugLower", 1.0, "fixed"), ("mouth_chinRaise_u", "mouthShrugUpper", 1.0, "fixed"),
    ("mouth_lipCornerDepress_l", "mouthFrownLeft", 1.0, "fixed"),
    ("mouth_lipCornerDepress_r", "mouthFrownRight", 1.0, "fixed"),
    ("mouth_dimple_l", "mouthDimpleLeft", 1.0, "fixed"), ("mouth_dimple_r", "mouthDimpleRight", 1.0, "fixed"),
    ("jaw_thrust_c", "jawForward", 1.0, "fixed"),
    ("jaw_sideways_l", "jawLeft", 1.0, "fixed"), ("jaw_sideways_r", "jawRight", 1.0, "fixed"),
    ("mouth_sideways_l", "mouthLeft", 1.0, "fixed"), ("mouth_sideways_r", "mouthRight", 1.0, "fixed"),
    ("cheek_puff_l", "cheekPuff", 0.5, "fixed"), ("cheek_puff_r", "cheekPuff", 0.5, "fixed"),
    ("cheek_raise_l", "cheekSquintLeft", 1.0, "fixed"), ("cheek_raise_r", "cheekSquintRight", 1.0, "fixed"),
    ("nose_wrinkle_l", "noseSneerLeft", 1.0, "fixed"), ("nose_wrinkle_r", "noseSneerRight", 1.0, "fixed"),
)
FITTED_GROUPS: tuple[str, ...] = ("jaw", "oh", "funnel", "pucker", "lower", "upper", "stretch", "smile")
# FACEGOOD channels whose activity means "the mouth is open" (kappa -> 0).
OPENERS: tuple[str, ...] = ("mouth_stretch_c", "mouth_oh_c", "tooth_d_d", "mouth_lowerLipDepress_l",
                            "mouth_upperLipRaise_l", "mouth_funnel_dl", "mouth_funnel_ul")
OPEN_AT = 0.12   # summed opener activity above which the lips are fully apart

# Fitted by `fit_gains(max_frames=3000, seed=0, maxiter=250, transfer_takes=<13 train takes>)` with
# real_takes = alexdjulin/S07-001, S88-001, apfel (train split), 30 fps, REST_POSE on. Objective
# 1.73 against 2.0 for the name mapping. Checked on the held-out val split (never fitted on):
#   gains        dist (alexdjulin/facial)   transfer MSE (val takes)
#   name only    0.368                      0.00414
#   dist only    0.308                      0.00573   (the previous fit: right shapes, wrong mix)
#   these        0.293                      0.00240
DEFAULT_GAINS: dict[str, float] = {
    "jaw": 0.6404, "oh": 1.4196, "funnel": 0.8471, "pucker": 0.4026, "lower": 1.2097, "upper": 0.9601,
    "stretch": 3.5833, "smile": 1.0359, "press": 1.0, "roll": 1.0, "fixed": 1.0,
}
NAME_ONLY_GAINS: dict[str, float] = {g: 1.0 for g in DEFAULT_GAINS}
GAIN_BOUNDS = (0.25, 4.0)

# A captured face at rest is never all zeros (FACEGOOD's neutral is): the median over the train
# takes of each take's 15th percentile, left/right averaged (`rest_pose_of`, 13 train takes).
REST_POSE: dict[str, float] = {
    "jawForward": 0.019, "jawOpen": 0.01, "mouthPucker": 0.017, "mouthStretchLeft": 0.057,
    "mouthStretchRight": 0.057, "mouthRollLower": 0.028, "mouthShrugLower": 0.022, "mouthShrugUpper": 0.048,
    "mouthPressLeft": 0.007, "mouthPressRight": 0.007, "cheekSquintLeft": 0.019, "cheekSquintRight": 0.019,
    "noseSneerLeft": 0.024, "noseSneerRight": 0.024,
}


def rest_pose_of(real_takes: list[Take]) -> dict[str, float]:
    """How REST_POSE was measured: per take the 15th percentile of each lower-face channel, the
    median over takes, left and right averaged; entries below 0.005 dropped."""
    lower = [i for i, c in enumerate(CHANNELS) if c.startswith(("jaw", "mouth", "cheek", "nose")) and c != "mouthClose"]
    q = np.median([np.quantile(np.asarray(t.weights)[:, lower], 0.15, axis=0) for t in real_takes], axis=0)
    rest = np.zeros(len(CHANNELS))
    rest[lower] = q
    rest = 0.5 * (rest + rest[[CHANNEL_INDEX[mirror_name(c)] for c in CHANNELS]])
    return {c: round(float(v), 3) for c, v in zip(CHANNELS, rest) if v >= 0.005}


def read_raw(data_root: Path | str) -> tuple[list[str], list[tuple[str, np.ndarray]]]:
    """names (116,) and [(take name, (T, 116) float64)] from other-rigs/facegood (Python-2 pickles)."""
    folder = Path(data_root) / FOLDER
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpy warns about the Python-2 header on every file
        names = [str(n) for n in np.load(folder / "names.npy", allow_pickle=True, encoding="latin1")]
        takes = [(p.stem.removeprefix("bs_value_"),
                  np.asarray(np.load(p, allow_pickle=True, encoding="latin1"), dtype=np.float64))
                 for p in sorted(folder.glob("bs_value_*.npy"))]
    return names, takes


def _mapping_matrix(names: list[str], gains: dict[str, float]) -> np.ndarray:
    """(116, 52) linear map from FACEGOOD weights to ARKit weights."""
    m = np.zeros((len(names), len(CHANNELS)))
    index = {n: i for i, n in enumerate(names)}
    for fg, ark, share, group in NAME_MAP:
        if fg in index:
            m[index[fg], CHANNEL_INDEX[ark]] += share * gains.get(group, 1.0)
    return m


def closure_kappa(raw: np.ndarray, names: list[str]) -> np.ndarray:
    """(T,) closure strength: 1 where no FACEGOOD opener is active, 0 once they sum past OPEN_AT."""
    cols = [names.index(n) for n in OPENERS if n in names]
    opening = raw[:, cols].sum(axis=1)
    return closure_strength(1.0 - opening / OPEN_AT, lo=0.0, hi=1.0)


def map_weights(raw: np.ndarray, names: list[str], rig: Rig, gains: dict[str, float] | None = None,
                rest: dict[str, float] | None = REST_POSE) -> np.ndarray:
    """(T, 116) FACEGOOD weights -> (T, 52) ARKit weights in [0, 1], closures solved on the rig."""
    offset = np.zeros(len(CHANNELS))
    for name, value in (rest or {}).items():
        offset[CHANNEL_INDEX[name]] = value
    w = np.clip(raw @ _mapping_matrix(names, gains or DEFAULT_GAINS) + offset, 0.0, 1.0)
    # The tracker's jaw/mouthClose mix of real ARKit captures, as in the procedural speech.
    w[:, CHANNEL_INDEX["mouthClose"]] += JAW_CLOSE_COUPLING * w[:, CHANNEL_INDEX["jawOpen"]]
    kappa = closure_kappa(raw, names)
    w = close_lips(suppress_openers(w, kappa), kappa, rig, CLOSED_GAP_CM)
    return np.clip(w, 0.0, 1.0)


def load_takes(data_root: Path | str, rig: Rig, fps: float = 30.0, gains: dict[str, float] | None = None) -> list[Take]:
    """The seven FACEGOOD takes mapped onto ARKit (mouth only), resampled to `fps`, kind FACEGOOD."""
    names, raw_takes = read_raw(data_root)
    out = []
    for name, raw in raw_takes:
        w = _resample(map_weights(raw, names, rig, gains), FPS, fps)
        out.append(Take(
            id=f"facegood/{name}", kind=FACEGOOD, fps=fps, weights=w.astype(np.float32), rotations=None,
            source=SOURCE, license=LICENSE, path=str(FOLDER / f"bs_value_{name}.npy"),
            meta={"mouth_only": True, "language": "Mandarin", "gains": dict(gains or DEFAULT_GAINS)},
        ))
    return out


# ----------------------------------------------------------------------------------------------
# Refinement: gains fitted to the control distributions of real ARKit takes
# ----------------------------------------------------------------------------------------------

# Controls compared: inner-lip opening and width, mean lip corner, both protrusions.
_FIT_QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)


def _fit_features(ctrl: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """(5, Q) quantiles of the mouth controls' change from rest over the open frames."""
    c = np.stack([ctrl[:, 0], ctrl[:, 1], 0.5 * (ctrl[:, 2] + ctrl[:, 3]), ctrl[:, 4], ctrl[:, 5]], axis=1)
    rest = np.median(c[closed], axis=0)
    open_ = c[:, 0] > rest[0] + 0.15
    return np.quantile(c[open_] - rest, _FIT_QUANTILES, axis=0).T


def gain_loss(raw_takes: list[np.ndarray], names: list[str], real_takes: list[Take], rig: Rig,
              max_frames: int = 4000, seed: int = 0) -> Callable[[dict[str, float]], float]:
    """The refinement objective: gains -> mismatch of control distributions (0 = identical).

    Both sides are compared as changes from their own rest (the real performer's rest pose is
    not FACEGOOD's), over frames where the lips are open: quantiles of inner-lip opening and
    width, mean lip corner and both protrusions, each scaled by the real spread.
    """
    rng = np.random.default_rng(seed)
    raw = np.concatenate(raw_takes)
    raw = raw[np.sort(rng.choice(len(raw), min(max_frames, len(raw)), replace=False))]
    real_ctrl = np.concatenate([rig.controls(np.asarray(t.weights)) for t in real_takes])
    real_closed = real_ctrl[:, 0] < np.quantile(real_ctrl[:, 0], 0.2)
    target = _fit_features(real_ctrl, real_closed)
    scale = np.maximum(target[:, -1] - target[:, 0], 0.05)[:, None]

    def loss(gains: dict[str, float]) -> float:
        ctrl = rig.controls(map_weights(raw, names, rig, gains))
        feats = _fit_features(ctrl, ctrl[:, 0] < np.quantile(ctrl[:, 0], 0.2))  # rest as on the real side
        return float(np.mean(((feats - target) / scale) ** 2))

    return loss


def transfer_loss(raw_takes: list[np.ndarray], names: list[str], real_takes: list[Take], rig: Rig,
                  frames_per_take: int = 1500, ridge: float = 1e-2) -> Callable[[dict[str, float]], float]:
    """The weight-level objective: gains -> `speech.probe_transfer` from the mapped FACEGOOD frames
    (the first frames_per_take of each take) to the real takes.

    Distributions of controls do not pin down which ARKit channels make a shape (jawOpen and
    mouthLowerDown both open the lips); this does: the mapped material must imply the same
    controls -> weights relation as real captures, or it teaches the networks a different one.
    """
    chunks = [r[:frames_per_take] for r in raw_takes]
    target = [(rig.controls(np.asarray(t.weights)), np.asarray(t.weights)) for t in real_takes]

    def loss(gains: dict[str, float]) -> float:
        source = []
        for c in chunks:
            w = map_weights(c, names, rig, gains)
            source.append((rig.controls(w), w))
        return probe_transfer(source, target, ridge)

    return loss


def fit_gains(raw_takes: list[np.ndarray], names: list[str], real_takes: list[Take], rig: Rig,
              max_frames: int = 4000, seed: int = 0, maxiter: int = 400,
              groups: tuple[str, ...] = FITTED_GROUPS, transfer_weight: float = 1.0,
              transfer_takes: list[Take] | None = None) -> tuple[dict[str, float], float]:
    """Group gains (within GAIN_BOUNDS) minimising, from the name mapping, the control-distribution
    mismatch `gain_loss` (against real_takes) plus transfer_weight times the weight-level
    `transfer_loss` (against transfer_takes, default real_takes), each relative to its value
    for the name mapping; returns (gains, that objective). Nelder-Mead on log gains with a weak
    pull towards 1. All real takes: TRAIN split only.
    """
    dist = gain_loss(raw_takes, names, real_takes, rig, max_frames, seed)
    trans = transfer_loss(raw_takes, names, transfer_takes or real_takes, rig) if transfer_weight else None
    d0 = dist(NAME_ONLY_GAINS)
    t0 = trans(NAME_ONLY_GAINS) if trans else 1.0
    lo, hi = np.log(GAIN_BOUNDS[0]), np.log(GAIN_BOUNDS[1])

    def gains_of(log_g: np.ndarray) -> dict[str, float]:
        return dict(NAME_ONLY_GAINS) | {g: round(float(v), 4) for g, v in zip(groups, np.exp(np.clip(log_g, lo, hi)))}

    def objective(log_g: np.ndarray) -> float:
        gains = gains_of(log_g)
        value = dist(gains) / d0 + (transfer_weight * trans(gains) / t0 if trans else 0.0)
        return value + 0.01 * float(np.mean(np.clip(log_g, lo, hi) ** 2))

    k = len(groups)
    simplex = np.vstack([np.zeros(k), 0.3 * np.eye(k)])  # steps of ~35% in each gain
    res = optimize.minimize(objective, np.zeros(k), method="Nelder-Mead",
                            options={"maxiter": maxiter, "xatol": 1e-3, "fatol": 1e-5, "initial_simplex": simplex})
    return gains_of(res.x), float(res.fun)
