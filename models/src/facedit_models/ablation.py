"""Corpus-extension ablation: each switch (mirror, warp, procedural speech, FACEGOOD) on its own,
measured on the REAL test takes with a shorter regressor-only training (lower face and eyelids).

`python -m facedit_models ablate` prints a table and writes ablation.json in the run directory.
"""

from __future__ import annotations

import copy
import json
import logging
import time
from pathlib import Path

import numpy as np
import torch

from . import data as D
from .arkit import CONTROLS
from .config import Config
from .evaluate import closure_events
from .export import padded_run
from .rig import Rig
from .train import build_corpus, data_root, input_stats, region_arrays, train_regressor, windows, take_controls

log = logging.getLogger(__name__)
VARIANTS = {
    "real only": {},
    "+ mirror": {"mirror": True},
    "+ warp": {"warp": True},
    "+ procedural speech": {"procedural_seconds": 600.0},
    "+ facegood": {"facegood": True},
    "all": {"mirror": True, "warp": True, "procedural_seconds": 600.0, "facegood": True},
}


def ablate(cfg: Config, out: Path, epochs: int = 60, variants: list[str] | None = None,
           regions: tuple[str, ...] = ("lower_face", "eyelids")) -> dict:
    torch.set_num_threads(cfg.train.threads)
    root = data_root(cfg)
    rig = Rig.load(root / "rig")
    real = D.load_real_takes(root, cfg.data.fps)
    test, val = D.split_takes(real, "test"), D.split_takes(real, "val")
    train_real = D.split_takes(real, "train")
    res = {}
    for name in variants or list(VARIANTS):
        c = copy.deepcopy(cfg)
        # every variant starts from the real takes alone, whatever the configured defaults switch on
        c.data.mirror, c.data.warp, c.data.procedural_seconds, c.data.facegood = False, False, 0.0, False
        for k, v in VARIANTS[name].items():
            setattr(c.data, k, v)
        t0 = time.time()
        try:
            corpus, gen = build_corpus(c, rig, real)
        except Exception as err:  # a data-extension module missing or failing: report, go on
            log.warning("%s: corpus failed: %s", name, err)
            res[name] = {"error": str(err)}
            continue
        row = {"generated": gen}
        for region in regions:
            torch.manual_seed(c.train.seed)
            stats = input_stats(train_real, rig, region, c)
            reg, _ = train_regressor(region, windows(corpus, rig, region, c), windows(val, rig, region, c), stats, c,
                                     epochs=epochs, rig=rig)
            for t in test:
                x, y = region_arrays(t, rig, region, c)
                p = padded_run(reg, x, 2 ** c.model.depth)
                row.setdefault(region, {})[t.id] = float(((p - y) ** 2).mean())
                if region == "lower_face":
                    w = t.weights.astype(np.float64).copy()
                    from .arkit import CHANNEL_INDEX, REGION_OUTPUTS
                    w[:, [CHANNEL_INDEX[n] for n in REGION_OUTPUTS[region]]] = p.T
                    gt = take_controls(t, rig)[:, 0]
                    pc = rig.controls(w)[:, 0]
                    n, tp, fp = closure_events(gt, pc, 0.2)
                    row.setdefault("mouth_closure@0.2cm", {})[t.id] = {"closures": n, "tp": tp, "fp": fp}
            row[f"{region}_mean"] = float(np.mean(list(row[region].values())))
        row["seconds"] = round(time.time() - t0, 1)
        res[name] = row
        log.info("%s: %s", name, {k: v for k, v in row.items() if k.endswith("_mean")})
        out.mkdir(parents=True, exist_ok=True)
        (out / "ablation.json").write_text(json.dumps(res, indent=1))
    print(format_ablation(res))
    return res


def format_ablation(res: dict) -> str:
    lines = ["| corpus | lower face MSE (mean over test takes) | speech take | eyelids MSE | generated s |",
             "|---|---|---|---|---|"]
    for name, r in res.items():
        if "error" in r:
            lines.append(f"| {name} | failed: {r['error'][:60]} | | | |")
            continue
        sp = r.get("lower_face", {}).get("neurosync-trainer/testset", float("nan"))
        g = sum(x["seconds"] for x in r["generated"])
        lines.append(f"| {name} | {r.get('lower_face_mean', float('nan')):.5f} | {sp:.5f} | {r.get('eyelids_mean', float('nan')):.5f} | {g:.0f} |")
    return "\n".join(lines)
