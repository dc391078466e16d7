//! Linear resampling by time between the caller's frames and the model's uniform grid.
//!
//! The caller's frames may be irregular (dropped frames in a take), so the source is a list of
//! frame times; the model grid is uniform at the bundle's rate. When the caller is already uniform
//! at the model rate the mapping is the identity, bit for bit.

use ndarray::{Array2, ArrayView2};

/// Most model frames per caller frame: frame rates down to an eighth of the model's (3.75 fps
/// for a 30 fps bundle) are accepted at any length.
pub const MAX_UPSAMPLING: usize = 8;
/// Model frames allowed on top of that, for the gaps of dropped frames (5 minutes at 30 fps;
/// the tracking-lost rows of a Live Link Face take count as rows, so their gaps are free).
pub const MAX_EXTRA_MODEL_FRAMES: usize = 9000;
/// Model frames a tracking-lost row may stand for: Live Link Face writes one per capture frame
/// (24 fps or more, 1.25 model frames at most), with room to spare.
pub const MODEL_FRAMES_PER_LOST_ROW: usize = 2;

/// The mapping between one animation's frame times and the model grid.
#[derive(Debug, Clone)]
pub struct Timeline {
    /// Caller frame times in seconds, non-decreasing, first = 0.
    times: Vec<f64>,
    /// Model frame rate.
    model_fps: f64,
    /// Number of model frames covering the caller's span.
    model_len: usize,
    /// Caller frames are exactly the model frames.
    identity: bool,
}

impl Timeline {
    /// A timeline for caller frames at `times` (seconds) against a model grid at `model_fps`.
    /// `caller_fps` is only used to detect the identity case.
    pub fn new(times: Vec<f64>, caller_fps: f64, model_fps: f64) -> Timeline {
        let n = times.len().max(1);
        let uniform = times.iter().enumerate().all(|(i, t)| *t == i as f64 / caller_fps);
        let identity = uniform && caller_fps == model_fps;
        let last = times.last().copied().unwrap_or(0.0);
        // The grid reaches the last caller frame (one model frame past it when it falls between
        // two), so that the networks see an edit of the last frames: a grid that stopped short
        // left the last frame to the projection alone, a step. A small tolerance so that
        // 201 / 30 * 30 still yields 202 frames. Saturates rather than wraps: a span of absurd
        // length must reach `within_work_bound` as such.
        let model_len = if identity { n } else { ((last * model_fps - 1e-6).ceil().max(0.0) as usize).saturating_add(1) };
        Timeline { times, model_fps, model_len, identity }
    }

    /// Whether the model grid stays within the work a request of `frames` frames and `lost`
    /// tracking-lost rows may cause: at most [`MAX_UPSAMPLING`] model frames per frame,
    /// [`MODEL_FRAMES_PER_LOST_ROW`] per lost row, plus [`MAX_EXTRA_MODEL_FRAMES`] (for
    /// dropped-frame gaps). A tiny request with a tiny frame rate or a timecode jump of hours
    /// would otherwise make millions of model frames, and a body of lost rows spread apart
    /// would buy the slow-take allowance without a frame.
    pub fn within_work_bound(&self, frames: usize, lost: usize) -> bool {
        let allowed = frames.saturating_mul(MAX_UPSAMPLING).saturating_add(lost.saturating_mul(MODEL_FRAMES_PER_LOST_ROW));
        self.model_len <= allowed.saturating_add(MAX_EXTRA_MODEL_FRAMES)
    }

    /// Seconds from the first caller frame to the last.
    pub fn span_secs(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// A uniform timeline of `len` frames at `fps`.
    pub fn uniform(len: usize, fps: f64, model_fps: f64) -> Timeline {
        Timeline::new((0..len).map(|i| i as f64 / fps).collect(), fps, model_fps)
    }

    /// Number of caller frames.
    pub fn caller_len(&self) -> usize {
        self.times.len()
    }

    /// Number of model frames.
    pub fn model_len(&self) -> usize {
        self.model_len
    }

    /// True when no interpolation happens.
    pub fn is_identity(&self) -> bool {
        self.identity
    }

    /// `(T, C)` caller frames -> `(Tm, C)` model frames.
    pub fn to_model(&self, x: ArrayView2<f32>) -> Array2<f32> {
        self.to_model_range(x, 0, self.model_len)
    }

    /// `(T, C)` caller frames -> model frames `ma..mb`, `(mb - ma, C)`.
    pub fn to_model_range(&self, x: ArrayView2<f32>, ma: usize, mb: usize) -> Array2<f32> {
        if self.identity {
            return x.slice(ndarray::s![ma..mb, ..]).to_owned();
        }
        let mut out = Array2::zeros((mb - ma, x.ncols()));
        let t0 = ma as f64 / self.model_fps;
        let mut j = self.times.partition_point(|t| *t <= t0).saturating_sub(1);
        for i in ma..mb {
            let t = i as f64 / self.model_fps;
            while j + 1 < self.times.len() && self.times[j + 1] <= t {
                j += 1;
            }
            let (a, b, u) = self.bracket(j, t);
            lerp_row(&mut out, i - ma, x, a, b, u);
        }
        out
    }

    /// `(Tm, C)` model frames -> `(b - a, C)` caller frames `a..b`.
    pub fn to_caller(&self, y: ArrayView2<f32>, a: usize, b: usize) -> Array2<f32> {
        self.to_caller_window(y, 0, a, b)
    }

    /// Like `to_caller` for model frames `offset..offset + y.nrows()` only; positions outside
    /// the window take its edge frame.
    pub fn to_caller_window(&self, y: ArrayView2<f32>, offset: usize, a: usize, b: usize) -> Array2<f32> {
        if self.identity {
            let (lo, hi) = (a - offset.min(a), b - offset.min(b));
            return y.slice(ndarray::s![lo..hi, ..]).to_owned();
        }
        let mut out = Array2::zeros((b - a, y.ncols()));
        let last = y.nrows().saturating_sub(1);
        for j in a..b {
            let p = (self.times[j] * self.model_fps - offset as f64).max(0.0);
            let i0 = (p.floor() as usize).min(last);
            let i1 = (i0 + 1).min(last);
            let u = (p - i0 as f64).clamp(0.0, 1.0) as f32;
            lerp_row(&mut out, j - a, y, i0, i1, u);
        }
        out
    }

    /// Model frames whose value depends on caller frames `a..b` (end exclusive).
    pub fn caller_to_model_span(&self, a: usize, b: usize) -> (usize, usize) {
        if self.identity {
            return (a, b);
        }
        let lo = self.times[a.saturating_sub(1)] * self.model_fps;
        let hi = self.times[b.min(self.times.len() - 1)] * self.model_fps;
        (lo.floor() as usize, ((hi.ceil() as usize) + 1).min(self.model_len))
    }

    /// Caller frames whose value depends on model frames `a..b` (end exclusive).
    pub fn model_to_caller_span(&self, a: usize, b: usize) -> (usize, usize) {
        if self.identity {
            return (a, b);
        }
        let lo = (a as f64 - 1.0) / self.model_fps;
        let hi = b as f64 / self.model_fps;
        let start = self.times.partition_point(|t| *t <= lo);
        let end = self.times.partition_point(|t| *t < hi);
        (start, end.max(start))
    }

    /// Caller frames around time `t` and the interpolation weight of the second.
    fn bracket(&self, j: usize, t: f64) -> (usize, usize, f32) {
        let k = (j + 1).min(self.times.len() - 1);
        let (ta, tb) = (self.times[j], self.times[k]);
        let u = if tb > ta { ((t - ta) / (tb - ta)).clamp(0.0, 1.0) } else { 0.0 };
        (j, k, u as f32)
    }
}

fn lerp_row(out: &mut Array2<f32>, row: usize, src: ArrayView2<f32>, a: usize, b: usize, u: f32) {
    for c in 0..src.ncols() {
        let (va, vb) = (src[[a, c]], src[[b, c]]);
        // Exact copies at u = 0 keep constant stretches bit-identical.
        out[[row, c]] = if u == 0.0 { va } else { va + (vb - va) * u };
    }
}

/// Resamples a uniform `(T, C)` curve set from `from_fps` to `to_fps` over the same duration.
pub fn resample_uniform(x: ArrayView2<f32>, from_fps: f64, to_fps: f64) -> Array2<f32> {
    Timeline::uniform(x.nrows(), from_fps, to_fps).to_model(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn ramp(t: usize) -> Array2<f32> {
        Array2::from_shape_fn((t, 2), |(i, c)| (i as f32 * 0.1).sin() + c as f32)
    }

    #[test]
    fn identity_when_rates_match() {
        let x = ramp(50);
        let tl = Timeline::uniform(50, 30.0, 30.0);
        assert!(tl.is_identity());
        assert_eq!(tl.to_model(x.view()), x);
        assert_eq!(tl.to_caller(x.view(), 0, 50), x);
    }

    #[test]
    fn round_trip_60_to_30_and_back_is_close_on_smooth_curves() {
        let x = ramp(121);
        let tl = Timeline::uniform(121, 60.0, 30.0);
        let m = tl.to_model(x.view());
        assert_eq!(m.nrows(), 61);
        let back = tl.to_caller(m.view(), 0, 121);
        let err = (&back - &x).mapv(f32::abs).fold(0.0f32, |a, b| a.max(*b));
        // Linear interpolation of sin(0.1 t) sampled every 2 frames: error ≤ h²/8 = 0.005.
        assert!(err < 6e-3, "round trip error {err}");
        // Frames on the shared grid come back exactly.
        assert_eq!(back.row(40), x.row(40));
    }

    #[test]
    fn round_trip_30_to_60_and_back_is_exact() {
        let x = ramp(40);
        let up = resample_uniform(x.view(), 30.0, 60.0);
        let back = resample_uniform(up.view(), 60.0, 30.0);
        let err = (&back - &x).mapv(f32::abs).fold(0.0f32, |a, b| a.max(*b));
        assert!(err < 1e-6, "{err}");
    }

    #[test]
    fn gaps_are_resampled_by_time() {
        // Frame 2 is dropped: times 0, 1, 3, 4 (at 1 fps); a linear ramp in time survives.
        let times = vec![0.0, 1.0, 3.0, 4.0];
        let x = Array2::from_shape_vec((4, 1), vec![0.0, 1.0, 3.0, 4.0]).unwrap();
        let tl = Timeline::new(times, 1.0, 1.0);
        let m = tl.to_model(x.view());
        assert_eq!(m.column(0).to_vec(), vec![0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(tl.to_caller(m.view(), 0, 4), x);
    }

    #[test]
    fn spans_cover_their_dependencies() {
        let tl = Timeline::uniform(120, 60.0, 30.0);
        let (a, b) = tl.caller_to_model_span(40, 44);
        assert!(a <= 19 && b >= 23, "{a}..{b}");
        let (c, d) = tl.model_to_caller_span(20, 22);
        assert!(c <= 39 && d >= 44, "{c}..{d}");
    }
}
