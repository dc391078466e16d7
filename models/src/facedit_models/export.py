"""Export: a trained run directory -> a model bundle directory (BUNDLE.md is the contract).

Per region: `<region>.onnx` (regressor -> autoencoder fused, normalisation in the graph) and
`<region>.regressor.onnx`; then bundle.json, test_vectors.json, MODEL_CARD.md and SHA256SUMS.
Batch-norm layers are exported in eval mode as a constant per-channel scale and shift (Mul, Add):
a BN placed *before* a zero-padded conv cannot be folded into that conv exactly at the edges.
"""

from __future__ import annotations

import copy
import datetime as dt
import hashlib
import json
import logging
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from . import data as D
from .arkit import CHANNELS, CONTROL_PAIRS, CONTROLS, PASS_THROUGH, REGION_CONTROLS, REGION_OUTPUTS, ROTATIONS
from .config import Config
from .rig import Rig
from .train import data_root, load_models, region_arrays, region_blocks, take_controls

log = logging.getLogger(__name__)
OPSET = 17
DESCRIPTIONS = {
    "lips_inner_vertical": "inner upper-lip centre to inner lower-lip centre",
    "lips_inner_horizontal": "inner mouth corner to inner mouth corner",
    "lip_corner_left": "upper-lip centre to the left mouth corner",
    "lip_corner_right": "upper-lip centre to the right mouth corner",
    "upper_lip_protrusion": "top of the nose bridge to the upper-lip centre",
    "lower_lip_protrusion": "chin to the lower-lip centre",
    "eyelid_left": "left upper to lower eyelid (mean of two pairs)",
    "eyelid_right": "right upper to lower eyelid (mean of two pairs)",
    "brow_inner_left": "left inner brow to the left eye's inner corner",
    "brow_outer_left": "left outer brow to the left eye's outer corner",
    "brow_inner_right": "right inner brow to the right eye's inner corner",
    "brow_outer_right": "right outer brow to the right eye's outer corner",
}


class Affine(nn.Module):
    """Eval-mode batch-norm as x * scale + shift with constant (1, C, 1) tensors."""

    def __init__(self, bn: nn.BatchNorm1d):
        super().__init__()
        scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
        shift = bn.bias.detach() - bn.running_mean * scale
        self.register_buffer("scale", scale.view(1, -1, 1).clone())
        self.register_buffer("shift", shift.view(1, -1, 1).clone())

    def forward(self, x):
        return x * self.scale + self.shift


def freeze_bn(module: nn.Module) -> nn.Module:
    """A copy of `module` in eval mode with every BatchNorm1d replaced by its Affine."""
    m = copy.deepcopy(module).eval()
    for name, child in list(m.named_modules()):
        for attr, sub in list(child.named_children()):
            if isinstance(sub, nn.BatchNorm1d):
                setattr(child, attr, Affine(sub))
    for p in m.parameters():
        p.requires_grad_(False)
    return m


def export_onnx(module: nn.Module, n_in: int, path: Path, frames: int = 64) -> None:
    """ONNX with input `input` (1, n_in, frames) and output `output`, frame axis `frames`."""
    m = freeze_bn(module)
    x = torch.zeros(1, n_in, frames)
    with warnings.catch_warnings():  # the TorchScript exporter is deprecated but gives dim_param names
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(m, (x,), str(path), input_names=["input"], output_names=["output"],
                          dynamic_axes={"input": {2: "frames"}, "output": {2: "frames"}},
                          opset_version=OPSET, dynamo=False, do_constant_folding=True)
    import onnx
    onnx.checker.check_model(onnx.load(str(path)))


def receptive_field(module: nn.Module, n_in: int, multiple: int, frames: int = 512) -> int:
    """Frames each side an output frame depends on, measured by perturbing single input frames
    at every phase of the pooling grid (the largest reach is returned)."""
    m = freeze_bn(module).double()
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1, n_in, frames, generator=g, dtype=torch.float64)
    with torch.no_grad():
        base = m(x)
        reach = 0
        for t0 in range(frames // 2, frames // 2 + multiple):
            xp = x.clone()
            xp[:, :, t0] += 1.0
            diff = (m(xp) - base).abs().amax(dim=1)[0]
            hit = torch.nonzero(diff > 1e-12).flatten()
            if hit.numel():
                reach = max(reach, int((hit - t0).abs().max()))
    return reach


def padded_run(module: nn.Module, x: np.ndarray, multiple: int) -> np.ndarray:
    """(n_in, T) -> (n_out, T): edge-pad T to a multiple, run in eval mode, crop."""
    T = x.shape[1]
    pad = (-T) % multiple
    xp = np.pad(x, ((0, 0), (0, pad)), mode="edge") if pad else x
    with torch.no_grad():
        y = module(torch.from_numpy(np.ascontiguousarray(xp, dtype=np.float32))[None])[0].numpy()
    return y[:, :T]


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_checksums(out: Path) -> None:
    """SHA256SUMS over every other file in the bundle (recursively), sorted."""
    files = sorted(p for p in out.rglob("*") if p.is_file() and p.name != "SHA256SUMS")
    lines = [f"{sha256(p)}  {p.relative_to(out).as_posix()}" for p in files]
    (out / "SHA256SUMS").write_text("\n".join(lines) + "\n")


# ----------------------------------------------------------------------------------------------
# closure statistics from real takes
# ----------------------------------------------------------------------------------------------


def runs_below(x: np.ndarray, thr: float) -> list[tuple[int, int]]:
    """[start, end) runs where x < thr."""
    b = np.concatenate([[False], x < thr, [False]])
    d = np.diff(b.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def closure_defaults(takes: list[D.Take], rig: Rig) -> dict:
    """Thresholds and preset targets from the real train takes (refined later by `evaluate`).

    threshold = 5th percentile of the gap; target = median apex (minimum) of the closures below it.
    """
    c = np.concatenate([take_controls(t, rig) for t in takes])
    out = {}
    for key, names in (("mouth", ["lips_inner_vertical"]), ("eyelid", ["eyelid_left", "eyelid_right"])):
        x = c[:, [CONTROLS.index(n) for n in names]]
        thr = float(np.percentile(x, 5))
        apex = [x[s:e, k].min() for k in range(x.shape[1]) for s, e in runs_below(x[:, k], thr)]
        out[f"{key}_threshold_cm"] = round(thr, 4)
        out[f"{key}_closed_cm"] = round(float(np.median(apex)) if apex else thr / 2, 4)
    return out


def blink_duration(takes: list[D.Take], rig: Rig, fps: float) -> tuple[int, str]:
    """Typical blink length in frames: the speech module's fit when present, else the median
    length of runs with eyeBlinkLeft > 0.5 on the real takes."""
    try:
        from . import speech
        return int(round(speech.fit_blink_stats(takes).duration_frames)), "speech.fit_blink_stats"
    except Exception as err:  # the speech module is optional (developed alongside)
        log.warning("speech.fit_blink_stats unavailable (%s); using the fallback fit", err)
    lens = []
    for t in takes:
        w = t.weights[:, CHANNELS.index("eyeBlinkLeft")]
        lens += [e - s for s, e in runs_below(-w, -0.5) if e - s <= fps]  # runs above 0.5
    return int(round(np.median(lens))) if lens else 7, "median eyeBlinkLeft>0.5 run"


# ----------------------------------------------------------------------------------------------
# the bundle
# ----------------------------------------------------------------------------------------------


def control_table(rig: Rig, train_real: list[D.Take]) -> list[dict]:
    c = np.concatenate([take_controls(t, rig) for t in train_real])
    neutral = rig.controls(np.zeros((1, len(CHANNELS))))[0]
    region_of = {n: r for r, ns in REGION_CONTROLS.items() for n in ns}
    return [{
        "id": name, "unit": "cm", "pairs": [list(p) for p in CONTROL_PAIRS[name]], "region": region_of[name],
        "neutral": round(float(neutral[k]), 5),
        "typical_range": [round(float(np.percentile(c[:, k], 1)), 4), round(float(np.percentile(c[:, k], 99)), 4)],
        "description": DESCRIPTIONS[name],
    } for k, name in enumerate(CONTROLS)]


def take_record(t: D.Take) -> dict:
    return {"id": t.id, "path": t.path, "kind": t.kind, "split": t.meta.get("split", "train"),
            "seconds": round(t.seconds, 2), "fps": t.meta.get("source_fps", t.fps), "license": t.license,
            "source": t.source, "clamped": int(t.meta.get("clamped", 0))}


def test_vectors(rig: Rig, regions: dict, test_takes: list[D.Take], cfg: Config, multiple: int) -> dict:
    rng = np.random.default_rng(0)
    weights = [np.zeros(len(CHANNELS))]
    for combo in (["jawOpen"], ["eyeBlinkLeft"], ["jawOpen", "mouthClose"], ["mouthSmileLeft", "browInnerUp"]):
        w = np.zeros(len(CHANNELS))
        w[[CHANNELS.index(n) for n in combo]] = 1.0
        weights.append(w)
    weights += [rng.uniform(0, 1, len(CHANNELS)) * (rng.uniform(0, 1, len(CHANNELS)) < 0.3) for _ in range(5)]
    controls = [{"weights": [float(v) for v in w], "controls": [float(v) for v in rig.controls(w[None])[0]]}
                for w in weights]
    out = []
    take = max(test_takes, key=lambda t: t.frames)
    for name, mods in regions.items():
        for T, start in ((8, 48), (64, 96), (208, 400)):
            x, _ = region_arrays(take, rig, name, cfg)
            x = x[:, start:start + T]
            y = padded_run(mods["full"], x, multiple)
            out.append({"region": name, "input": x.astype(float).tolist(), "output": y.astype(float).tolist()})
    return {"controls": controls, "regions": out}


def export(run: Path, out: Path, name: str = "facedit-default") -> Path:
    """Write the bundle for the run directory `run` into `out` (replacing its networks and json)."""
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    cfg = Config.from_dict(ckpt["config"])
    out.mkdir(parents=True, exist_ok=True)
    root = data_root(cfg)
    rig = Rig.load(root / "rig")
    real = D.load_real_takes(root, cfg.data.fps)
    train_real = D.split_takes(real, "train")
    multiple = 2 ** cfg.model.depth
    regions, rf, params = {}, 0, {}
    entries, norm = [], {"in_graph": True}
    for region in cfg.train.regions:
        mods = load_models(ckpt, region)
        regions[region] = mods
        e = ckpt["regions"][region]
        n_in = len(e["inputs"])
        export_onnx(mods["full"], n_in, out / f"{region}.onnx")
        export_onnx(mods["regressor"], n_in, out / f"{region}.regressor.onnx")
        region_rf = receptive_field(mods["full"], n_in, multiple)
        rf = max(rf, region_rf)
        n_reg = sum(p.numel() for p in mods["regressor"].parameters())
        n_ae = sum(p.numel() for p in mods["full"].autoencoder.parameters())
        params[region] = {"regressor": n_reg, "autoencoder": n_ae, "total": n_reg + n_ae}
        entries.append({"name": region, "file": f"{region}.onnx", "regressor_file": f"{region}.regressor.onnx",
                        "sha256": sha256(out / f"{region}.onnx"), "inputs": e["inputs"], "outputs": e["outputs"],
                        "input_name": "input", "output_name": "output",
                        "blocks": region_blocks(ckpt, region), "receptive_field": region_rf})
        norm[region] = {"mean": [float(v) for v in e["stats"]["mean"]], "std": [float(v) for v in e["stats"]["std"]]}
        log.info("exported %s (%d -> %d)", region, n_in, len(e["outputs"]))
    old = json.loads((out / "bundle.json").read_text()) if (out / "bundle.json").exists() else {}
    blink, blink_src = blink_duration(train_real, rig, cfg.data.fps)
    closure = closure_defaults(train_real, rig)
    bundle = {
        "format_version": 1,
        "name": name,
        "created": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "fps": cfg.data.fps,
        "window": cfg.data.window,
        "padding_multiple": multiple,
        "receptive_field": rf,
        "channels": list(CHANNELS),
        "rotations": list(ROTATIONS),
        "pass_through": list(PASS_THROUGH),
        "controls": control_table(rig, train_real),
        "closure": closure,
        "blink": {"duration_frames": blink},
        "geometry": rig.to_bundle(),
        "regions": entries,
        "normalisation": norm,
        "training": {**ckpt["training"], "config": ckpt["config"], "parameters": params, "blink_fit": blink_src,
                     "closure_fit": "export: 5th percentile / median apex on the real train takes",
                     "takes": [take_record(t) for t in real]},
        "evaluation": {},
    }
    (out / "bundle.json").write_text(json.dumps(bundle, indent=1))
    tv = test_vectors(rig, regions, D.split_takes(real, "test"), cfg, multiple)
    (out / "test_vectors.json").write_text(json.dumps(tv))
    write_model_card(out, bundle)
    write_checksums(out)
    log.info("bundle written to %s (receptive field %d)", out, rf)
    return out


def write_model_card(out: Path, b: dict) -> None:
    t = b["training"]
    real = [x for x in t["takes"]]
    by_split = {s: [x["id"] for x in real if x["split"] == s] for s in ("train", "val", "test")}
    lic = sorted({(x["id"].split("/")[0], x["license"], x["source"].split("@")[0]) for x in real})
    lines = [
        f"# Model card: {b['name']}", "",
        "Per-region networks that map facial control curves (centimetres on the ARKit reference rig) to",
        "ARKit blendshape weights, after Berson et al., *A Robust Interactive Facial Animation Editing",
        "System* (MIG 2019): a 1-D U-Net regressor followed by a denoising U-Net autoencoder, per region.", "",
        "## Intended use", "",
        "Editing existing ARKit (Live Link Face) animation through the twelve controls of `bundle.json`,",
        "in the facedit service. Not for identity, emotion or speech recognition.", "",
        "## Networks", "",
        f"- frame rate {b['fps']} fps, training window {b['window']} frames, padding multiple {b['padding_multiple']},",
        f"  receptive field up to {b['receptive_field']} frames each side (measured by perturbation, per region below).",
    ]
    m = t.get("config", {}).get("model", {})
    if m:
        lines.append(f"- U-Net depth {m['depth']}, {m['blocks']} blocks per level unless a region says otherwise, "
                     f"width {m['width']} (regressor) / {m['ae_width']} (autoencoder) channels at the top level, "
                     "doubled per level down.")
    for r in b["regions"]:
        n = t.get("parameters", {}).get(r["name"])
        size = (f"; {n['total']:,} parameters (regressor {n['regressor']:,} + autoencoder {n['autoencoder']:,})"
                if n else "")
        shape = (f"; {r['blocks']} block{'s' if r['blocks'] != 1 else ''} per level, receptive field "
                 f"{r['receptive_field']} frames" if "blocks" in r else "")
        lines.append(f"- `{r['name']}`: inputs {', '.join(r['inputs'])} -> {len(r['outputs'])} channels{size}{shape}.")
    lines += ["", "## Training", "",
              f"- device: {t['device']}; wall time {t['seconds']} s; seed {t['seed']}.",
              f"- generated material: {json.dumps(t.get('generated', []))} (tagged by kind; never in val/test).",
              f"- overrides after the main run: {json.dumps(t.get('overrides', []))}.",
              "- reproduce: `python -m facedit_models train --run-dir runs/default` then, for each override,",
              "  `python -m facedit_models retrain-ae --run runs/default --region R --alpha A --noise N`",
              "  (plus `--freeze-reg-bn true` where the override says `freeze_reg_bn`, `--epochs E` where it",
              "  gives `epochs`); a `networks_from` override is a donor run trained the same way with its own",
              "  `--blocks` and its own overrides (`donor_overrides`), taken with",
              "  `python -m facedit_models graft --run runs/default --donor D --regions R... --out RUN`;",
              "  then `export` and `evaluate`.",
              "- split by take (fixed list in `facedit_models.data.SPLIT`):"]
    for s, ids in by_split.items():
        lines.append(f"  - {s}: {', '.join(ids)}")
    lines += ["", "## Data sources and licenses", "",
              "- ARKit reference rig: yunik1004/SAiD@bb7b180 (Apache-2.0); only landmark rows are shipped."]
    for folder, license, src in lic:
        lines.append(f"- `{folder}` takes: {src} ({license}).")
    if any(g.get("kind") == D.FACEGOOD for g in t.get("generated", [])):
        from .facegood import LICENSE as FG_LICENSE, SOURCE as FG_SOURCE
        lines.append(f"- FACEGOOD speech (another rig, mapped onto ARKit names by `facegood.py`; train split only, "
                     f"reported as its own kind): {FG_SOURCE} ({FG_LICENSE}).")
    lines += ["- Real takes are read from the data root at training time; no data file is in the bundle.", "",
              "## Evaluation", "", "See `EVALUATION.md` (real held-out test takes only) and `bundle.json` `evaluation`.",
              "", "## Limitations", "",
              "- ~14.6 minutes of real capture from about four performers, only ~20 s continuous speech;",
              "  the paper trained on ~85 minutes. Expect weaker generalisation to unseen speakers and styles.",
              "- Generated / mapped material (see `generated` above) only ever enters the train split; FACEGOOD",
              "  speech is Mandarin from another rig, its eyes and brows constant, so it teaches lower-face timing only.",
              "- Controls are distances on one fixed rig; other characters are driven only through their ARKit weights.",
              "- Targets met and missed, with numbers: `EVALUATION.md` (Targets); what was tried and what is left:",
              "  `models/README.md` (Status).", ""]
    (out / "MODEL_CARD.md").write_text("\n".join(lines))
