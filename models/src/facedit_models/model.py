"""Networks: the 1-D U-Net regressor and autoencoder (paper Fig. 5), the Holden et al. baseline,
and the per-region wrapper that puts normalisation inside the graph.

All modules take and return (B, C, T) tensors; T must be a multiple of 2**depth for the U-Nets.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


class Block(nn.Module):
    """BN -> Conv1d(k=3, same length) -> ELU."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(c_in)
        self.conv = nn.Conv1d(c_in, c_out, 3, padding=1)
        self.act = nn.ELU()

    def forward(self, x):  # (B, c_in, T) -> (B, c_out, T)
        return self.act(self.conv(self.bn(x)))


class Upsample(nn.Module):
    """x2 upsampling along time as a depthwise ConvTranspose1d(k=2, s=2) initialised to nearest.

    A transposed conv rather than `Resize`: every ONNX runtime we target (tract included) runs it.
    """

    def __init__(self, c: int):
        super().__init__()
        self.up = nn.ConvTranspose1d(c, c, 2, stride=2, groups=c, bias=False)
        nn.init.ones_(self.up.weight)

    def forward(self, x):  # (B, C, T) -> (B, C, 2T)
        return self.up(x)


class UNet1d(nn.Module):
    """Resolution-preserving fully convolutional U-Net with skip connections."""

    def __init__(self, n_in: int, n_out: int, width: int = 32, depth: int = 3, blocks: int = 2):
        super().__init__()
        self.depth = depth
        chans = [width * 2**l for l in range(depth + 1)]

        def stack(c_in, c_out):
            return nn.Sequential(Block(c_in, c_out), *[Block(c_out, c_out) for _ in range(blocks - 1)])

        self.down = nn.ModuleList()
        c = n_in
        for l in range(depth):
            self.down.append(stack(c, chans[l]))
            c = chans[l]
        self.pool = nn.MaxPool1d(2)
        self.mid = stack(c, chans[depth])
        self.ups = nn.ModuleList([Upsample(chans[l + 1]) for l in reversed(range(depth))])
        self.dec = nn.ModuleList([stack(chans[l + 1] + chans[l], chans[l]) for l in reversed(range(depth))])
        self.head = nn.Conv1d(chans[0], n_out, 1)

    def forward(self, x):  # (B, n_in, T) -> (B, n_out, T)
        skips = []
        for down in self.down:
            x = down(x)
            skips.append(x)          # (B, C_l, T / 2**l)
            x = self.pool(x)
        x = self.mid(x)              # (B, C_depth, T / 2**depth)
        for up, dec, skip in zip(self.ups, self.dec, reversed(skips)):
            x = dec(torch.cat([up(x), skip], dim=1))
        return self.head(x)


class Normalise(nn.Module):
    """(x - mean) / std per channel, stats stored as buffers so they travel into the ONNX graph."""

    def __init__(self, mean, std):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32).view(1, -1, 1))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).view(1, -1, 1))

    def forward(self, x):  # (B, C, T)
        return (x - self.mean) / self.std


class Regressor(nn.Module):
    """Raw region inputs (cm, weights) -> blendshape weights."""

    def __init__(self, n_in, n_out, mean, std, width=32, depth=3, blocks=2):
        super().__init__()
        self.norm = Normalise(mean, std)
        self.net = UNet1d(n_in, n_out, width, depth, blocks)

    def forward(self, x):  # (B, n_in, T) -> (B, n_out, T)
        return self.net(self.norm(x))


class AutoEncoder(nn.Module):
    """Weights -> cleaned weights; same U-Net family as the regressor.

    Residual: w + net(w), with the last layer zero-initialised, so training starts from the
    identity and only learns the correction (converges in far fewer epochs on a 2-core CPU).
    """

    def __init__(self, n_out, width=32, depth=3, blocks=2, residual=True):
        super().__init__()
        self.net = UNet1d(n_out, n_out, width, depth, blocks)
        self.residual = residual
        if residual:
            nn.init.zeros_(self.net.head.weight)
            nn.init.zeros_(self.net.head.bias)

    def forward(self, w):  # (B, n_out, T) -> (B, n_out, T)
        return w + self.net(w) if self.residual else self.net(w)


class Stacked(nn.Module):
    """Regressor then autoencoder: the full per-region system (what `<region>.onnx` holds)."""

    def __init__(self, regressor: nn.Module, autoencoder: nn.Module):
        super().__init__()
        self.regressor = regressor
        self.autoencoder = autoencoder

    def forward(self, x):  # (B, n_in, T) -> (B, n_out, T)
        return self.autoencoder(self.regressor(x))


# ----------------------------------------------------------------------------------------------
# Holden et al. 2016 baseline (paper 5.1): one-layer conv autoencoder + two-layer regressor into
# its latent space, per region.
# ----------------------------------------------------------------------------------------------


class HoldenAE(nn.Module):
    def __init__(self, n_out: int, latent: int = 64, kernel: int = 25):
        super().__init__()
        self.enc = nn.Conv1d(n_out, latent, kernel, padding=kernel // 2)
        self.dec = nn.Conv1d(latent, n_out, kernel, padding=kernel // 2)

    def encode(self, w):  # (B, n_out, T) -> (B, latent, T/2)
        return F.max_pool1d(F.elu(self.enc(w)), 2)

    def decode(self, h):  # (B, latent, T/2) -> (B, n_out, T)
        return self.dec(F.interpolate(h, scale_factor=2.0, mode="nearest"))

    def forward(self, w):
        return self.decode(self.encode(w))


class HoldenRegressor(nn.Module):
    """Two conv layers from normalised controls into the autoencoder's latent, then its decoder."""

    def __init__(self, n_in, ae: HoldenAE, mean, std, hidden: int = 64, kernel: int = 25):
        super().__init__()
        latent = ae.enc.out_channels
        self.norm = Normalise(mean, std)
        self.l1 = nn.Conv1d(n_in, hidden, kernel, padding=kernel // 2)
        self.l2 = nn.Conv1d(hidden, latent, kernel, padding=kernel // 2)
        self.ae = ae

    def latent(self, x):  # (B, n_in, T) -> (B, latent, T/2)
        return F.max_pool1d(F.elu(self.l2(F.elu(self.l1(self.norm(x))))), 2)

    def forward(self, x):  # (B, n_in, T) -> (B, n_out, T)
        return self.ae.decode(self.latent(x))


def l2_penalty(module: nn.Module) -> torch.Tensor:
    """Mean squared conv weight (biases and BN excluded): the paper's L2 term, size-independent."""
    ws = [p for n, p in module.named_parameters() if p.requires_grad and p.dim() == 3]
    if not ws:
        return torch.zeros(())
    return sum((p**2).sum() for p in ws) / sum(p.numel() for p in ws)
