//! Finding takes and planning outputs: walk a file or directory tree for Live Link Face CSV and
//! JSON takes, mirror each into the output tree, and decide what is already done.
//!
//! The walk is sorted, so every run (and every shard of an Indexed Job) sees the same order.
//! Dot-files and dot-directories are skipped (this covers the atomic writer's temporary files),
//! and so is the output tree when it lies inside the input tree.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use walkdir::WalkDir;

/// The two take formats the CLI reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TakeFormat {
    /// Live Link Face CSV (`Timecode,BlendShapeCount,<names>...`).
    Csv,
    /// The service's JSON bodies (`{"fps", "names", "frames"}`).
    Json,
}

impl TakeFormat {
    /// The format a file name implies, by extension (case-insensitive).
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "csv" => Some(Self::Csv),
            "json" => Some(Self::Json),
            _ => None,
        }
    }

    /// The file extension written for this format.
    pub fn extension(self) -> &'static str {
        match self {
            Self::Csv => "csv",
            Self::Json => "json",
        }
    }

    /// The HTTP media type of this format.
    pub fn media_type(self) -> &'static str {
        match self {
            Self::Csv => facedit_proto::CSV,
            Self::Json => facedit_proto::JSON,
        }
    }
}

/// A file that could not be processed, and why; reported in the summary.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// The input (or directory) concerned.
    pub path: PathBuf,
    /// What went wrong, for a human.
    pub reason: String,
}

/// One unit of work: one input take and the output it produces.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Input file.
    pub input: PathBuf,
    /// Output file (its directories may not exist yet).
    pub output: PathBuf,
    /// Input path relative to the input root (the file name for a single-file input).
    pub rel: PathBuf,
    /// Format of the input.
    pub format: TakeFormat,
    /// Format of the output.
    pub out_format: TakeFormat,
    /// Input size in bytes (the progress bar's unit of work).
    pub bytes: u64,
}

/// A take found by [`discover`], relative to the input root.
#[derive(Debug, Clone, PartialEq)]
pub struct Found {
    pub rel: PathBuf,
    pub format: TakeFormat,
    pub bytes: u64,
}

/// What [`discover`] found: takes in sorted order, entries that could not be read, and what
/// it passed over.
#[derive(Debug, Default)]
pub struct Discovery {
    pub takes: Vec<Found>,
    pub errors: Vec<Failure>,
    pub skipped: Skipped,
}

/// What a walk passed over on purpose, told in the summary so that no take goes missing unseen.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Skipped {
    /// Dot-files and dot-directories (each directory counts once, not its content).
    pub hidden: usize,
    /// Files whose extension this command does not read.
    pub not_takes: usize,
    /// Entries that are neither files nor folders (pipes, sockets, devices, dangling links).
    pub special: usize,
    /// The output folder, when it lies inside the input folder.
    pub output_folder: Option<PathBuf>,
}

impl Skipped {
    /// One line for the summary, or None when nothing was skipped.
    pub fn describe(&self) -> Option<String> {
        let mut parts = Vec::new();
        if self.hidden > 0 {
            parts.push(format!("{} hidden (names starting with '.')", self.hidden));
        }
        if self.not_takes > 0 {
            let files = if self.not_takes == 1 { "file" } else { "files" };
            parts.push(format!("{} {files} this command does not read (by extension)", self.not_takes));
        }
        if self.special > 0 {
            parts.push(format!("{} neither files nor folders", self.special));
        }
        if let Some(folder) = &self.output_folder {
            parts.push(format!("the output folder {} inside the input", folder.display()));
        }
        (!parts.is_empty()).then(|| format!("skipped: {}", parts.join(", ")))
    }
}

/// Walks `input` (a file or a directory) for takes whose format `accepts` allows.
///
/// A single file is taken as given (its format must be known and accepted). `exclude` (the output
/// root) is never entered.
pub fn discover(input: &Path, exclude: Option<&Path>, accepts: impl Fn(TakeFormat) -> bool) -> Discovery {
    let mut found = Discovery::default();
    if input.is_file() {
        single_file(input, &accepts, &mut found);
        return found;
    }
    let exclude = exclude.and_then(|p| fs::canonicalize(p).ok());
    let walk = WalkDir::new(input).follow_links(true).sort_by_file_name();
    // What the filter passes over it counts here; the loop counts the files it cannot take.
    let mut passed_over = Skipped::default();
    let entries = walk.into_iter().filter_entry(|e| keep_entry(e, exclude.as_deref(), &mut passed_over));
    for entry in entries {
        match entry {
            Ok(entry) if entry.file_type().is_file() => add_file(input, &entry, &accepts, &mut found),
            Ok(entry) if entry.file_type().is_dir() => {}
            Ok(_) => found.skipped.special += 1,
            Err(err) => found.errors.push(walk_failure(input, err)),
        }
    }
    found.skipped.hidden = passed_over.hidden;
    found.skipped.output_folder = passed_over.output_folder;
    found
}

fn single_file(input: &Path, accepts: &impl Fn(TakeFormat) -> bool, found: &mut Discovery) {
    let format = TakeFormat::from_path(input).filter(|f| accepts(*f));
    let bytes = fs::metadata(input).map(|m| m.len()).unwrap_or(0);
    match (format, input.file_name()) {
        (Some(format), Some(name)) => found.takes.push(Found { rel: name.into(), format, bytes }),
        _ => found.errors.push(Failure {
            path: input.to_path_buf(),
            reason: "not a take this command reads (by extension)".into(),
        }),
    }
}

/// Skips dot-entries below the root and the excluded (output) directory, counting them
/// (facedit's own records and temporary files are not worth telling).
fn keep_entry(entry: &walkdir::DirEntry, exclude: Option<&Path>, skipped: &mut Skipped) -> bool {
    // The output folder first: a hidden one (`-o takes/.cleaned`) is still told as the output.
    let excluded = match exclude {
        Some(ex) if entry.file_type().is_dir() => fs::canonicalize(entry.path()).is_ok_and(|p| p == ex),
        _ => false,
    };
    if excluded {
        skipped.output_folder = Some(entry.path().to_path_buf());
        return false;
    }
    let name = entry.file_name().to_string_lossy();
    if entry.depth() > 0 && name.starts_with('.') {
        let facedits = name == RECORD_DIR || name.ends_with(crate::atomic::TMP_SUFFIX);
        skipped.hidden += usize::from(!facedits);
        return false;
    }
    true
}

fn add_file(root: &Path, entry: &walkdir::DirEntry, accepts: &impl Fn(TakeFormat) -> bool, found: &mut Discovery) {
    let Some(format) = TakeFormat::from_path(entry.path()).filter(|f| accepts(*f)) else {
        found.skipped.not_takes += 1;
        return;
    };
    let rel = entry.path().strip_prefix(root).unwrap_or(entry.path()).to_path_buf();
    let bytes = entry.metadata().map(|m| m.len()).unwrap_or(0);
    found.takes.push(Found { rel, format, bytes });
}

fn walk_failure(root: &Path, err: walkdir::Error) -> Failure {
    let path = err.path().unwrap_or(root).to_path_buf();
    Failure { path, reason: format!("cannot read: {err}") }
}

/// Mirrors found takes into jobs: `<output>/<rel>` with the extension of `out_format(format)`.
///
/// For a single-file input, `output` is the output file itself unless it is an existing
/// directory. Two inputs that would write the same output (`a.csv` and `a.json` both giving
/// `a.json`) both fail rather than overwrite each other.
pub fn plan(
    input: &Path,
    output: &Path,
    takes: Vec<Found>,
    out_format: impl Fn(TakeFormat) -> TakeFormat,
) -> (Vec<Job>, Vec<Failure>) {
    let single = input.is_file();
    let jobs: Vec<Job> = takes
        .into_iter()
        .map(|found| {
            let out_format = out_format(found.format);
            let output = output_path(single, output, &found.rel, out_format);
            let input = if single { input.to_path_buf() } else { input.join(&found.rel) };
            Job { input, output, rel: found.rel, format: found.format, out_format, bytes: found.bytes }
        })
        .collect();
    let (jobs, mut failures) = split_collisions(jobs);
    // A take whose output name no file system takes (a long `.csv` name written as `.json`).
    let (jobs, too_long): (Vec<Job>, Vec<Job>) = jobs.into_iter().partition(|j| j.output.file_name().is_none_or(|n| n.len() <= crate::atomic::NAME_MAX));
    failures.extend(too_long.into_iter().map(|job| Failure { reason: format!("the output name {} is longer than {} bytes", job.output.display(), crate::atomic::NAME_MAX), path: job.input }));
    (jobs, failures)
}

fn output_path(single: bool, output: &Path, rel: &Path, format: TakeFormat) -> PathBuf {
    // A single take's output is a file unless it names a directory: an existing one, or one
    // spelled with a trailing separator (`-o cleaned/`), which is created.
    let names_dir = output.is_dir() || output.as_os_str().to_string_lossy().ends_with(std::path::MAIN_SEPARATOR);
    if single && !names_dir {
        return output.to_path_buf();
    }
    // The extension as facedit writes it (`A.CSV` → `A.csv`), as every release has: keeping
    // the take's spelling would leave an upgraded farm's outputs beside new ones, each redone.
    output.join(rel).with_extension(format.extension())
}

/// Takes two or more of which write one output fail, all of them. Outputs are compared
/// case-folded: names are kept as spelled (`A.CSV`), but `take.CSV` and `take.csv` are one file
/// on a case-insensitive volume (SMB, macOS) and would overwrite each other.
fn split_collisions(jobs: Vec<Job>) -> (Vec<Job>, Vec<Failure>) {
    let mut count: HashMap<Vec<u8>, usize> = HashMap::new();
    for job in &jobs {
        *count.entry(case_folded(&job.output)).or_default() += 1;
    }
    let (ok, clashing): (Vec<Job>, Vec<Job>) = jobs.into_iter().partition(|j| count[&case_folded(&j.output)] == 1);
    let failures = clashing
        .into_iter()
        .map(|job| Failure {
            reason: format!("another input also writes {} (or a name differing from it only in case: one file on a case-insensitive volume)", job.output.display()),
            path: job.input,
        })
        .collect();
    (ok, failures)
}

/// `path` as a case-insensitive volume compares it: Unicode lower case when it is UTF-8, else
/// its bytes with ASCII lower-cased (never lossy, so names differing in bytes that are not
/// UTF-8 stay apart).
fn case_folded(path: &Path) -> Vec<u8> {
    use std::os::unix::ffi::OsStrExt;
    match path.to_str() {
        Some(text) => text.to_lowercase().into_bytes(),
        None => path.as_os_str().as_bytes().to_ascii_lowercase(),
    }
}

/// Where the record of how `output` was made lives: `.facedit/<name>.recipe` beside it (a
/// dot-directory, which the tree walk skips).
pub fn record_path(output: &Path) -> PathBuf {
    // OsString, not a lossy string: two names that differ only in bytes that are not UTF-8
    // must not share a record.
    let name = crate::atomic::fitted_name("", output.file_name().unwrap_or_default(), ".recipe");
    output.parent().unwrap_or(Path::new("")).join(RECORD_DIR).join(name)
}

/// The dot-directory of output records.
pub const RECORD_DIR: &str = ".facedit";
/// Starts the record of an output being written (not up to date until the record is final).
pub const PENDING: &str = "pending: ";

/// What a job's output path holds and whether it is done, read once per take (the record and
/// the output's metadata): see [`inspect`].
#[derive(Debug, Clone, PartialEq)]
pub struct Inspection {
    /// Who holds the output path.
    pub holder: Holder,
    /// Whether the output is done: see [`inspect`].
    pub up_to_date: bool,
    /// The output's size and modification time when inspected (None: no output).
    seen: Option<Stamp>,
}

/// A file's size and modification time.
type Stamp = (u64, Option<std::time::SystemTime>);

fn stamp(meta: &fs::Metadata) -> Stamp {
    (meta.len(), meta.modified().ok())
}

impl Inspection {
    /// Nothing inspected (`--force` needs to know nothing): an output path held by nobody.
    pub const SKIPPED: Self = Self { holder: Holder::Nothing, up_to_date: false, seen: None };

    /// Who holds the output path now: as inspected while the output's size and modification
    /// time are the ones seen then (one `stat`), judged again otherwise (an output edited by
    /// hand, or written by another run, since the batch was planned).
    pub fn holder_now(&self, job: &Job) -> Holder {
        let now = fs::metadata(&job.output).ok().map(|meta| stamp(&meta));
        if now == self.seen {
            self.holder
        } else {
            inspect(job, "").holder
        }
    }
}

/// Who holds `job`'s output path ([`Holder`]), and whether the output is up to date: it
/// exists, is facedit's as it left it ([`Holder::Facedit`]), and its record says it was made
/// by this `recipe` (the command, its options, the edit script's content, the model) from this
/// input as it is (its size and modification time), in this format. A re-run with another
/// script, strength or model redoes it, and so does an output path that another input
/// (another take, a re-pointed link) wrote. Outputs are only ever renamed into place once
/// complete, so an existing output is a complete one.
///
/// The output need not be newer than its input: the record pins the input's exact time, and
/// an input stamped ahead of this host's clock (NFS clock skew) would otherwise be redone on
/// every run. Only unrecorded outputs (`--adopt`) are judged by [`newer_than_input`].
///
/// An output whose size and modification time are the recorded ones is as facedit left it;
/// one whose time moved (a copy of the tree, a `touch`, another run writing the same output)
/// is judged by its content's SHA-256. A record of an older facedit, with a size only, is
/// judged by the size.
pub fn inspect(job: &Job, recipe: &str) -> Inspection {
    let Ok(meta) = fs::metadata(&job.output) else { return Inspection::SKIPPED };
    let seen = Some(stamp(&meta));
    let judged = |holder, up_to_date| Inspection { holder, up_to_date, seen };
    let Ok(record) = fs::read_to_string(record_path(&job.output)) else { return judged(Holder::Unrecorded, false) };
    if !as_recorded(job, &meta, &record) {
        return judged(Holder::ChangedSince, false);
    }
    judged(Holder::Facedit, made_this_way(job, recipe, &record))
}

/// Whether `record` says its output was made by `recipe` from `job`'s input as it is now, in
/// `job`'s output format.
fn made_this_way(job: &Job, recipe: &str, record: &str) -> bool {
    let Some((how, output)) = record.trim_end().rsplit_once('\n') else { return false };
    let format = format!("output {} ", job.out_format.extension());
    output.starts_with(&format) && made_by(job, recipe).is_some_and(|now| how == now)
}

/// The record of `job`'s output as it stands (read back from the file): see [`record_of`].
/// `None` when either file cannot be read.
pub fn output_record(job: &Job, recipe: &str) -> Option<String> {
    record_of(job, recipe, &fs::read(&job.output).ok()?)
}

/// The record of `job`'s output, whose content is `output` (just written): how and from which
/// input it was made ([`made_by`]), then the output: its format, size, modification time and
/// SHA-256. `None` when either file cannot be read.
pub fn record_of(job: &Job, recipe: &str, output: &[u8]) -> Option<String> {
    let mtime = mtime_ns(&fs::metadata(&job.output).ok()?)?;
    let format = job.out_format.extension();
    Some(format!("{}\noutput {format} bytes={} mtime-ns={mtime} sha256={}\n", made_by(job, recipe)?, output.len(), sha256_hex(output)))
}

/// The record's first lines: `recipe`, then which input made the output (its path under the
/// input root, size and modification time).
fn made_by(job: &Job, recipe: &str) -> Option<String> {
    let input = fs::metadata(&job.input).ok()?;
    Some(format!("{recipe}\ninput {:?} bytes={} mtime-ns={}", job.rel, input.len(), mtime_ns(&input)?))
}

fn mtime_ns(meta: &fs::Metadata) -> Option<u128> {
    Some(meta.modified().ok()?.duration_since(std::time::UNIX_EPOCH).ok()?.as_nanos())
}

fn sha256_hex(bytes: &[u8]) -> String {
    facedit_service::bundle::hex(&Sha256::digest(bytes))
}

/// What a job's output path holds, as far as overwriting it goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Holder {
    /// Nothing yet.
    Nothing,
    /// An output facedit wrote (or was writing), as it left it.
    Facedit,
    /// A file with no facedit record: a take or anything else the user keeps there.
    Unrecorded,
    /// An output facedit wrote, changed since (its size, or its content, differs from its
    /// record's): perhaps fixed by hand, so not overwritten unasked either.
    ChangedSince,
}

/// Whether the output (`meta`) is as its `record` left it (see [`inspect`]); a pending
/// record's output is facedit's.
fn as_recorded(job: &Job, meta: &fs::Metadata, record: &str) -> bool {
    if record.starts_with(PENDING) {
        return true;
    }
    let line = record.lines().last().unwrap_or_default();
    let field = |name: &str| line.split(' ').find_map(|f| f.strip_prefix(name)?.strip_prefix('='));
    match (field("bytes").and_then(|b| b.parse::<u64>().ok()), field("mtime-ns"), field("sha256")) {
        (Some(bytes), _, _) if bytes != meta.len() => false,
        (_, Some(mtime), _) if mtime_ns(meta).is_some_and(|m| m.to_string() == mtime) => true,
        (_, _, Some(sha)) => fs::read(&job.output).is_ok_and(|out| sha256_hex(&out) == sha),
        _ => true,
    }
}

/// True when `job`'s output exists and is at least as new as its input.
pub fn newer_than_input(job: &Job) -> bool {
    let modified = |p: &Path| fs::metadata(p).and_then(|m| m.modified()).ok();
    matches!((modified(&job.output), modified(&job.input)), (Some(out), Some(inp)) if out >= inp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::TempDir;
    use std::time::{Duration, SystemTime};

    fn up_to_date(job: &Job, recipe: &str) -> bool {
        inspect(job, recipe).up_to_date
    }

    fn holder(job: &Job) -> Holder {
        inspect(job, "").holder
    }

    fn touch(path: &Path, text: &str) {
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(path, text).unwrap();
    }

    fn library(root: &Path) {
        for rel in ["b/take2.csv", "a/take1.CSV", "a/deep/x.json", "notes.txt", ".hidden/h.csv", "a/.tmp.csv"] {
            touch(&root.join(rel), "x");
        }
    }

    #[test]
    fn walk_is_sorted_filtered_and_relative() {
        let dir = TempDir::new("walk");
        library(dir.path());
        let found = discover(dir.path(), None, |_| true);
        let rels: Vec<_> = found.takes.iter().map(|f| f.rel.to_string_lossy().into_owned()).collect();
        assert_eq!(rels, ["a/deep/x.json", "a/take1.CSV", "b/take2.csv"]);
        assert!(found.errors.is_empty());
        // What was passed over is counted: .hidden/ (once) and a/.tmp.csv; notes.txt.
        assert_eq!(found.skipped, Skipped { hidden: 2, not_takes: 1, special: 0, output_folder: None });
        assert_eq!(found.skipped.describe().as_deref(), Some("skipped: 2 hidden (names starting with '.'), 1 file this command does not read (by extension)"));
        let csv_only = discover(dir.path(), None, |f| f == TakeFormat::Csv);
        assert_eq!(csv_only.takes.len(), 2);
        assert_eq!(csv_only.skipped.not_takes, 2, "the JSON take too");
        // facedit's own records and temporary files are not told; a pipe is.
        touch(&dir.path().join("a/.facedit/take1.csv.recipe"), "x");
        touch(&dir.path().join("a/.take1.csv.0123.facedit-tmp"), "x");
        assert!(std::process::Command::new("mkfifo").arg(dir.path().join("b/pipe.csv")).status().unwrap().success());
        let again = discover(dir.path(), None, |_| true);
        assert_eq!((again.skipped.hidden, again.skipped.special, again.takes.len()), (2, 1, 3), "{:?}", again.skipped);
    }

    #[test]
    fn output_inside_input_is_not_walked() {
        let dir = TempDir::new("walk-out");
        library(dir.path());
        touch(&dir.path().join("out/a/take1.csv"), "x");
        let found = discover(dir.path(), Some(&dir.path().join("out")), |_| true);
        assert!(found.takes.iter().all(|f| !f.rel.starts_with("out")));
        assert_eq!(found.skipped.output_folder, Some(dir.path().join("out")), "and said so");
        assert!(found.skipped.describe().is_some_and(|d| d.ends_with("out inside the input")));
        // A hidden output folder is still told as the output folder.
        touch(&dir.path().join(".cleaned/a/take1.csv"), "x");
        let hidden = discover(dir.path(), Some(&dir.path().join(".cleaned")), |_| true);
        assert_eq!((hidden.skipped.output_folder, hidden.skipped.hidden), (Some(dir.path().join(".cleaned")), 2));
    }

    #[test]
    fn plan_mirrors_tree_and_changes_extension() {
        let dir = TempDir::new("plan");
        library(dir.path());
        let found = discover(dir.path(), None, |_| true);
        let out = dir.path().join("out");
        let (jobs, failures) = plan(dir.path(), &out, found.takes, |_| TakeFormat::Json);
        assert!(failures.is_empty());
        let outs: Vec<_> = jobs.iter().map(|j| j.output.strip_prefix(&out).unwrap().to_path_buf()).collect();
        assert_eq!(outs, [PathBuf::from("a/deep/x.json"), "a/take1.json".into(), "b/take2.json".into()]);
        assert_eq!(jobs[1].input, dir.path().join("a/take1.CSV"));
        // In its own format too, the extension is written as facedit spells it.
        let found = discover(dir.path(), None, |_| true);
        let (jobs, _) = plan(dir.path(), &out, found.takes, |f| f);
        assert_eq!(jobs[1].output, out.join("a/take1.csv"));
    }

    #[test]
    fn colliding_outputs_fail_both() {
        let dir = TempDir::new("collide");
        touch(&dir.path().join("t.csv"), "x");
        touch(&dir.path().join("t.json"), "x");
        let found = discover(dir.path(), None, |_| true);
        let (jobs, failures) = plan(dir.path(), &dir.path().join("o"), found.takes, |_| TakeFormat::Json);
        assert!(jobs.is_empty());
        assert_eq!(failures.len(), 2);
        // A name that fits as .csv but not as .json fails before any work.
        let long = format!("{}.csv", "t".repeat(251));
        touch(&dir.path().join("long").join(&long), "x");
        let found = discover(&dir.path().join("long"), None, |_| true);
        let (jobs, failures) = plan(&dir.path().join("long"), &dir.path().join("o"), found.takes, |_| TakeFormat::Json);
        assert!(jobs.is_empty() && failures[0].reason.contains("longer than 255 bytes"), "{failures:?}");
    }

    /// Outputs keep their names' case, and two that differ only in it collide: on a
    /// case-insensitive volume (SMB, macOS) they are one file.
    #[test]
    fn outputs_differing_only_in_case_collide() {
        let dir = TempDir::new("collide-case");
        let input = dir.path().join("in");
        for rel in ["take.CSV", "take.csv", "Ünï.csv", "ünÏ.CSV", "other.csv"] {
            touch(&input.join(rel), "x");
        }
        let found = discover(&input, None, |_| true);
        let (jobs, failures) = plan(&input, &dir.path().join("o"), found.takes, |f| f);
        let outs: Vec<_> = jobs.iter().map(|j| j.output.strip_prefix(dir.path()).unwrap().to_path_buf()).collect();
        assert_eq!(outs, [PathBuf::from("o/other.csv")]);
        assert_eq!(failures.len(), 4, "{failures:?}");
        assert!(failures[0].reason.contains("differing from it only in case"), "{failures:?}");
        // Names differing in bytes that are not UTF-8 stay apart.
        use std::os::unix::ffi::OsStrExt;
        let (a, b) = (Path::new(std::ffi::OsStr::from_bytes(b"a\xff.csv")), Path::new(std::ffi::OsStr::from_bytes(b"a\xfe.csv")));
        assert_ne!(case_folded(a), case_folded(b));
        assert_eq!(case_folded(Path::new(std::ffi::OsStr::from_bytes(b"A\xff.CSV"))), case_folded(a));
    }

    #[test]
    fn single_file_to_file_or_directory() {
        let dir = TempDir::new("single");
        let take = dir.path().join("in/take.csv");
        touch(&take, "x");
        let found = discover(&take, None, |_| true);
        let (jobs, _) = plan(&take, &dir.path().join("res.csv"), found.takes.clone(), |f| f);
        assert_eq!(jobs[0].output, dir.path().join("res.csv"));
        let (jobs, _) = plan(&take, dir.path(), found.takes.clone(), |_| TakeFormat::Json);
        assert_eq!(jobs[0].output, dir.path().join("take.json"));
        // A directory that does not exist yet, spelled as one.
        let new_dir = PathBuf::from(format!("{}/new/", dir.path().display()));
        let (jobs, _) = plan(&take, &new_dir, found.takes, |f| f);
        assert_eq!(jobs[0].output, dir.path().join("new/take.csv"));
        assert!(!discover(&dir.path().join("in/../in/take.txt"), None, |_| true).errors.is_empty());
    }

    #[test]
    fn skip_needs_a_newer_output_made_by_the_same_recipe() {
        let dir = TempDir::new("skip");
        let (input, output) = (dir.path().join("in.csv"), dir.path().join("out.csv"));
        touch(&input, "x");
        let job = Job {
            input: input.clone(),
            output: output.clone(),
            rel: "in.csv".into(),
            format: TakeFormat::Csv,
            out_format: TakeFormat::Csv,
            bytes: 1,
        };
        assert!(!up_to_date(&job, "clean 1"), "missing output is not done");
        touch(&output, "y");
        assert_eq!(holder(&job), Holder::Unrecorded, "a file facedit did not write");
        assert!(!up_to_date(&job, "clean 1"), "nor is it done");
        touch(&record_path(&output), "clean 1");
        assert_eq!(holder(&job), Holder::Facedit, "a record that names no output (an older facedit's)");
        let now = SystemTime::now();
        set_mtime(&input, now - Duration::from_secs(60));
        set_mtime(&output, now - Duration::from_secs(30));
        assert!(!up_to_date(&job, "clean 1"), "a record that names no input (an older facedit's)");
        touch(&record_path(&output), &output_record(&job, "clean 1").unwrap());
        assert!(up_to_date(&job, "clean 1"));
        assert!(!up_to_date(&job, "clean 0.5"), "made by another recipe");
        assert!(!up_to_date(&Job { rel: "other.csv".into(), ..job.clone() }, "clean 1"), "made from another take");
        assert!(!up_to_date(&Job { out_format: TakeFormat::Json, ..job.clone() }, "clean 1"), "in another format");
        assert_eq!(holder(&job), Holder::Facedit);
        touch(&output, "yy");
        set_mtime(&output, now - Duration::from_secs(30));
        assert!(!up_to_date(&job, "clean 1"), "the output changed since");
        assert_eq!(holder(&job), Holder::ChangedSince, "and is not overwritten unasked");
        touch(&output, "z");
        set_mtime(&output, now - Duration::from_secs(20));
        assert_eq!(holder(&job), Holder::ChangedSince, "changed to the same size");
        touch(&output, "y");
        set_mtime(&output, now - Duration::from_secs(20));
        assert_eq!(holder(&job), Holder::Facedit, "its time moved (a copy, a touch, a second writer), its content did not");
        assert!(up_to_date(&job, "clean 1"), "still done");
        // A record of the previous facedit (a size, no time or hash) is judged by the size.
        let record = output_record(&job, "clean 1").unwrap();
        let (how, _) = record.trim_end().rsplit_once('\n').unwrap();
        touch(&record_path(&output), &format!("{how}\noutput csv bytes=1\n"));
        assert_eq!(holder(&job), Holder::Facedit);
        touch(&output, "yy");
        assert_eq!(holder(&job), Holder::ChangedSince, "a size the older record does not have");
        touch(&output, "y");
        set_mtime(&output, now - Duration::from_secs(30));
        touch(&record_path(&output), &record);
        touch(&input, "x2");
        set_mtime(&input, now - Duration::from_secs(90));
        assert!(!up_to_date(&job, "clean 1"), "another input at the same path, older than the output");
        set_mtime(&input, now);
        assert!(!up_to_date(&job, "clean 1"), "input changed after the output");
        assert_eq!(record_path(&output), dir.path().join(".facedit/out.csv.recipe"));
        // Names that differ only in bytes that are not UTF-8 keep records of their own.
        use std::os::unix::ffi::OsStrExt;
        let (a, b) = (std::ffi::OsStr::from_bytes(b"a\xff.csv"), std::ffi::OsStr::from_bytes(b"a\xfe.csv"));
        assert_ne!(record_path(&dir.path().join(a)), record_path(&dir.path().join(b)));
    }

    /// A take stamped ahead of this host's clock (NFS clock skew), and so newer than the output
    /// made from it: the record pins its time, so a re-run takes the output as done.
    #[test]
    fn an_input_stamped_in_the_future_is_done_once() {
        let dir = TempDir::new("skew");
        let (input, output) = (dir.path().join("in.csv"), dir.path().join("out.csv"));
        touch(&input, "x");
        set_mtime(&input, SystemTime::now() + Duration::from_secs(3600));
        let job = Job { input, output: output.clone(), rel: "in.csv".into(), format: TakeFormat::Csv, out_format: TakeFormat::Csv, bytes: 1 };
        touch(&output, "y");
        touch(&record_path(&output), &output_record(&job, "clean 1").unwrap());
        assert!(!newer_than_input(&job));
        assert!(up_to_date(&job, "clean 1"), "recorded from this input as it is");
    }

    fn set_mtime(path: &Path, when: SystemTime) {
        fs::File::options().write(true).open(path).unwrap().set_modified(when).unwrap();
    }
}
