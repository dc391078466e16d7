//! facedit-service: edits facial animation (ARKit blendshape weights) through a few intuitive
//! control curves, with per-region neural networks (see `DESIGN.md` for the layout).

pub mod bundle;
pub mod pipeline;
pub mod runtime;
