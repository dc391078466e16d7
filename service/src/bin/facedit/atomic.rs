//! Atomic output files: write a temporary file in the destination's directory, fsync it, rename
//! it over the destination, fsync the directory. A reader (or a re-run after a crash) sees either
//! the old file, no file, or the complete new one — never a prefix.

use std::ffi::{OsStr, OsString};
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Suffix of temporary files; the tree walk ignores them (they are also dot-files).
pub const TMP_SUFFIX: &str = ".facedit-tmp";

/// Writes `bytes` to `path` atomically, creating parent directories as needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = parent_dir(path);
    fs::create_dir_all(dir)?;
    let (mut file, guard) = create_temp(path)?;
    file.write_all(bytes)?;
    // Data on disk before the rename: otherwise a crash right after it can leave a complete
    // name with empty or partial content on delayed-allocation file systems (ext4, xfs).
    file.sync_all()?;
    drop(file);
    fs::rename(&guard.path, path)?;
    guard.disarm();
    sync_dir(dir)
}

/// Whether `dir` takes a new file: creates one under a unique temporary name (`create_new`,
/// so never another writer's file) and removes it. A fixed or pid-based name would not do:
/// pods starting at once on a shared output folder are all pid 1, and would delete each
/// other's probe.
pub fn probe_writable(dir: &Path) -> io::Result<()> {
    let (file, guard) = create_temp(&dir.join(".facedit-probe"))?;
    drop((file, guard));
    Ok(())
}

/// The directory a file lives in (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    }
}

/// A new temporary file beside `path`, and the guard that removes it. Created with
/// `create_new`, so never a file some other writer owns; a name already taken (a leftover of
/// a killed run, or another pod's on a shared volume) is passed over for the next, and left
/// alone.
fn create_temp(path: &Path) -> io::Result<(File, TempFile)> {
    create_temp_from(path, || temp_path(path))
}

/// [`create_temp`] with the names to try from `names`.
fn create_temp_from(path: &Path, mut names: impl FnMut() -> PathBuf) -> io::Result<(File, TempFile)> {
    let mut taken = None;
    for _ in 0..8 {
        let tmp = names();
        match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(file) => return Ok((file, TempFile { path: tmp })),
            Err(err) if err.kind() == io::ErrorKind::AlreadyExists => taken = Some(tmp),
            Err(err) => return Err(io::Error::new(err.kind(), format!("creating {}: {err}", tmp.display()))),
        }
    }
    let at = taken.map(|t| t.display().to_string()).unwrap_or_default();
    Err(io::Error::new(io::ErrorKind::AlreadyExists, format!("no free temporary name beside {} (last tried {at})", path.display())))
}

/// A unique temporary name beside `path`: `.<name>.<random>.facedit-tmp`, the name shortened as
/// [`fitted_name`] does when the whole would be too long for a file name. Random, not the
/// process id: in a container every run is pid 1, so a killed run's names would come back.
fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().unwrap_or_default();
    let unique = uuid::Uuid::new_v4().simple().to_string();
    parent_dir(path).join(fitted_name(".", name, &format!(".{}{TMP_SUFFIX}", &unique[..16])))
}

/// The longest file name most file systems take, in bytes.
pub const NAME_MAX: usize = 255;

/// `prefix + name + suffix`, or, when that would be longer than a file name may be, with `name`
/// cut short and a hash of the whole of it in its place: a take whose own name fits still gets
/// its temporary file and its record, each its own (distinct names keep distinct hashes).
pub fn fitted_name(prefix: &str, name: &OsStr, suffix: &str) -> OsString {
    let bytes = name.as_encoded_bytes();
    if prefix.len() + bytes.len() + suffix.len() <= NAME_MAX {
        return [OsStr::new(prefix), name, OsStr::new(suffix)].into_iter().collect();
    }
    use sha2::{Digest, Sha256};
    let hash = facedit_service::bundle::hex(&Sha256::digest(bytes)[..8]);
    let keep = NAME_MAX - prefix.len() - suffix.len() - hash.len() - 1;
    // Cut at a character boundary where the name is text (the shortened name is never parsed).
    let lossy = name.to_string_lossy();
    let cut = (0..=keep.min(lossy.len())).rev().find(|i| lossy.is_char_boundary(*i)).unwrap_or(0);
    format!("{prefix}{}~{hash}{suffix}", &lossy[..cut]).into()
}

/// Makes the rename durable (the directory entry itself). A no-op where directories cannot be
/// opened for syncing.
fn sync_dir(dir: &Path) -> io::Result<()> {
    #[cfg(unix)]
    File::open(dir)?.sync_all()?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// Removes the temporary file on every early return (error or panic) unless disarmed.
struct TempFile {
    path: PathBuf,
}

impl TempFile {
    fn disarm(self) {
        std::mem::forget(self);
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::TempDir;

    #[test]
    fn writes_creates_dirs_and_replaces() {
        let dir = TempDir::new("atomic");
        let target = dir.path().join("a/b/take.csv");
        write_atomic(&target, b"first").unwrap();
        write_atomic(&target, b"second").unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"second");
        let names: Vec<_> = fs::read_dir(target.parent().unwrap()).unwrap().collect();
        assert_eq!(names.len(), 1, "no temporary file left behind");
    }

    #[test]
    fn failure_leaves_old_file_and_no_temp() {
        let dir = TempDir::new("atomic-fail");
        let target = dir.path().join("out");
        write_atomic(&target, b"old").unwrap();
        // Renaming a file over a non-empty directory fails: the old content must survive.
        let blocked = dir.path().join("blocked");
        fs::create_dir_all(blocked.join("inner")).unwrap();
        assert!(write_atomic(&blocked, b"new").is_err());
        assert_eq!(fs::read(&target).unwrap(), b"old");
        let leftovers: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(TMP_SUFFIX))
            .collect();
        assert!(leftovers.is_empty(), "temporary file removed on failure");
    }

    #[test]
    fn probing_a_folder_leaves_other_writers_files_alone() {
        let dir = TempDir::new("atomic-probe");
        // Another pod's probe, named as a pid-1 process named it.
        let theirs = dir.path().join(format!(".facedit-probe-{}", std::process::id()));
        fs::write(&theirs, b"another pod's").unwrap();
        probe_writable(dir.path()).unwrap();
        assert_eq!(fs::read(&theirs).unwrap(), b"another pod's", "not ours: left alone");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "ours removed");
        assert!(probe_writable(&dir.path().join("missing")).is_err());
    }

    #[test]
    fn temp_names_are_unique_hidden_and_local() {
        let a = temp_path(Path::new("/x/y/take.json"));
        let b = temp_path(Path::new("/x/y/take.json"));
        assert_ne!(a, b);
        assert_eq!(a.parent(), Some(Path::new("/x/y")));
        let name = a.file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with('.') && name.ends_with(TMP_SUFFIX));
    }

    #[test]
    fn a_leftover_temporary_file_is_passed_over_and_kept() {
        let dir = TempDir::new("atomic-leftover");
        let target = dir.path().join("take.csv");
        let leftover = dir.path().join(".take.csv.0123456789abcdef.facedit-tmp");
        fs::write(&leftover, b"a killed run's").unwrap();
        // The first name tried is the leftover's: the writer moves on to the next.
        let mut names = [leftover.clone(), dir.path().join(".take.csv.fresh.facedit-tmp")].into_iter();
        let (file, guard) = create_temp_from(&target, || names.next().unwrap()).unwrap();
        assert_eq!(guard.path, dir.path().join(".take.csv.fresh.facedit-tmp"));
        drop((file, guard));
        assert_eq!(fs::read(&leftover).unwrap(), b"a killed run's", "not ours: left alone");
        assert!(!dir.path().join(".take.csv.fresh.facedit-tmp").exists(), "ours: removed");
        write_atomic(&target, b"take").unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"take");
    }

    #[test]
    fn a_take_whose_name_fits_gets_its_temporary_file_and_record() {
        let dir = TempDir::new("atomic-long");
        for len in [NAME_MAX - 4, NAME_MAX - 8] {
            let name = format!("{}.csv", "é".repeat(len / 2 - 2) + &"t".repeat(len % 2));
            assert!(name.len() <= NAME_MAX, "{}", name.len());
            let target = dir.path().join(&name);
            write_atomic(&target, b"take").unwrap();
            let record = crate::tree::record_path(&target);
            write_atomic(&record, b"record").unwrap();
            assert_eq!((fs::read(&target).unwrap(), fs::read(&record).unwrap()), (b"take".to_vec(), b"record".to_vec()));
        }
        // Two long names alike in their first 200 bytes keep records of their own.
        let (a, b) = ("a".repeat(250), format!("{}b", "a".repeat(249)));
        assert_ne!(crate::tree::record_path(Path::new(&a)), crate::tree::record_path(Path::new(&b)));
        assert_eq!(fitted_name(".", OsStr::new("take.csv"), ".recipe"), OsString::from(".take.csv.recipe"), "short names as they are");
    }
}
