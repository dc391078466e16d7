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
3. **Refinement** (`fit_gains`): one gain per group, fitted so that the distributions of the mouth
   controls measured on our rig (inner-lip opening and width, lip corners, protrusions), taken as
   changes from each side's own rest, match those of real ARKit train takes. `DEFAULT_GAINS` were
   fitted that way on alexdjulin/S07-001, S88-001 and apfel (train split; never on test takes).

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

from .arkit import CHANNEL_INDEX, CHANNELS
from .data import FACEGOOD, Take
from .rig import Rig
from .speech import JAW_CLOSE_COUPLING, _resample, close_lips, closure_strength, suppress_openers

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

# Fitted by `fit_gains(max_frames=3000, seed=0, maxiter=400)` on alexdjulin/S07-001, S88-001 and
# apfel at 30 fps (train split): `gain_loss` 0.029 against 0.040 for the pure name mapping (all
# gains 1); against the held-out alexdjulin/facial (val split) 0.27 against 0.36. The fit shrinks
# funnel (FACEGOOD's corner funnels overlap its oh_c) and raises lower-lip depression, corner pull
# and upper-lip raise, which real ARKit captures use far more than FACEGOOD's solve does.
DEFAULT_GAINS: dict[str, float] = {
    "jaw": 0.8496, "oh": 1.2541, "funnel": 0.397, "pucker": 0.8134, "lower": 3.9176, "upper": 1.7608,
    "stretch": 0.7926, "smile": 2.1901, "press": 1.0, "roll": 1.0, "fixed": 1.0,
}
NAME_ONLY_GAINS: dict[str, float] = {g: 1.0 for g in DEFAULT_GAINS}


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


def map_weights(raw: np.ndarray, names: list[str], rig: Rig, gains: dict[str, float] | None = None) -> np.ndarray:
    """(T, 116) FACEGOOD weights -> (T, 52) ARKit weights in [0, 1], closures solved on the rig."""
    w = np.clip(raw @ _mapping_matrix(names, gains or DEFAULT_GAINS), 0.0, 1.0)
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
    closed = closure_kappa(raw, names) > 0.99

    def loss(gains: dict[str, float]) -> float:
        feats = _fit_features(rig.controls(map_weights(raw, names, rig, gains)), closed)
        return float(np.mean(((feats - target) / scale) ** 2))

    return loss


def fit_gains(raw_takes: list[np.ndarray], names: list[str], real_takes: list[Take], rig: Rig,
              max_frames: int = 4000, seed: int = 0, maxiter: int = 400,
              groups: tuple[str, ...] = FITTED_GROUPS) -> tuple[dict[str, float], float]:
    """Group gains minimising `gain_loss`, starting from the name mapping; (gains, loss).

    Nelder-Mead on log gains with a weak pull towards 1. real_takes: TRAIN takes only.
    """
    loss = gain_loss(raw_takes, names, real_takes, rig, max_frames, seed)

    def objective(log_g: np.ndarray) -> float:
        gains = dict(NAME_ONLY_GAINS) | dict(zip(groups, np.exp(log_g)))
        return loss(gains) + 0.01 * float(np.mean(log_g**2))

    k = len(groups)
    simplex = np.vstack([np.zeros(k), 0.3 * np.eye(k)])  # steps of ~35% in each gain
    res = optimize.minimize(objective, np.zeros(k), method="Nelder-Mead",
                            options={"maxiter": maxiter, "xatol": 1e-3, "fatol": 1e-5, "initial_simplex": simplex})
    gains = dict(NAME_ONLY_GAINS) | {g: round(float(v), 4) for g, v in zip(groups, np.exp(res.x))}
    return gains, loss(gains)
