//! Live Link Face CSV ⇄ `Animation`.
//!
//! Layout: `Timecode,BlendShapeCount,<52 ARKit names>,<9 rotations>`. Columns are read by name
//! (case-insensitively; exports differ in order and in `BlendShapeCount` / `BlendshapeCount`).
//! The frame rate is derived from the timecodes `HH:MM:SS:FF.mmm` (FF counted at the timecode
//! rate, `.mmm` the sub-frame fraction), never assumed. Rotations and any unknown numeric columns
//! are kept as columns; timecodes are written back unchanged.

use std::borrow::Cow;

use ndarray::Array2;

use super::anim::{Animation, LostRow};
use super::engine::PipelineError;

/// Frame times recovered from timecodes.
#[derive(Debug, Clone, PartialEq)]
pub struct TimecodeTimes {
    /// Seconds from the first frame.
    pub times: Vec<f64>,
    /// Frame rate: the mean over the steps that are not gaps (at most 1.5 median steps),
    /// rounded to 0.01.
    pub fps: f64,
    /// Some step is longer than 1.5 median steps (dropped frames).
    pub has_gaps: bool,
    /// The timecode rate (FF per second) was measured where a second rolls over; a take that
    /// never crosses a second is read at 60, Live Link Face's rate, and its fps is a guess.
    pub rate_measured: bool,
}

/// Live Link Face's timecode rate: assumed where a take's timecodes do not tell theirs, given
/// to a one-frame take (nothing to derive its fps from), and written into synthesized timecodes.
const LIVE_LINK_TIMECODE_RATE: f64 = 60.0;

/// A step back of the clock by more than this (seconds) is a take passing midnight.
pub(crate) const HALF_DAY_SECS: f64 = 43_200.0;

/// Standard timecode rates, used to snap the rate measured at second boundaries.
const TIMECODE_RATES: [f64; 10] = [24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 72.0, 90.0, 100.0, 120.0];

/// One parsed timecode: whole seconds of the day and frames (with fraction) within the second.
pub(crate) fn parse_timecode(tc: &str) -> Option<(f64, f64)> {
    let mut parts = tc.trim().split([':', ';']);
    let mut num = || parts.next().and_then(|p| p.parse::<f64>().ok());
    let (h, m, s, ff) = (num()?, num()?, num()?, num()?);
    if parts.next().is_some() || [h, m, s, ff].iter().any(|v| !v.is_finite() || *v < 0.0) || h >= 24.0 || m >= 60.0 || s >= 60.0 {
        return None;
    }
    Some((h * 3600.0 + m * 60.0 + s, ff))
}

/// Recovers frame times and the frame rate from Live Link Face timecodes.
pub fn timecode_times(timecodes: &[String]) -> Result<TimecodeTimes, PipelineError> {
    let mut parsed = Vec::with_capacity(timecodes.len());
    for (i, tc) in timecodes.iter().enumerate() {
        let p = parse_timecode(tc).ok_or_else(|| {
            PipelineError::invalid(format!("timecodes[{i}]"), format!("{tc:?} is not HH:MM:SS:FF.mmm"))
        })?;
        parsed.push(p);
    }
    if parsed.len() < 2 {
        return Err(PipelineError::invalid("timecodes", "at least two frames are needed to derive fps"));
    }
    let (rate, rate_measured) = match timecode_rate(&parsed) {
        Some(rate) => (rate, true),
        None => (LIVE_LINK_TIMECODE_RATE, false),
    };
    if let Some(i) = parsed.iter().position(|(_, ff)| *ff >= rate) {
        return Err(PipelineError::invalid(format!("timecodes[{i}]"), format!("{:?}: frame {} is past the timecode rate ({rate})", timecodes[i], parsed[i].1)));
    }
    let mut times = Vec::with_capacity(parsed.len());
    let mut day = 0.0;
    for (i, (s, ff)) in parsed.iter().enumerate() {
        let t = s + day + ff / rate;
        // A take running past midnight wraps the clock.
        if i > 0 && t < times[i - 1] - HALF_DAY_SECS {
            day += 86_400.0;
        }
        times.push(s + day + ff / rate);
    }
    let t0 = times[0];
    times.iter_mut().for_each(|t| *t -= t0);
    Ok(TimecodeTimes { rate_measured, ..frame_rate(times)? })
}

/// Whether timecodes read as `times` give the frame rate `fps` (within 1%). When the timecode
/// rate was not measured, at any standard rate: the times scale with it.
pub fn agrees_with(times: &TimecodeTimes, fps: f64) -> bool {
    // Times were read at 60 when the rate was not measured; at rate r they are 60 / r as long.
    let scales: Vec<f64> = match times.rate_measured {
        true => vec![1.0],
        false => TIMECODE_RATES.iter().map(|rate| LIVE_LINK_TIMECODE_RATE / rate).collect(),
    };
    // A few frames tell no rate when a step is a dropped frame: there, every step must be a
    // whole number of frames at `fps`.
    let whole_frames = |scale: f64| {
        times.times.windows(2).all(|w| {
            let k = (w[1] - w[0]) * scale * fps;
            k.round() >= 1.0 && (k - k.round()).abs() <= 0.05
        })
    };
    let close = |scale: f64| (times.fps / scale / fps - 1.0).abs() <= 0.01;
    let short = times.times.len() <= SHORT_TAKE;
    scales.into_iter().any(|scale| close(scale) || (short && whole_frames(scale)))
}

/// Takes this short (frames) may hold a dropped frame in most of their steps.
const SHORT_TAKE: usize = 8;

/// The timecode rate: the FF count at which the second rolls over, measured at second
/// boundaries and snapped to a standard rate (None when the take never crosses a second).
fn timecode_rate(parsed: &[(f64, f64)]) -> Option<f64> {
    let steps: Vec<f64> = parsed.windows(2).filter(|w| w[0].0 == w[1].0).map(|w| w[1].1 - w[0].1).collect();
    let step = median(steps).unwrap_or(1.0);
    let rolls: Vec<f64> = parsed
        .windows(2)
        .filter(|w| w[1].0 == w[0].0 + 1.0)
        .map(|w| w[0].1 + step - w[1].1)
        .collect();
    let r = median(rolls)?;
    // A rate above every frame count seen (a roll measured across a dropped frame can fall
    // between two rates).
    let top = parsed.iter().map(|(_, ff)| *ff).fold(0.0, f64::max);
    TIMECODE_RATES.iter().copied().filter(|rate| *rate > top).min_by(|a, b| (*a - r).abs().total_cmp(&(*b - r).abs()))
}

/// fps from the steps that are not gaps; refuses non-increasing timecodes.
fn frame_rate(times: Vec<f64>) -> Result<TimecodeTimes, PipelineError> {
    let dts: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    if let Some(i) = dts.iter().position(|d| *d <= 0.0) {
        return Err(PipelineError::invalid(format!("timecodes[{}]", i + 1), "timecodes must increase"));
    }
    let med = median(dts.clone()).unwrap_or(1.0);
    let regular: Vec<f64> = dts.iter().copied().filter(|d| *d <= 1.5 * med).collect();
    let fps = regular.len() as f64 / regular.iter().sum::<f64>();
    let fps = (fps * 100.0).round() / 100.0;
    let has_gaps = regular.len() < dts.len();
    Ok(TimecodeTimes { times, fps, has_gaps, rate_measured: true })
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// The text of a Live Link Face CSV, as it was read.
#[derive(Debug, PartialEq)]
pub struct CsvSource {
    text: String,
}

/// A reader of Live Link Face CSV text: fields trimmed, rows of any length (lost rows are short).
fn reader(text: &str) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new().trim(csv::Trim::All).flexible(true).from_reader(text.as_bytes())
}

/// Where a CSV's columns are: the Timecode column, the value columns, and their names.
struct Columns {
    timecode: Option<usize>,
    /// Live Link Face's BlendShapeCount column.
    count: Option<usize>,
    values: Vec<usize>,
    names: Vec<String>,
}

impl Columns {
    fn of(headers: &csv::StringRecord) -> Columns {
        let timecode = headers.iter().position(|h| h.eq_ignore_ascii_case("timecode"));
        let count = headers.iter().position(|h| h.eq_ignore_ascii_case("blendshapecount"));
        let skip = |i: usize, h: &str| Some(i) == timecode || h.eq_ignore_ascii_case("blendshapecount");
        let values: Vec<usize> = headers.iter().enumerate().filter(|(i, h)| !skip(*i, h)).map(|(i, _)| i).collect();
        let names = values.iter().map(|&i| headers[i].to_owned()).collect();
        Columns { timecode, count, values, names }
    }
}

/// Parses a Live Link Face CSV. `fallback_fps` is used only when there is no Timecode column.
pub fn parse(text: &str, fallback_fps: Option<f64>) -> Result<Animation, PipelineError> {
    let mut reader = reader(text);
    let headers = reader.headers().map_err(|e| PipelineError::invalid("csv", e.to_string()))?.clone();
    if headers.iter().all(str::is_empty) {
        return Err(PipelineError::invalid("csv", "empty: no header row"));
    }
    let Columns { timecode: tc_col, count: count_col, values: cols, names } = Columns::of(&headers);
    // Before any row: a blank header (a trailing comma on every line) is the column's fault.
    if let Some(k) = names.iter().position(|n| n.trim().is_empty()) {
        return Err(PipelineError::invalid(format!("names[{k}]"), "a column needs a name (a trailing comma on each line?)"));
    }
    let mut values = Vec::new();
    let mut timecodes = Vec::new();
    let mut lost = Vec::new();
    // Each frame's and lost row's line in the file, for the errors found once all are read.
    let (mut lines, mut lost_lines) = (Vec::new(), Vec::new());
    for (t, record) in reader.records().enumerate() {
        let record = record.map_err(|e| PipelineError::invalid(format!("csv row {}", t + 2), e.to_string()))?;
        let t = timecodes.len().max(values.len() / names.len().max(1));
        // The file's own line in every message: frame indices skip tracking-lost rows and value
        // indices skip the Timecode and count columns, so neither finds the line in an editor.
        let line = record.position().map_or(0, csv::Position::line);
        if is_lost_frame(&record, &cols) {
            // Live Link Face writes `timecode,0` when tracking is lost: a dropped frame, kept
            // aside to be written back in its place. A count of values with none is no such
            // row but a damaged one.
            if let Some(n) = count_col.and_then(|c| record.get(c)).filter(|n| n.parse::<f64>().is_ok_and(|n| n != 0.0)) {
                return Err(PipelineError::invalid(format!("frames[{t}]"), format!("line {line}: BlendShapeCount is {n} but the row has no values (a row where tracking was lost has 0)")));
            }
            // One whose timecode is no timecode is dropped, as every lost row used to be.
            if let Some(tc) = tc_col.and_then(|c| record.get(c)).filter(|tc| parse_timecode(tc).is_some()) {
                lost.push(LostRow { before: t, timecode: tc.to_owned() });
                lost_lines.push(line);
            }
            continue;
        }
        if record.len() != headers.len() {
            return Err(PipelineError::invalid(format!("frames[{t}]"), format!("line {line}: {} fields, header has {}", record.len(), headers.len())));
        }
        lines.push(line);
        if let Some(c) = tc_col {
            timecodes.push(record.get(c).unwrap_or_default().to_owned());
        }
        for (k, &c) in cols.iter().enumerate() {
            let v = record.get(c).unwrap_or_default();
            let v: f32 = v.parse().map_err(|_| {
                PipelineError::invalid(format!("frames[{t}][{k}]"), format!("line {line}, column {}: {v:?} is not a number", names[k]))
            })?;
            values.push(v);
        }
    }
    let n = timecodes.len().max(if names.is_empty() { 0 } else { values.len() / names.len() });
    if n == 0 {
        return Err(PipelineError::invalid("frames", "the CSV has no frame rows"));
    }
    let frames = Array2::from_shape_vec((n, names.len()), values)
        .map_err(|e| PipelineError::invalid("csv", e.to_string()))?;
    let (fps, timecodes) = match tc_col {
        // One frame has no rate to derive: the fallback, else the timecode rate.
        Some(_) if timecodes.len() == 1 => (fallback_fps.unwrap_or(LIVE_LINK_TIMECODE_RATE), Some(timecodes)),
        Some(_) => (derived_fps(&timecodes).map_err(|e| at_line(e, (&lines, &lost_lines), &names))?, Some(timecodes)),
        None => (fallback_fps.ok_or_else(|| PipelineError::invalid("Timecode", "no Timecode column: a Live Link Face take's timecodes give its frame rate (send the take as JSON with fps otherwise)"))?, None),
    };
    let source = Some(std::sync::Arc::new(CsvSource { text: text.to_owned() }));
    let anim = Animation { fps, names, frames, timecodes, lost, source };
    anim.validate().map_err(|e| at_line(e, (&lines, &lost_lines), &anim.names))?;
    Ok(anim)
}

/// An error found after the rows were read (a value that is no finite number, a timecode out
/// of order) with the file's line, and the column for a value, in front of its message: its
/// field counts frames (or lost rows), which skip the other kind of row and the header.
fn at_line(e: PipelineError, (lines, lost_lines): (&[u64], &[u64]), names: &[String]) -> PipelineError {
    let PipelineError::Invalid { field, message } = e else { return e };
    let index = |prefix: &str| field.strip_prefix(prefix)?.split(']').next()?.parse::<usize>().ok();
    let line = index("frames[").or_else(|| index("timecodes[")).and_then(|t| lines.get(t));
    let Some(line) = line.or_else(|| index("lost[").and_then(|i| lost_lines.get(i))) else { return PipelineError::Invalid { field, message } };
    let column = field.strip_prefix("frames[").and_then(|r| r.split_once("][")).and_then(|(_, k)| k.trim_end_matches(']').parse::<usize>().ok());
    let message = match column.and_then(|k| names.get(k)) {
        Some(name) => format!("line {line}, column {name}: {message}"),
        None => format!("line {line}: {message}"),
    };
    PipelineError::Invalid { field, message }
}

/// The frame rate a CSV's timecodes give, refused on `timecodes` when it is no frame rate.
fn derived_fps(timecodes: &[String]) -> Result<f64, PipelineError> {
    let fps = timecode_times(timecodes)?.fps;
    super::anim::validate_fps(fps).map_err(|_| PipelineError::invalid("timecodes", format!("the timecodes give {fps} frames per second")))?;
    Ok(fps)
}

/// A row that carries none of the value columns.
fn is_lost_frame(record: &csv::StringRecord, cols: &[usize]) -> bool {
    cols.iter().all(|&c| record.get(c).is_none_or(|v| v.is_empty()))
}

/// Writes an animation as Live Link Face CSV: the original timecodes when it has them,
/// otherwise timecodes generated from `fps` at a 60 fps timecode rate.
pub fn write(anim: &Animation) -> Result<String, PipelineError> {
    anim.validate()?;
    let reserved = |n: &str| n.trim().eq_ignore_ascii_case("timecode") || n.trim().eq_ignore_ascii_case("blendshapecount");
    if let Some(i) = anim.names.iter().position(|n| reserved(n)) {
        return Err(PipelineError::invalid(format!("names[{i}]"), "a Live Link Face CSV reserves this column name"));
    }
    if let Some(text) = anim.source.as_deref().and_then(|src| rewrite(src, anim)) {
        return Ok(text);
    }
    // Flexible: a tracking-lost row is a timecode and a 0, as Live Link Face writes it.
    let mut w = csv::WriterBuilder::new().flexible(true).from_writer(Vec::new());
    let io = |e: csv::Error| PipelineError::invalid("csv", e.to_string());
    let mut header = vec!["Timecode".to_owned(), "BlendShapeCount".to_owned()];
    header.extend(anim.names.iter().cloned());
    w.write_record(&header).map_err(io)?;
    let count = anim.names.len().to_string();
    let mut lost = anim.lost.iter().peekable();
    let mut write_lost_before = |t: usize, w: &mut csv::Writer<Vec<u8>>| -> Result<(), PipelineError> {
        while let Some(row) = lost.next_if(|l| l.before <= t) {
            w.write_record([row.timecode.as_str(), "0"]).map_err(io)?;
        }
        Ok(())
    };
    for (t, row) in anim.frames.rows().into_iter().enumerate() {
        write_lost_before(t, &mut w)?;
        let tc = match &anim.timecodes {
            Some(tc) => tc[t].clone(),
            None => make_timecode(t as f64 / anim.fps),
        };
        let mut rec = vec![tc, count.clone()];
        // `{}` prints the shortest text that parses back to the same f32.
        rec.extend(row.iter().map(|v| format!("{v}")));
        w.write_record(&rec).map_err(io)?;
    }
    write_lost_before(anim.len(), &mut w)?;
    let bytes = w.into_inner().map_err(|e| PipelineError::invalid("csv", e.to_string()))?;
    String::from_utf8(bytes).map_err(|e| PipelineError::invalid("csv", e.to_string()))
}

/// The columns of a Live Link Face capture after `Timecode,BlendShapeCount`, in its order (the
/// app's export layout; importers of its takes may read columns by position).
pub const CAPTURE_COLUMNS: [&str; 61] = [
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft",
    "EyeSquintLeft", "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight",
    "EyeLookOutRight", "EyeLookUpRight", "EyeSquintRight", "EyeWideRight", "JawForward",
    "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel", "MouthPucker", "MouthRight",
    "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight",
    "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft",
    "MouthPressRight", "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft",
    "MouthUpperUpRight", "BrowDownLeft", "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft",
    "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft", "CheekSquintRight", "NoseSneerLeft",
    "NoseSneerRight", "TongueOut", "HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw",
    "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll",
];

/// A synthesized animation (ARKit channels, no CSV of its own) laid out as a Live Link Face
/// capture: [`CAPTURE_COLUMNS`] in order, the head and eye rotations (and any channel it does
/// not carry) held at 0, since control curves say nothing of them; a column the capture layout
/// does not name comes after. `BlendShapeCount` then reads 61, as in a capture.
pub fn synthesized_take(anim: Animation) -> Animation {
    let extra = anim.names.iter().filter(|n| !CAPTURE_COLUMNS.iter().any(|c| c.eq_ignore_ascii_case(n)));
    let names: Vec<String> = CAPTURE_COLUMNS.iter().map(|c| c.to_string()).chain(extra.cloned()).collect();
    let mut frames = Array2::zeros((anim.len(), names.len()));
    for (j, name) in names.iter().enumerate() {
        if let Some(c) = anim.names.iter().position(|n| n.eq_ignore_ascii_case(name)) {
            frames.column_mut(j).assign(&anim.frames.column(c));
        }
    }
    Animation { names, frames, ..anim }
}

/// `anim` written over the CSV it was read from: every record whose cells all hold the
/// animation's values is copied as it was (line ending, quoting, digits), the others with
/// only the changed cells rewritten (the others' text as it was, quotes and spaces kept).
/// `None` when the animation no longer fits its source (other columns, frames or timecodes).
fn rewrite(src: &CsvSource, anim: &Animation) -> Option<String> {
    let mut reader = reader(&src.text);
    let columns = Columns::of(reader.headers().ok()?);
    if columns.names != anim.names {
        return None;
    }
    let mut out = String::with_capacity(src.text.len());
    let mut start = usize::try_from(reader.position().byte()).ok()?;
    out.push_str(src.text.get(..start)?);
    let (mut t, mut record) = (0, csv::StringRecord::new());
    while reader.read_record(&mut record).ok()? {
        let end = usize::try_from(reader.position().byte()).ok()?;
        let raw = src.text.get(start..end)?;
        start = end;
        if is_lost_frame(&record, &columns.values) {
            out.push_str(raw);
            continue;
        }
        let timecode = columns.timecode.and_then(|c| record.get(c));
        if t >= anim.len() || timecode != anim.timecodes.as_ref().map(|tc| tc[t].as_str()) {
            return None;
        }
        let row = anim.frames.row(t);
        let same = |k: usize, c: usize| record.get(c).and_then(|v| v.parse::<f32>().ok()).is_some_and(|v| v.to_bits() == row[k].to_bits());
        let changed: Vec<(usize, usize)> = columns.values.iter().copied().enumerate().filter(|&(k, c)| !same(k, c)).collect();
        if changed.is_empty() {
            out.push_str(raw);
        } else {
            // The blank lines before it and its line ending, as they were.
            let body = raw.trim_start_matches(['\r', '\n']);
            let line = body.trim_end_matches(['\r', '\n']);
            out.push_str(&raw[..raw.len() - body.len()]);
            let raw_cells = raw_fields(line);
            let mut cells: Vec<Cow<str>> = match raw_cells.len() == record.len() {
                true => raw_cells.into_iter().map(Cow::Borrowed).collect(),
                // Not split as the reader split it (a quote inside an unquoted field): its
                // fields, quoted where they need it.
                false => record.iter().map(quoted).collect(),
            };
            for (k, c) in changed {
                // A number never needs quotes.
                cells[c] = format!("{}", row[k]).into();
            }
            out.push_str(&cells.join(","));
            out.push_str(&body[line.len()..]);
        }
        t += 1;
    }
    // What follows the last record: a CRLF file's last `\n` (the reader stops at its `\r`),
    // trailing blank lines.
    out.push_str(src.text.get(start..)?);
    (t == anim.len()).then_some(out)
}

/// The fields of one CSV record's text (no line ending) as written, quotes and spaces kept:
/// split at the commas outside quotes.
fn raw_fields(line: &str) -> Vec<&str> {
    let (mut fields, mut start, mut quoted) = (Vec::new(), 0, false);
    for (i, b) in line.bytes().enumerate() {
        match b {
            b'"' => quoted = !quoted,
            b',' if !quoted => {
                fields.push(&line[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    fields.push(&line[start..]);
    fields
}

/// A CSV field's text: quoted where it needs it.
fn quoted(field: &str) -> Cow<'_, str> {
    match field.contains([',', '"', '\n', '\r']) {
        true => format!("\"{}\"", field.replace('"', "\"\"")).into(),
        false => field.into(),
    }
}

/// `HH:MM:SS:FF.mmm` for `t` seconds at a 60 fps timecode rate.
fn make_timecode(t: f64) -> String {
    let whole = t.floor();
    let frames = (t - whole) * LIVE_LINK_TIMECODE_RATE;
    let (h, m, s) = (whole as u64 / 3600, whole as u64 / 60 % 60, whole as u64 % 60);
    format!("{h:02}:{m:02}:{s:02}:{:06.3}", frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "Timecode,BlendshapeCount,JawOpen,EyeBlinkLeft,HeadYaw\n\
        12:21:59:58.595,3,0.1,0.0,0.25\n\
        12:22:00:00.595,3,0.2,0.5,-0.125\n\
        12:22:00:02.595,3,0.3,1.0625,0.5\n\
        12:22:00:06.595,3,0.4,0.0,0.0\n\
        12:22:00:08.595,0\n";

    #[test]
    fn capture_columns_are_a_real_captures_and_a_synthesized_take_keeps_them() {
        if let Some(take) = crate::pipeline::testutil::real_take("alexdjulin/apfel.csv") {
            assert_eq!(take.names, CAPTURE_COLUMNS, "the layout of a Live Link Face export");
        }
        let names = vec!["jawOpen".to_owned(), "eyeBlinkLeft".to_owned(), "custom".to_owned()];
        let anim = Animation { fps: 30.0, names, frames: ndarray::array![[0.5, 0.25, 7.0]], timecodes: None, lost: vec![], source: None };
        let take = synthesized_take(anim);
        assert_eq!(take.names.len(), 62);
        assert_eq!((&take.names[..61], take.names[61].as_str()), (&CAPTURE_COLUMNS.map(String::from)[..], "custom"));
        let at = |name: &str| take.frames[[0, take.names.iter().position(|n| n == name).unwrap()]];
        assert_eq!((at("JawOpen"), at("EyeBlinkLeft"), at("custom"), at("HeadYaw")), (0.5, 0.25, 7.0, 0.0));
    }

    #[test]
    fn parses_by_name_and_derives_fps_with_gaps() {
        let a = parse(SAMPLE, None).unwrap();
        // The last row (tracking lost, no values) is not a frame; it is kept aside.
        assert_eq!(a.len(), 4);
        assert_eq!(a.lost, vec![LostRow { before: 4, timecode: "12:22:00:08.595".into() }]);
        assert_eq!(a.names, vec!["JawOpen", "EyeBlinkLeft", "HeadYaw"]);
        assert_eq!(a.fps, 30.0);
        assert_eq!(a.frames[[2, 1]], 1.0625);
        let tt = timecode_times(a.timecodes.as_ref().unwrap()).unwrap();
        assert!(tt.has_gaps);
        assert!((tt.times[3] - 4.0 / 30.0).abs() < 1e-3, "{:?}", tt.times);
    }

    #[test]
    fn round_trip_keeps_timecodes_rotations_and_values() {
        let a = parse(SAMPLE, None).unwrap();
        let text = write(&a).unwrap();
        assert!(text.contains("12:22:00:02.595"));
        let b = parse(&text, None).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn tracking_lost_rows_are_written_back_where_they_were() {
        let text = "Timecode,BlendShapeCount,JawOpen\n\
            00:00:00:00.000,0\n\
            00:00:00:01.000,1,0.1\n\
            00:00:00:02.000,0\n\
            00:00:00:03.000,0\n\
            00:00:00:04.000,1,0.4\n";
        let a = parse(text, None).unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a.lost.iter().map(|l| l.before).collect::<Vec<_>>(), [0, 1, 1]);
        assert_eq!(write(&a).unwrap(), text, "byte for byte");
    }

    #[test]
    fn a_lost_row_without_a_timecode_is_dropped() {
        let a = parse("Timecode,BlendShapeCount,JawOpen\nbogus,0\n00:00:00:01.000,1,0.1\n00:00:00:02.000,1,0.2\n", None).unwrap();
        assert_eq!((a.len(), a.lost.len()), (2, 0));
    }

    #[test]
    fn empty_and_header_only_csvs_say_so() {
        let field = |text: &str| match parse(text, None) {
            Err(PipelineError::Invalid { field, message }) => format!("{field}: {message}"),
            other => panic!("{other:?}"),
        };
        assert_eq!(field(""), "csv: empty: no header row");
        assert_eq!(field("Timecode,BlendShapeCount,JawOpen\n"), "frames: the CSV has no frame rows");
    }

    /// Every row of every real take comes back, each in its place.
    #[test]
    fn real_takes_keep_every_row() {
        let dir = crate::pipeline::data_dir().join("takes");
        let Ok(text) = std::fs::read_to_string(dir.join("alexdjulin/S88-001.csv")) else { return };
        let a = parse(&text, None).unwrap();
        assert!(!a.lost.is_empty(), "this take has tracking-lost rows");
        let out = write(&a).unwrap();
        let timecodes = |t: &str| t.lines().skip(1).map(|l| l.split(',').next().unwrap_or("").trim().to_owned()).collect::<Vec<_>>();
        assert_eq!(timecodes(&out), timecodes(&text));
    }

    #[test]
    fn fps_is_derived_for_59_94_style_timecodes() {
        let tcs: Vec<String> = (0..200).map(|i| make_timecode(i as f64 / 59.94)).collect();
        assert_eq!(timecode_times(&tcs).unwrap().fps, 59.94);
        let tcs: Vec<String> = (0..200).map(|i| make_timecode(i as f64 / 59.88)).collect();
        assert_eq!(timecode_times(&tcs).unwrap().fps, 59.88);
    }

    #[test]
    fn one_frame_round_trips() {
        let text = "Timecode,BlendShapeCount,JawOpen\n00:00:01:02.500,1,0.25\n";
        let a = parse(text, None).unwrap();
        assert_eq!((a.len(), a.fps), (1, LIVE_LINK_TIMECODE_RATE));
        let b = parse(&write(&a).unwrap(), None).unwrap();
        assert_eq!(a, b);
        let mut c = a.clone();
        c.timecodes = None;
        assert_eq!(parse(&write(&c).unwrap(), None).unwrap().len(), 1);
        // The fuzzer's input: an odd header, one frame, an fps given.
        let d = parse("\"Timek\"\"d\"\n\"0\n", Some(30.0)).unwrap();
        assert_eq!(parse(&write(&d).unwrap(), Some(30.0)).unwrap().frames.dim(), d.frames.dim());
        c.names[0] = "timecode".into();
        assert!(write(&c).is_err());
    }

    #[test]
    fn bad_cell_names_its_frame_and_column() {
        let text = "Timecode,JawOpen\n00:00:00:00.000,0.1\n00:00:00:01.000,x\n";
        let err = parse(text, None).unwrap_err();
        assert!(matches!(err, PipelineError::Invalid { ref field, .. } if field == "frames[1][0]"), "{err:?}");
    }

    #[test]
    fn a_bad_row_is_told_by_its_line_in_the_file() {
        // A tracking-lost row before it: frame 1 is the file's line 4.
        let head = "Timecode,BlendShapeCount,JawOpen,MouthClose\n00:00:00:00.000,2,0.1,0\n00:00:00:01.000,0\n";
        let err = parse(&format!("{head}00:00:00:02.000,2,0.2,x\n"), None).unwrap_err();
        let PipelineError::Invalid { field, message } = err else { panic!("{err:?}") };
        assert_eq!((field.as_str(), message.as_str()), ("frames[1][1]", "line 4, column MouthClose: \"x\" is not a number"));
        let err = parse(&format!("{head}00:00:00:02.000,2,0.2\n"), None).unwrap_err();
        assert!(err.to_string().contains("line 4: 3 fields, header has 4"), "{err}");
    }

    #[test]
    fn an_error_found_after_reading_names_the_line_too() {
        // Frame 1 is the file's line 4 (a tracking-lost row before it).
        let head = "Timecode,BlendShapeCount,JawOpen,MouthClose\n00:00:00:00.000,2,0.1,0\n00:00:00:01.000,0\n";
        let err = parse(&format!("{head}00:00:00:02.000,2,0.2,1e39\n"), None).unwrap_err();
        let PipelineError::Invalid { field, message } = err else { panic!("{err:?}") };
        assert_eq!(field, "frames[1][1]");
        assert!(message.starts_with("line 4, column MouthClose: inf is not finite"), "{message}");
        let err = parse(&format!("{head}00:00:00:00.000,2,0.2,0\n"), None).unwrap_err();
        let PipelineError::Invalid { field, message } = err else { panic!("{err:?}") };
        assert_eq!(field, "timecodes[1]");
        assert!(message.starts_with("line 4: "), "{message}");
    }

    #[test]
    fn a_damaged_lost_row_is_refused_by_its_line() {
        let head = "Timecode,BlendShapeCount,JawOpen,MouthClose\n00:00:00:00.000,2,0.1,0\n";
        // A count of values and none: read as a lost row, it used to vanish from the take.
        let err = parse(&format!("{head}00:00:00:01.000,2,,\n00:00:00:02.000,2,0.2,0\n"), None).unwrap_err();
        assert!(err.to_string().contains("line 3: BlendShapeCount is 2 but the row has no values"), "{err}");
        // A lost row stamped after the frame that follows it would be written back out of order.
        let err = parse(&format!("{head}00:00:00:05.000,0\n00:00:00:02.000,2,0.2,0\n00:00:00:03.000,2,0.2,0\n"), None).unwrap_err();
        let PipelineError::Invalid { field, message } = err else { panic!("{err:?}") };
        assert_eq!(field, "lost[0]");
        assert!(message.starts_with("line 3: "), "{message}");
        // In their places they are taken.
        let ok = parse(&format!("{head}00:00:00:01.000,0\n00:00:00:02.000,2,0.2,0\n"), None).unwrap();
        assert_eq!(ok.lost.len(), 1);
    }

    #[test]
    fn no_timecode_column_needs_a_fallback_fps() {
        let text = "jawOpen\n0.1\n0.2\n";
        assert!(parse(text, None).is_err());
        let a = parse(text, Some(60.0)).unwrap();
        assert_eq!((a.fps, a.len()), (60.0, 2));
        assert_eq!(write(&a).unwrap(), text, "written back in its own layout");
        let generated = Animation { source: None, ..a };
        assert!(write(&generated).unwrap().starts_with("Timecode,BlendShapeCount,jawOpen"));
    }

    #[test]
    fn a_rebuilt_record_quotes_what_needs_it() {
        let fields: Vec<Cow<str>> = ["a", "b,c", "d\"e", ""].into_iter().map(quoted).collect();
        assert_eq!(fields.join(","), "a,\"b,c\",\"d\"\"e\",");
    }

    #[test]
    fn a_csv_comes_back_as_it_was_but_for_the_cells_that_changed() {
        // A BOM, CRLF line endings, quoting, extra digits, lowercase headers, a lost row, no final
        // line break: all kept.
        let text = "\u{feff}timecode,BlendshapeCount,\"JawOpen\",HeadYaw\r\n\
                    00:00:00:00.000,2,0.1000000001,-0.0278781932\r\n\
                    00:00:00:01.000,0\r\n\
                    00:00:00:02.000,2,0.2,0.0000000000\r\n\
                    00:00:00:03.000,2,0.3,0.5";
        for ending in ["\r\n", "\r\n\r\n", "\n"] {
            let ended = format!("{text}{ending}");
            assert_eq!(write(&parse(&ended, None).unwrap()).unwrap(), ended, "ending {ending:?}: byte for byte");
        }
        let mut a = parse(text, None).unwrap();
        assert_eq!(write(&a).unwrap(), text, "unchanged: byte for byte");
        a.frames[[1, 0]] = 0.75;
        let expected = text.replace("00:00:00:02.000,2,0.2,0.0000000000", "00:00:00:02.000,2,0.75,0.0000000000");
        assert_eq!(write(&a).unwrap(), expected, "only the changed cell is rewritten");
        // The other cells of a changed row keep their text: quotes, spaces, digits.
        let quoted = "Timecode,BlendShapeCount,JawOpen,HeadYaw\n\"00:00:00:00.000\", 1 ,0.1,\"-0.50\"\n";
        let mut q = parse(quoted, None).unwrap();
        q.frames[[0, 0]] = 0.25;
        assert_eq!(write(&q).unwrap(), quoted.replace(",0.1,", ",0.25,"));
        // An animation that no longer fits its source is written in the standard layout.
        let other = Animation { names: vec!["jawOpen".into(), "HeadYaw".into()], ..a };
        assert!(write(&other).unwrap().starts_with("Timecode,BlendShapeCount,jawOpen,HeadYaw\n"));
    }

    #[test]
    fn real_takes_give_their_frame_rates() {
        let root = crate::pipeline::data_dir().join("takes");
        if !root.exists() {
            eprintln!("skipping: no data directory at {}", root.display());
            return;
        }
        for (path, fps) in [("alexdjulin/apfel.csv", 30.0), ("neurosync-trainer/testset.csv", 59.9)] {
            let text = std::fs::read_to_string(root.join(path)).unwrap();
            let a = parse(&text, None).unwrap();
            assert_eq!(a.fps, fps, "{path}");
            assert_eq!(a.names.len(), 61);
            let back = parse(&write(&a).unwrap(), None).unwrap();
            assert_eq!(a, back, "{path}");
        }
    }
}
