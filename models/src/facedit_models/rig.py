"""The fixed-morphology reference rig: blendshape geometry at the landmarks, and control curves.

Controls are inter-vertex distances (cm) on the ARKit reference character animated with a take's
weights, so they do not depend on the performer. Only the landmark vertices the controls and the
distance loss use are kept: that small table is what the bundle ships (`geometry` in BUNDLE.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .arkit import CHANNELS, CONTROL_PAIRS, CONTROLS

# Every channel but tongueOut has geometry on the rig.
GEOMETRY_CHANNELS: tuple[str, ...] = tuple(c for c in CHANNELS if c != "tongueOut")
RIG_SOURCE = "yunik1004/SAiD@bb7b18018358d3156569d8051f386943744a5ea0 ARKit reference rig (Apache-2.0)"


def used_landmarks() -> tuple[int, ...]:
    """Landmark numbers any control (and so the distance loss) measures, sorted."""
    return tuple(sorted({p for pairs in CONTROL_PAIRS.values() for pair in pairs for p in pair}))


def _read_obj_vertices(path: Path) -> np.ndarray:
    rows = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
    return np.asarray(rows, dtype=np.float64)


@dataclass(frozen=True)
class Rig:
    """Landmark geometry in centimetres.

    landmarks: (L,) landmark numbers (68-point scheme); vertices: (L,) rig vertex indices;
    neutral: (L, 3); deltas: (L, 51, 3), deltas[:, j] belongs to GEOMETRY_CHANNELS[j].
    """

    landmarks: np.ndarray
    vertices: np.ndarray
    neutral: np.ndarray
    deltas: np.ndarray

    @classmethod
    def load(cls, rig_dir: Path | str) -> "Rig":
        """Reads `landmarks68.txt` and `arkit/*.obj` from the data README's rig directory."""
        rig_dir = Path(rig_dir)
        all_vertices = [int(t) for t in (rig_dir / "landmarks68.txt").read_text().split()]
        landmarks = np.asarray(used_landmarks())
        vertices = np.asarray([all_vertices[i] for i in landmarks])
        neutral = _read_obj_vertices(rig_dir / "arkit" / "Neutral.obj")[vertices]
        deltas = np.stack(
            [_read_obj_vertices(rig_dir / "arkit" / f"{c}.obj")[vertices] - neutral for c in GEOMETRY_CHANNELS],
            axis=1,
        )
        return cls(landmarks, vertices, neutral * 100.0, deltas * 100.0)

    def _row(self, landmark: int) -> int:
        return int(np.searchsorted(self.landmarks, landmark))

    def points(self, weights: np.ndarray) -> np.ndarray:
        """(T, 52) weights in CHANNELS order -> (T, L, 3) landmark positions in cm."""
        w = np.asarray(weights, dtype=np.float64)[:, : len(GEOMETRY_CHANNELS)]  # tongueOut is last
        return self.neutral[None] + np.einsum("tj,ljk->tlk", w, self.deltas)

    def controls(self, weights: np.ndarray) -> np.ndarray:
        """(T, 52) weights -> (T, 12) control curves in cm, CONTROLS order."""
        p = self.points(np.atleast_2d(weights))
        out = np.empty((p.shape[0], len(CONTROLS)))
        for k, name in enumerate(CONTROLS):
            dists = [np.linalg.norm(p[:, self._row(a)] - p[:, self._row(b)], axis=-1) for a, b in CONTROL_PAIRS[name]]
            out[:, k] = np.mean(dists, axis=0)
        return out

    def to_bundle(self) -> dict:
        """The `geometry` table of bundle.json (see BUNDLE.md)."""
        return {
            "units": "cm",
            "source": RIG_SOURCE,
            "channels": list(GEOMETRY_CHANNELS),
            "landmarks": [
                {
                    "landmark": int(l),
                    "vertex": int(v),
                    "neutral": [float(x) for x in n],
                    "deltas": [[float(x) for x in d] for d in ds],
                }
                for l, v, n, ds in zip(self.landmarks, self.vertices, self.neutral, self.deltas)
            ],
        }


class TorchRig:
    """Differentiable controls on the rig, for the distance loss: (B, 52, T) weights -> (B, K, T) cm."""

    def __init__(self, rig: Rig, controls: tuple[str, ...]):
        import torch

        self.controls = tuple(controls)
        rows = sorted({rig._row(p) for c in self.controls for pair in CONTROL_PAIRS[c] for p in pair})
        self._pos = {int(rig.landmarks[r]): i for i, r in enumerate(rows)}
        self.neutral = torch.as_tensor(rig.neutral[rows], dtype=torch.float32)  # (L, 3)
        self.deltas = torch.as_tensor(rig.deltas[rows], dtype=torch.float32)    # (L, 51, 3)

    def __call__(self, w):
        import torch

        g = w[:, : self.deltas.shape[1]]                                        # (B, 51, T)
        p = self.neutral[None, :, :, None] + torch.einsum("bjt,ljk->blkt", g, self.deltas)  # (B, L, 3, T)
        out = []
        for c in self.controls:
            d = [torch.linalg.vector_norm(p[:, self._pos[a]] - p[:, self._pos[b]], dim=1) for a, b in CONTROL_PAIRS[c]]
            out.append(torch.stack(d).mean(0))                                  # (B, T)
        return torch.stack(out, dim=1)                                          # (B, K, T)
