//! `ControlRig`: blendshape weights -> the twelve control curves (centimetres), measured on the
//! bundle's reference geometry exactly as `models/BUNDLE.md` defines them: each landmark is
//! `neutral + Σ_j w_j · deltas[j]` (weights unclamped), a control is the mean Euclidean distance
//! over its landmark pairs.

use std::collections::HashMap;

use ndarray::{Array2, ArrayView1, ArrayView2};

use crate::bundle::{Bundle, Closure, Landmark};

/// The reference rig reduced to what the controls need.
#[derive(Debug, Clone)]
pub struct ControlRig {
    /// Control ids, bundle order.
    ids: Vec<String>,
    /// Neutral value of each control.
    neutral: Vec<f32>,
    /// Typical range of each control (1st, 99th percentile of the real takes).
    typical: Vec<[f32; 2]>,
    /// For each control, the gaps of its landmark pairs.
    pairs: Vec<Vec<Gap>>,
    /// Closure thresholds and targets, for the presets.
    closure: Closure,
    /// Typical blink length in model frames.
    blink_frames: usize,
    /// The model's frame rate, which `blink_frames` counts in.
    model_fps: f64,
}

impl ControlRig {
    /// Builds the rig from the bundle geometry; the bundle has been validated, so every pair
    /// names a landmark with geometry.
    pub fn from_bundle(bundle: &Bundle) -> ControlRig {
        let g = &bundle.geometry;
        let channel_index: HashMap<&str, usize> =
            bundle.channels.iter().enumerate().map(|(i, c)| (c.as_str(), i)).collect();
        let geo_to_canonical: Vec<Option<usize>> =
            g.channels.iter().map(|c| channel_index.get(c.as_str()).copied()).collect();
        let landmark = |lm: u32| g.landmarks.iter().find(|l| l.landmark == lm).expect("validated bundle");
        let pairs = bundle
            .controls
            .iter()
            .map(|c| c.pairs.iter().map(|[a, b]| Gap::between(landmark(*a), landmark(*b), &geo_to_canonical, bundle.channels.len())).collect())
            .collect();
        ControlRig {
            ids: bundle.controls.iter().map(|c| c.id.clone()).collect(),
            neutral: bundle.controls.iter().map(|c| c.neutral).collect(),
            typical: bundle.controls.iter().map(|c| c.typical_range).collect(),
            pairs,
            closure: bundle.closure.clone(),
            blink_frames: bundle.blink.duration_frames,
            model_fps: bundle.fps,
        }
    }

    /// Control ids in bundle order.
    pub fn ids(&self) -> &[String] {
        &self.ids
    }

    /// Index of a control id.
    pub fn index(&self, id: &str) -> Option<usize> {
        self.ids.iter().position(|c| c == id)
    }

    /// Neutral value of control `k`.
    pub fn neutral(&self, k: usize) -> f32 {
        self.neutral[k]
    }

    /// Typical range of control `k`.
    pub fn typical_range(&self, k: usize) -> [f32; 2] {
        self.typical[k]
    }

    /// Closure thresholds and targets.
    pub fn closure(&self) -> &Closure {
        &self.closure
    }

    /// Typical blink length in model frames.
    pub fn blink_frames(&self) -> usize {
        self.blink_frames
    }

    /// Half the typical blink (the bundle's whole model frames), as frames of an animation at
    /// `fps`, at least 1: the insert-blink preset's default ramp.
    pub fn half_blink_frames(&self, fps: f64) -> usize {
        let secs = (self.blink_frames / 2) as f64 / self.model_fps;
        ((secs * fps).round() as usize).max(1)
    }

    /// `(T, 52)` canonical weights -> `(T, K)` controls.
    pub fn measure(&self, weights: ArrayView2<f32>) -> Array2<f32> {
        let all: Vec<usize> = (0..self.ids.len()).collect();
        self.measure_controls(weights, &all)
    }

    /// `(T, 52)` canonical weights -> `(T, K)` with only controls `ks` measured (the other
    /// columns are 0): a region's fidelity check needs its own controls only.
    pub fn measure_controls(&self, weights: ArrayView2<f32>, ks: &[usize]) -> Array2<f32> {
        let mut out = Array2::zeros((weights.nrows(), self.ids.len()));
        for (t, w) in weights.rows().into_iter().enumerate() {
            for &k in ks {
                let sum: f64 = self.pairs[k].iter().map(|gap| norm(&gap.at(w))).sum();
                out[[t, k]] = (sum / self.pairs[k].len() as f64) as f32;
            }
        }
        out
    }

    /// Controls `ks` at one frame `w` into `out` (len ks), without allocating: the projection's
    /// line search evaluates them up to about a hundred times per edited frame. Same arithmetic
    /// as the distances [`ControlRig::linearise`] differentiates.
    pub fn values_into(&self, w: ArrayView1<f32>, ks: &[usize], out: &mut [f64]) {
        for (slot, &k) in out.iter_mut().zip(ks) {
            let n = self.pairs[k].len() as f64;
            *slot = self.pairs[k].iter().map(|gap| norm(&gap.at(w)).max(1e-9) / n).sum();
        }
    }

    /// Linearises controls `ks` in canonical channels `channels` at one frame `w`, into `out`
    /// (its buffers are reused, so that projecting a frame allocates nothing per iteration):
    /// - `gap_j`, `gap_r`: the landmark gap vectors as a linear system, one row per gap
    ///   component, such that `gap_j Δw = gap_r` scales every gap of control `ks[i]` to `goal[i]`
    ///   (its current direction kept). Gap vectors are linear in the weights, so this converges
    ///   where the distance itself, not smooth where lips meet, does not;
    /// - `dist_j`: the derivatives of the controls themselves, `(len ks, len channels)`.
    pub fn linearise(&self, w: ArrayView1<f32>, ks: &[usize], channels: &[usize], goal: &[f64], out: &mut Linearisation) {
        self.linearise_as(w, ks, channels, Some(goal), out);
    }

    /// [`ControlRig::linearise`]'s `dist_j` alone (`gap_j` and `gap_r` left empty).
    pub fn distance_derivatives(&self, w: ArrayView1<f32>, ks: &[usize], channels: &[usize], out: &mut Linearisation) {
        self.linearise_as(w, ks, channels, None, out);
    }

    /// The gap system too when `goal` is given.
    fn linearise_as(&self, w: ArrayView1<f32>, ks: &[usize], channels: &[usize], goal: Option<&[f64]>, out: &mut Linearisation) {
        let rows: usize = if goal.is_some() { ks.iter().map(|&k| 3 * self.pairs[k].len()).sum() } else { 0 };
        let Linearisation { gap_j, gap_r, dist_j, gaps } = out;
        zeroed(gap_j, (rows, channels.len()));
        zeroed(dist_j, (ks.len(), channels.len()));
        gap_r.clear();
        for (i, &k) in ks.iter().enumerate() {
            let n = self.pairs[k].len() as f64;
            gaps.clear();
            gaps.extend(self.pairs[k].iter().map(|gap| gap.at(w)));
            let mean: f64 = gaps.iter().map(norm).sum::<f64>() / n;
            for (gap, diff) in self.pairs[k].iter().zip(gaps.iter()) {
                let d = norm(diff).max(1e-9);
                if let Some(goal) = goal {
                    let (row0, scale) = (gap_r.len(), goal[i] / mean.max(1e-9));
                    (0..3).for_each(|x| gap_r.push((scale - 1.0) * diff[x]));
                    for (j, &c) in channels.iter().enumerate() {
                        (0..3).for_each(|x| gap_j[[row0 + x, j]] = gap.by_channel[c][x]);
                    }
                }
                for (j, &c) in channels.iter().enumerate() {
                    let delta = gap.by_channel[c];
                    dist_j[[i, j]] += (diff[0] * delta[0] + diff[1] * delta[1] + diff[2] * delta[2]) / d / n;
                }
            }
        }
    }
}

/// The buffers of [`ControlRig::linearise`], reused from one call to the next.
#[derive(Debug, Clone, Default)]
pub struct Linearisation {
    /// `(3 · pairs of ks, len channels)`: the gap system.
    pub gap_j: Array2<f64>,
    /// The gap system's right-hand side.
    pub gap_r: Vec<f64>,
    /// `(len ks, len channels)`: derivatives of the controls.
    pub dist_j: Array2<f64>,
    /// The current gap vectors of one control's pairs.
    gaps: Vec<[f64; 3]>,
}

/// Makes `a` a zero matrix of `shape`, reusing its buffer when the shape is unchanged.
fn zeroed(a: &mut Array2<f64>, shape: (usize, usize)) {
    if a.dim() == shape {
        a.fill(0.0);
    } else {
        *a = Array2::zeros(shape);
    }
}

/// One landmark pair's gap, first landmark minus second: `rest + Σ_c w_c · deltas_c`, linear
/// in the weights. The projection evaluates gaps thousands of times per drag step, so a pair
/// is stored as its gap rather than as two landmarks: half the channels to sum, one vector.
#[derive(Debug, Clone)]
struct Gap {
    /// The gap on the neutral face.
    rest: [f64; 3],
    /// (canonical channel, delta of the gap), channels that move neither landmark dropped.
    deltas: Vec<(usize, [f64; 3])>,
    /// The delta of every canonical channel (zero for those dropped above), for the Jacobian.
    by_channel: Vec<[f64; 3]>,
}

impl Gap {
    /// The gap from landmark `b` to landmark `a`; `geo_to_canonical` maps the geometry's
    /// channels.
    fn between(a: &Landmark, b: &Landmark, geo_to_canonical: &[Option<usize>], channels: usize) -> Gap {
        let rest = std::array::from_fn(|x| a.neutral[x] - b.neutral[x]);
        let moved = a.deltas.iter().zip(&b.deltas).zip(geo_to_canonical);
        let deltas: Vec<(usize, [f64; 3])> = moved
            .filter_map(|((da, db), c)| c.filter(|_| da.iter().chain(db).any(|v| *v != 0.0)).map(|c| (c, std::array::from_fn(|x| da[x] - db[x]))))
            .collect();
        let mut by_channel = vec![[0.0; 3]; channels];
        deltas.iter().for_each(|(c, d)| by_channel[*c] = *d);
        Gap { rest, deltas, by_channel }
    }

    /// The gap at weights `w`, summed in two interleaved halves: one chain of dependent adds
    /// would wait on every add in turn.
    fn at(&self, w: ArrayView1<f32>) -> [f64; 3] {
        let (mut even, mut odd) = ([0.0f64; 3], [0.0f64; 3]);
        let mut terms = self.deltas.chunks_exact(2);
        for two in &mut terms {
            let ((c0, d0), (c1, d1)) = (&two[0], &two[1]);
            let (w0, w1) = (f64::from(w[*c0]), f64::from(w[*c1]));
            (0..3).for_each(|x| {
                even[x] += w0 * d0[x];
                odd[x] += w1 * d1[x];
            });
        }
        for (c, d) in terms.remainder() {
            let wc = f64::from(w[*c]);
            (0..3).for_each(|x| even[x] += wc * d[x]);
        }
        std::array::from_fn(|x| self.rest[x] + (even[x] + odd[x]))
    }
}

/// The Euclidean length of `v`.
fn norm(v: &[f64; 3]) -> f64 {
    (v[0].powi(2) + v[1].powi(2) + v[2].powi(2)).sqrt()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::pipeline::testutil::{default_bundle, synthetic_bundle};

    #[test]
    fn synthetic_rig_measures_distances() {
        let b = synthetic_bundle();
        let rig = ControlRig::from_bundle(&b);
        let mut w = Array2::zeros((2, b.channels.len()));
        w[[1, 17]] = 1.0; // jawOpen moves landmark 1 by +1 cm in y on the synthetic rig
        let c = rig.measure(w.view());
        let n = crate::pipeline::testutil::SYNTH_NEUTRAL;
        assert!((c[[0, 0]] - n).abs() < 1e-6);
        assert!((c[[1, 0]] - (n + 1.0)).abs() < 1e-6);
    }

    #[test]
    fn control_derivatives_match_finite_differences() {
        let Some((bundle, _)) = default_bundle() else { return };
        let rig = ControlRig::from_bundle(&bundle);
        let mut w = ndarray::Array1::from_elem(bundle.channels.len(), 0.2f32);
        w[17] = 0.6;
        let ks = [0, 6];
        let chans = [17, 18, 0];
        let mut lin = Linearisation::default();
        rig.linearise(w.view(), &ks, &chans, &[1.0, 1.0], &mut lin);
        let jac = &lin.dist_j;
        for (j, &c) in chans.iter().enumerate() {
            let mut up = w.clone();
            up[c] += 1e-3;
            let m0 = rig.measure(w.view().insert_axis(ndarray::Axis(0)));
            let m1 = rig.measure(up.view().insert_axis(ndarray::Axis(0)));
            for (i, &k) in ks.iter().enumerate() {
                let fd = f64::from(m1[[0, k]] - m0[[0, k]]) / 1e-3;
                assert!((fd - jac[[i, j]]).abs() < 2e-2, "d{k}/d{c}: {fd} vs {}", jac[[i, j]]);
            }
        }
    }

    #[test]
    fn controls_match_python_test_vectors() {
        let Some((bundle, vectors)) = default_bundle() else { return };
        let rig = ControlRig::from_bundle(&bundle);
        let cases = vectors["controls"].as_array().expect("controls vectors");
        assert!(!cases.is_empty());
        for (n, case) in cases.iter().enumerate() {
            let w: Vec<f32> = serde_json::from_value(case["weights"].clone()).unwrap();
            let expected: Vec<f32> = serde_json::from_value(case["controls"].clone()).unwrap();
            let w = Array2::from_shape_vec((1, w.len()), w).unwrap();
            let got = rig.measure(w.view());
            for (k, e) in expected.iter().enumerate() {
                let d = (got[[0, k]] - e).abs();
                assert!(d <= 1e-5, "case {n} control {}: {} vs {e}", rig.ids()[k], got[[0, k]]);
            }
        }
    }
}
