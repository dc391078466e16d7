//! The two data types of the pipeline: an `Animation` (blendshape weights and any other columns,
//! frame by frame) and `ControlCurves` (the control parameters in centimetres, frame by frame).

use ndarray::Array2;

use super::edit::MAX_CM;
use super::engine::PipelineError;
use super::livelink;

/// Frames of named columns at a frame rate, as the caller sent them.
#[derive(Debug, Clone, PartialEq)]
pub struct Animation {
    /// Frames per second of `frames`.
    pub fps: f64,
    /// Column names as the caller spelled them; their order is kept on the way out.
    pub names: Vec<String>,
    /// `(T, C)`: one row per frame, one column per name.
    pub frames: Array2<f32>,
    /// Live Link Face timecodes, one per frame, written back unchanged.
    pub timecodes: Option<Vec<String>>,
    /// Live Link Face's tracking-lost rows (a timecode, no values): not frames, but written back
    /// where they were, so that a CSV comes back with every row it had.
    pub lost: Vec<LostRow>,
    /// The CSV text this animation was read from, when it was: written back, its records that
    /// did not change come out byte for byte, and the unchanged cells of the others as they were.
    pub source: Option<std::sync::Arc<livelink::CsvSource>>,
}

/// A row of a Live Link Face CSV without values (tracking was lost there).
#[derive(Debug, Clone, PartialEq)]
pub struct LostRow {
    /// The frame it came before (`len()` when after the last).
    pub before: usize,
    pub timecode: String,
}

/// Control curves (centimetres on the reference rig), frame by frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlCurves {
    pub fps: f64,
    /// Control ids.
    pub names: Vec<String>,
    /// `(T, K)`.
    pub frames: Array2<f32>,
    /// The timecodes of the animation they were measured on, one per frame: they carry its
    /// timing (dropped frames) into a synthesis.
    pub timecodes: Option<Vec<String>>,
}

impl Animation {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.nrows()
    }

    /// True when the animation has no frame.
    pub fn is_empty(&self) -> bool {
        self.frames.nrows() == 0
    }

    /// Checks the invariants every pipeline entry point relies on; names the offending field.
    pub fn validate(&self) -> Result<(), PipelineError> {
        validate_fps(self.fps)?;
        validate_frames(&self.frames, self.names.len())?;
        if let Some(tc) = &self.timecodes {
            validate_timecodes(tc, self.len(), self.fps)?;
        }
        if let Some(i) = self.lost.iter().position(|l| l.before > self.len() || !is_timecode(&l.timecode)) {
            return Err(PipelineError::invalid(format!("lost[{i}]"), "a lost row needs a timecode and a frame it comes before"));
        }
        self.validate_lost_order()
    }

    /// Each lost row's timecode lies between the rows before and after it in the file's order
    /// (a stamp equal to a neighbour's passes): written back in its place, it must not turn
    /// the timecodes back.
    fn validate_lost_order(&self) -> Result<(), PipelineError> {
        let Some(tc) = &self.timecodes else { return Ok(()) };
        let mut rows: Vec<(Option<usize>, &str)> = Vec::with_capacity(tc.len() + self.lost.len());
        let mut lost = self.lost.iter().enumerate().peekable();
        for t in 0..=tc.len() {
            while let Some((i, l)) = lost.next_if(|(_, l)| l.before <= t) {
                rows.push((Some(i), &l.timecode));
            }
            if let Some(frame) = tc.get(t) {
                rows.push((None, frame));
            }
        }
        for pair in rows.windows(2) {
            let [(a, ta), (b, tb)] = [pair[0], pair[1]];
            let Some(i) = b.or(a) else { continue }; // two frames: `validate_timecodes` checks those
            if !is_not_before(tb, ta) {
                return Err(PipelineError::invalid(format!("lost[{i}]"), format!("{tb:?} comes before {ta:?}: a lost row's timecode lies between the rows around it")));
            }
        }
        Ok(())
    }

    /// Time of each frame in seconds from the first. Uniform (`i / fps`) unless the timecodes
    /// show dropped frames, in which case the timecodes give the times: the pipeline resamples by
    /// time, not by row.
    pub fn times(&self) -> Vec<f64> {
        frame_times(self.len(), self.fps, self.timecodes.as_deref())
    }
}

impl ControlCurves {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.nrows()
    }

    /// True when there is no frame.
    pub fn is_empty(&self) -> bool {
        self.frames.nrows() == 0
    }

    /// Checks fps, shape, values (distances: finite, in [0, [`MAX_CM`]] cm) and timecodes;
    /// names the offending field.
    pub fn validate(&self) -> Result<(), PipelineError> {
        validate_fps(self.fps)?;
        validate_frames(&self.frames, self.names.len())?;
        // Every control is a distance between landmarks.
        if let Some(((t, k), v)) = self.frames.indexed_iter().find(|(_, v)| !(0.0..=MAX_CM).contains(*v)) {
            return Err(PipelineError::invalid(format!("frames[{t}][{k}]"), format!("{v} cm is no distance in [0, {MAX_CM}] cm")));
        }
        match &self.timecodes {
            Some(tc) => validate_timecodes(tc, self.len(), self.fps),
            None => Ok(()),
        }
    }

    /// Time of each frame in seconds from the first, as [`Animation::times`].
    pub fn times(&self) -> Vec<f64> {
        frame_times(self.len(), self.fps, self.timecodes.as_deref())
    }
}

/// Uniform frame times (`i / fps`) unless the timecodes show dropped frames.
fn frame_times(len: usize, fps: f64, timecodes: Option<&[String]>) -> Vec<f64> {
    let uniform = || (0..len).map(|i| i as f64 / fps).collect();
    let Some(tc) = timecodes else { return uniform() };
    match livelink::timecode_times(tc) {
        Ok(tt) if tt.has_gaps => tt.times,
        _ => uniform(),
    }
}

/// One timecode per frame, each written back into CSV as it is: a newline or a comma in one
/// would break the file, and anything else is no timecode either. They must increase, as a
/// CSV's must (they give the frames' times), and give the frame rate `fps` says (within 1%):
/// written to CSV they are all that tells it.
fn validate_timecodes(tc: &[String], frames: usize, fps: f64) -> Result<(), PipelineError> {
    if tc.len() != frames {
        return Err(PipelineError::invalid("timecodes", format!("{} timecodes for {frames} frames", tc.len())));
    }
    if let Some(i) = tc.iter().position(|t| !is_timecode(t)) {
        return Err(PipelineError::invalid(format!("timecodes[{i}]"), format!("{:?} is not HH:MM:SS:FF.mmm", tc[i])));
    }
    if frames >= 2 {
        let times = livelink::timecode_times(tc)?;
        if !livelink::agrees_with(&times, fps) {
            return Err(PipelineError::invalid("timecodes", format!("the timecodes give {} frames per second, fps says {fps}", times.fps)));
        }
    }
    Ok(())
}

/// Whether timecode `b` is not earlier than `a` (both valid); a step back of more than 12
/// hours is the clock passing midnight.
fn is_not_before(b: &str, a: &str) -> bool {
    let (Some((sb, fb)), Some((sa, fa))) = (livelink::parse_timecode(b), livelink::parse_timecode(a)) else { return false };
    match sb - sa {
        d if d < -livelink::HALF_DAY_SECS => true,
        d if d > livelink::HALF_DAY_SECS => false,
        d => d > 0.0 || (d == 0.0 && fb >= fa),
    }
}

/// A timecode as a CSV field can carry it: `HH:MM:SS:FF.mmm`, no comma, no line break.
fn is_timecode(t: &str) -> bool {
    !t.contains(|c: char| c == ',' || c.is_control()) && livelink::parse_timecode(t).is_some()
}

/// A frame rate must be finite and not absurd: from one frame a second (a coarser animation
/// gives the networks nothing to follow) to 1000.
/// The frame rates an animation or control curves may have.
pub const MIN_FPS: f64 = 1.0;
/// See [`MIN_FPS`].
pub const MAX_FPS: f64 = 1000.0;

pub(crate) fn validate_fps(fps: f64) -> Result<(), PipelineError> {
    if !(fps.is_finite() && (MIN_FPS..=MAX_FPS).contains(&fps)) {
        // In exponent form when huge: 1e308 would print as 309 digits.
        let shown = if fps.abs() > 1e6 { format!("{fps:e}") } else { format!("{fps}") };
        return Err(PipelineError::invalid("fps", format!("{shown} is not a frame rate in [{MIN_FPS}, {MAX_FPS}]")));
    }
    Ok(())
}

/// At least one frame, one column per name, every value finite (`frames[t][c]` otherwise).
pub(crate) fn validate_frames(frames: &Array2<f32>, n_names: usize) -> Result<(), PipelineError> {
    if frames.nrows() == 0 {
        return Err(PipelineError::invalid("frames", "the animation has no frame"));
    }
    if n_names == 0 {
        return Err(PipelineError::invalid("names", "no column names"));
    }
    if frames.ncols() != n_names {
        return Err(PipelineError::invalid(
            "frames[0]",
            format!("{} values for {} names", frames.ncols(), n_names),
        ));
    }
    if let Some(((t, c), v)) = frames.indexed_iter().find(|(_, v)| !v.is_finite()) {
        let why = if v.is_infinite() { " (a number beyond ±3.4e38, the range of a 32-bit float, reads as one)" } else { "" };
        return Err(PipelineError::invalid(format!("frames[{t}][{c}]"), format!("{v} is not finite{why}")));
    }
    Ok(())
}

/// Builds a `(T, C)` array from rows, refusing ragged rows (`frames[t]`).
pub fn frames_from_rows(rows: &[Vec<f32>], n_cols: usize) -> Result<Array2<f32>, PipelineError> {
    let mut out = Array2::zeros((rows.len(), n_cols));
    for (t, row) in rows.iter().enumerate() {
        if row.len() != n_cols {
            return Err(PipelineError::invalid(
                format!("frames[{t}]"),
                format!("{} values, expected {n_cols}", row.len()),
            ));
        }
        for (c, v) in row.iter().enumerate() {
            out[[t, c]] = *v;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn anim(frames: Array2<f32>) -> Animation {
        let names = (0..frames.ncols()).map(|i| format!("c{i}")).collect();
        Animation { fps: 30.0, names, frames, timecodes: None, lost: vec![], source: None }
    }

    #[test]
    fn nan_is_refused_with_its_position() {
        let err = anim(array![[0.0, 1.0], [0.5, f32::NAN]]).validate().unwrap_err();
        assert!(matches!(err, PipelineError::Invalid { ref field, .. } if field == "frames[1][1]"));
    }

    #[test]
    fn empty_and_bad_fps_are_refused() {
        assert!(anim(Array2::zeros((0, 2))).validate().is_err());
        let mut a = anim(array![[0.0]]);
        for fps in [0.0, 1e-30, 0.99, 1000.5, f64::NAN] {
            a.fps = fps;
            assert!(matches!(a.validate(), Err(PipelineError::Invalid { ref field, .. }) if field == "fps"), "{fps}");
        }
        for fps in [MIN_FPS, 59.94, MAX_FPS] {
            a.fps = fps;
            assert!(a.validate().is_ok(), "{fps}");
        }
        let huge = validate_fps(1e308).unwrap_err().to_string();
        assert!(huge.contains("1e308 is not a frame rate in [1, 1000]"), "{huge}");
    }

    #[test]
    fn ragged_rows_are_refused() {
        let err = frames_from_rows(&[vec![0.0, 1.0], vec![0.0]], 2).unwrap_err();
        assert!(matches!(err, PipelineError::Invalid { ref field, .. } if field == "frames[1]"));
    }

    #[test]
    fn timecodes_must_be_timecodes() {
        let mut a = anim(Array2::zeros((2, 1)));
        for (bad, at) in [(["00:00:00:00.000", "x"], 1), (["00:00:00:00.000\n1", "00:00:00:01.000"], 0), (["00:00:00:00.000,", "00:00:00:01.000"], 0)] {
            a.timecodes = Some(bad.map(String::from).to_vec());
            assert!(matches!(a.validate(), Err(PipelineError::Invalid { field, .. }) if field == format!("timecodes[{at}]")), "{bad:?}");
        }
        a.timecodes = Some(["10:00:00:00.000", "10:00:00:01.000"].map(String::from).to_vec());
        assert!(a.validate().is_ok(), "within a second: 30 fps at a 30 fps timecode rate");
        // They give the frame rate fps says: measured where a second rolls over, else at any
        // standard timecode rate.
        let mut b = anim(Array2::zeros((3, 1)));
        b.timecodes = Some(["00:00:00:58.000", "00:00:00:59.000", "00:00:01:00.000"].map(String::from).to_vec());
        assert!(matches!(b.validate(), Err(PipelineError::Invalid { field, .. }) if field == "timecodes"), "60 fps timecodes, fps 30");
        b.fps = 60.0;
        assert!(b.validate().is_ok());
        b.timecodes = Some(["00:00:00:00.000", "00:00:00:00.030", "00:00:00:00.060"].map(String::from).to_vec());
        assert!(b.validate().is_err(), "2000 fps at 60, 800 at 24: no rate gives 60");
        // Two frames of a 30 fps take with a dropped frame between them.
        let mut c = anim(Array2::zeros((2, 1)));
        c.timecodes = Some(["16:48:39:57.243", "16:48:40:01.242"].map(String::from).to_vec());
        assert!(c.validate().is_ok(), "a short take's one step may be a dropped frame");
        // Steps of one and two frames across a second; two dropped frames across a second
        // (a roll that reads as 55, between 50 and 60: FF 54 says 60).
        let mut d = anim(Array2::zeros((3, 1)));
        d.timecodes = Some(["16:48:39:55.243", "16:48:39:57.243", "16:48:40:01.242"].map(String::from).to_vec());
        assert!(d.validate().is_ok(), "steps of 1 and 2 frames");
        c.timecodes = Some(["01:00:10:54.000", "01:00:11:00.000"].map(String::from).to_vec());
        c.fps = 20.0;
        assert!(c.validate().is_ok(), "one step of 3 frames at 20 fps, 60 fps timecodes");
        // Longer takes agree within 1%, or not at all.
        let mut e = anim(Array2::zeros((10, 1)));
        e.timecodes = Some((0..10).map(|t| format!("00:00:{:02}:{:02}.000", (2 * t + 50) / 60, (2 * t + 50) % 60)).collect());
        e.fps = 60.0;
        assert!(e.validate().is_err(), "30 fps steps are no 60 fps take");
    }

    #[test]
    fn times_are_uniform_without_timecodes() {
        let a = anim(Array2::zeros((3, 1)));
        assert_eq!(a.times(), vec![0.0, 1.0 / 30.0, 2.0 / 30.0]);
    }
}
