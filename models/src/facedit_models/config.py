"""Dataclass configs for data, networks, training and export; filled by the CLI's argparse.

Every default below is the one the committed `models/default/` bundle was trained with.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from .arkit import EYE_LOOK, REGION_CONTROLS, REGION_OUTPUTS


@dataclass
class DataConfig:
    data_root: str = ""             # "" = $FACEDIT_DATA or ../shared/data from the repo root
    fps: float = 30.0               # model frame rate (all takes are resampled to it)
    window: int = 64                # training window, frames
    overlap: float = 0.75           # window overlap ratio (stride = window * (1 - overlap))
    # corpus extension switches (the augment / speech / facegood modules); off = real takes only
    mirror: bool = True             # left/right mirrored copies of the train takes
    warp: bool = False              # time-warped + amplitude-jittered copies of the train takes
    warp_copies: int = 2            # how many warped copies per train take
    procedural_seconds: float = 0.0  # seconds of procedural speech (0 = off)
    facegood: bool = True           # FACEGOOD speech mapped onto ARKit names


@dataclass
class ModelConfig:
    depth: int = 3                  # U-Net pooling levels; padding_multiple = 2**depth
    width: int = 16                 # channels at the top level, doubled at each level down (16: the 3 ms budget)
    blocks: int = 2                 # BN -> Conv1d(k=3) -> ELU blocks per level
    ae_width: int = 16              # autoencoder top-level width (same family, same depth)
    ae_residual: bool = True        # autoencoder = w + U-Net(w), zero-initialised head (starts as identity)
    # conditioning: extra inputs appended after each region's controls
    eyelids_gaze: bool = True       # eyeLook* channels into the eyelid networks
    upper_face_extra: tuple[str, ...] = ()  # extra brow inputs; a ridge probe found none that helps
    holden_latent: int = 64         # Holden et al. baseline: latent channels
    holden_kernel: int = 25         # Holden et al. baseline: filter width


@dataclass
class TrainConfig:
    seed: int = 0
    threads: int = 1                # torch.set_num_threads; 1 ran 2-4x faster than 2 on the shared 2-core box
    batch: int = 128
    lr: float = 1e-3
    lr_decay: float = 0.95          # x0.95 after `patience` epochs without validation improvement
    patience: int = 5
    early_stop: int = 20            # stop after this many epochs without validation improvement (0 = never)
    beta: float = 1e-2              # beta * mean(p**2) over conv weights (the paper's L2 term)
    alpha: float = 1.0              # distance-loss weight for the autoencoder (cm**2)
    closure_weight: float = 0.0     # extra distance-loss weight on gap frames whose target is < 0.25 cm (AE)
    reg_alpha: float = 0.0          # distance-loss weight for the regressor (0 = the paper's MSE + L2 only)
    noise: float = 0.1              # mean share of control samples hit by salt-and-pepper noise
    ae_freeze_reg_bn: bool = False  # keep the regressor's batch-norm statistics fixed while the AE trains
    reg_epochs: int = 80
    ae_epochs: int = 40
    holden_epochs: int = 20
    holden: bool = True             # also train the Holden et al. baseline
    regions: tuple[str, ...] = tuple(REGION_OUTPUTS)
    run_dir: str = "runs/default"   # relative to models/ unless absolute


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        m = dict(d.get("model", {}))
        if "upper_face_extra" in m:
            m["upper_face_extra"] = tuple(m["upper_face_extra"])
        t = dict(d.get("train", {}))
        if "regions" in t:
            t["regions"] = tuple(t["regions"])
        return cls(DataConfig(**d.get("data", {})), ModelConfig(**m), TrainConfig(**t))


def region_inputs(region: str, model: ModelConfig) -> tuple[str, ...]:
    """Tensor order of a region's inputs: its controls, then its conditioning channels."""
    extra: tuple[str, ...] = ()
    if region == "eyelids" and model.eyelids_gaze:
        extra = EYE_LOOK
    if region == "upper_face":
        extra = tuple(model.upper_face_extra)
    return tuple(REGION_CONTROLS[region]) + extra
