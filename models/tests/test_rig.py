"""Controls on the reference rig (needs ../shared/data; skipped without it)."""

import numpy as np
import torch

from facedit_models.arkit import CHANNELS, CONTROLS
from facedit_models.rig import TorchRig


def pose(**w):
    v = np.zeros((1, 52))
    for k, x in w.items():
        v[0, CHANNELS.index(k)] = x
    return v


def test_neutral_and_jaw_open(rig):
    c = rig.controls(pose())[0]
    assert abs(c[CONTROLS.index("lips_inner_vertical")] - 0.33) < 0.01
    assert abs(rig.controls(pose(jawOpen=1))[0][CONTROLS.index("lips_inner_vertical")] - 4.7) < 0.05
    assert abs(rig.controls(pose(jawOpen=1, mouthClose=1))[0][0] - 0.35) < 0.02


def test_blink_closes_left_lid_only(rig):
    n = rig.controls(pose())[0]
    b = rig.controls(pose(eyeBlinkLeft=1))[0]
    assert abs(n[CONTROLS.index("eyelid_left")] - 0.75) < 0.1
    assert b[CONTROLS.index("eyelid_left")] < 0.1
    assert abs(b[CONTROLS.index("eyelid_right")] - n[CONTROLS.index("eyelid_right")]) < 0.02


def test_torch_rig_matches_numpy(rig):
    w = np.random.default_rng(0).uniform(0, 1, (7, 52))
    tr = TorchRig(rig, CONTROLS)
    got = tr(torch.tensor(w.T[None], dtype=torch.float32))[0].numpy().T
    np.testing.assert_allclose(got, rig.controls(w), atol=1e-4)
