"""facedit_models: control curves -> ARKit blendshape weights (Berson et al. 2019), per face region.

# Layout
- `arkit`   channel, control and region vocabulary
- `data`    Live Link Face CSV reader, resampling, the fixed split (`Take`)
- `rig`     the reference rig: controls in cm (numpy, and differentiable in torch)
- `config`  dataclass configs
- `model`   U-Net regressor / autoencoder, Holden et al. baseline
- `train`   corpus, windows, the trainers, ridge floor, run directory
- `export`  ONNX + bundle.json + test vectors + checksums (BUNDLE.md)
- `evaluate` Table 1, Fig. 8, Fig. 9, HF retention on real test takes
- `cli`     `python -m facedit_models train | export | evaluate | synth-corpus`
"""

__version__ = "0.1.0"
