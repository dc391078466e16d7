"""Networks on tiny configs: shapes, one training step, export -> onnxruntime parity."""

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from facedit_models.export import export_onnx, freeze_bn, receptive_field
from facedit_models.model import AutoEncoder, HoldenAE, HoldenRegressor, Regressor, Stacked, UNet1d, l2_penalty
from facedit_models.train import salt_and_pepper


def tiny(n_in=6, n_out=5):
    torch.manual_seed(0)
    reg = Regressor(n_in, n_out, np.full(n_in, 1.0), np.full(n_in, 0.5), width=4, depth=3, blocks=1)
    return Stacked(reg, AutoEncoder(n_out, width=4, depth=3, blocks=1))


@pytest.mark.parametrize("T", [8, 64, 208])
def test_unet_shapes(T):
    net = UNet1d(6, 5, width=4, depth=3, blocks=2)
    assert net(torch.randn(2, 6, T)).shape == (2, 5, T)
    m = tiny()
    assert m(torch.randn(3, 6, T)).shape == (3, 5, T)


def test_holden_shapes():
    ae = HoldenAE(5, latent=8, kernel=5)
    reg = HoldenRegressor(6, ae, np.zeros(6), np.ones(6), hidden=8, kernel=5)
    assert reg(torch.randn(2, 6, 64)).shape == (2, 5, 64)


def test_one_training_step_lowers_the_loss():
    m = tiny()
    x, y = torch.randn(16, 6, 64), torch.rand(16, 5, 64)
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    m.train()
    losses = []
    for _ in range(2):
        loss = ((m(x) - y) ** 2).mean() + 1e-2 * l2_penalty(m)
        opt.zero_grad(); loss.backward(); opt.step()
        losses.append(float(loss.detach()))
    m.eval()
    with torch.no_grad():
        after = float(((m(x) - y) ** 2).mean() + 1e-2 * l2_penalty(m))
    assert after < losses[0]


def test_salt_and_pepper_only_touches_controls():
    x = torch.zeros(4, 10, 64)
    g = torch.Generator().manual_seed(0)
    out = salt_and_pepper(x, 2, torch.tensor([-1.0, -1.0]), torch.tensor([1.0, 1.0]), 0.2, g)
    assert (out[:, 2:] == 0).all()
    hit = (out[:, :2] != 0).float().mean()
    assert 0.05 < hit < 0.4


def test_export_checker_and_onnxruntime_parity(tmp_path):
    m = tiny()
    m.train()
    m(torch.randn(8, 6, 64) + 1.0)  # move BN statistics off their init
    m.eval()
    path = tmp_path / "r.onnx"
    export_onnx(m, 6, path)
    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    assert model.opset_import[0].version == 17
    assert [i.name for i in model.graph.input] == ["input"] and [o.name for o in model.graph.output] == ["output"]
    assert model.graph.input[0].type.tensor_type.shape.dim[2].dim_param == "frames"
    assert not any(n.op_type == "BatchNormalization" for n in model.graph.node)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for T in (8, 64, 208):
        x = np.random.default_rng(T).normal(1.0, 0.5, (1, 6, T)).astype(np.float32)
        with torch.no_grad():
            ref = m(torch.from_numpy(x)).numpy()
        got = sess.run(["output"], {"input": x})[0]
        np.testing.assert_allclose(got, ref, atol=1e-4)
        np.testing.assert_allclose(freeze_bn(m)(torch.from_numpy(x)).numpy(), ref, atol=1e-5)


def test_receptive_field_is_finite_and_windowed_runs_match():
    m = tiny()
    m.eval()
    rf = receptive_field(m, 6, 8, frames=256)
    assert 0 < rf < 128
    # a window aligned on the pooling grid, with rf margin, reproduces the whole-sequence run
    x = torch.randn(1, 6, 256)
    with torch.no_grad():
        full = m(x)
        s, e = 64, 192
        lo, hi = s - ((rf + 7) // 8) * 8, e + ((rf + 7) // 8) * 8
        part = m(x[:, :, lo:hi])
    torch.testing.assert_close(part[:, :, s - lo:e - lo], full[:, :, s:e], atol=1e-5, rtol=0)
