"""A whole tiny training run on synthetic takes (no shared data): windows, trainers, ridge."""

import numpy as np
import pytest
import torch

from facedit_models import data as D
from facedit_models.arkit import CHANNELS
from facedit_models.config import Config
from facedit_models.train import (fit_ridge, input_stats, train_autoencoder, train_holden, train_regressor,
                                  windows)


def synthetic_takes(rig, n=3, T=200):
    rng = np.random.default_rng(0)
    takes = []
    for i in range(n):
        t = np.arange(T) / 30
        w = np.zeros((T, 52), np.float32)
        w[:, CHANNELS.index("jawOpen")] = 0.3 + 0.3 * np.sin(2 * np.pi * (1 + i) * t)
        w[:, CHANNELS.index("eyeBlinkLeft")] = (np.sin(2 * np.pi * 0.5 * t) > 0.9).astype(np.float32)
        w += rng.uniform(0, 0.05, w.shape).astype(np.float32)
        takes.append(D.Take(id=f"syn/{i}", kind=D.REAL, fps=30.0, weights=np.clip(w, 0, 1), meta={"split": "train"}))
    return takes


def test_tiny_training_run(rig):
    torch.manual_seed(0)
    cfg = Config()
    cfg.model.width, cfg.model.ae_width, cfg.model.blocks = 4, 4, 1
    cfg.model.holden_latent, cfg.model.holden_kernel = 8, 5
    takes = synthetic_takes(rig)
    for region in ("lower_face", "eyelids"):
        stats = input_stats(takes, rig, region, cfg)
        tr = windows(takes[:2], rig, region, cfg)
        va = windows(takes[2:], rig, region, cfg)
        assert tr["x"].shape[1:] == (len(stats["mean"]), 64) and tr["w"].shape[1] == 52
        reg, hist = train_regressor(region, tr, va, stats, cfg, epochs=3)
        assert hist[-1]["train"] < hist[0]["train"]
        stacked, _ = train_autoencoder(region, reg, tr, va, stats, rig, cfg, epochs=1)
        assert stacked(tr["x"][:2]).shape == tr["y"][:2].shape
        # the regressor's weights stay frozen during autoencoder training
        for (n, p), q in zip(reg.named_parameters(), stacked.regressor.parameters()):
            assert torch.equal(p, q), n
        hol, _ = train_holden(region, tr, va, stats, cfg, epochs=1)
        assert hol(tr["x"][:2]).shape == tr["y"][:2].shape
        W = fit_ridge(takes, rig, region, cfg, stats)
        assert W.shape[1] == tr["y"].shape[1]


def test_autoencoder_can_keep_regressor_bn_statistics(rig):
    """With ae_freeze_reg_bn the regressor inside the stacked system keeps its batch-norm running
    statistics (and so its clean-input behaviour); by default (paper 4.3) they follow the noisy inputs."""
    takes = synthetic_takes(rig)
    region = "lower_face"
    for freeze in (False, True):
        torch.manual_seed(0)
        cfg = Config()
        cfg.model.width, cfg.model.ae_width, cfg.model.blocks = 4, 4, 1
        cfg.train.ae_freeze_reg_bn = freeze
        stats = input_stats(takes, rig, region, cfg)
        tr, va = windows(takes[:2], rig, region, cfg), windows(takes[2:], rig, region, cfg)
        reg, _ = train_regressor(region, tr, va, stats, cfg, epochs=1)
        stacked, _ = train_autoencoder(region, reg, tr, va, stats, rig, cfg, epochs=1)
        same = all(torch.equal(a, b) for (n, a), b in zip(reg.state_dict().items(), stacked.regressor.state_dict().values())
                   if "running" in n)
        assert same is freeze


def tiny_checkpoint(blocks: int, seconds: float) -> dict:
    """A checkpoint of untrained width-4 lower-face networks with `blocks` blocks per level."""
    from facedit_models.arkit import REGION_OUTPUTS
    from facedit_models.model import AutoEncoder, Regressor, Stacked
    from facedit_models.train import region_inputs
    cfg = Config()
    cfg.model.width, cfg.model.ae_width, cfg.model.blocks = 4, 4, blocks
    ins, outs = list(region_inputs("lower_face", cfg.model)), list(REGION_OUTPUTS["lower_face"])
    mean, std = np.zeros(len(ins)), np.ones(len(ins))
    reg = Regressor(len(ins), len(outs), mean, std, 4, cfg.model.depth, blocks)
    stacked = Stacked(reg, AutoEncoder(len(outs), 4, cfg.model.depth, blocks))
    entry = {"inputs": ins, "outputs": outs, "stats": {"mean": mean.tolist(), "std": std.tolist()},
             "regressor": reg.state_dict(), "stacked": stacked.state_dict()}
    return {"config": cfg.to_dict(), "regions": {"lower_face": entry}, "training": {"seconds": seconds}}


def test_graft_takes_a_regions_networks_with_their_blocks(tmp_path):
    from facedit_models.train import graft, load_models, region_blocks
    for name, blocks, seconds in (("main", 2, 10.0), ("donor", 1, 5.0)):
        (tmp_path / name).mkdir()
        torch.save(tiny_checkpoint(blocks, seconds), tmp_path / name / "checkpoint.pt")
    out = graft(tmp_path / "main", tmp_path / "donor", ["lower_face"], tmp_path / "mixed")
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert region_blocks(ckpt, "lower_face") == 1 and ckpt["config"]["model"]["blocks"] == 2
    assert ckpt["training"]["seconds"] == 15.0
    assert ckpt["training"]["overrides"][-1]["networks_from"] == str(tmp_path / "donor")
    full = load_models(ckpt, "lower_face")["full"]
    assert len(full.regressor.net.mid) == 1 and len(full.autoencoder.net.mid) == 1
    # A donor trained on another corpus is refused.
    other = tiny_checkpoint(1, 5.0)
    other["config"]["data"]["mirror"] = not other["config"]["data"]["mirror"]
    torch.save(other, tmp_path / "donor" / "checkpoint.pt")
    with pytest.raises(ValueError, match="another corpus"):
        graft(tmp_path / "main", tmp_path / "donor", ["lower_face"], tmp_path / "mixed2")
