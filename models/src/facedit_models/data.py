"""Takes: real Live Link Face captures and generated material, in one in-memory form.

Every take carries a `kind` so real and generated material stay apart in every report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Take kinds. Only REAL takes are ever used for reported metrics.
REAL = "real"
MIRRORED = "mirrored"          # left/right swap of a real take
WARPED = "warped"              # time warp / amplitude jitter of a real take
PROCEDURAL = "procedural-speech"
FACEGOOD = "facegood-mapped"   # real speech timing solved on another rig, mapped onto ARKit


@dataclass
class Take:
    """One performance at a uniform frame rate.

    weights: (T, 52) float32 in arkit.CHANNELS order; rotations: (T, 9) in arkit.ROTATIONS order
    (radians as exported), or None when the source has none.
    """

    id: str                      # e.g. "alexdjulin/apfel" or "procedural/0007"
    kind: str                    # one of the kinds above
    fps: float
    weights: np.ndarray
    rotations: np.ndarray | None = None
    source: str = ""             # repository@commit or generator name
    license: str = ""
    path: str = ""               # relative to the data root, for real takes
    meta: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.weights.shape[0])

    @property
    def seconds(self) -> float:
        return self.frames / self.fps
