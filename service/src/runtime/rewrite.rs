//! Graph rewrites applied once at load, each replacing what tract-core 0.23.10 runs slowly on
//! these networks with plain float ops or one op of ours. Every rewrite computes the same
//! products, sums and kernels in the same order as the ops it replaces, so outputs are bit for bit
//! those of the plain import (a test compares both; BENCHMARKS.md, sixth session, has the timings).

use std::sync::OnceLock;

use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::cnn::{Deconv, KernelFormat, PaddingSpec};
use tract_onnx::tract_core::ops::logic::Iff;
use tract_onnx::tract_core::ops::math;
use tract_onnx::tract_core::ops::nn::DataFormat;
use tract_onnx::tract_core::tract_linalg::element_wise::ElementWise;
use tract_onnx::tract_core::tract_linalg::routines::Func;

/// tract-onnx expands ONNX `Elu` (alpha 1) into `Iff(0 < x, x, exp(x) − 1)`: a bool tensor and
/// a select per activation, about a fifth of the run time of these networks. The same function
/// is `max(x, exp(min(x, 0)) − 1)` (for x < 0, eˣ − 1 > x): the negative branch becomes one
/// [`EluNegative`] pass, and tract fuses the `max` into the next layer's batch norm. Returns how
/// many activations were rewritten; anything else is left alone.
pub(super) fn elu(model: &mut TypedModel) -> TractResult<usize> {
    let candidates: Vec<(usize, OutletId)> = model
        .nodes()
        .iter()
        .filter(|n| n.op_is::<Iff>() && n.inputs.len() == 3)
        .filter_map(|n| is_elu(model, n.inputs[0], n.inputs[1], n.inputs[2]).then_some((n.id, n.inputs[1])))
        .collect();
    for (id, x) in &candidates {
        let name = model.node(*id).name.clone();
        let mut patch = TypedModelPatch::default();
        let xt = patch.tap_model(model, *x)?;
        let neg = patch.wire_node(format!("{name}.negative"), EluNegative, &[xt])?[0];
        let out = patch.wire_node(format!("{name}.max"), math::max(), &[xt, neg])?[0];
        patch.shunt_outside(model, OutletId::new(*id, 0), out)?;
        patch.apply(model)?;
    }
    Ok(candidates.len())
}

/// `cond = 0 < x`, `neg = exp(x) − 1`: the ELU pattern with alpha 1.
fn is_elu(model: &TypedModel, cond: OutletId, x: OutletId, neg: OutletId) -> bool {
    let node = |o: OutletId| model.node(o.node);
    let is_scalar = |o: OutletId, v: f32| {
        model.outlet_fact(o).ok().and_then(|f| f.konst.clone()).is_some_and(|k| {
            k.len() == 1 && k.cast_to_scalar::<f32>().is_ok_and(|s| s == v)
        })
    };
    let c = node(cond);
    let n = node(neg);
    let lt = c.op().name() == "LT" && c.inputs.len() == 2 && c.inputs[1] == x && is_scalar(c.inputs[0], 0.0);
    let sub = n.op().name() == "Sub" && n.inputs.len() == 2 && is_scalar(n.inputs[1], 1.0);
    let exp = sub && node(n.inputs[0]).op().name() == "Exp" && node(n.inputs[0]).inputs.first() == Some(&x);
    lt && exp && model.outlet_fact(x).is_ok_and(|f| f.datum_type == f32::datum_type())
}

/// `exp(min(x, 0)) − 1` of f32 `x`, elementwise, in one pass over L1-sized chunks: tract's own
/// ops take three passes over the whole tensor (min, exp, minus one). The exponential is tract's
/// kernel for this host, as its `Exp` op runs it.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct EluNegative;

/// Elements per chunk: 16 KiB, in L1 between the three steps.
const ELU_CHUNK: usize = 4096;

impl EluNegative {
    fn exp() -> TractResult<&'static dyn ElementWise<f32>> {
        static EXP: OnceLock<Option<Box<dyn ElementWise<f32>>>> = OnceLock::new();
        EXP.get_or_init(|| Func::Exp.ew_f32().ok()).as_deref().context("no f32 exp kernel")
    }

    fn compute(x: &[f32], out: &mut [f32]) -> TractResult<()> {
        let exp = Self::exp()?;
        for (x, out) in x.chunks(ELU_CHUNK).zip(out.chunks_mut(ELU_CHUNK)) {
            for (o, &v) in out.iter_mut().zip(x) {
                *o = if v < 0.0 { v } else { 0.0 };
            }
            exp.run(out)?;
            for o in out.iter_mut() {
                *o -= 1.0;
            }
        }
        Ok(())
    }
}

impl Op for EluNegative {
    fn name(&self) -> StaticName {
        "FaceditEluNegative".into()
    }

    op_as_typed_op!();
}

impl EvalOp for EluNegative {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let input = args_1!(inputs);
        // `compute` writes every element.
        written_from(&input, input.shape(), Self::compute)
    }
}

impl TypedOp for EluNegative {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        Ok(tvec!(f32::fact(inputs[0].shape.clone())))
    }

    as_op!();
}

/// `models/`'s `Upsample` is a depthwise transposed convolution whose kernel equals its stride:
/// output frame `t·s + j` of channel `c` is `b[c] + x[c, t] · w[c, j]`. tract runs it as a
/// broadcast product into a `(C, s, T)` buffer, then scatters that into place (`DeconvSum`): two
/// passes and a buffer, 5% of a lower-face run at 1024 frames. This replaces each one by an
/// [`Upsample`], which writes each output once; returns how many. Any other transposed
/// convolution is left to tract.
pub(super) fn upsampling(model: &mut TypedModel) -> TractResult<usize> {
    let found: Vec<(usize, Upsample)> = model.nodes().iter().filter_map(|n| Some((n.id, Upsample::matching(model, n)?))).collect();
    for (id, op) in &found {
        let node = model.node(*id);
        let (name, input) = (node.name.clone(), node.inputs[0]);
        let mut patch = TypedModelPatch::default();
        let x = patch.tap_model(model, input)?;
        let y = patch.wire_node(name, op.clone(), &[x])?[0];
        patch.shunt_outside(model, OutletId::new(*id, 0), y)?;
        patch.apply(model)?;
    }
    Ok(found.len())
}

/// `(N, C, T) → (N, C, T·stride)`: each frame repeated `stride` times, scaled per channel and
/// tap, plus a per-channel bias.
#[derive(Clone, Debug)]
struct Upsample {
    stride: usize,
    /// `w[c, j]`, channel-major: `C · stride` values.
    taps: Arc<Vec<f32>>,
    /// `b[c]`.
    bias: Arc<Vec<f32>>,
}

impl Upsample {
    /// The op standing for `node` when it is a 1-D depthwise transposed convolution of f32
    /// (batch, channels, frames), kernel equal to its stride, no padding, constant weights.
    fn matching(model: &TypedModel, node: &TypedNode) -> Option<Upsample> {
        let op = node.op_as::<Deconv>()?;
        let spec = &op.pool_spec;
        let stride = *spec.kernel_shape.first()?;
        let channels = spec.input_channels;
        let unpadded = match &spec.padding {
            PaddingSpec::Valid => true,
            PaddingSpec::Explicit(before, after) => before.iter().chain(after).all(|&p| p == 0),
            _ => false,
        };
        let geometry = spec.kernel_shape.len() == 1
            && spec.strides()[0] == stride
            && spec.dilations()[0] == 1
            && op.adjustments.iter().all(|&a| a == 0)
            && unpadded
            && spec.data_format == DataFormat::NCHW
            && op.kernel_format == KernelFormat::OIHW
            && op.group == channels
            && spec.output_channels == channels
            && node.inputs.len() == 3
            && model.outlet_fact(node.inputs[0]).is_ok_and(|f| f.datum_type == f32::datum_type());
        if !geometry {
            return None;
        }
        let konst = |slot: usize| model.outlet_fact(node.inputs[slot]).ok()?.konst.clone();
        let (kernel, bias) = (konst(1)?, konst(2)?);
        if kernel.shape() != [channels, 1, stride] {
            return None;
        }
        let taps = kernel.cast_to::<f32>().ok()?.try_as_plain_ram().ok()?.as_slice::<f32>().ok()?.to_vec();
        let bias = bias.cast_to::<f32>().ok()?.try_as_plain_ram().ok()?.as_slice::<f32>().ok()?.to_vec();
        let bias = match bias.len() {
            1 => vec![bias[0]; channels],
            n if n == channels => bias,
            _ => return None,
        };
        Some(Upsample { stride, taps: Arc::new(taps), bias: Arc::new(bias) })
    }

    /// Upsamples `(N, C, T)` contiguous `input` into `output`, `(N, C, T·stride)`.
    fn upsample(&self, input: &[f32], frames: usize, output: &mut [f32]) {
        match self.stride {
            2 => self.upsample_by::<2>(input, frames, output),
            _ => self.upsample_by_any(input, frames, output),
        }
    }

    /// [`Upsample::upsample`] for a stride known at compile time (`S == self.stride`): the
    /// models' own, which the compiler then vectorises.
    fn upsample_by<const S: usize>(&self, input: &[f32], frames: usize, output: &mut [f32]) {
        let channels = self.bias.len();
        let rows = input.chunks_exact(frames).zip(output.chunks_exact_mut(frames * S));
        for (row, (x, y)) in rows.enumerate() {
            let c = row % channels;
            let w: [f32; S] = self.taps[c * S..][..S].try_into().expect("S taps per channel");
            let b = self.bias[c];
            for (&v, out) in x.iter().zip(y.chunks_exact_mut(S)) {
                for j in 0..S {
                    // Bias plus product, as tract's `DeconvSum` sums them.
                    out[j] = b + v * w[j];
                }
            }
        }
    }

    fn upsample_by_any(&self, input: &[f32], frames: usize, output: &mut [f32]) {
        let (channels, stride) = (self.bias.len(), self.stride);
        let rows = input.chunks_exact(frames).zip(output.chunks_exact_mut(frames * stride));
        for (row, (x, y)) in rows.enumerate() {
            let c = row % channels;
            let (w, b) = (&self.taps[c * stride..][..stride], self.bias[c]);
            for (&v, out) in x.iter().zip(y.chunks_exact_mut(stride)) {
                for (o, &wj) in out.iter_mut().zip(w) {
                    *o = b + v * wj;
                }
            }
        }
    }
}

/// Equal when every weight is the same bit pattern (tract compares ops to share nodes), which
/// makes it an equivalence even with NaN weights.
impl PartialEq for Upsample {
    fn eq(&self, other: &Upsample) -> bool {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        self.stride == other.stride && bits(&self.taps) == bits(&other.taps) && bits(&self.bias) == bits(&other.bias)
    }
}

impl Eq for Upsample {}

impl Op for Upsample {
    fn name(&self) -> StaticName {
        "FaceditUpsample".into()
    }

    op_as_typed_op!();
}

impl EvalOp for Upsample {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let input = args_1!(inputs);
        let shape = input.shape();
        ensure!(shape.len() == 3 && shape[1] == self.bias.len(), "Upsample: input shape {shape:?}");
        let frames = shape[2];
        // `upsample` writes every element.
        written_from(&input, &[shape[0], shape[1], frames * self.stride], |x, out| {
            self.upsample(x, frames, out);
            Ok(())
        })
    }
}

impl TypedOp for Upsample {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let shape = &inputs[0].shape;
        ensure!(shape.rank() == 3, "Upsample: input of rank {}", shape.rank());
        Ok(tvec!(f32::fact([shape[0].clone(), shape[1].clone(), shape[2].clone() * self.stride as i64])))
    }

    as_op!();
}

/// The one output of an op of ours: an f32 tensor of `shape` that `write` fills from the f32
/// elements of `input`. `write` must write every element: the tensor starts uninitialised.
fn written_from(input: &TValue, shape: &[usize], write: impl FnOnce(&[f32], &mut [f32]) -> TractResult<()>) -> TractResult<TVec<TValue>> {
    // SAFETY: f32 has no invalid bit patterns, and every caller writes each element (above)
    // before the tensor leaves this function, so nothing reads an uninitialised value.
    let mut output = unsafe { Tensor::uninitialized::<f32>(shape)? };
    {
        let x = input.try_as_plain_ram()?;
        let mut out = output.try_as_plain_ram_mut()?;
        write(x.as_slice::<f32>()?, out.as_slice_mut::<f32>()?)?;
    }
    Ok(tvec!(output.into_tvalue()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `wire` (one input wire → one output wire) on `x` as an optimised tract plan.
    fn run_graph(x: &[f32], wire: impl Fn(&mut TypedModel, OutletId) -> TractResult<OutletId>) -> Vec<f32> {
        let mut model = TypedModel::default();
        let source = model.add_source("x", f32::fact([x.len()])).unwrap();
        let out = wire(&mut model, source).unwrap();
        model.select_output_outlets(&[out]).unwrap();
        let plan = model.into_optimized().unwrap().into_runnable().unwrap();
        let y = plan.run(tvec!(tensor1(x).into())).unwrap();
        y[0].try_as_plain_ram().unwrap().as_slice::<f32>().unwrap().to_vec()
    }

    #[test]
    fn the_fused_elu_branch_matches_tracts_min_exp_minus_one_bit_for_bit() {
        // Over two chunks and a ragged tail, through zero, tiny and large magnitudes.
        let x: Vec<f32> = (0..ELU_CHUNK + 1037)
            .map(|i| match i % 7 {
                0 => -0.0,
                1 => -1e-9 * i as f32,
                _ => (i as f32 * 0.173).sin() * 12.0 - 4.0,
            })
            .collect();
        let constant = |m: &mut TypedModel, name: &str, v: f32| m.add_const(name, tensor1(&[v]));
        let theirs = run_graph(&x, |m, x| {
            let zero = constant(m, "zero", 0.0)?;
            let one = constant(m, "one", 1.0)?;
            let y = m.wire_node("min0", math::min(), &[x, zero])?[0];
            let y = m.wire_node("exp", math::exp(), &[y])?[0];
            Ok(m.wire_node("minus1", math::sub(), &[y, one])?[0])
        });
        let ours = run_graph(&x, |m, x| Ok(m.wire_node("negative", EluNegative, &[x])?[0]));
        let bits = |v: &[f32]| v.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&ours), bits(&theirs));
    }

    #[test]
    fn every_frame_becomes_stride_frames_scaled_per_channel_and_tap() {
        let op = Upsample { stride: 2, taps: Arc::new(vec![1.0, 2.0, -1.0, 0.5]), bias: Arc::new(vec![0.0, 10.0]) };
        // (N=1, C=2, T=3)
        let input = [1.0, 2.0, 3.0, 4.0, 6.0, 8.0];
        let mut output = [0.0; 12];
        op.upsample(&input, 3, &mut output);
        assert_eq!(output, [1.0, 2.0, 2.0, 4.0, 3.0, 6.0, 6.0, 12.0, 4.0, 13.0, 2.0, 14.0]);
        let mut any_stride = [0.0; 12];
        op.upsample_by_any(&input, 3, &mut any_stride);
        assert_eq!(any_stride, output);
    }
}
