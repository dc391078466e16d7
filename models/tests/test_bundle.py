"""The committed models/default bundle keeps the BUNDLE.md contract."""

import hashlib
import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from facedit_models.arkit import CHANNELS, CONTROLS, PASS_THROUGH, REGION_OUTPUTS, ROTATIONS

BUNDLE = Path(__file__).resolve().parents[1] / "default"


@pytest.fixture(scope="module")
def bundle():
    if not (BUNDLE / "bundle.json").exists():
        pytest.skip("no committed bundle")
    return json.loads((BUNDLE / "bundle.json").read_text())


def test_files_and_checksums(bundle):
    lines = (BUNDLE / "SHA256SUMS").read_text().splitlines()
    listed = {}
    for line in lines:
        digest, name = line.split("  ", 1)
        listed[name] = digest
        assert hashlib.sha256((BUNDLE / name).read_bytes()).hexdigest() == digest, name
    files = {p.relative_to(BUNDLE).as_posix() for p in BUNDLE.rglob("*") if p.is_file() and p.name != "SHA256SUMS"}
    assert files == set(listed)
    for f in ("bundle.json", "test_vectors.json", "MODEL_CARD.md"):
        assert f in listed
    for r in bundle["regions"]:
        assert r["file"] in listed and r["regressor_file"] in listed
        assert r["sha256"] == listed[r["file"]]


def test_header_fields(bundle):
    assert bundle["format_version"] == 1
    assert bundle["fps"] == 30.0 and bundle["window"] == 64 and bundle["padding_multiple"] == 8
    assert isinstance(bundle["receptive_field"], int) and bundle["receptive_field"] > 0
    assert bundle["channels"] == list(CHANNELS) and bundle["rotations"] == list(ROTATIONS)
    assert bundle["pass_through"] == list(PASS_THROUGH)
    assert [c["id"] for c in bundle["controls"]] == list(CONTROLS)
    for k in ("mouth_threshold_cm", "eyelid_threshold_cm", "mouth_closed_cm", "eyelid_closed_cm"):
        assert bundle["closure"][k] > 0
    # The presets' targets must count as closed under the bundle's own thresholds.
    for part in ("mouth", "eyelid"):
        assert bundle["closure"][f"{part}_closed_cm"] < bundle["closure"][f"{part}_threshold_cm"]
    assert bundle["blink"]["duration_frames"] > 0
    g = bundle["geometry"]
    assert g["units"] == "cm" and len(g["channels"]) == 51
    assert all(len(l["deltas"]) == 51 for l in g["landmarks"])
    used = {p for c in bundle["controls"] for pair in c["pairs"] for p in pair}
    assert {l["landmark"] for l in g["landmarks"]} == used
    assert bundle["normalisation"]["in_graph"] is True
    for t in bundle["training"]["takes"]:
        assert not t["path"].startswith("/") and t["license"] and t["split"] in ("train", "val", "test")


def test_regions_onnx_contract(bundle):
    assert [r["name"] for r in bundle["regions"]] == list(REGION_OUTPUTS)
    for r in bundle["regions"]:
        assert r["outputs"] == list(REGION_OUTPUTS[r["name"]])
        for f in (r["file"], r["regressor_file"]):
            m = onnx.load(str(BUNDLE / f))
            onnx.checker.check_model(m)
            assert m.opset_import[0].version == 17
            (inp,), (out,) = m.graph.input, m.graph.output
            assert inp.name == "input" and out.name == "output"
            dims = [d.dim_value or d.dim_param for d in inp.type.tensor_type.shape.dim]
            assert dims == [1, len(r["inputs"]), "frames"]
            dims = [d.dim_value or d.dim_param for d in out.type.tensor_type.shape.dim]
            assert dims == [1, len(r["outputs"]), "frames"]
            assert not any(n.op_type in ("BatchNormalization", "Dropout") for n in m.graph.node)


def geometry_controls(bundle, w):
    g = bundle["geometry"]
    pos = {}
    for l in g["landmarks"]:
        pos[l["landmark"]] = np.asarray(l["neutral"]) + np.asarray(w[:51]) @ np.asarray(l["deltas"])
    return [float(np.mean([np.linalg.norm(pos[a] - pos[b]) for a, b in c["pairs"]])) for c in bundle["controls"]]


def test_vectors_replay(bundle):
    tv = json.loads((BUNDLE / "test_vectors.json").read_text())
    for v in tv["controls"]:
        assert len(v["weights"]) == 52
        np.testing.assert_allclose(geometry_controls(bundle, v["weights"]), v["controls"], atol=1e-5)
    regions = {r["name"]: r for r in bundle["regions"]}
    assert {v["region"] for v in tv["regions"]} == set(regions)
    for v in tv["regions"]:
        r = regions[v["region"]]
        x = np.asarray(v["input"], dtype=np.float32)[None]
        assert x.shape[1] == len(r["inputs"]) and x.shape[2] % bundle["padding_multiple"] == 0
        sess = ort.InferenceSession(str(BUNDLE / r["file"]), providers=["CPUExecutionProvider"])
        got = sess.run(["output"], {"input": x})[0][0]
        np.testing.assert_allclose(got, np.asarray(v["output"]), atol=1e-4)
