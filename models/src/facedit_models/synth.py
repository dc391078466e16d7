"""`synth-corpus`: write the generated training material to a directory, tagged by kind.

One `.npz` per take (weights (T, 52) in arkit.CHANNELS order, fps, kind, id) plus `index.json`
listing every take with its kind, seconds and generator. Calls the data-extension modules
(`speech.generate_corpus`, `facegood.load_takes`); nothing real is copied.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import data as D
from .rig import Rig

log = logging.getLogger(__name__)


def synth_corpus(out: Path, seconds: float, seed: int, data_root: str = "", facegood: bool = True,
                 fps: float = 30.0) -> Path:
    root = Path(data_root) if data_root else D.default_data_root()
    rig = Rig.load(root / "rig")
    train = D.split_takes(D.load_real_takes(root, fps), "train")
    takes: list[D.Take] = []
    if seconds > 0:
        from . import speech
        takes += speech.generate_corpus(seconds, seed, train, rig, fps=fps)
    if facegood:
        from . import facegood as fg
        takes += [D.resample(t, fps) for t in fg.load_takes(root, rig, fps=fps)]
    out.mkdir(parents=True, exist_ok=True)
    index = []
    for i, t in enumerate(tqdm(takes, desc="writing corpus")):
        name = f"{i:04d}_{t.kind}.npz"
        np.savez_compressed(out / name, weights=t.weights.astype(np.float32), fps=t.fps, kind=t.kind, id=t.id,
                            rotations=np.zeros((0, 9), np.float32) if t.rotations is None else t.rotations)
        index.append({"file": name, "id": t.id, "kind": t.kind, "seconds": round(t.seconds, 2), "fps": t.fps,
                      "source": t.source, "license": t.license})
    (out / "index.json").write_text(json.dumps({"seed": seed, "seconds_requested": seconds, "takes": index}, indent=1))
    log.info("wrote %d generated takes (%.0f s) to %s", len(takes), sum(t.seconds for t in takes), out)
    return out
