"""Training: corpus assembly, per-region regressor, autoencoder, Holden baseline and ridge floor.

`train(cfg)` writes a run directory (config.json, train.log, checkpoint.pt, metrics.json) that
`export` turns into a bundle. Real and generated takes are kept apart: generated material only
ever enters the *train* split; validation and test are real takes.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
from tqdm import tqdm

from . import data as D
from .arkit import CHANNEL_INDEX, CONTROLS, REGION_CONTROLS, REGION_OUTPUTS
from .config import Config, region_inputs
from .model import AutoEncoder, HoldenAE, HoldenRegressor, Regressor, Stacked, l2_penalty
from .rig import Rig, TorchRig

log = logging.getLogger(__name__)
MODELS_DIR = Path(__file__).resolve().parents[2]  # models/


# ----------------------------------------------------------------------------------------------
# corpus
# ----------------------------------------------------------------------------------------------


def data_root(cfg: Config) -> Path:
    return Path(cfg.data.data_root) if cfg.data.data_root else D.default_data_root()


def take_controls(take: D.Take, rig: Rig) -> np.ndarray:
    """(T, 12) control curves in cm, cached on the take (keyed by its weights array, because
    derived takes such as mirrors copy their parent's meta)."""
    cached = take.meta.get("_controls")
    if cached is None or cached[0] is not take.weights:
        take.meta["_controls"] = (take.weights, rig.controls(take.weights).astype(np.float32))
    return take.meta["_controls"][1]


def region_arrays(take: D.Take, rig: Rig, region: str, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """(n_in, T) raw inputs and (n_out, T) target weights of one take for one region."""
    c = take_controls(take, rig)
    cols = []
    for name in region_inputs(region, cfg.model):
        cols.append(c[:, CONTROLS.index(name)] if name in CONTROLS else take.weights[:, CHANNEL_INDEX[name]])
    x = np.stack(cols, axis=0).astype(np.float32)
    y = take.weights[:, [CHANNEL_INDEX[n] for n in REGION_OUTPUTS[region]]].T.astype(np.float32)
    return x, y


def build_corpus(cfg: Config, rig: Rig, real: list[D.Take]) -> tuple[list[D.Take], list[dict]]:
    """Train-split real takes plus the switched-on generated material; returns (takes, report)."""
    train = D.split_takes(real, "train")
    out = list(train)
    report: list[dict] = []
    if cfg.data.mirror:
        from . import augment
        m = [augment.mirror(t) for t in train]
        out += m
        report.append({"kind": D.MIRRORED, "seconds": round(sum(t.seconds for t in m), 1), "seed": None})
    if cfg.data.warp:
        from . import augment
        rng = np.random.default_rng(cfg.train.seed + 1)
        w = [augment.warp(t, rng) for t in train for _ in range(cfg.data.warp_copies)]
        out += w
        report.append({"kind": D.WARPED, "seconds": round(sum(t.seconds for t in w), 1), "seed": cfg.train.seed + 1})
    if cfg.data.procedural_seconds > 0:
        from . import speech
        p = speech.generate_corpus(cfg.data.procedural_seconds, cfg.train.seed, train, rig, fps=cfg.data.fps)
        out += p
        report.append({"kind": D.PROCEDURAL, "seconds": round(sum(t.seconds for t in p), 1), "seed": cfg.train.seed})
    if cfg.data.facegood:
        from . import facegood
        f = [D.resample(t, cfg.data.fps) for t in facegood.load_takes(data_root(cfg), rig, fps=cfg.data.fps)]
        out += f
        report.append({"kind": D.FACEGOOD, "seconds": round(sum(t.seconds for t in f), 1), "seed": None})
    for t in out:
        t.meta.setdefault("split", "train")
    return out, report


def windows(takes: list[D.Take], rig: Rig, region: str, cfg: Config) -> dict[str, torch.Tensor]:
    """Windows of `cfg.data.window` frames, stride window*(1-overlap), never across a take.

    Returns x (N, n_in, W), y (N, n_out, W), w (N, 52, W) full weights (for the distance loss).
    Windows touching a tracking gap are skipped; takes shorter than a window are edge-padded.
    """
    W = cfg.data.window
    stride = max(1, int(round(W * (1 - cfg.data.overlap))))
    xs, ys, ws = [], [], []
    for t in takes:
        x, y = region_arrays(t, rig, region, cfg)
        full = t.weights.T.astype(np.float32)
        valid = np.asarray(t.meta.get("valid", np.ones(t.frames, bool)), dtype=bool)
        if t.frames < W:
            pad = W - t.frames
            x, y, full = (np.pad(a, ((0, 0), (0, pad)), mode="edge") for a in (x, y, full))
            valid = np.pad(valid, (0, pad), mode="edge")
        for s in range(0, x.shape[1] - W + 1, stride):
            if valid[s:s + W].all():
                xs.append(x[:, s:s + W]); ys.append(y[:, s:s + W]); ws.append(full[:, s:s + W])
    return {"x": torch.from_numpy(np.stack(xs)), "y": torch.from_numpy(np.stack(ys)), "w": torch.from_numpy(np.stack(ws))}


def input_stats(takes: list[D.Take], rig: Rig, region: str, cfg: Config) -> dict[str, np.ndarray]:
    """Per-input mean, std, min, max over the real train takes (raw units)."""
    x = np.concatenate([region_arrays(t, rig, region, cfg)[0] for t in takes if t.kind == D.REAL], axis=1)
    return {"mean": x.mean(1), "std": np.maximum(x.std(1), 1e-3), "min": x.min(1), "max": x.max(1)}


# ----------------------------------------------------------------------------------------------
# losses and noise
# ----------------------------------------------------------------------------------------------


def salt_and_pepper(x: torch.Tensor, n_controls: int, lo: torch.Tensor, hi: torch.Tensor, rate: float,
                    gen: torch.Generator) -> torch.Tensor:
    """Replace a share of control samples by their train minimum or maximum.

    The share is drawn per window, uniform in [0, 2*rate] (mean `rate`), so the autoencoder also
    sees nearly clean windows. Conditioning channels (gaze) are left alone.
    """
    B, _, T = x.shape
    x = x.clone()
    share = torch.rand(B, 1, 1, generator=gen) * 2 * rate
    hit = torch.rand(B, n_controls, T, generator=gen) < share
    salt = torch.rand(B, n_controls, T, generator=gen) < 0.5
    val = torch.where(salt, hi.view(1, -1, 1), lo.view(1, -1, 1))
    x[:, :n_controls] = torch.where(hit, val, x[:, :n_controls])
    return x


class DistanceLoss:
    """Squared control error (cm^2) on the rig between target and predicted faces.

    The prediction only replaces the region's channels; the rest of the face keeps its target
    weights, so the distances measure exactly what the region changes.
    """

    def __init__(self, rig: Rig, region: str, closure_weight: float = 0.0, closure_cm: float = 0.25):
        self.rig = TorchRig(rig, REGION_CONTROLS[region])
        self.idx = torch.as_tensor([CHANNEL_INDEX[n] for n in REGION_OUTPUTS[region]])
        # closures are rare frames: optionally weight the gap controls more where the target is closed
        gaps = [k for k, c in enumerate(REGION_CONTROLS[region]) if c in ("lips_inner_vertical", "eyelid_left", "eyelid_right")]
        self.gaps, self.cw, self.ccm = gaps, closure_weight, closure_cm

    def __call__(self, pred: torch.Tensor, full: torch.Tensor) -> torch.Tensor:
        face = full.clone()
        face[:, self.idx] = pred
        target = self.rig(full)
        err = (self.rig(face) - target) ** 2                              # (B, K, T)
        if self.cw > 0 and self.gaps:
            w = torch.ones_like(err)
            w[:, self.gaps] += self.cw * (target[:, self.gaps] < self.ccm).float()
            err = err * w
        return err.mean()


# ----------------------------------------------------------------------------------------------
# generic fitting loop
# ----------------------------------------------------------------------------------------------


def fit(model: nn.Module, params, loss_fn, train: dict, val: dict, epochs: int, cfg: Config, desc: str,
        train_mode=None) -> tuple[nn.Module, list[dict]]:
    """Adam, batch `cfg.train.batch`, lr x`lr_decay` after `patience` epochs without improvement;
    returns the model at its best validation epoch and the per-epoch history.

    loss_fn(model, batch: dict, gen) -> scalar; the validation loss uses gen=None (no noise).
    """
    tc = cfg.train
    opt = torch.optim.Adam(params, lr=tc.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=tc.lr_decay, patience=tc.patience)
    gen = torch.Generator().manual_seed(tc.seed)
    n = train["x"].shape[0]
    best, best_state, hist, since = math.inf, copy.deepcopy(model.state_dict()), [], 0
    bar = tqdm(range(epochs), desc=desc, leave=False)
    for ep in bar:
        (train_mode or model.train)()
        perm = torch.randperm(n, generator=gen)
        tot = 0.0
        for i in range(0, n, tc.batch):
            b = {k: v[perm[i:i + tc.batch]] for k, v in train.items()}
            loss = loss_fn(model, b, gen)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * b["x"].shape[0]
        model.eval()
        with torch.no_grad():
            v = float(loss_fn(model, val, None))
        sched.step(v)
        hist.append({"epoch": ep, "train": tot / n, "val": v, "lr": opt.param_groups[0]["lr"]})
        if v < best:
            best, best_state, since = v, copy.deepcopy(model.state_dict()), 0
        else:
            since += 1
        bar.set_postfix(train=f"{tot / n:.5f}", val=f"{v:.5f}", best=f"{best:.5f}")
        if tc.early_stop and since >= tc.early_stop:
            break
    model.load_state_dict(best_state)
    model.eval()
    log.info("%s: best val %.6f (epoch %d of %d run)", desc, best, int(np.argmin([h["val"] for h in hist])), len(hist))
    return model, hist


# ----------------------------------------------------------------------------------------------
# the three trainers
# ----------------------------------------------------------------------------------------------


def train_regressor(region: str, tr: dict, va: dict, stats: dict, cfg: Config, epochs: int | None = None,
                    rig: Rig | None = None):
    """MSE + beta * L2 (paper 4.2), plus reg_alpha * distance loss when set and a rig is given."""
    m = cfg.model
    n_in, n_out = tr["x"].shape[1], tr["y"].shape[1]
    reg = Regressor(n_in, n_out, stats["mean"], stats["std"], m.width, m.depth, m.blocks)
    beta, ra = cfg.train.beta, cfg.train.reg_alpha
    dist = DistanceLoss(rig, region) if (ra > 0 and rig is not None) else None

    def loss_fn(model, b, gen):
        out = model(b["x"])
        loss = ((out - b["y"]) ** 2).mean()
        if dist is not None:
            loss = loss + ra * dist(out, b["w"])
        return loss + beta * l2_penalty(model) if gen is not None else loss

    return fit(reg, reg.parameters(), loss_fn, tr, va, cfg.train.reg_epochs if epochs is None else epochs,
               cfg, f"{region} regressor")


def train_autoencoder(region: str, reg: Regressor, tr: dict, va: dict, stats: dict, rig: Rig, cfg: Config,
                      epochs: int | None = None):
    """The regressor is frozen except its batch-norm statistics (paper 4.3; with
    `ae_freeze_reg_bn` those stay fixed too); the stacked system is trained as a denoiser from
    salt-and-pepper controls to the clean target weights."""
    m, tc = cfg.model, cfg.train
    reg = copy.deepcopy(reg)
    for p in reg.parameters():
        p.requires_grad_(False)
    # Same blocks per level as the regressor it is stacked on (regions of a grafted run differ).
    ae = AutoEncoder(tr["y"].shape[1], m.ae_width, m.depth, len(reg.net.mid), m.ae_residual)
    stacked = Stacked(reg, ae)
    dist = DistanceLoss(rig, region, tc.closure_weight)
    n_c = len(REGION_CONTROLS[region])
    lo = torch.as_tensor(stats["min"][:n_c], dtype=torch.float32)
    hi = torch.as_tensor(stats["max"][:n_c], dtype=torch.float32)

    def loss_fn(model, b, gen):
        x = b["x"] if gen is None else salt_and_pepper(b["x"], n_c, lo, hi, tc.noise, gen)
        out = model(x)
        loss = ((out - b["y"]) ** 2).mean() + tc.alpha * dist(out, b["w"])
        if gen is None:  # validation: clean and noisy objectives, equally weighted
            g = torch.Generator().manual_seed(1234)
            xn = salt_and_pepper(b["x"], n_c, lo, hi, tc.noise, g)
            outn = model(xn)
            loss = 0.5 * loss + 0.5 * (((outn - b["y"]) ** 2).mean() + tc.alpha * dist(outn, b["w"]))
        else:
            loss = loss + tc.beta * l2_penalty(ae)
        return loss

    def train_mode():
        stacked.train()
        if tc.ae_freeze_reg_bn:  # the regressor keeps the statistics of clean inputs
            stacked.regressor.eval()

    return fit(stacked, ae.parameters(), loss_fn, tr, va, tc.ae_epochs if epochs is None else epochs, cfg,
               f"{region} autoencoder", train_mode=train_mode)


def train_holden(region: str, tr: dict, va: dict, stats: dict, cfg: Config, epochs: int | None = None):
    """Holden et al.: autoencoder on weights first, then the regressor into its latent."""
    m = cfg.model
    n_in, n_out = tr["x"].shape[1], tr["y"].shape[1]
    ep = cfg.train.holden_epochs if epochs is None else epochs
    ae = HoldenAE(n_out, m.holden_latent, m.holden_kernel)

    def ae_loss(model, b, gen):
        return ((model(b["y"]) - b["y"]) ** 2).mean()

    ae, h1 = fit(ae, ae.parameters(), ae_loss, tr, va, ep, cfg, f"{region} holden-ae")
    for p in ae.parameters():
        p.requires_grad_(False)
    reg = HoldenRegressor(n_in, ae, stats["mean"], stats["std"], m.holden_latent, m.holden_kernel)

    def reg_loss(model, b, gen):
        with torch.no_grad():
            target = model.ae.encode(b["y"])
        return ((model.latent(b["x"]) - target) ** 2).mean() + ((model(b["x"]) - b["y"]) ** 2).mean()

    params = [p for n, p in reg.named_parameters() if not n.startswith("ae.")]
    reg, h2 = fit(reg, params, reg_loss, tr, va, ep, cfg, f"{region} holden-regressor")
    return reg, h1 + h2


# ----------------------------------------------------------------------------------------------
# ridge floor: controls over +-8 frames -> channels
# ----------------------------------------------------------------------------------------------


def lagged(x: np.ndarray, mean: np.ndarray, std: np.ndarray, lags: int = 8) -> np.ndarray:
    """(n_in, T) -> (T, n_in * (2*lags+1) + 1) normalised, edge-padded lag features plus a bias."""
    z = (x - mean[:, None]) / std[:, None]
    zp = np.pad(z, ((0, 0), (lags, lags)), mode="edge")
    T = x.shape[1]
    feats = [zp[:, k:k + T] for k in range(2 * lags + 1)]
    return np.concatenate([np.concatenate(feats, 0).T, np.ones((T, 1))], axis=1)


def fit_ridge(takes: list[D.Take], rig: Rig, region: str, cfg: Config, stats: dict, lam: float = 1.0) -> np.ndarray:
    A, B = [], []
    for t in takes:
        x, y = region_arrays(t, rig, region, cfg)
        A.append(lagged(x, stats["mean"], stats["std"]))
        B.append(y.T)
    A, B = np.concatenate(A), np.concatenate(B)
    reg = lam * np.eye(A.shape[1])
    reg[-1, -1] = 0.0
    return np.linalg.solve(A.T @ A + reg, A.T @ B)  # (F, n_out)


# ----------------------------------------------------------------------------------------------
# the whole run
# ----------------------------------------------------------------------------------------------


def run_dir(cfg: Config) -> Path:
    p = Path(cfg.train.run_dir)
    return p if p.is_absolute() else MODELS_DIR / p


def device_string() -> str:
    import os
    return (f"cpu ({os.cpu_count()} cores shared with other builds, torch threads={torch.get_num_threads()}, "
            f"{platform.machine()}); no GPU")


def train(cfg: Config) -> Path:
    """Train every region of `cfg` and write the run directory; returns its path."""
    out = run_dir(cfg)
    out.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(out / "train.log", mode="w")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.getLogger("facedit_models").addHandler(handler)
    logging.getLogger("facedit_models").setLevel(logging.INFO)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
    torch.manual_seed(cfg.train.seed)
    np.random.seed(cfg.train.seed)
    torch.set_num_threads(cfg.train.threads)
    t0 = time.time()

    root = data_root(cfg)
    rig = Rig.load(root / "rig")
    real = D.load_real_takes(root, cfg.data.fps)
    corpus, generated = build_corpus(cfg, rig, real)
    val_takes = D.split_takes(real, "val")
    train_real = D.split_takes(real, "train")
    log.info("corpus: %d train takes (%.0f s real, %.0f s generated), %d val takes", len(corpus),
             sum(t.seconds for t in train_real), sum(t.seconds for t in corpus if t.kind != D.REAL), len(val_takes))

    ckpt: dict = {"config": cfg.to_dict(), "regions": {}}
    metrics: dict = {"history": {}}
    for region in cfg.train.regions:
        torch.manual_seed(cfg.train.seed)
        stats = input_stats(train_real, rig, region, cfg)
        tr = windows(corpus, rig, region, cfg)
        va = windows(val_takes, rig, region, cfg)
        log.info("%s: %d train windows, %d val windows, inputs %s", region, tr["x"].shape[0], va["x"].shape[0],
                 region_inputs(region, cfg.model))
        reg, h_reg = train_regressor(region, tr, va, stats, cfg, rig=rig)
        stacked, h_ae = train_autoencoder(region, reg, tr, va, stats, rig, cfg)
        entry = {
            "inputs": list(region_inputs(region, cfg.model)), "outputs": list(REGION_OUTPUTS[region]),
            "stats": {k: v.tolist() for k, v in stats.items()},
            "regressor": reg.state_dict(), "stacked": stacked.state_dict(),
            "ridge": fit_ridge(train_real, rig, region, cfg, stats).tolist(),
        }
        metrics["history"][region] = {"regressor": h_reg, "autoencoder": h_ae}
        if cfg.train.holden:
            torch.manual_seed(cfg.train.seed)
            hol, h_hol = train_holden(region, tr, va, stats, cfg)
            entry["holden"] = hol.state_dict()
            metrics["history"][region]["holden"] = h_hol
        ckpt["regions"][region] = entry
        torch.save(ckpt, out / "partial.pt")  # survives a crash in a later region
        log.info("%s done at %.0f s", region, time.time() - t0)
    seconds = time.time() - t0
    ckpt["training"] = {"device": device_string(), "seed": cfg.train.seed, "seconds": round(seconds, 1),
                        "generated": generated}
    torch.save(ckpt, out / "checkpoint.pt")
    metrics["seconds"] = seconds
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    log.info("trained in %.1f s -> %s", seconds, out)
    logging.getLogger("facedit_models").removeHandler(handler)
    return out


def load_models(ckpt: dict, region: str) -> dict[str, nn.Module]:
    """Rebuild the trained modules of one region from a checkpoint (eval mode)."""
    cfg = Config.from_dict(ckpt["config"])
    e = ckpt["regions"][region]
    m = cfg.model
    blocks = region_blocks(ckpt, region)
    n_in, n_out = len(e["inputs"]), len(e["outputs"])
    mean, std = np.asarray(e["stats"]["mean"]), np.asarray(e["stats"]["std"])
    reg = Regressor(n_in, n_out, mean, std, m.width, m.depth, blocks)
    reg.load_state_dict(e["regressor"])
    stacked = Stacked(Regressor(n_in, n_out, mean, std, m.width, m.depth, blocks),
                      AutoEncoder(n_out, m.ae_width, m.depth, blocks, m.ae_residual))
    stacked.load_state_dict(e["stacked"])
    out = {"regressor": reg.eval(), "full": stacked.eval()}
    if "holden" in e:
        hol = HoldenRegressor(n_in, HoldenAE(n_out, m.holden_latent, m.holden_kernel), mean, std,
                              m.holden_latent, m.holden_kernel)
        hol.load_state_dict(e["holden"])
        out["holden"] = hol.eval()
    return out


def region_blocks(ckpt: dict, region: str) -> int:
    """Blocks per U-Net level of one region: its own (a grafted region) or the run's."""
    return int(ckpt["regions"][region].get("blocks", ckpt["config"]["model"]["blocks"]))


def graft(run: Path, donor: Path, regions: list[str], out: Path) -> Path:
    """Write `out/checkpoint.pt`: `run`'s checkpoint with the named regions' networks (regressor,
    autoencoder, Holden baseline, ridge, stats) taken from `donor`, a run on the same corpus and
    seed that may differ in blocks per level. Each grafted region records where it came from in
    `training.overrides`; `training.seconds` adds the donor's whole run."""
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    other = torch.load(donor / "checkpoint.pt", weights_only=False)
    # Same corpus and seed, or the grafted networks' figures are not comparable; training options
    # (epochs, autoencoder settings) may differ: that is what a donor run varies.
    if ckpt["config"]["data"] != other["config"]["data"]:
        raise ValueError(f"{donor} was trained on another corpus (data config) than {run}")
    if ckpt["config"]["train"]["seed"] != other["config"]["train"]["seed"]:
        raise ValueError(f"{donor} was trained with another seed than {run}")
    for region in regions:
        ckpt["regions"][region] = dict(other["regions"][region], blocks=region_blocks(other, region))
        ckpt["training"].setdefault("overrides", []).append(
            {"region": region, "networks_from": str(donor), "blocks": region_blocks(other, region),
             "donor_overrides": [o for o in other["training"].get("overrides", []) if o.get("region") == region]})
    ckpt["training"]["seconds"] = round(float(ckpt["training"]["seconds"]) + float(other["training"]["seconds"]), 1)
    out.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, out / "checkpoint.pt")
    log.info("%s: %s grafted from %s", out, ", ".join(regions), donor)
    return out


def retrain_autoencoder(run: Path, region: str, alpha: float, noise: float, freeze_reg_bn: bool = False,
                        epochs: int | None = None) -> Path:
    """Retrain one region's autoencoder on its trained regressor with another alpha / noise and
    write it into the run's checkpoint (the override is recorded in `training.overrides`)."""
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    cfg = Config.from_dict(ckpt["config"])
    cfg.train.alpha, cfg.train.noise, cfg.train.ae_freeze_reg_bn = alpha, noise, freeze_reg_bn
    torch.set_num_threads(cfg.train.threads)
    t0 = time.time()
    root = data_root(cfg)
    rig = Rig.load(root / "rig")
    real = D.load_real_takes(root, cfg.data.fps)
    corpus, _ = build_corpus(cfg, rig, real)
    e = ckpt["regions"][region]
    stats = {k: np.asarray(v) for k, v in e["stats"].items()}
    torch.manual_seed(cfg.train.seed)
    stacked, hist = train_autoencoder(region, load_models(ckpt, region)["regressor"], windows(corpus, rig, region, cfg),
                                      windows(D.split_takes(real, "val"), rig, region, cfg), stats, rig, cfg, epochs)
    return save_override(run, ckpt, region, stacked.state_dict(), alpha, noise, time.time() - t0, freeze_reg_bn,
                         epochs or cfg.train.ae_epochs)


def save_override(run: Path, ckpt: dict, region: str, state: dict, alpha: float, noise: float, seconds: float,
                  freeze_reg_bn: bool = False, epochs: int | None = None) -> Path:
    ckpt["regions"][region]["stacked"] = state
    ae = {"alpha": alpha, "noise": noise}
    if epochs is not None and epochs != Config.from_dict(ckpt["config"]).train.ae_epochs:
        ae["epochs"] = epochs
    if freeze_reg_bn:
        ae["freeze_reg_bn"] = True
    ckpt["training"].setdefault("overrides", []).append(
        {"region": region, "autoencoder": ae, "seconds": round(seconds, 1)})
    ckpt["training"]["seconds"] = round(ckpt["training"]["seconds"] + seconds, 1)
    torch.save(ckpt, run / "checkpoint.pt")
    log.info("%s autoencoder replaced (alpha %g, noise %g)", region, alpha, noise)
    return run
