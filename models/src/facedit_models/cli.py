"""Command line: `python -m facedit_models train | export | evaluate | synth-corpus`.

Each subcommand fills the dataclass configs from its options; `--help` documents every option.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from pathlib import Path

from .config import Config, DataConfig, ModelConfig, TrainConfig

MODELS_DIR = Path(__file__).resolve().parents[2]

HELP = {
    "data_root": "data directory with takes/ and rig/ (default: $FACEDIT_DATA or ../shared/data)",
    "fps": "model frame rate; every take is resampled to it",
    "window": "training window length in frames",
    "overlap": "overlap ratio between consecutive training windows",
    "mirror": "add left/right mirrored copies of the train takes (augment.mirror)",
    "warp": "add time-warped, amplitude-jittered copies of the train takes (augment.warp)",
    "warp_copies": "number of warped copies per train take",
    "procedural_seconds": "seconds of procedural speech to generate into the train split (0 = off)",
    "facegood": "add FACEGOOD speech mapped onto ARKit to the train split",
    "depth": "U-Net pooling levels (padding multiple = 2**depth)",
    "width": "regressor channels at the top level (doubled per level)",
    "blocks": "BN-Conv-ELU blocks per U-Net level",
    "ae_width": "autoencoder channels at the top level",
    "ae_residual": "autoencoder predicts a correction added to its input (identity at init)",
    "eyelids_gaze": "condition the eyelid networks on the eyeLook* channels",
    "upper_face_extra": "extra inputs of the upper-face networks (control ids or ARKit names)",
    "holden_latent": "Holden baseline latent channels",
    "holden_kernel": "Holden baseline filter width",
    "seed": "random seed (torch, numpy, noise)",
    "threads": "torch CPU threads",
    "batch": "batch size",
    "lr": "initial Adam learning rate",
    "lr_decay": "learning-rate factor after `patience` epochs without validation improvement",
    "patience": "epochs without validation improvement before the learning rate decays",
    "beta": "weight of the L2 penalty (mean squared conv weight)",
    "alpha": "weight of the rig distance loss for the autoencoder",
    "noise": "mean share of control samples replaced by salt-and-pepper noise (autoencoder training)",
    "ae_freeze_reg_bn": "keep the regressor's batch-norm statistics fixed while the autoencoder trains (paper: updated)",
    "closure_weight": "extra autoencoder distance-loss weight on closed-gap frames (target < 0.25 cm)",
    "reg_alpha": "weight of the rig distance loss for the regressor (0 = paper)",
    "early_stop": "stop after this many epochs without validation improvement (0 = never)",
    "reg_epochs": "regressor epochs (the best validation epoch is kept)",
    "ae_epochs": "autoencoder epochs (the best validation epoch is kept)",
    "holden_epochs": "epochs for each half of the Holden baseline",
    "holden": "train the Holden et al. baseline too",
    "regions": "regions to train",
    "run_dir": "run directory (relative to models/) for config, log and checkpoint",
}


def _bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes", "on"):
        return True
    if s.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"not a boolean: {s}")


def add_dataclass_args(p: argparse.ArgumentParser, obj) -> None:
    for f in dataclasses.fields(obj):
        default = getattr(obj, f.name)
        flag = "--" + f.name.replace("_", "-")
        h = f"{HELP.get(f.name, f.name)} (default: {default})"
        if isinstance(default, bool):
            p.add_argument(flag, type=_bool, default=default, metavar="BOOL", help=h)
        elif isinstance(default, tuple):
            p.add_argument(flag, nargs="*", default=default, help=h)
        else:
            p.add_argument(flag, type=type(default), default=default, help=h)


def config_from_args(a: argparse.Namespace) -> Config:
    def fill(cls):
        kw = {f.name: getattr(a, f.name) for f in dataclasses.fields(cls)}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in kw.items()})

    return Config(fill(DataConfig), fill(ModelConfig), fill(TrainConfig))


def cmd_train(a):
    from .export import export
    from .train import train
    cfg = config_from_args(a)
    run = train(cfg)
    if a.export_to:
        export(run, Path(a.export_to))


def cmd_export(a):
    from .export import export
    export(Path(a.run), Path(a.out), name=a.name)


def cmd_evaluate(a):
    from .evaluate import evaluate
    evaluate(Path(a.run), Path(a.bundle) if a.bundle else None, write=not a.no_write,
             ablation=Path(a.ablation) if a.ablation else None)


def cmd_val_report(a):
    from .evaluate import validation_report
    print(json.dumps(validation_report(Path(a.run), a.noise), indent=1))


def cmd_synth(a):
    from .synth import synth_corpus
    synth_corpus(Path(a.out), a.seconds, a.seed, a.data_root, a.facegood)


def cmd_retrain_ae(a):
    from .train import retrain_autoencoder
    retrain_autoencoder(Path(a.run), a.region, a.alpha, a.noise, a.freeze_reg_bn, a.epochs)


def cmd_graft(a):
    from .train import graft
    graft(Path(a.run), Path(a.donor), a.regions, Path(a.out))


def cmd_ablate(a):
    from .ablation import ablate
    cfg = config_from_args(a)
    ablate(cfg, Path(a.out), epochs=a.epochs, variants=a.variants or None, regions=tuple(a.regions))


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="facedit_models", description=__doc__.splitlines()[0])
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="train every region; writes the run directory",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for obj in (DataConfig(), ModelConfig(), TrainConfig()):
        add_dataclass_args(t, obj)
    t.add_argument("--export-to", default="", help="also export the bundle into this directory")
    t.set_defaults(fn=cmd_train)

    e = sub.add_parser("export", help="write a model bundle from a run directory")
    e.add_argument("--run", default=str(MODELS_DIR / "runs" / "default"), help="run directory with checkpoint.pt")
    e.add_argument("--out", default=str(MODELS_DIR / "default"), help="bundle directory to write")
    e.add_argument("--name", default="facedit-default", help="bundle name")
    e.set_defaults(fn=cmd_export)

    v = sub.add_parser("evaluate", help="Table 1, Fig. 8, Fig. 9, HF retention on the real test takes")
    v.add_argument("--run", default=str(MODELS_DIR / "runs" / "default"), help="run directory with checkpoint.pt")
    v.add_argument("--bundle", default=str(MODELS_DIR / "default"),
                   help="bundle to update (evaluation in bundle.json, EVALUATION.md, plots/, closure)")
    v.add_argument("--no-write", action="store_true", help="print the tables only; write nothing")
    v.add_argument("--ablation", default=str(MODELS_DIR / "runs" / "ablation" / "ablation.json"),
                   help="ablation.json from `ablate` to include (skipped when missing)")
    v.set_defaults(fn=cmd_evaluate)

    vr = sub.add_parser("val-report", help="validation-take figures (clean / noisy MSE, closures) to choose variants on")
    vr.add_argument("--run", default=str(MODELS_DIR / "runs" / "default"), help="run directory with checkpoint.pt")
    vr.add_argument("--noise", type=float, default=0.1, help="salt-and-pepper share for the noisy MSE")
    vr.set_defaults(fn=cmd_val_report)

    ab = sub.add_parser("ablate", help="corpus-extension ablation (regressor only, real test takes)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for obj in (DataConfig(), ModelConfig(), TrainConfig()):
        add_dataclass_args(ab, obj)
    ab.add_argument("--out", default=str(MODELS_DIR / "runs" / "ablation"), help="where ablation.json goes")
    ab.add_argument("--epochs", type=int, default=60, help="regressor epochs per variant")
    ab.add_argument("--variants", nargs="*", default=[], help="subset of variants (default: all)")
    ab.set_defaults(fn=cmd_ablate)

    r = sub.add_parser("retrain-ae", help="retrain one region's autoencoder with another alpha / noise")
    r.add_argument("--run", default=str(MODELS_DIR / "runs" / "default"), help="run directory with checkpoint.pt")
    r.add_argument("--region", default="lower_face", help="region whose autoencoder is retrained")
    r.add_argument("--alpha", type=float, default=1.0, help=HELP["alpha"])
    r.add_argument("--noise", type=float, default=0.2, help=HELP["noise"])
    r.add_argument("--freeze-reg-bn", type=_bool, default=False, metavar="BOOL", help=HELP["ae_freeze_reg_bn"])
    r.add_argument("--epochs", type=int, default=None, help="autoencoder epochs (default: the run's ae_epochs)")
    r.set_defaults(fn=cmd_retrain_ae)

    g = sub.add_parser("graft", help="a run whose named regions take their networks from another run")
    g.add_argument("--run", default=str(MODELS_DIR / "runs" / "default"), help="run directory with checkpoint.pt")
    g.add_argument("--donor", required=True, help="run directory the regions' networks come from (same corpus and seed)")
    g.add_argument("--regions", nargs="+", required=True, help="regions to take from the donor")
    g.add_argument("--out", required=True, help="run directory to write (checkpoint.pt)")
    g.set_defaults(fn=cmd_graft)

    s = sub.add_parser("synth-corpus", help="write generated training material (tagged by kind) to a directory")
    s.add_argument("--out", required=True, help="output directory (one .npz per take plus index.json)")
    s.add_argument("--seconds", type=float, default=600.0, help="seconds of procedural speech")
    s.add_argument("--seed", type=int, default=0, help="generator seed")
    s.add_argument("--data-root", default="", help=HELP["data_root"])
    s.add_argument("--facegood", type=_bool, default=True, metavar="BOOL", help="also write the FACEGOOD-mapped takes")
    s.set_defaults(fn=cmd_synth)
    return p


def main(argv=None):
    a = parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    a.fn(a)
