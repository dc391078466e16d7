//! End-to-end tests of the `facedit` command: each runs the CLI as a separate process (this test
//! executable re-run with the arguments in an environment variable, so exit codes and stderr are
//! real) on a take tree generated in a temporary directory, with the synthetic bundle of the
//! service library so no trained model is needed.

use std::fs;
use std::path::Path;
use std::process::Command as Process;

use facedit_service::pipeline::testutil::{synthetic_bundle, synthetic_models};

use crate::backend::Backend;
use crate::testutil::{livelink_csv, TempDir};

const CHILD_ARGS: &str = "FACEDIT_TEST_CHILD_ARGS";
const SYNTHETIC: &str = "FACEDIT_TEST_SYNTHETIC";

/// In a child process started by [`facedit`], the in-process backend on the synthetic bundle.
pub fn synthetic_backend() -> Option<Box<dyn Backend>> {
    std::env::var_os(SYNTHETIC)?;
    let bundle = synthetic_bundle();
    let models = synthetic_models(&bundle);
    Some(Box::new(crate::local::Local::new(bundle, models).expect("synthetic engine")))
}

/// The child side: runs the CLI with the given arguments and exits with its status. A no-op
/// test when run normally.
#[test]
fn cli_child_process() {
    let Ok(args) = std::env::var(CHILD_ARGS) else { return };
    let argv = std::iter::once("facedit".to_string()).chain(args.split('\u{1f}').map(str::to_owned));
    std::process::exit(i32::from(crate::run_cli(argv.map(Into::into))));
}

/// Runs `facedit <args>` in a child process; returns its exit status and stderr.
fn facedit(args: &[&str]) -> (i32, String) {
    let (code, _, stderr) = facedit_with_stdout(args);
    (code, stderr)
}

/// The test executable set to run [`cli_child_process`] on `args`.
fn child(args: &[&str]) -> Process {
    let mut child = Process::new(std::env::current_exe().expect("test executable"));
    child.args(["tests::cli_child_process", "--exact", "--nocapture", "--test-threads=1"]).env(CHILD_ARGS, args.join("\u{1f}"));
    child
}

/// `child`'s exit status, stdout and stderr.
fn finished(mut child: Process) -> (i32, String, String) {
    let output = child.output().expect("spawn the CLI");
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (output.status.code().unwrap_or(-1), text(&output.stdout), text(&output.stderr))
}

/// [`facedit`], with its stdout too (the test harness's lines among the command's).
fn facedit_with_stdout(args: &[&str]) -> (i32, String, String) {
    let mut child = child(args);
    child.env(SYNTHETIC, "1").env("RUST_LOG", "warn");
    finished(child)
}

/// [`facedit`] logging at `info` with `envs` set: its exit status and stderr.
fn facedit_logging(args: &[&str], envs: &[(&str, &str)]) -> (i32, String) {
    let mut child = child(args);
    child.env(SYNTHETIC, "1").env("RUST_LOG", "info").env_remove("FACEDIT_LOG_JSON").envs(envs.iter().copied());
    let (code, _, stderr) = finished(child);
    (code, stderr)
}

/// The summary is told once on stderr: rendered, with plain-text logs; its structured event
/// is logged only with JSON logs, for log collectors.
#[test]
fn the_summary_is_told_once() {
    let dir = TempDir::new("e2e-summary");
    write(&dir.path().join("in/t.csv"), &livelink_csv(30, 1));
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    let args = ["clean", input.to_str().unwrap(), "-o", output.to_str().unwrap()];
    let (code, stderr) = facedit_logging(&args, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(stderr.matches("1 takes: 1 written").count(), 1, "{stderr}");
    assert!(!stderr.contains(" summary ") && !stderr.contains("written=1"), "no summary event in plain text: {stderr}");
    let (code, stderr) = facedit_logging(&args, &[("FACEDIT_LOG_JSON", "1")]);
    assert_eq!(code, 0, "{stderr}");
    let event = stderr.lines().find(|l| l.contains(r#""message":"summary""#)).unwrap_or_else(|| panic!("{stderr}"));
    assert!(event.contains(r#""takes":1"#) && event.contains(r#""up_to_date":1"#), "{event}");
}

/// Three good CSV takes in a nested tree, one JSON take, one broken CSV.
fn library(root: &Path) {
    for (rel, frames, seed) in [("s1/a.csv", 90, 1), ("s1/deep/b.csv", 61, 2), ("s2/c.csv", 30, 3)] {
        write(&root.join(rel), &livelink_csv(frames, seed));
    }
    let json = r#"{"fps": 30.0, "names": ["jawOpen", "eyeBlinkLeft", "custom"], "frames": [[0.1, 0.2, 7.0], [0.3, 0.1, 7.0], [0.2, 0.0, 7.0]]}"#;
    write(&root.join("s2/j.json"), json);
    write(&root.join("s2/broken.csv"), "Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1,zero\n");
}

fn write(path: &Path, text: &str) {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    fs::write(path, text).unwrap();
}

/// The files under `root`, relative and sorted; the output records (`.facedit/`) left out.
fn files_under(root: &Path) -> Vec<String> {
    let mut found: Vec<String> = walkdir::WalkDir::new(root)
        .into_iter()
        .filter_map(Result::ok)
        .filter(|e| e.file_type().is_file() && !e.path().components().any(|c| c.as_os_str() == crate::tree::RECORD_DIR))
        .map(|e| e.path().strip_prefix(root).unwrap().to_string_lossy().into_owned())
        .collect();
    found.sort();
    found
}

#[test]
fn clean_tree_reports_failure_resumes_and_forces() {
    let dir = TempDir::new("e2e-clean");
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    library(&input);
    let (input, output) = (input.to_str().unwrap(), output.to_str().unwrap());
    let (code, stderr) = facedit(&["clean", input, "-o", output, "-j", "2", "--strength", "0.8"]);
    assert_eq!(code, 1, "one take fails: {stderr}");
    assert!(stderr.contains("5 takes: 4 written, 0 up to date, 1 failed"), "{stderr}");
    assert!(stderr.contains("FAILED") && stderr.contains("broken.csv"), "{stderr}");
    let outs = files_under(Path::new(output));
    assert_eq!(outs, ["s1/a.csv", "s1/deep/b.csv", "s2/c.csv", "s2/j.json"], "mirrored, nothing partial");
    let cleaned = fs::read_to_string(Path::new(output).join("s1/a.csv")).unwrap();
    assert_eq!(cleaned.lines().count(), 91, "same length");
    assert!(cleaned.lines().nth(1).unwrap().starts_with("10:00:00:00.000,61,"), "timecodes kept");

    let (code, stderr) = facedit(&["clean", input, "-o", output, "--strength", "0.8"]);
    assert_eq!(code, 1);
    assert!(stderr.contains("4 up to date, 1 failed"), "re-run skips finished work: {stderr}");
    let (code, stderr) = facedit(&["clean", input, "-o", output]);
    assert_eq!(code, 1);
    assert!(stderr.contains("4 written, 0 up to date, 1 failed"), "another strength redoes: {stderr}");
    fs::remove_file(Path::new(input).join("s2/broken.csv")).unwrap();
    let (code, stderr) = facedit(&["clean", input, "-o", output, "--force", "--no-progress"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("4 takes: 4 written, 0 up to date, 0 failed"), "{stderr}");
}

#[test]
fn shards_split_the_library_exactly() {
    let dir = TempDir::new("e2e-shard");
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    library(&input);
    fs::remove_file(input.join("s2/broken.csv")).unwrap();
    let (input_s, output_s) = (input.to_str().unwrap(), output.to_str().unwrap());
    let mut written = 0;
    for shard in ["0/3", "1/3", "2/3"] {
        let (code, stderr) = facedit(&["controls", input_s, "-o", output_s, "--shard", shard]);
        assert_eq!(code, 0, "{stderr}");
        let line = stderr.lines().find(|l| l.starts_with("facedit controls:")).unwrap().to_string();
        written += line.split(": ").nth(2).unwrap().split(' ').next().unwrap().parse::<usize>().unwrap();
    }
    assert_eq!(written, 4, "every take once");
    assert_eq!(files_under(&output), ["s1/a.json", "s1/deep/b.json", "s2/c.json", "s2/j.json"]);
    let curves: facedit_proto::ControlCurves =
        serde_json::from_str(&fs::read_to_string(output.join("s1/a.json")).unwrap()).unwrap();
    assert_eq!((curves.names.len(), curves.frames.len()), (12, 90));

    // Takes arriving between shard runs move no other take to another shard, and two takes
    // writing one output fail once each, in whichever shards hold them.
    let fresh = dir.path().join("fresh");
    let fresh_s = fresh.to_str().unwrap();
    let (_, first) = facedit(&["controls", input_s, "-o", fresh_s, "--shard", "0/3"]);
    for (rel, seed) in [("s1/0new.csv", 5), ("x.csv", 6), ("x.json", 7)] {
        let take = if rel.ends_with(".json") { json_take(30) } else { livelink_csv(30, seed) };
        write(&input.join(rel), &take);
    }
    let mut failed = 0;
    for shard in ["1/3", "2/3", "0/3"] {
        let (_, stderr) = facedit(&["controls", input_s, "-o", fresh_s, "--shard", shard]);
        failed += stderr.matches("another input also writes").count();
    }
    assert_eq!(failed, 2, "each of the clashing takes told once");
    assert_eq!(files_under(&fresh), ["s1/0new.json", "s1/a.json", "s1/deep/b.json", "s2/c.json", "s2/j.json"], "shard 0 then: {first}");
}

/// A small JSON take of `frames` frames.
fn json_take(frames: usize) -> String {
    let rows: Vec<String> = (0..frames).map(|t| format!("[{}, 0.1]", 0.01 * t as f32)).collect();
    format!(r#"{{"fps": 30.0, "names": ["jawOpen", "eyeBlinkLeft"], "frames": [{}]}}"#, rows.join(", "))
}

#[test]
fn edit_then_synthesize_and_script_changes_redo() {
    let dir = TempDir::new("e2e-edit");
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    write(&input.join("t.csv"), &livelink_csv(120, 9));
    let script = dir.path().join("close.json");
    write(&script, r#"{"edits": [{"op": "close_mouth", "start": 20, "end": 60, "ramp": 4}], "mode": "preserve"}"#);
    let args = |s: &Path| {
        ["edit", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "-e", s.to_str().unwrap()].map(String::from)
    };
    let run = |a: [String; 6]| facedit(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let (code, stderr) = run(args(&script));
    assert_eq!(code, 0, "{stderr}");
    assert!(run(args(&script)).1.contains("1 up to date"), "unchanged script: skipped");
    std::thread::sleep(std::time::Duration::from_millis(20));
    write(&script, r#"{"edits": [{"op": "insert_blink", "start": 30, "end": 34}]}"#);
    assert!(run(args(&script)).1.contains("1 written"), "a newer script redoes the take");

    let bad = dir.path().join("bad.json");
    write(&bad, r#"{"edits": [{"op": "teleport"}]}"#);
    let (code, stderr) = run(args(&bad));
    assert_eq!(code, 2, "a bad script is a setup error: {stderr}");
    write(&bad, r#"{"edits": [{"op": "insert_blink", "start": 3, "end": 9}, {"op": "smile", "start": 0, "end": 9, "amount": "big"}]}"#);
    let (code, stderr) = run(args(&bad));
    assert!(code == 2 && stderr.contains("edits[1].amount"), "the bad field is named: {stderr}");
    write(&bad, r#"{"edits": [{"op": "set", "control": "nose_length", "start": 0, "end": 9, "value": 1}]}"#);
    let (code, stderr) = run(args(&bad));
    assert_eq!(code, 2, "an unknown control fails the batch, not each take: {stderr}");
    assert!(stderr.contains("edits[0].control") && stderr.contains("nose_length"), "{stderr}");

    let (curves, synth) = (dir.path().join("curves"), dir.path().join("synth"));
    assert_eq!(facedit(&["controls", output.to_str().unwrap(), "-o", curves.to_str().unwrap()]).0, 0);
    let (code, stderr) = facedit(&["synthesize", curves.to_str().unwrap(), "-o", synth.to_str().unwrap(), "--format", "csv"]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(files_under(&synth), ["t.csv"]);
    // Laid out as a Live Link Face capture.
    let header = fs::read_to_string(synth.join("t.csv")).unwrap().lines().next().unwrap_or_default().to_owned();
    let capture = facedit_service::pipeline::livelink::CAPTURE_COLUMNS.join(",");
    assert_eq!(header, format!("Timecode,BlendShapeCount,{capture}"));
}

/// A lock naming no channel or region of the model, or with half a range, fails the batch at
/// setup (exit 2, the script named) instead of failing every take; good locks still run.
#[test]
fn script_mistakes_in_locks_stop_the_batch_at_setup() {
    let dir = TempDir::new("e2e-locks");
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    write(&input.join("t.csv"), &livelink_csv(40, 3));
    let script = dir.path().join("s.json");
    let script_s = script.to_str().unwrap();
    let run = || facedit(&["edit", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "-e", script_s]);
    write(&script, r#"{"edits": [{"op": "insert_blink", "start": 3, "end": 9}], "locks": [{"channels": ["jawOpen", "nose"]}]}"#);
    let (code, stderr) = run();
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(&format!("edit script {script_s}: locks[0].channels[1]")) && stderr.contains("\"nose\""), "{stderr}");
    assert!(!output.join("t.csv").exists(), "no take tried");
    write(&script, r#"{"edits": [], "locks": [{"channels": [], "start": 4}]}"#);
    let (code, stderr) = run();
    assert!(code == 2 && stderr.contains("locks[0].end"), "{stderr}");
    write(&script, r#"{"edits": [{"op": "set", "control": "nose_length", "start": 0, "end": 9, "value": 1}]}"#);
    let (code, stderr) = run();
    assert!(code == 2 && stderr.contains(&format!("edit script {script_s}: edits[0].control")), "the script named: {stderr}");
    write(&script, r#"{"edits": [{"op": "insert_blink", "start": 3, "end": 9}], "locks": [{"channels": ["JawOpen", "lower_face", "HeadYaw"], "start": 0, "end": 5}]}"#);
    let (code, stderr) = run();
    assert_eq!(code, 0, "channels in either spelling, regions, rotation columns: {stderr}");
}

/// The committed bundle copied to `to`, with `bundle.json` changed by `edit` and its line of
/// `SHA256SUMS` brought up to date: what a model update on a farm's volume looks like.
fn copy_bundle(to: &Path, edit: impl Fn(String) -> String) {
    use sha2::{Digest, Sha256};
    let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default");
    for entry in walkdir::WalkDir::new(&from).into_iter().filter_map(Result::ok).filter(|e| e.file_type().is_file()) {
        let dest = to.join(entry.path().strip_prefix(&from).unwrap());
        fs::create_dir_all(dest.parent().unwrap()).unwrap();
        fs::copy(entry.path(), dest).unwrap();
    }
    let manifest = edit(fs::read_to_string(to.join("bundle.json")).unwrap());
    let sha: String = Sha256::digest(manifest.as_bytes()).iter().map(|b| format!("{b:02x}")).collect();
    let sums = fs::read_to_string(to.join("SHA256SUMS")).unwrap();
    let sums: String = sums.lines().map(|l| if l.ends_with(" bundle.json") { format!("{sha}  bundle.json\n") } else { format!("{l}\n") }).collect();
    write(&to.join("bundle.json"), &manifest);
    write(&to.join("SHA256SUMS"), &sums);
}

/// On the real bundle: a re-run with the same model skips the take, one after a model update
/// (another `bundle.json`) remakes it.
#[test]
fn a_model_update_redoes_the_outputs() {
    let dir = TempDir::new("e2e-model");
    let path = |p: &str| dir.path().join(p).to_string_lossy().into_owned();
    write(&dir.path().join("in/t.csv"), &livelink_csv(60, 4));
    copy_bundle(&dir.path().join("bundle"), |m| m);
    let run = || facedit_remote_logging(&["clean", &path("in"), "-o", &path("out"), "--bundle", &path("bundle")], "info");
    let (code, stderr) = run();
    assert!(code == 0 && stderr.contains("1 written"), "{stderr}");
    let (_, again) = run();
    assert!(again.contains("1 up to date"), "same model: skipped: {again}");
    assert!(again.lines().any(|l| l.contains("up to date") && l.contains("take=t.csv")), "and logged: {again}");
    copy_bundle(&dir.path().join("bundle"), |m| m.replacen("\"created\": \"", "\"created\": \"retrained ", 1));
    let (code, stderr) = run();
    assert!(code == 0 && stderr.contains("1 written"), "a model update remakes the take: {stderr}");
}

#[test]
fn health_url_follows_the_bind_address() {
    assert_eq!(crate::readyz_url(None), "http://127.0.0.1:8080/readyz");
    assert_eq!(crate::readyz_url(Some("0.0.0.0:9000")), "http://127.0.0.1:9000/readyz");
    assert_eq!(crate::readyz_url(Some("[::]:8081")), "http://127.0.0.1:8081/readyz");
}

#[test]
fn usage_errors_exit_2() {
    let dir = TempDir::new("e2e-usage");
    let missing = dir.path().join("nope");
    assert_eq!(facedit(&["clean", missing.to_str().unwrap(), "-o", "x"]).0, 2);
    let pipe = dir.path().join("pipe.csv");
    assert!(Process::new("mkfifo").arg(&pipe).status().unwrap().success());
    let (code, stderr) = facedit(&["clean", pipe.to_str().unwrap(), "-o", "x.csv"]);
    assert!(code == 2 && stderr.contains("neither a file nor a folder"), "a pipe is no take: {stderr}");
    let input = dir.path().join("t.csv");
    write(&input, &livelink_csv(10, 0));
    let (code, stderr) = facedit(&["controls", input.to_str().unwrap(), "-o", "x.csv"]);
    assert_eq!(code, 2, "controls have no CSV layout: {stderr}");
    assert_eq!(facedit(&["clean", input.to_str().unwrap(), "-o", "y", "--strength", "2"]).0, 2);
    let (root, same) = (dir.path().to_str().unwrap(), dir.path().join(".").to_string_lossy().into_owned());
    assert_eq!(facedit(&["clean", root, "-o", &same]).0, 2, "in place is refused");
    assert_eq!(fs::read_to_string(&input).unwrap(), livelink_csv(10, 0), "take untouched");
    // Setup errors that would otherwise fail every take alike.
    let takes = dir.path().join("takes");
    write(&takes.join("t.csv"), &livelink_csv(10, 0));
    let (takes, file) = (takes.to_str().unwrap(), input.to_str().unwrap());
    assert_eq!(facedit(&["clean", takes, "-o", file]).0, 2, "a folder of takes into a file");
    let under_a_file = input.join("sub");
    let (code, stderr) = facedit(&["clean", takes, "-o", under_a_file.to_str().unwrap()]);
    assert!(code == 2 && stderr.contains("output folder"), "no output folder can be made: {stderr}");
    let script = dir.path().join("s.json");
    write(&script, r#"{"edits": [{"op": "close_mouth", "start": 40, "end": 10}]}"#);
    let (code, stderr) = facedit(&["edit", takes, "-o", "y", "-e", script.to_str().unwrap()]);
    assert!(code == 2 && stderr.contains("edits[0].start"), "an empty range in the script: {stderr}");
    assert_eq!(facedit(&["clean", takes, "-o", "y", "--server", "http://127.0.0.1:9", "--request-timeout-s", "0"]).0, 2);
    // A library with no take at all: a wrong path or mount, unless allowed.
    let empty = dir.path().join("empty");
    write(&empty.join("notes.txt"), "x");
    let (empty, out) = (empty.to_str().unwrap(), dir.path().join("out-empty"));
    let (code, stderr) = facedit(&["clean", empty, "-o", out.to_str().unwrap()]);
    assert!(code == 2 && stderr.contains("no take found") && stderr.contains("1 file this command does not read"), "{stderr}");
    let (code, stderr) = facedit(&["clean", empty, "-o", out.to_str().unwrap(), "--allow-empty"]);
    assert!(code == 0 && stderr.contains("0 takes"), "{stderr}");
}

/// The real Live Link Face takes (skipped when the data directory is absent): every take is
/// either written or named as failed, the output tree mirrors the library, and most takes clean.
/// (Some real exports hold rows of a dropped frame, `timecode,0` with no values; whether the
/// pipeline's CSV reader accepts them is its call, so this test does not insist on all.)
#[test]
fn cleans_the_real_take_library() {
    let takes = facedit_service::pipeline::data_dir().join("takes");
    if !takes.is_dir() {
        eprintln!("skipping: no takes at {} (set FACEDIT_DATA)", takes.display());
        return;
    }
    let dir = TempDir::new("e2e-real");
    let (code, stderr) = facedit(&["clean", takes.to_str().unwrap(), "-o", dir.path().to_str().unwrap(), "-j", "2"]);
    let expected: Vec<String> = files_under(&takes).into_iter().filter(|f| f.ends_with(".csv")).collect();
    let written = files_under(dir.path());
    let failed = stderr.lines().filter(|l| l.trim_start().starts_with("FAILED")).count();
    assert_eq!(code, i32::from(failed > 0), "{stderr}");
    assert_eq!(written.len() + failed, expected.len(), "{stderr}");
    assert!(written.iter().all(|w| expected.contains(w)), "mirrored names");
    assert!(written.len() * 4 >= expected.len() * 3, "most real takes clean: {stderr}");
}

#[test]
fn dry_run_lists_and_writes_nothing() {
    let dir = TempDir::new("e2e-dry");
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    write(&input.join("a.csv"), &livelink_csv(10, 1));
    let (code, stderr) = facedit(&["clean", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "--dry-run"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(!output.exists(), "a dry run writes nothing");
    // Takes that would fail before processing are listed too: two takes writing one output.
    let curves = r#"{"fps": 30, "names": ["jawOpen"], "frames": [[0.1]]}"#;
    write(&input.join("a.json"), curves);
    let (code, stdout, stderr) = facedit_with_stdout(&["clean", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "--format", "json", "--dry-run"]);
    assert_eq!(code, 1, "takes bound to fail: exit 1, as the run would: {stderr}");
    assert_eq!(stdout.matches("fail\t").count(), 2, "{stdout}");
    assert_eq!(stdout.matches("another input also writes").count(), 2, "{stdout}");
    // What the walk passed over is told beside the plan too.
    write(&input.join("notes.txt"), "x");
    let (_, stdout, stderr) = facedit_with_stdout(&["clean", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "--dry-run"]);
    assert!(stderr.contains("facedit clean: skipped: 1 file this command does not read"), "{stderr}");
    assert!(!stdout.contains("skipped"), "the plan's lines stay parseable: {stdout}");
}

/// SIGKILL in the middle of a batch: every output present afterwards is complete, and the re-run
/// writes exactly the missing ones (an interrupted farm job resumes without losing or
/// duplicating work).
#[test]
fn killed_batch_leaves_only_complete_outputs_and_resumes() {
    let dir = TempDir::new("e2e-kill");
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    let (takes, frames) = (24usize, 1500);
    for i in 0..takes {
        write(&input.join(format!("t{i:02}.csv")), &livelink_csv(frames, i as u32));
    }
    let args = ["clean", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "-j", "1"];
    let mut child = Process::new(std::env::current_exe().unwrap())
        .args(["tests::cli_child_process", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ARGS, args.join("\u{1f}"))
        .env(SYNTHETIC, "1")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while files_under(&output).iter().filter(|f| !f.starts_with('.')).count() < 3 && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let done: Vec<String> = fs::read_dir(&output)
        .map(|rd| rd.filter_map(Result::ok).map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    let complete: Vec<&String> = done.iter().filter(|n| !n.starts_with('.')).collect();
    for name in &complete {
        let text = fs::read_to_string(output.join(name)).unwrap();
        assert_eq!(text.lines().count(), frames + 1, "{name} is complete");
    }
    // An output whose record was still pending when the batch died is redone (and not taken
    // for a file of the user's).
    let recorded = |name: &str| fs::read_to_string(crate::tree::record_path(&output.join(name))).is_ok_and(|r| !r.starts_with(crate::tree::PENDING));
    let finished = complete.iter().filter(|name| recorded(name.as_str())).count();
    eprintln!("killed with {} of {takes} outputs complete ({finished} recorded), {} temporary", complete.len(), done.len() - complete.len());
    let (code, stderr) = facedit(&args);
    assert_eq!(code, 0, "{stderr}");
    let expect = format!("{takes} takes: {} written, {finished} up to date, 0 failed", takes - finished);
    assert!(stderr.contains(&expect), "expected {expect:?} in {stderr}");
}

/// The service on the synthetic bundle, on a loopback port, in its own thread and runtime;
/// dropping the guard shuts it down.
struct Service {
    base: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Service {
    fn start() -> Self {
        Self::start_with(facedit_service::config::Config::from_defaults())
    }

    fn start_with(config: facedit_service::config::Config) -> Self {
        use facedit_service::{pipeline::Engine, AppState};
        let bundle = synthetic_bundle();
        let models = synthetic_models(&bundle);
        let engine = Engine::new(std::sync::Arc::new(bundle), std::sync::Arc::new(models)).unwrap();
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            let runtime = tokio::runtime::Runtime::new().unwrap();
            runtime.block_on(async move {
                let listener = tokio::net::TcpListener::from_std(listener).unwrap();
                let state = AppState::with_engine(config, engine);
                let _ = facedit_service::run(listener, state, async move { let _ = stopped.await; }).await;
            });
        });
        Self { base, stop: Some(stop), thread: Some(thread) }
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Runs `facedit` without the synthetic in-process backend (so `--server` is what answers).
fn facedit_remote(args: &[&str]) -> (i32, String) {
    facedit_remote_logging(args, "warn")
}

/// [`facedit_remote`] logging at `level` (`RUST_LOG`).
fn facedit_remote_logging(args: &[&str], level: &str) -> (i32, String) {
    let mut child = child(args);
    child.env_remove(SYNTHETIC).env("RUST_LOG", level);
    let (code, _, stderr) = finished(child);
    (code, stderr)
}

/// `--server` against the real service (same synthetic engine): every subcommand works, the
/// outputs are byte-identical to the in-process ones, and a vanished server is retried, then
/// reported per take.
#[test]
fn server_mode_matches_in_process_and_reports_an_unreachable_server() {
    let dir = TempDir::new("e2e-server");
    let input = dir.path().join("in");
    library(&input);
    fs::remove_file(input.join("s2/broken.csv")).unwrap();
    let path = |p: &str| dir.path().join(p).to_string_lossy().into_owned();
    let service = Service::start();
    let server = ["--server", service.base.as_str()];
    let (code, stderr) = facedit_remote(&[&["clean", &path("in"), "-o", &path("remote"), "-j", "2"][..], &server].concat());
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(facedit(&["clean", &path("in"), "-o", &path("local")]).0, 0);
    for take in ["s1/a.csv", "s1/deep/b.csv", "s2/c.csv", "s2/j.json"] {
        let (remote, local) = (fs::read(dir.path().join("remote").join(take)), fs::read(dir.path().join("local").join(take)));
        assert_eq!(remote.unwrap(), local.unwrap(), "{take}: both modes give the same bytes");
    }
    write(&dir.path().join("s.json"), r#"{"edits": [{"op": "smile", "start": 0, "end": 3, "amount": 0.2}]}"#);
    let steps: [&[&str]; 3] = [
        &["edit", &path("in"), "-o", &path("edited"), "-e", &path("s.json")],
        &["controls", &path("edited"), "-o", &path("curves")],
        &["synthesize", &path("curves"), "-o", &path("synth"), "--format", "csv"],
    ];
    for step in steps {
        let (code, stderr) = facedit_remote(&[step, &server].concat());
        assert_eq!(code, 0, "{step:?}: {stderr}");
    }
    assert_eq!(files_under(&dir.path().join("synth")).len(), 4);
    let (code, stderr) = facedit(&["synthesize", &path("curves"), "-o", &path("synth-local"), "--format", "csv"]);
    assert_eq!(code, 0, "{stderr}");
    for take in ["s1/a.csv", "s2/j.csv"] {
        let remote = fs::read(dir.path().join("synth").join(take)).unwrap();
        assert_eq!(remote, fs::read(dir.path().join("synth-local").join(take)).unwrap(), "{take}: same take from the curves");
    }
    let (code, stderr) = facedit(&["edit", &path("in"), "-o", &path("edited-local"), "-e", &path("s.json")]);
    assert_eq!(code, 0, "{stderr}");
    for take in ["s1/a.csv", "s2/j.json"] {
        let remote = fs::read(dir.path().join("edited").join(take)).unwrap();
        assert_eq!(remote, fs::read(dir.path().join("edited-local").join(take)).unwrap(), "{take}: same edit");
    }

    let base = service.base.clone();
    drop(service);
    let args = ["controls", &path("in"), "-o", &path("gone"), "--server", &base, "--retries", "1"];
    let (code, stderr) = facedit_remote(&args);
    assert_eq!(code, 3, "no server to ask which model it runs is an outage, retried by a Job: {stderr}");
    assert!(stderr.contains("cannot reach the server"), "{stderr}");
    assert!(!dir.path().join("gone").exists(), "nothing written");
}

/// A take larger than the server's body limit fails at once with the limit named, without being
/// uploaded (a 413 met mid-upload reads as a broken connection, which was retried).
#[test]
fn a_take_over_the_servers_body_limit_is_not_sent() {
    let dir = TempDir::new("e2e-limit");
    write(&dir.path().join("in/t.csv"), &livelink_csv(90, 1));
    let config = facedit_service::config::Config { max_body_bytes: 4000, ..facedit_service::config::Config::from_defaults() };
    let service = Service::start_with(config);
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    let started = std::time::Instant::now();
    let (code, stderr) = facedit_remote(&["clean", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "--server", &service.base]);
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("over the server's limit of 4000"), "{stderr}");
    assert!(started.elapsed() < std::time::Duration::from_secs(5), "no retries: {:?}", started.elapsed());
}

/// SIGTERM mid-batch (a pod deleted, a node drained): no new take is started, the one in
/// flight finishes, no temporary file is left, the summary is printed and the exit status is
/// 143; the re-run writes the rest.
#[test]
fn sigterm_finishes_the_take_in_flight_and_prints_the_summary() {
    let dir = TempDir::new("e2e-term");
    let (input, output) = (dir.path().join("in"), dir.path().join("out"));
    let takes = 12usize;
    for i in 0..takes {
        write(&input.join(format!("t{i:02}.csv")), &livelink_csv(1500, i as u32));
    }
    let args = ["clean", input.to_str().unwrap(), "-o", output.to_str().unwrap(), "-j", "1"];
    let child = Process::new(std::env::current_exe().unwrap())
        .args(["tests::cli_child_process", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ARGS, args.join("\u{1f}"))
        .env(SYNTHETIC, "1")
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while files_under(&output).iter().filter(|f| f.ends_with(".csv")).count() < 1 && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(Process::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{stderr}");
    assert!(stderr.contains("not started") && stderr.contains("stopped by signal 15"), "{stderr}");
    let leftovers: Vec<String> = files_under(&output).into_iter().filter(|f| f.ends_with(crate::atomic::TMP_SUFFIX)).collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let written = files_under(&output).len();
    assert!(written < takes, "stopped early: {stderr}");
    let (code, stderr) = facedit(&args);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains(&format!("{} written, {written} up to date", takes - written)), "{stderr}");
}
