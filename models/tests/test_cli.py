"""The CLI: every subcommand has --help and every option is documented; configs round-trip."""

import pytest

from facedit_models.cli import config_from_args, parser
from facedit_models.config import Config


@pytest.mark.parametrize("cmd", ["train", "export", "evaluate", "synth-corpus", "ablate", "retrain-ae", "val-report", "graft"])
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        parser().parse_args([cmd, "--help"])
    assert e.value.code == 0
    assert "usage" in capsys.readouterr().out


def test_every_option_has_help():
    p = parser()
    sub = next(a for a in p._actions if a.dest == "cmd")
    for name, sp in sub.choices.items():
        for a in sp._actions:
            if a.dest != "help":
                assert a.help, f"{name} --{a.dest} has no help"


def test_train_args_fill_config():
    a = parser().parse_args(["train", "--width", "8", "--mirror", "false", "--regions", "eyelids",
                             "--upper-face-extra", "eyelid_left"])
    cfg = config_from_args(a)
    assert cfg.model.width == 8 and cfg.data.mirror is False
    assert cfg.train.regions == ("eyelids",) and cfg.model.upper_face_extra == ("eyelid_left",)
    assert Config.from_dict(cfg.to_dict()) == cfg


def test_synth_corpus_writes_tagged_takes(tmp_path, data_root):
    import json

    from facedit_models.cli import main
    main(["synth-corpus", "--out", str(tmp_path), "--seconds", "20", "--seed", "1", "--facegood", "false",
          "--data-root", str(data_root)])
    index = json.loads((tmp_path / "index.json").read_text())
    assert index["takes"] and all(t["kind"] == "procedural-speech" for t in index["takes"])
    assert all((tmp_path / t["file"]).exists() for t in index["takes"])
