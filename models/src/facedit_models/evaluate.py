"""Evaluation on the REAL held-out test takes (paper 5.1 and 5.3, plus the issue's additions).

- Table 1: MSE per region for regressor only, full system (regressor -> autoencoder), Holden et
  al. baseline and the ridge floor, with the controls unchanged (computed from the ground truth).
- Fig. 8: mouth and eyelid closure TPR / FPR against the detection threshold. Closures are events
  (runs of frames with the gap below the threshold); a ground-truth event is a true positive when
  the output also closes within +-2 frames of it; an output event that meets no ground-truth event
  is a false positive (runs closer than 2 frames are merged into one event). As in the paper, TPR = TP / actual closures and FPR = FP / actual closures.
  The threshold is chosen on the *validation* takes (plus the real train takes when validation
  holds too few closures), never on the test takes, and then reported on the test takes.
- Fig. 9: robustness to exaggerated inputs (2x amplitude, spikes, held extremes, 30% salt and
  pepper): share of frames with any output outside [-0.05, 1.05], and jerk relative to natural data.
- HF retention: share of the inner-lip gap's spectral energy above 3 Hz kept by the output.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import torch

from . import data as D
from .arkit import CHANNEL_INDEX, CONTROLS, EYE_LOOK, REGION_CONTROLS, REGION_OUTPUTS
from .config import Config
from .export import closure_defaults, padded_run, runs_below, write_checksums
from .rig import Rig
from .train import data_root, lagged, load_models, region_arrays, take_controls

log = logging.getLogger(__name__)
SYSTEMS = ("ridge", "holden", "regressor", "full")
LABELS = {"ridge": "Ridge floor (±8 frames)", "holden": "Holden et al. [13]", "regressor": "Regressor only",
          "full": "Our system (regressor + AE)"}
THRESHOLDS = np.round(np.arange(0.02, 0.62, 0.02), 3)
OUT_OF_RANGE = 0.05  # tolerance around [0, 1] before a frame counts as out of range
CHOICE_RANGE = (0.1, 0.3)  # cm: where a closure threshold may be chosen


def predict(system: str, mods: dict, ridge: np.ndarray, stats: dict, x: np.ndarray, multiple: int) -> np.ndarray:
    """(n_in, T) raw inputs -> (n_out, T) weights for one system."""
    if system == "ridge":
        return (lagged(x, np.asarray(stats["mean"]), np.asarray(stats["std"])) @ ridge).T
    return padded_run(mods[system], x, multiple)


def face_with(take: D.Take, region: str, y: np.ndarray) -> np.ndarray:
    """(T, 52) ground-truth weights with the region's channels replaced by y (n_out, T)."""
    w = take.weights.astype(np.float64).copy()
    w[:, [CHANNEL_INDEX[n] for n in REGION_OUTPUTS[region]]] = y.T
    return w


def merged_runs(x: np.ndarray, thr: float, tol: int) -> list[tuple[int, int]]:
    """Runs below thr, merging runs separated by fewer than `tol` frames (one flickering closure
    is one event)."""
    out: list[list[int]] = []
    for s, e in runs_below(x, thr):
        if out and s - out[-1][1] < tol:
            out[-1][1] = e
        else:
            out.append([s, e])
    return [(s, e) for s, e in out]


def closure_events(gt: np.ndarray, pred: np.ndarray, thr: float, tol: int = 2) -> tuple[int, int, int]:
    """(actual closures, true positives, false positives) for one gap curve pair."""
    g, p = merged_runs(gt, thr, tol), merged_runs(pred, thr, tol)
    tp = sum(any(ps < ge + tol and pe > gs - tol for ps, pe in p) for gs, ge in g)
    fp = sum(not any(gs < pe + tol and ge > ps - tol for gs, ge in g) for ps, pe in p)
    return len(g), tp, fp


def rates(curves: list[tuple[np.ndarray, np.ndarray]], thr: float) -> tuple[float, float, int]:
    n = tp = fp = 0
    for gt, pred in curves:
        a, b, c = closure_events(gt, pred, thr)
        n, tp, fp = n + a, tp + b, fp + c
    return (tp / n if n else float("nan")), (fp / n if n else float("nan")), n


def hf_share(x: np.ndarray, fps: float, cutoff: float = 3.0) -> float:
    """Spectral energy above `cutoff` Hz (mean removed)."""
    f = np.fft.rfftfreq(len(x), 1 / fps)
    e = np.abs(np.fft.rfft(x - x.mean())) ** 2
    return float(e[f > cutoff].sum())


def jerk(y: np.ndarray) -> float:
    """Mean absolute third difference over channels and frames, (n_out, T)."""
    return float(np.abs(np.diff(y, n=3, axis=1)).mean())


def perturb(x: np.ndarray, kind: str, n_c: int, stats: dict, neutral: np.ndarray, rng, share: float = 0.3) -> np.ndarray:
    """The Fig. 9 inputs: unrealistic edits of the control rows (conditioning rows untouched)."""
    x = x.copy()
    c = x[:n_c]
    lo, hi = np.asarray(stats["min"][:n_c])[:, None], np.asarray(stats["max"][:n_c])[:, None]
    T = c.shape[1]
    if kind == "2x amplitude":
        c[:] = neutral[:, None] + 2.0 * (c - neutral[:, None])
    elif kind == "spikes":
        idx = rng.random(c.shape) < 0.05
        c[:] = np.where(idx, hi + (hi - lo) * 0.5, c)
    elif kind == "held extremes":
        for s in range(0, T, 90):
            c[:, s:s + 30] = np.where(rng.random((n_c, 1)) < 0.5, lo, hi)
    elif kind.startswith("salt & pepper"):  # "salt & pepper 30%" is the Fig. 9 row (share 0.3)
        hit = rng.random(c.shape) < share
        c[:] = np.where(hit, np.where(rng.random(c.shape) < 0.5, lo, hi), c)
    return x


PROBE_CANDIDATES = {
    "upper_face": {"brow controls only": (), "+ eyelid controls": ("eyelid_left", "eyelid_right"),
                   "+ eyeLook*": EYE_LOOK, "+ eyelid controls + eyeLook*": ("eyelid_left", "eyelid_right") + EYE_LOOK,
                   "+ mouth corner controls": ("lip_corner_left", "lip_corner_right"),
                   "+ inner-lip gap": ("lips_inner_vertical",)},
    "eyelids": {"lid controls only": None, "+ eyeLook*": EYE_LOOK},
}


def conditioning_probe(cfg: Config, rig: Rig, train: list[D.Take], val: list[D.Take]) -> dict:
    """Ridge (+-8 frames) MSE on the validation takes for candidate conditioning inputs: the
    measurement behind the choice of each region's extra inputs (test takes are not used)."""
    from dataclasses import replace
    from .train import fit_ridge, input_stats
    out = {}
    for region, cands in PROBE_CANDIDATES.items():
        out[region] = {}
        for name, extra in cands.items():
            m = replace(cfg.model, upper_face_extra=tuple(extra or ())) if region == "upper_face" else \
                replace(cfg.model, eyelids_gaze=extra is not None)
            c = Config(cfg.data, m, cfg.train)
            st = input_stats(train, rig, region, c)
            W = fit_ridge(train, rig, region, c, st)
            se = [((lagged(x, st["mean"], st["std"]) @ W).T - y) ** 2 for x, y in
                  (region_arrays(t, rig, region, c) for t in val)]
            out[region][name] = float(np.concatenate([e.ravel() for e in se]).mean())
    return out


NOTES = """## Notes

- Systems: the regressor is the U-Net of paper 4.2; the full system stacks the denoising U-Net
  autoencoder of 4.3 (trained with the regressor frozen except batch-norm statistics, on controls
  with salt-and-pepper noise, loss MSE + alpha * rig distance loss); Holden et al. is the one-layer
  conv autoencoder + two-layer regressor into its latent (5.1); the ridge floor regresses the
  weights on the controls over +-8 frames.
- Closure thresholds are chosen on the validation takes (never on test) within 0.1-0.3 cm, with the
  real train takes added to the pool when validation has fewer than 10 closures there; the
  speech test take (`neurosync-trainer/testset`) has almost no inner-lip gap below 0.2 cm, so the
  mouth-closure events come mostly from the emotion and range-of-motion takes, and there are few
  of them: read TPR/FPR with their closure counts.
- Out-of-range share counts frames where any output channel leaves [-0.05, 1.05]; jerk is the mean
  absolute third difference, divided by that of the ground-truth weights of the same takes.
- The corpus ablation trains the regressor only, for 25 epochs, one seed; more data also means
  more gradient steps per epoch, so read it as indicative. Its closure counts predate event merging.
  It was measured with the width-32 regressor, before the width-16 retrain (issue #6), and is
  repeated here as the evidence for the corpus choice, not as a figure of this bundle.
- What was tried for the missed targets, with numbers: `models/README.md`, "Status".
"""


def load_run(run: Path) -> tuple[dict, Config, Rig, list]:
    """A run directory's checkpoint and config, the rig and the real takes it was trained on."""
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    cfg = Config.from_dict(ckpt["config"])
    root = data_root(cfg)
    return ckpt, cfg, Rig.load(root / "rig"), D.load_real_takes(root, cfg.data.fps)


def evaluate(run: Path, bundle: Path | None = None, write: bool = True, ablation: Path | None = None) -> dict:
    ckpt, cfg, rig, real = load_run(run)
    test, val = D.split_takes(real, "test"), D.split_takes(real, "val")
    multiple = 2 ** cfg.model.depth
    neutral_c = rig.controls(np.zeros((1, 52)))[0]
    systems = [s for s in SYSTEMS if s != "holden" or cfg.train.holden]
    res: dict = {"test_takes": [t.id for t in test], "kind": "real", "table1": {}, "per_take": {}}
    preds: dict = {}  # (system, region, take id) -> (n_out, T)
    for region in cfg.train.regions:
        mods = load_models(ckpt, region)
        e = ckpt["regions"][region]
        ridge = np.asarray(e["ridge"])
        for take in test + val + D.split_takes(real, "train"):
            x, y = region_arrays(take, rig, region, cfg)
            for s in systems:
                preds[(s, region, take.id)] = predict(s, mods, ridge, e["stats"], x, multiple)
        row = {}
        for s in systems:
            se = np.concatenate([((preds[(s, region, t.id)] - region_arrays(t, rig, region, cfg)[1]) ** 2).ravel()
                                 for t in test])
            row[s] = float(se.mean())
            for t in test:
                y = region_arrays(t, rig, region, cfg)[1]
                res["per_take"].setdefault(t.id, {}).setdefault(region, {})[s] = float(
                    ((preds[(s, region, t.id)] - y) ** 2).mean())
        res["table1"][region] = row

    # --- Fig. 8: closure detection sweep --------------------------------------------------
    def curves(system: str, takes: list[D.Take], key: str):
        out = []
        region = "lower_face" if key == "mouth" else "eyelids"
        names = ["lips_inner_vertical"] if key == "mouth" else ["eyelid_left", "eyelid_right"]
        for t in takes:
            gt = take_controls(t, rig)
            pc = rig.controls(face_with(t, region, preds[(system, region, t.id)]))
            for n in names:
                k = CONTROLS.index(n)
                out.append((gt[:, k], pc[:, k]))
        return out

    fig8 = {}
    chosen = {}
    for key in ("mouth", "eyelid"):
        sweep = {}
        for s in systems:
            c_test = curves(s, test, key)
            sweep[s] = [dict(zip(("tpr", "fpr", "closures"), rates(c_test, thr))) for thr in THRESHOLDS]
        # threshold from the validation takes: the smallest one where the full system reaches
        # TPR >= 0.95 at FPR <= 0.2 with >= 10 closures; else the best TPR - FPR. The validation
        # takes have almost no inner-lip gap below 0.3 cm, so when they hold < 10 closures in the
        # range the real train takes join the pool (never the test takes).
        pool = val
        if max(rates(curves("full", val, key), t)[2] for t in THRESHOLDS if t <= CHOICE_RANGE[1]) < 10:
            pool = val + D.split_takes(real, "train")
        c_val = curves("full", pool, key)
        vr = [rates(c_val, thr) for thr in THRESHOLDS]
        # only thresholds a user would call "closed" on this rig (neutral gap 0.33 cm) qualify
        allowed = [i for i, t in enumerate(THRESHOLDS) if CHOICE_RANGE[0] <= t <= CHOICE_RANGE[1]]
        ok = [i for i in allowed if vr[i][2] >= 10 and vr[i][0] >= 0.95 and vr[i][1] <= 0.2]
        i = ok[0] if ok else max(allowed, key=lambda j: vr[j][0] - vr[j][1] if vr[j][2] >= 10 else -1)
        chosen[key] = float(THRESHOLDS[i])
        fig8[key] = {"thresholds_cm": THRESHOLDS.tolist(), "sweep": sweep, "chosen_threshold_cm": chosen[key],
                     "at_chosen": {s: sweep[s][i] for s in systems},
                     "selection_at_chosen": dict(zip(("tpr", "fpr", "closures"), vr[i])),
                     "selection_pool": "validation" if pool is val else "validation + real train takes"}
    res["fig8"] = fig8

    # --- closure preset targets: median apex of the real train-take closures below the 5th
    # percentile of the gap (export's rule), independent of the detection threshold
    train_real = D.split_takes(real, "train")
    defaults = closure_defaults(train_real, rig)
    # A preset target must be closed by the bundle's own definition, so strictly below the chosen
    # detection threshold: captured closures often stop short of contact, and their median apex
    # can sit above a threshold chosen for detection (eyelids: 0.137 cm apex vs 0.12 cm).
    targets = {k: min(defaults[f"{k}_closed_cm"], 0.5 * chosen[k]) for k in ("mouth", "eyelid")}

    # --- Fig. 9: robustness -------------------------------------------------------------------
    rng = np.random.default_rng(0)
    fig9: dict = {}
    for region in cfg.train.regions:
        mods = load_models(ckpt, region)
        e = ckpt["regions"][region]
        n_c = len(REGION_CONTROLS[region])
        neutral = np.asarray([neutral_c[CONTROLS.index(n)] for n in REGION_CONTROLS[region]])
        nat = np.mean([jerk(region_arrays(t, rig, region, cfg)[1]) for t in test])
        fig9[region] = {"natural_jerk": nat}
        for kind in ("none", "2x amplitude", "spikes", "held extremes", "salt & pepper 30%"):
            row = {}
            for s in ("regressor", "full"):
                oor, jr = [], []
                for t in test:
                    x, _ = region_arrays(t, rig, region, cfg)
                    xp = perturb(x, kind, n_c, e["stats"], neutral, np.random.default_rng(7))
                    y = padded_run(mods[s], xp, multiple)
                    oor.append(np.mean(((y < -OUT_OF_RANGE) | (y > 1 + OUT_OF_RANGE)).any(axis=0)))
                    jr.append(jerk(y) / nat)
                row[s] = {"out_of_range_frames": float(np.mean(oor)), "jerk_vs_natural": float(np.mean(jr))}
            fig9[region][kind] = row
    res["fig9"] = fig9

    # --- high-frequency retention of the inner-lip gap -----------------------------------------
    hf = {}
    for s in systems:
        kept, tot = 0.0, 0.0
        for t in test:
            gt = take_controls(t, rig)[:, 0]
            pc = rig.controls(face_with(t, "lower_face", preds[(s, "lower_face", t.id)]))[:, 0]
            kept += hf_share(pc, cfg.data.fps)
            tot += hf_share(gt, cfg.data.fps)
        hf[s] = kept / tot
    res["hf_retention"] = hf
    res["closure"] = {"mouth_threshold_cm": chosen["mouth"], "eyelid_threshold_cm": chosen["eyelid"],
                      "mouth_closed_cm": round(targets["mouth"], 4), "eyelid_closed_cm": round(targets["eyelid"], 4)}
    res["targets"] = targets_report(res)
    res["conditioning_probe"] = conditioning_probe(cfg, rig, train_real, val)
    if ablation is not None and ablation.exists():
        res["corpus_ablation"] = json.loads(ablation.read_text())
    print(format_tables(res, systems))
    if write and bundle is not None:
        write_bundle(bundle, res, preds, test, rig, cfg, systems)
    if write:
        (run / "evaluation.json").write_text(json.dumps(res, indent=1))
    return res


def targets_report(res: dict) -> dict:
    t1, f8, f9 = res["table1"], res["fig8"], res["fig9"]
    mouth = f8["mouth"]["at_chosen"]["full"]
    rob = {r: {k: v["full"]["out_of_range_frames"] <= v["regressor"]["out_of_range_frames"]
               and v["full"]["jerk_vs_natural"] <= v["regressor"]["jerk_vs_natural"]
               for k, v in f9[r].items() if k not in ("none", "natural_jerk")} for r in f9}
    return {
        "lower_face_mse<=0.008": {"value": t1["lower_face"]["full"], "met": t1["lower_face"]["full"] <= 0.008},
        "eyelids_mse<=0.0086": {"value": t1["eyelids"]["full"], "met": t1["eyelids"]["full"] <= 0.0086},
        "beats_ridge": {r: {"full": v["full"] < v["ridge"], "regressor": v["regressor"] < v["ridge"]}
                        for r, v in t1.items()},
        "mouth_tpr>=0.95_fpr<=0.2": {"tpr": mouth["tpr"], "fpr": mouth["fpr"],
                                     "met": mouth["tpr"] >= 0.95 and mouth["fpr"] <= 0.2},
        "ae_reduces_oor_and_jerk": rob,
    }


def targets_text(res: dict) -> str:
    """The issue's targets, met or missed and by how much, in words."""
    t1, tg = res["table1"], res["targets"]
    lines = []
    for region, target in (("lower_face", 0.008), ("eyelids", 0.0086)):
        v = t1[region]["full"]
        verdict = "met" if v <= target else f"MISSED by {v - target:.5f} ({(v / target - 1) * 100:.0f}% over)"
        lines.append(f"- full-system MSE {region}: {v:.5f} vs target <= {target} — {verdict}.")
    for region, v in t1.items():
        for s in ("full", "regressor"):
            d = v[s] - v["ridge"]
            lines.append(f"- {region} {s} vs ridge floor: {v[s]:.5f} vs {v['ridge']:.5f} — "
                         + ("beats it" if d < 0 else f"does NOT beat it (+{d:.5f})") + ".")
    m = tg["mouth_tpr>=0.95_fpr<=0.2"]
    thr = res["fig8"]["mouth"]["chosen_threshold_cm"]
    lines.append(f"- mouth closure at {thr} cm: TPR {m['tpr']:.3f} (target >= 0.95), FPR {m['fpr']:.3f} "
                 f"(target <= 0.2) — " + ("met" if m["met"] else "MISSED") + ".")
    for region, rows in tg["ae_reduces_oor_and_jerk"].items():
        ok = [k for k, v in rows.items() if v]
        bad = [k for k, v in rows.items() if not v]
        lines.append(f"- autoencoder on exaggerated input, {region}: reduces out-of-range frames and jerk for "
                     f"{', '.join(ok) or 'none'}" + (f"; not for {', '.join(bad)}" if bad else "") + ".")
    return "\n".join(lines)


def format_tables(res: dict, systems) -> str:
    regions = list(res["table1"])
    lines = ["Table 1 - MSE on the real test takes (" + ", ".join(res["test_takes"]) + ")", "",
             "| system | " + " | ".join(f"MSE ({r})" for r in regions) + " |",
             "|---|" + "---|" * len(regions)]
    for s in systems:
        lines.append(f"| {LABELS[s]} | " + " | ".join(f"{res['table1'][r][s]:.5f}" for r in regions) + " |")
    lines += ["", "Per test take (full system / ridge):", ""]
    for tid, rr in res["per_take"].items():
        lines.append(f"- {tid}: " + ", ".join(f"{r} {v['full']:.5f} / {v['ridge']:.5f}" for r, v in rr.items()))
    for key in ("mouth", "eyelid"):
        f = res["fig8"][key]
        lines += ["", f"Fig. 8 - {key} closures at the chosen threshold {f['chosen_threshold_cm']} cm "
                  f"(chosen on {f.get('selection_pool', 'validation')}): " + ", ".join(
                      f"{LABELS[s]} TPR {v['tpr']:.3f} FPR {v['fpr']:.3f}" for s, v in f["at_chosen"].items())
                  + f" ({f['at_chosen']['full']['closures']} closures)"]
    lines += ["", "Fig. 9 - robustness (share of frames out of [-0.05, 1.05] / jerk vs natural), regressor -> full:", ""]
    for r, rows in res["fig9"].items():
        for kind, v in rows.items():
            if kind == "natural_jerk":
                continue
            a, b = v["regressor"], v["full"]
            lines.append(f"- {r}, {kind}: out-of-range {a['out_of_range_frames']:.3f} -> {b['out_of_range_frames']:.3f}; "
                         f"jerk {a['jerk_vs_natural']:.2f} -> {b['jerk_vs_natural']:.2f}")
    lines += ["", "HF retention (inner-lip gap energy above 3 Hz kept): " +
              ", ".join(f"{LABELS[s]} {v:.3f}" for s, v in res["hf_retention"].items())]
    if "corpus_ablation" in res:
        from .ablation import format_ablation
        lines += ["", "Corpus ablation (regressor only, shorter training, real test takes):", "",
                  format_ablation(res["corpus_ablation"])]
    if "conditioning_probe" in res:
        lines += ["", "Conditioning probe (ridge, validation takes, MSE):"]
        for r, rows in res["conditioning_probe"].items():
            lines.append(f"- {r}: " + ", ".join(f"{k} {v:.5f}" for k, v in rows.items()))
    return "\n".join(lines)


def write_bundle(bundle: Path, res: dict, preds: dict, test: list[D.Take], rig: Rig, cfg: Config, systems) -> None:
    """Plots, EVALUATION.md, bundle.json `evaluation` and `closure`, SHA256SUMS."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = bundle / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key in zip(axes, ("mouth", "eyelid")):
        f = res["fig8"][key]
        for s in systems:
            ax.plot(f["thresholds_cm"], [v["tpr"] for v in f["sweep"][s]], label=f"TPR {LABELS[s]}")
            ax.plot(f["thresholds_cm"], [v["fpr"] for v in f["sweep"][s]], "--", label=f"FPR {LABELS[s]}")
        ax.axvline(f["chosen_threshold_cm"], color="k", lw=0.5)
        ax.set_title(f"{key} closures (real test takes)")
        ax.set_xlabel("detection threshold (cm)")
        ax.set_ylim(0, 1.5)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(plots / "fig8_closure_tpr_fpr.png", dpi=110)
    plt.close(fig)

    speech = next((t for t in test if "testset" in t.id), test[0])
    fig, ax = plt.subplots(figsize=(11, 3.5))
    gt = take_controls(speech, rig)[:, 0]
    ax.plot(gt, "k", lw=1.5, label="ground truth")
    for s in systems:
        pc = rig.controls(face_with(speech, "lower_face", preds[(s, "lower_face", speech.id)]))[:, 0]
        ax.plot(pc, lw=0.9, label=LABELS[s])
    ax.set_title(f"inner-lip gap, {speech.id} (paper Fig. 6)")
    ax.set_xlabel(f"frame ({cfg.data.fps:g} fps)")
    ax.set_ylabel("cm")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(plots / "fig6_inner_lip_curves.png", dpi=110)
    plt.close(fig)

    f9 = res["fig9"]
    kinds = [k for k in f9["lower_face"] if k not in ("natural_jerk",)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
    xs = np.arange(len(kinds))
    for ax, metric in zip(axes, ("out_of_range_frames", "jerk_vs_natural")):
        for j, s in enumerate(("regressor", "full")):
            ax.bar(xs + 0.4 * j, [f9["lower_face"][k][s][metric] for k in kinds], 0.4, label=LABELS[s])
        ax.set_xticks(xs + 0.2, kinds, fontsize=7)
        ax.set_title(f"lower face: {metric}")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(plots / "fig9_robustness.png", dpi=110)
    plt.close(fig)

    md = ["# Evaluation of the default bundle", "",
          "All figures are on the REAL held-out test takes only (no generated or mapped material):",
          ", ".join(f"`{t}`" for t in res["test_takes"]) + ". Produced by `python -m facedit_models evaluate`.", "",
          "```", format_tables(res, systems), "```", "",
          "Definitions: see the docstring of `facedit_models/evaluate.py`. Closure events use a +-2 frame",
          "tolerance; FPR is false-positive closures over actual closures, as in the paper.", "",
          "## Targets", "", targets_text(res), "", NOTES, "",
          "![Fig. 8](plots/fig8_closure_tpr_fpr.png)", "", "![Fig. 6](plots/fig6_inner_lip_curves.png)", "",
          "![Fig. 9](plots/fig9_robustness.png)", ""]
    (bundle / "EVALUATION.md").write_text("\n".join(md))

    b = json.loads((bundle / "bundle.json").read_text())
    b["evaluation"] = {k: v for k, v in res.items() if k != "fig8"}
    b["evaluation"]["fig8"] = {k: {kk: vv for kk, vv in v.items() if kk != "sweep"} for k, v in res["fig8"].items()}
    b["closure"] = dict(res["closure"])
    b["training"]["closure_fit"] = ("evaluate: thresholds from the Fig. 8 sweep (0.1-0.3 cm) on "
                                    f"{res['fig8']['mouth']['selection_pool']} (mouth), "
                                    f"{res['fig8']['eyelid']['selection_pool']} (eyelids); targets = median apex "
                                    "of real train-take closures below the 5th percentile of the gap")
    (bundle / "bundle.json").write_text(json.dumps(b, indent=1))
    write_checksums(bundle)


def validation_report(run: Path, noise: float = 0.1) -> dict:
    """Figures on the validation takes (and, for closures, the real train takes) only, for choosing
    between runs or autoencoder variants without looking at the test takes.

    Per region: MSE of the regressor and the full system on clean controls and on controls with
    salt-and-pepper noise (each control sample replaced by its train min or max with
    probability `noise`, fixed seed); mouth / eyelid closure TPR and FPR at 0.2
    and 0.3 cm on the validation + real train takes.
    """
    ckpt, cfg, rig, real = load_run(run)
    val, train_real = D.split_takes(real, "val"), D.split_takes(real, "train")
    multiple = 2 ** cfg.model.depth
    out: dict = {"run": str(run), "val_takes": [t.id for t in val], "regions": {}}
    preds: dict = {}
    for region in cfg.train.regions:
        mods = load_models(ckpt, region)
        e = ckpt["regions"][region]
        n_c = len(REGION_CONTROLS[region])
        row: dict = {}
        for s in ("regressor", "full"):
            clean, noisy = [], []
            for i, t in enumerate(val):
                x, y = region_arrays(t, rig, region, cfg)
                clean.append(((padded_run(mods[s], x, multiple) - y) ** 2).ravel())
                xn = perturb(x, "salt & pepper", n_c, e["stats"], None, np.random.default_rng(1000 + i), share=noise)
                noisy.append(((padded_run(mods[s], xn, multiple) - y) ** 2).ravel())
            row[s] = {"clean": float(np.concatenate(clean).mean()), "noisy": float(np.concatenate(noisy).mean())}
        out["regions"][region] = row
        if region in ("lower_face", "eyelids"):
            for t in val + train_real:
                x, _ = region_arrays(t, rig, region, cfg)
                for s in ("regressor", "full"):
                    preds[(s, region, t.id)] = padded_run(mods[s], x, multiple)
    closures: dict = {}
    for key, region, names in (("mouth", "lower_face", ["lips_inner_vertical"]),
                               ("eyelid", "eyelids", ["eyelid_left", "eyelid_right"])):
        if region not in cfg.train.regions:
            continue
        closures[key] = {}
        for s in ("regressor", "full"):
            c = []
            for t in val + train_real:
                gt = take_controls(t, rig)
                pc = rig.controls(face_with(t, region, preds[(s, region, t.id)]))
                c += [(gt[:, CONTROLS.index(n)], pc[:, CONTROLS.index(n)]) for n in names]
            closures[key][s] = {f"{thr} cm": dict(zip(("tpr", "fpr", "closures"), rates(c, thr))) for thr in (0.2, 0.3)}
    out["closures_val_and_train"] = closures
    return out
