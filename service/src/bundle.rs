//! The model bundle (`models/BUNDLE.md`): parse `bundle.json`, check it is self-consistent and
//! verify every file against `SHA256SUMS` before anything is loaded.
//!
//! Only the fields the service uses are typed; `normalisation`, `training` and `evaluation` are
//! kept as raw JSON so that the model side can grow them without breaking the reader.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use sha2::{Digest, Sha256};

/// The bundle format this reader understands.
pub const FORMAT_VERSION: u32 = 1;

/// Why a bundle could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// A file of the bundle could not be read.
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// `bundle.json` is not valid JSON or misses a field.
    #[error("bundle.json does not parse: {0}")]
    Parse(#[from] serde_json::Error),
    /// `bundle.json` parses but contradicts the contract.
    #[error("bundle.json is inconsistent: {0}")]
    Invalid(String),
    /// A file's SHA-256 differs from the one recorded for it.
    #[error("checksum mismatch for {file}: expected {expected}, found {found}")]
    Checksum { file: String, expected: String, found: String },
}

/// Everything in `bundle.json` the service needs (see `models/BUNDLE.md`).
#[derive(Debug, Clone, Deserialize)]
pub struct Bundle {
    pub format_version: u32,
    pub name: String,
    #[serde(default)]
    pub created: String,
    /// Model frame rate; the pipeline resamples to and from it.
    pub fps: f64,
    /// Training window in frames (informational).
    pub window: usize,
    /// Frame counts fed to a network must be a multiple of this (2^depth of the U-Net).
    pub padding_multiple: usize,
    /// Frames each side an output frame depends on: the largest over the regions.
    pub receptive_field: usize,
    /// The 52 ARKit names in canonical order.
    pub channels: Vec<String>,
    /// The Live Link Face rotation columns, passed through.
    pub rotations: Vec<String>,
    /// Channels the service never changes.
    pub pass_through: Vec<String>,
    pub controls: Vec<ControlSpec>,
    pub closure: Closure,
    pub blink: Blink,
    pub geometry: Geometry,
    pub regions: Vec<RegionSpec>,
    #[serde(default)]
    pub normalisation: serde_json::Value,
    /// Hex SHA-256 of the `bundle.json` text: the bundle's identity, since the manifest pins
    /// every network file by its own SHA-256 (set by [`Bundle::from_json`]).
    #[serde(skip)]
    pub digest: String,
    #[serde(default)]
    pub training: serde_json::Value,
    #[serde(default)]
    pub evaluation: serde_json::Value,
}

/// One control curve: a mean landmark distance in centimetres.
#[derive(Debug, Clone, Deserialize)]
pub struct ControlSpec {
    pub id: String,
    pub unit: String,
    /// Landmark pairs (68-point numbering); the control is their mean distance.
    pub pairs: Vec<[u32; 2]>,
    pub region: String,
    /// Value on the rig's neutral pose.
    pub neutral: f32,
    /// 1st and 99th percentile over the real training takes.
    pub typical_range: [f32; 2],
    #[serde(default)]
    pub description: String,
}

/// Closure thresholds and preset targets, all in centimetres.
#[derive(Debug, Clone, Deserialize)]
pub struct Closure {
    pub mouth_threshold_cm: f32,
    pub eyelid_threshold_cm: f32,
    pub mouth_closed_cm: f32,
    pub eyelid_closed_cm: f32,
}

/// Blink statistics fitted on the real takes.
#[derive(Debug, Clone, Deserialize)]
pub struct Blink {
    /// Typical blink length in frames at the bundle's `fps`.
    pub duration_frames: usize,
}

/// The reference rig, reduced to the landmarks the controls and losses use.
#[derive(Debug, Clone, Deserialize)]
pub struct Geometry {
    pub units: String,
    #[serde(default)]
    pub source: String,
    /// Channels that have geometry, canonical order; `deltas[j]` belongs to `channels[j]`.
    pub channels: Vec<String>,
    pub landmarks: Vec<Landmark>,
}

/// One landmark: its neutral position and one delta per geometry channel.
#[derive(Debug, Clone, Deserialize)]
pub struct Landmark {
    pub landmark: u32,
    #[serde(default)]
    pub vertex: u32,
    pub neutral: [f64; 3],
    pub deltas: Vec<[f64; 3]>,
}

/// One face region and its fused regressor + autoencoder network.
#[derive(Debug, Clone, Deserialize)]
pub struct RegionSpec {
    pub name: String,
    pub file: String,
    #[serde(default)]
    pub regressor_file: Option<String>,
    pub sha256: String,
    /// Tensor order of the input: control ids or ARKit channel names (conditioning).
    pub inputs: Vec<String>,
    /// Tensor order of the output: ARKit channel names.
    pub outputs: Vec<String>,
    pub input_name: String,
    pub output_name: String,
    /// Frames each side this region's output depends on (model frames); the bundle's
    /// `receptive_field` when absent (bundles written before regions could differ).
    #[serde(default)]
    pub receptive_field: Option<usize>,
}

impl Bundle {
    /// Reads `dir/bundle.json`, checks it and verifies every file listed in `dir/SHA256SUMS`
    /// plus each region's own `sha256`.
    pub fn load(dir: &Path) -> Result<Bundle, BundleError> {
        let text = read_text(&dir.join("bundle.json"))?;
        let bundle = Bundle::from_json(&text)?;
        verify_sums(dir)?;
        for region in &bundle.regions {
            verify_file(dir, &region.file, &region.sha256)?;
        }
        Ok(bundle)
    }

    /// Parses and checks `bundle.json` text without touching the filesystem. Python's `json`
    /// writes `NaN` / `Infinity` (not JSON) for undefined metrics; they are read as `null`.
    pub fn from_json(text: &str) -> Result<Bundle, BundleError> {
        let mut bundle: Bundle = serde_json::from_str(&non_finite_to_null(text))?;
        bundle.validate()?;
        bundle.digest = hex(&Sha256::digest(text.as_bytes()));
        Ok(bundle)
    }

    /// The control spec with this id.
    pub fn control(&self, id: &str) -> Option<&ControlSpec> {
        self.controls.iter().find(|c| c.id == id)
    }

    /// The region spec with this name.
    pub fn region(&self, name: &str) -> Option<&RegionSpec> {
        self.regions.iter().find(|r| r.name == name)
    }

    /// Frames each side region `spec`'s output depends on.
    pub fn receptive_field_of(&self, spec: &RegionSpec) -> usize {
        spec.receptive_field.unwrap_or(self.receptive_field)
    }

    fn validate(&self) -> Result<(), BundleError> {
        let bad = |m: String| Err(BundleError::Invalid(m));
        if self.format_version != FORMAT_VERSION {
            return bad(format!("format_version {} (expected {FORMAT_VERSION})", self.format_version));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return bad(format!("fps {} is not a positive number", self.fps));
        }
        if self.padding_multiple == 0 {
            return bad("padding_multiple is 0".into());
        }
        if self.channels.is_empty() || self.controls.is_empty() || self.regions.is_empty() {
            return bad("channels, controls and regions must be non-empty".into());
        }
        self.validate_geometry()?;
        self.validate_regions()
    }

    fn validate_geometry(&self) -> Result<(), BundleError> {
        let g = &self.geometry;
        if let Some(c) = g.channels.iter().find(|c| !self.channels.contains(c)) {
            return Err(BundleError::Invalid(format!("geometry channel {c} is not in channels")));
        }
        let known: HashSet<u32> = g.landmarks.iter().map(|l| l.landmark).collect();
        for l in &g.landmarks {
            if l.deltas.len() != g.channels.len() {
                return Err(BundleError::Invalid(format!(
                    "landmark {} has {} deltas for {} geometry channels",
                    l.landmark,
                    l.deltas.len(),
                    g.channels.len()
                )));
            }
        }
        for c in &self.controls {
            if c.pairs.is_empty() {
                return Err(BundleError::Invalid(format!("control {} has no pairs", c.id)));
            }
            if let Some(p) = c.pairs.iter().flatten().find(|p| !known.contains(p)) {
                return Err(BundleError::Invalid(format!("control {} uses landmark {p} without geometry", c.id)));
            }
        }
        Ok(())
    }

    fn validate_regions(&self) -> Result<(), BundleError> {
        for r in &self.regions {
            if r.inputs.is_empty() || r.outputs.is_empty() {
                return Err(BundleError::Invalid(format!("region {} has no inputs or outputs", r.name)));
            }
            let unknown_in = r.inputs.iter().find(|i| self.control(i).is_none() && !self.channels.contains(i));
            if let Some(i) = unknown_in {
                return Err(BundleError::Invalid(format!("region {} input {i} is neither a control nor a channel", r.name)));
            }
            if let Some(o) = r.outputs.iter().find(|o| !self.channels.contains(o)) {
                return Err(BundleError::Invalid(format!("region {} output {o} is not a channel", r.name)));
            }
            if r.receptive_field.is_some_and(|rf| rf > self.receptive_field) {
                return Err(BundleError::Invalid(format!(
                    "region {} receptive_field exceeds the bundle's ({})",
                    r.name, self.receptive_field
                )));
            }
            if r.file.contains('/') || r.file.contains("..") {
                return Err(BundleError::Invalid(format!("region {} file {} is not a plain file name", r.name, r.file)));
            }
        }
        Ok(())
    }
}

/// Replaces the bare tokens `NaN`, `Infinity` and `-Infinity` outside strings by `null`.
fn non_finite_to_null(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let (mut in_str, mut escaped) = (false, false);
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_str {
            (escaped, in_str) = (!escaped && c == '\\', escaped || c != '"');
        } else if c == '"' {
            in_str = true;
        } else if let Some(tok) = ["-Infinity", "Infinity", "NaN"].iter().find(|t| rest.starts_with(**t)) {
            out.push_str("null");
            rest = &rest[tok.len()..];
            continue;
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

fn read_text(path: &Path) -> Result<String, BundleError> {
    std::fs::read_to_string(path).map_err(|source| BundleError::Io { path: path.to_owned(), source })
}

/// Hex SHA-256 of a file's bytes.
fn sha256_hex(path: &Path) -> Result<String, BundleError> {
    let bytes = std::fs::read(path).map_err(|source| BundleError::Io { path: path.to_owned(), source })?;
    Ok(hex(&Sha256::digest(&bytes)))
}

/// Lower-case hex of `digest`'s bytes.
pub fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

fn verify_file(dir: &Path, file: &str, expected: &str) -> Result<(), BundleError> {
    let found = sha256_hex(&dir.join(file))?;
    if !found.eq_ignore_ascii_case(expected.trim()) {
        return Err(BundleError::Checksum { file: file.to_owned(), expected: expected.to_owned(), found });
    }
    Ok(())
}

/// Checks every line of `SHA256SUMS` (`<hex>  <file>` or `<hex> *<file>`, as `sha256sum` writes).
fn verify_sums(dir: &Path) -> Result<(), BundleError> {
    let text = read_text(&dir.join("SHA256SUMS"))?;
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let (hash, file) = parse_sum_line(line)
            .ok_or_else(|| BundleError::Invalid(format!("SHA256SUMS line {} is malformed", n + 1)))?;
        if file.contains("..") || file.starts_with('/') {
            return Err(BundleError::Invalid(format!("SHA256SUMS names a path outside the bundle: {file}")));
        }
        verify_file(dir, file, hash)?;
    }
    Ok(())
}

fn parse_sum_line(line: &str) -> Option<(&str, &str)> {
    let (hash, rest) = line.split_once(char::is_whitespace)?;
    let file = rest.trim_start().trim_start_matches('*').trim_end();
    let is_hex = hash.len() == 64 && hash.bytes().all(|b| b.is_ascii_hexdigit());
    (is_hex && !file.is_empty()).then_some((hash, file))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use crate::pipeline::testutil::{default_bundle_dir, synthetic_bundle_json, SYNTH_RF};

    #[test]
    fn sum_lines_parse_both_sha256sum_modes() {
        let h = "a".repeat(64);
        assert_eq!(parse_sum_line(&format!("{h}  x.onnx")), Some((h.as_str(), "x.onnx")));
        assert_eq!(parse_sum_line(&format!("{h} *x.onnx")), Some((h.as_str(), "x.onnx")));
        assert_eq!(parse_sum_line("zz  x.onnx"), None);
    }

    #[test]
    fn python_non_finite_numbers_read_as_null() {
        let t = r#"{"a": NaN, "b": [-Infinity, 1.5], "s": "NaN \" Infinity"}"#;
        let v: serde_json::Value = serde_json::from_str(&non_finite_to_null(t)).unwrap();
        assert_eq!(v, serde_json::json!({"a": null, "b": [null, 1.5], "s": "NaN \" Infinity"}));
    }

    #[test]
    fn rejects_wrong_format_version() {
        let err = Bundle::from_json(r#"{"format_version": 2}"#).unwrap_err();
        assert!(matches!(err, BundleError::Parse(_) | BundleError::Invalid(_)));
    }

    #[test]
    fn regions_may_declare_a_smaller_receptive_field() {
        let mut json = synthetic_bundle_json();
        json["regions"][1]["receptive_field"] = 2.into();
        let b = Bundle::from_json(&json.to_string()).unwrap();
        let reach: Vec<usize> = b.regions.iter().map(|r| b.receptive_field_of(r)).collect();
        assert_eq!(reach, [SYNTH_RF, 2, SYNTH_RF]);
        json["regions"][1]["receptive_field"] = (SYNTH_RF + 1).into();
        let err = Bundle::from_json(&json.to_string()).unwrap_err();
        assert!(err.to_string().contains("region eyelids receptive_field"), "{err}");
    }

    #[test]
    fn the_digest_is_the_manifests_sha256() {
        let text = synthetic_bundle_json().to_string();
        let b = Bundle::from_json(&text).unwrap();
        assert_eq!(b.digest, hex(&Sha256::digest(text.as_bytes())));
        let mut other = synthetic_bundle_json();
        other["created"] = "2027-01-01T00:00:00Z".into();
        assert_ne!(Bundle::from_json(&other.to_string()).unwrap().digest, b.digest, "any manifest change is another model");
    }

    #[test]
    fn default_bundle_loads_and_verifies() {
        let Some(dir) = default_bundle_dir() else { return };
        let b = Bundle::load(&dir).expect("default bundle");
        assert_eq!(b.channels.len(), 52);
        assert_eq!(b.controls.len(), 12);
        assert!(b.padding_multiple.is_power_of_two());
    }

    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap().flatten() {
            if e.path().is_dir() {
                copy_dir(&e.path(), &to.join(e.file_name()));
            } else {
                std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
            }
        }
    }

    #[test]
    fn tampered_file_is_refused() {
        let Some(dir) = default_bundle_dir() else { return };
        let tmp = std::env::temp_dir().join(format!("facedit-bundle-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        copy_dir(&dir, &tmp);
        let b = Bundle::load(&tmp).unwrap();
        let f = tmp.join(&b.regions[0].file);
        let mut bytes = std::fs::read(&f).unwrap();
        bytes.push(0);
        std::fs::write(&f, bytes).unwrap();
        assert!(matches!(Bundle::load(&tmp), Err(BundleError::Checksum { .. })));
        std::fs::remove_dir_all(&tmp).ok();
    }
}
