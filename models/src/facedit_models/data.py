"""Takes: real Live Link Face captures and generated material, in one in-memory form.

Every take carries a `kind` so real and generated material stay apart in every report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Take kinds. Only REAL takes are ever used for reported metrics.
REAL = "real"
MIRRORED = "mirrored"          # left/right swap of a real take
WARPED = "warped"              # time warp / amplitude jitter of a real take
PROCEDURAL = "procedural-speech"
FACEGOOD = "facegood-mapped"   # real speech timing solved on another rig, mapped onto ARKit


@dataclass
class Take:
    """One performance at a uniform frame rate.

    weights: (T, 52) float32 in arkit.CHANNELS order; rotations: (T, 9) in arkit.ROTATIONS order
    (radians as exported), or None when the source has none.
    """

    id: str                      # e.g. "alexdjulin/apfel" or "procedural/0007"
    kind: str                    # one of the kinds above
    fps: float
    weights: np.ndarray
    rotations: np.ndarray | None = None
    source: str = ""             # repository@commit or generator name
    license: str = ""
    path: str = ""               # relative to the data root, for real takes
    meta: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.weights.shape[0])

    @property
    def seconds(self) -> float:
        return self.frames / self.fps


# ----------------------------------------------------------------------------------------------
# Live Link Face CSV reader
# ----------------------------------------------------------------------------------------------

import csv
import io
import logging
import os
import re
from pathlib import Path

from .arkit import CHANNEL_INDEX, CHANNELS, ROTATIONS

log = logging.getLogger(__name__)

# Timecode rates a Live Link Face export may count frames at (the FF field).
TIMECODE_RATES: tuple[float, ...] = (24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 120.0)
_TIMECODE = re.compile(r"^\s*(\d+):(\d+):(\d+)[:;.](\d+)(\.\d+)?\s*$")
_CHANNEL_BY_LOWER = {c.lower(): c for c in CHANNELS}
_ROTATION_BY_LOWER = {r.lower(): r for r in ROTATIONS}


def default_data_root() -> Path:
    """`$FACEDIT_DATA`, else `../shared/data` relative to the repository root."""
    env = os.environ.get("FACEDIT_DATA")
    if env:
        return Path(env)
    repo_root = Path(__file__).resolve().parents[3]  # models/src/facedit_models/data.py -> repo
    return (repo_root / ".." / "shared" / "data").resolve()


def _parse_timecodes(codes: list[str]) -> tuple[np.ndarray, float]:
    """`HH:MM:SS:FF(.fff)` strings -> (seconds from the first row, timecode rate).

    The rate is not written in the file: it is the smallest standard rate above the largest FF
    seen, checked against the rows that cross a second boundary (the step must stay regular).
    """
    parts = []
    for c in codes:
        m = _TIMECODE.match(c)
        if not m:
            raise ValueError(f"bad timecode {c!r}")
        h, mi, s, ff, frac = m.groups()
        parts.append((int(h) * 3600 + int(mi) * 60 + int(s), int(ff) + (float(frac) if frac else 0.0)))
    secs = np.asarray([p[0] for p in parts], dtype=np.float64)
    frames = np.asarray([p[1] for p in parts], dtype=np.float64)
    candidates = [r for r in TIMECODE_RATES if r > np.floor(frames.max())] or [float(np.floor(frames.max()) + 1)]

    def spread(rate: float) -> float:
        t = secs + frames / rate
        d = np.diff(t)
        d = d[d > 0]
        if d.size < 2:
            return 0.0
        med = np.median(d)
        return float(np.mean(np.abs(d - med) > 0.25 * med))  # share of irregular steps

    rate = min(candidates, key=lambda r: (round(spread(r), 3), r))
    t = secs + frames / rate
    t = np.where(t < t[0] - 43200, t + 86400, t)  # crossed midnight
    return t - t[0], rate


def parse_livelink_csv(text: str, id: str = "take", path: str = "", source: str = "", license: str = "") -> Take:
    """A Live Link Face CSV (as text) -> a Take at its own measured frame rate (uniform grid).

    Columns are found by name, case-insensitively (PascalCase `EyeBlinkLeft` or camelCase
    `eyeBlinkLeft`); the count column may be `BlendShapeCount` or `BlendshapeCount` and is ignored.
    Rows are placed by timecode, so duplicated rows are dropped and dropped frames interpolated.
    Weights on a 0-100 scale are detected and divided by 100; weights are clamped to [0, 1] and the
    number of clamped values is kept in `meta["clamped"]`. Missing channels are zero.
    """
    reader = csv.reader(io.StringIO(text))
    header = [h.strip() for h in next(reader)]
    rows = [r for r in reader if r and any(x.strip() for x in r)]
    short = sum(len(r) < len(header) for r in rows)  # a truncated last row in some exports
    rows = [r for r in rows if len(r) >= len(header)]
    lower = [h.lower() for h in header]
    if "timecode" not in lower:
        raise ValueError(f"{id}: no Timecode column")
    tc_col = lower.index("timecode")
    ch_cols = {_CHANNEL_BY_LOWER[h]: i for i, h in enumerate(lower) if h in _CHANNEL_BY_LOWER}
    rot_cols = {_ROTATION_BY_LOWER[h]: i for i, h in enumerate(lower) if h in _ROTATION_BY_LOWER}
    if len(ch_cols) < 40:
        raise ValueError(f"{id}: only {len(ch_cols)} ARKit columns found")
    t, tc_rate = _parse_timecodes([r[tc_col] for r in rows])
    w = np.zeros((len(rows), len(CHANNELS)), dtype=np.float64)
    for name, col in ch_cols.items():
        w[:, CHANNEL_INDEX[name]] = [float(r[col]) for r in rows]
    rot = None
    if rot_cols:
        rot = np.zeros((len(rows), len(ROTATIONS)), dtype=np.float64)
        for k, name in enumerate(ROTATIONS):
            if name in rot_cols:
                rot[:, k] = [float(r[rot_cols[name]]) for r in rows]
    # duplicated / out-of-order rows: keep the first row at each time
    order = np.argsort(t, kind="stable")
    t, w = t[order], w[order]
    rot = rot[order] if rot is not None else None
    keep = np.concatenate([[True], np.diff(t) > 1e-6])
    t, w = t[keep], w[keep]
    rot = rot[keep] if rot is not None else None
    scale = 100.0 if w.max() > 2.0 else 1.0  # 0-100 exporters; real ARKit overshoot is <= ~1.08
    w = w / scale
    clamped = int(np.sum((w < 0) | (w > 1)))
    w = np.clip(w, 0.0, 1.0)
    dt = np.diff(t)
    fps = float(1.0 / np.median(dt)) if dt.size else 30.0
    n_gaps = int(np.sum(dt > 1.5 / fps)) if dt.size else 0
    take = Take(id=id, kind=REAL, fps=fps, weights=w.astype(np.float32),
                rotations=None if rot is None else rot.astype(np.float32),
                source=source, license=license, path=path,
                meta={"clamped": clamped, "short_rows": short, "scale": scale, "timecode_rate": tc_rate, "rows": len(rows),
                      "dropped_duplicates": int((~keep).sum()), "gaps": n_gaps, "source_fps": round(fps, 3)})
    # place rows on a uniform grid at the measured rate (fills the gaps by time)
    return _resample_times(take, t, fps)


def _resample_times(take: Take, t: np.ndarray, fps: float) -> Take:
    """Linear interpolation of a take sampled at times `t` (s) onto a uniform grid at `fps`."""
    n = int(np.floor(t[-1] * fps + 1e-6)) + 1
    grid = np.arange(n) / fps

    def interp(a: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(grid, t, a[:, k]) for k in range(a.shape[1])], axis=1).astype(np.float32)

    take.weights = interp(take.weights)
    if take.rotations is not None:
        take.rotations = interp(take.rotations)
    # frames more than 0.2 s from any sample lie inside a tracking gap: training skips them
    idx = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
    near = np.minimum(np.abs(grid - t[idx - 1]), np.abs(t[idx] - grid))
    valid = near <= 0.2
    take.meta["valid"] = valid
    take.fps = fps
    return take


def resample(take: Take, fps: float = 30.0) -> Take:
    """The take on a uniform grid at `fps` (linear interpolation by time).

    Linear interpolation rather than a low-pass filter first: 59.88 -> 30 fps halves the rate, and
    the closure minima and blink apexes that matter most here are kept better without smoothing.
    """
    if abs(take.fps - fps) < 1e-6:
        return take
    t = np.arange(take.frames) / take.fps
    meta = dict(take.meta)
    out = Take(id=take.id, kind=take.kind, fps=take.fps, weights=take.weights, rotations=take.rotations,
               source=take.source, license=take.license, path=take.path, meta=meta)
    if "valid" in meta:  # the mask is on the old grid; map it by time
        old = np.asarray(meta.pop("valid"), dtype=bool)
        out = _resample_times(out, t, fps)
        g = np.arange(out.frames) / fps
        out.meta["valid"] &= old[np.clip(np.rint(g * take.fps).astype(int), 0, len(old) - 1)]
        return out
    return _resample_times(out, t, fps)


def read_livelink_csv(path: Path | str, data_root: Path | str | None = None, **kw) -> Take:
    """Reads one CSV; the take id is its path relative to `data_root/takes` without `.csv`."""
    path = Path(path)
    text = path.read_text(encoding="utf-8-sig")
    rel = path.name
    tid = path.stem
    if data_root is not None:
        try:
            rel = str(path.resolve().relative_to(Path(data_root).resolve()))
            tid = str(Path(rel).relative_to("takes").with_suffix(""))
        except ValueError:
            pass
    return parse_livelink_csv(text, id=tid, path=rel, **kw)


# ----------------------------------------------------------------------------------------------
# The real takes, their provenance and the fixed split
# ----------------------------------------------------------------------------------------------

# folder -> (source repository@commit, license), from shared/data/README.md
SOURCES: dict[str, tuple[str, str]] = {
    "alexdjulin": ("alexdjulin/LiveLinkFace-CSV-Retarget-For-Motionbuilder", "MIT"),
    "neurosync-player": ("AnimaVR/NeuroSync_Player@f31b8fad", "dual (MIT under a revenue cap)"),
    "neurosync-trainer": ("wolfi/NeuroSync_Trainer_Lite@55ab3511", "dual (MIT under a revenue cap)"),
    "jmtechart": ("JMTechArt/Pipeline-Examples@03d16097", "MIT"),
}
_ALEX_COMMITS = {"alex_rom_3": "HEAD", "alex_rom_4": "HEAD", "S07-001": "ea12397c", "S88-001": "ea12397c",
                 "apfel": "3598fae3", "facial": "3598fae3"}

# Fixed split by take (ids relative to takes/, no extension). Test: the continuous-speech take, one
# acted-emotion take, one range-of-motion take. Validation picks the best epoch. The rest trains.
SPLIT: dict[str, str] = {
    "neurosync-trainer/testset": "test",
    "neurosync-player/Angry/MySlate_166_iPhone_cal": "test",
    "alexdjulin/alex_rom_4": "test",
    "neurosync-player/Fearful/MySlate_163_iPhone_cal": "val",
    "alexdjulin/facial": "val",
    "alexdjulin/S07-001": "train",
    "alexdjulin/S88-001": "train",
    "alexdjulin/alex_rom_3": "train",
    "alexdjulin/apfel": "train",
    "jmtechart/MySlate_3_Jason_Millers_iPhone": "train",
    "neurosync-player/Angry/MySlate_164_iPhone_cal": "train",
    "neurosync-player/Angry/MySlate_165_iPhone_cal": "train",
    "neurosync-player/Fearful/MySlate_161_iPhone_cal": "train",
    "neurosync-player/Fearful/MySlate_162_iPhone_cal": "train",
    "neurosync-player/Happy/Happy": "train",
    "neurosync-player/Sad/MySlate_167_iPhone_cal": "train",
    "neurosync-player/Sad/MySlate_168_iPhone_cal": "train",
    "neurosync-player/Sad/MySlate_169_iPhone_cal": "train",
}


def source_of(take_id: str) -> tuple[str, str]:
    folder = take_id.split("/")[0]
    src, lic = SOURCES.get(folder, ("unknown", "unknown"))
    if folder == "alexdjulin":
        src = f"{src}@{_ALEX_COMMITS.get(take_id.split('/')[-1], 'HEAD')}"
    return src, lic


def load_real_takes(data_root: Path | str, fps: float = 30.0) -> list[Take]:
    """Every CSV under `data_root/takes`, resampled to `fps`, with `meta["split"]` set (SPLIT)."""
    data_root = Path(data_root)
    takes = []
    for path in sorted((data_root / "takes").rglob("*.csv")):
        tid = str(path.relative_to(data_root / "takes").with_suffix(""))
        src, lic = source_of(tid)
        take = resample(read_livelink_csv(path, data_root, source=src, license=lic), fps)
        take.meta["split"] = SPLIT.get(tid, "train")
        if take.meta["clamped"]:
            log.info("%s: clamped %d weights to [0, 1]", tid, take.meta["clamped"])
        takes.append(take)
    return takes


def split_takes(takes: list[Take], split: str) -> list[Take]:
    return [t for t in takes if t.meta.get("split") == split]
