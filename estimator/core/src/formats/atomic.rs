//! Atomic writes: a file or a folder appears at its path complete, or the
//! path keeps what it held before.
//!
//! - [`AtomicFile`] (and [`write_file_atomically`] for bytes at hand): the
//!   file is written at the hidden sibling `.NAME.muse-partial`, synced to
//!   disk and renamed over the target by [`AtomicFile::commit`]. A rename
//!   replaces a file in one step, so a failed rename leaves the old file
//!   whole.
//! - [`StagingDir`]: the folder is written at the hidden sibling
//!   `.NAME.muse-partial`; [`StagingDir::commit`] moves the old target aside
//!   (`.NAME.muse-old`: a folder cannot be renamed over a non-empty one),
//!   renames the staging folder into place, puts the old target back if
//!   that rename fails, and only then removes the old one.
//!
//! Either, dropped without a commit, removes its temporary and leaves the
//! target as it was. Destructors do not run when a signal ends the process,
//! so every temporary not yet committed or dropped is also listed
//! process-wide, for a signal handler to remove with [`remove_unfinished`]
//! before it exits.
//!
//! The temporaries' names are fixed, so that what a killed process left is
//! replaced by the next write of the same target instead of piling up; a
//! target has one writer at a time.
//!
//! A file's content and its rename are synced to disk, so that a
//! checkpoint survives a power cut. A staging folder's files are not synced
//! one by one: a dataset holds thousands of images, and what the staging
//! guards against is a run that fails or is stopped, after which the
//! dataset is written again.

use std::collections::BTreeSet;
use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, PoisonError};

/// Suffix of the hidden sibling a file or folder is written at.
const PARTIAL: &str = "partial";

/// Suffix of the hidden sibling an old folder waits at while the new one
/// is moved into place.
const OLD: &str = "old";

/// Tries at removing a folder that a thread may still be writing into.
const REMOVAL_TRIES: usize = 3;

/// Why an atomic write failed; each names the file or folder concerned.
#[derive(Debug, thiserror::Error)]
pub enum AtomicWriteError {
    /// The target has no name to name its hidden sibling after (`/`, `..`).
    #[error("{0}: not a file or folder name to write to")]
    NoFileName(PathBuf),
    /// A file system operation failed; the target holds what it held
    /// before.
    #[error("cannot {action} {path}: {source}")]
    Io {
        /// What was attempted, e.g. "sync" or "move into place".
        action: &'static str,
        /// The file or folder it was attempted on.
        path: PathBuf,
        /// The operating system's error.
        source: io::Error,
    },
    /// The staging folder could not be renamed into place, nor the old
    /// target put back: the old content is left at `old`.
    #[error(
        "cannot move {staging} into place at {target}: {source}; nor move the old content back from {old}: {restore}; it is left there"
    )]
    NotRestored {
        /// The finished staging folder.
        staging: PathBuf,
        /// Where it was to go.
        target: PathBuf,
        /// Where the old target was moved aside to, and still is.
        old: PathBuf,
        /// Why the staging folder could not be renamed into place.
        source: io::Error,
        /// Why the old target could not be moved back.
        restore: io::Error,
    },
}

fn io_error(action: &'static str, path: &Path) -> impl FnOnce(io::Error) -> AtomicWriteError {
    let path = path.to_path_buf();
    move |source| AtomicWriteError::Io {
        action,
        path,
        source,
    }
}

/// Temporaries not yet committed or dropped, in this process.
static UNFINISHED: Mutex<BTreeSet<PathBuf>> = Mutex::new(BTreeSet::new());

fn unfinished() -> MutexGuard<'static, BTreeSet<PathBuf>> {
    // A panic while the list was held leaves it no less right: every entry
    // is still a temporary to remove.
    UNFINISHED.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A hidden sibling of `target` named after it: `.NAME.muse-KIND`.
fn sibling(target: &Path, kind: &str) -> Result<PathBuf, AtomicWriteError> {
    let name = target
        .file_name()
        .ok_or_else(|| AtomicWriteError::NoFileName(target.to_path_buf()))?;
    Ok(target.with_file_name(format!(".{}.muse-{kind}", name.to_string_lossy())))
}

/// Removes a file or a folder and all it holds; nothing there is no error.
fn remove(path: &Path) -> io::Result<()> {
    let mut tries = 0;
    loop {
        let removed = match fs::symlink_metadata(path) {
            Ok(metadata) if metadata.is_dir() => fs::remove_dir_all(path),
            Ok(_) => fs::remove_file(path),
            Err(error) => Err(error),
        };
        tries += 1;
        match removed {
            Err(error) if error.kind() == io::ErrorKind::NotFound => return Ok(()),
            // A thread still writing into the folder can add a file after
            // its folder was listed, which fails that folder's removal.
            Err(_) if tries < REMOVAL_TRIES => continue,
            removed => return removed,
        }
    }
}

/// Makes a rename in the folder of `path` durable.
fn sync_folder_of(path: &Path) -> Result<(), AtomicWriteError> {
    let folder = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    // Only Unix opens a folder as a file to sync it.
    if cfg!(unix) {
        File::open(folder)
            .and_then(|folder| folder.sync_all())
            .map_err(io_error("sync the folder", folder))?;
    }
    Ok(())
}

/// A file being written: at a hidden sibling of its target until
/// [`AtomicFile::commit`] renames it into place. Dropped without a commit,
/// the sibling is removed and the target is untouched.
#[derive(Debug)]
pub struct AtomicFile {
    target: PathBuf,
    temporary: PathBuf,
    committed: bool,
}

impl AtomicFile {
    /// Prepares to write `target`. Nothing is created yet: the caller writes
    /// the file at [`AtomicFile::path`], with any writer that takes a path.
    pub fn new(target: &Path) -> Result<Self, AtomicWriteError> {
        let temporary = sibling(target, PARTIAL)?;
        unfinished().insert(temporary.clone());
        Ok(Self {
            target: target.to_path_buf(),
            temporary,
            committed: false,
        })
    }

    /// Where to write the file now.
    pub fn path(&self) -> &Path {
        &self.temporary
    }

    /// Syncs the written file to disk and renames it over the target. On
    /// failure the target holds what it held before and the written file
    /// is removed.
    pub fn commit(mut self) -> Result<(), AtomicWriteError> {
        File::open(&self.temporary)
            .and_then(|file| file.sync_all())
            .map_err(io_error("sync", &self.temporary))?;
        {
            let mut unfinished = unfinished();
            fs::rename(&self.temporary, &self.target).map_err(io_error(
                "move the finished file into place at",
                &self.target,
            ))?;
            unfinished.remove(&self.temporary);
            self.committed = true;
        }
        sync_folder_of(&self.target)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if !self.committed {
            let mut unfinished = unfinished();
            // Best effort: what is left is a hidden file beside the target,
            // replaced by the next write of it.
            let _ = remove(&self.temporary);
            unfinished.remove(&self.temporary);
        }
    }
}

/// Writes `contents` to `target` through an [`AtomicFile`]: a failed write
/// leaves the target as it was.
pub fn write_file_atomically(
    target: &Path,
    contents: impl AsRef<[u8]>,
) -> Result<(), AtomicWriteError> {
    let file = AtomicFile::new(target)?;
    fs::write(file.path(), contents).map_err(io_error("write", file.path()))?;
    file.commit()
}

/// A folder being written: a hidden sibling of its target until
/// [`StagingDir::commit`] moves it into place. Dropped without a commit,
/// the staging folder is removed and the target is untouched.
#[derive(Debug)]
pub struct StagingDir {
    target: PathBuf,
    staging: PathBuf,
    old: PathBuf,
    committed: bool,
}

impl StagingDir {
    /// Creates the empty staging folder of `target` (and the folders above
    /// it), first removing what a killed run left there. The target is not
    /// looked at: whether it may be replaced is the caller's to decide.
    pub fn create(target: &Path) -> Result<Self, AtomicWriteError> {
        let staging = sibling(target, PARTIAL)?;
        let old = sibling(target, OLD)?;
        remove(&staging).map_err(io_error("remove the stale", &staging))?;
        {
            let mut unfinished = unfinished();
            fs::create_dir_all(&staging).map_err(io_error("create", &staging))?;
            unfinished.insert(staging.clone());
        }
        Ok(Self {
            target: target.to_path_buf(),
            staging,
            old,
            committed: false,
        })
    }

    /// The folder to write into now.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Where the folder goes at the commit.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Moves the finished folder to the target, replacing what was there
    /// (a folder or a file). If the staging folder cannot be renamed into
    /// place, the old target is put back.
    pub fn commit(mut self) -> Result<(), AtomicWriteError> {
        let replaced = {
            let mut unfinished = unfinished();
            let replaced = self.swap_into_place()?;
            self.committed = true;
            unfinished.remove(&self.staging);
            if replaced {
                // Listed until it is gone, so that a signal meanwhile
                // removes it too.
                unfinished.insert(self.old.clone());
            }
            replaced
        };
        if replaced {
            let removed = remove(&self.old);
            unfinished().remove(&self.old);
            removed.map_err(io_error("remove the replaced", &self.old))?;
        }
        Ok(())
    }

    /// Renames the staging folder to the target, the old target moved
    /// aside first; whether there was one.
    fn swap_into_place(&self) -> Result<bool, AtomicWriteError> {
        let replaced = match fs::symlink_metadata(&self.target) {
            Ok(_) => true,
            Err(error) if error.kind() == io::ErrorKind::NotFound => false,
            Err(error) => return Err(io_error("inspect", &self.target)(error)),
        };
        if replaced {
            remove(&self.old).map_err(io_error("remove the stale", &self.old))?;
            fs::rename(&self.target, &self.old).map_err(io_error("move aside", &self.target))?;
        }
        if let Err(source) = fs::rename(&self.staging, &self.target) {
            if replaced && let Err(restore) = fs::rename(&self.old, &self.target) {
                return Err(AtomicWriteError::NotRestored {
                    staging: self.staging.clone(),
                    target: self.target.clone(),
                    old: self.old.clone(),
                    source,
                    restore,
                });
            }
            return Err(io_error(
                "move the finished folder into place at",
                &self.target,
            )(source));
        }
        Ok(replaced)
    }
}

impl Drop for StagingDir {
    fn drop(&mut self) {
        if !self.committed {
            let mut unfinished = unfinished();
            // Best effort: what is left is a hidden folder beside the
            // target, removed when the target is written again.
            let _ = remove(&self.staging);
            unfinished.remove(&self.staging);
        }
    }
}

/// Removes every temporary file and staging folder of this process not yet
/// committed or dropped: for a signal handler about to exit the process,
/// as destructors do not run then.
///
/// The returned value holds the list of temporaries: while it lives, no
/// temporary is created, committed or dropped, so the handler should exit
/// before dropping it. A thread still writing can, until then, add files to
/// a temporary only where its folder still exists; one that creates folders
/// could bring a staging folder back, which the exit makes unlikely but
/// cannot rule out.
pub fn remove_unfinished() -> UnfinishedRemoved {
    let mut held = unfinished();
    let mut removed = Vec::new();
    let mut failed = Vec::new();
    for path in std::mem::take(&mut *held) {
        match remove(&path) {
            Ok(()) => removed.push(path),
            Err(error) => failed.push((path, error)),
        }
    }
    UnfinishedRemoved {
        _held: held,
        removed,
        failed,
    }
}

/// What [`remove_unfinished`] removed and failed to remove; keeps every
/// temporary from being created, committed or dropped while it lives.
#[must_use = "dropping it lets temporaries be created again: exit while holding it"]
pub struct UnfinishedRemoved {
    _held: MutexGuard<'static, BTreeSet<PathBuf>>,
    removed: Vec<PathBuf>,
    failed: Vec<(PathBuf, io::Error)>,
}

impl UnfinishedRemoved {
    /// The temporaries removed.
    pub fn removed(&self) -> &[PathBuf] {
        &self.removed
    }

    /// The temporaries that could not be removed, each with the error.
    pub fn failed(&self) -> &[(PathBuf, io::Error)] {
        &self.failed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::OsString;
    use std::sync::RwLock;

    /// Held for reading by every test that makes temporaries, for writing
    /// by the one that removes them all: the list is process-wide.
    static REGISTRY: RwLock<()> = RwLock::new(());

    fn names(dir: &Path) -> Vec<OsString> {
        let mut names: Vec<_> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_file_write_replaces_the_old_file_and_leaves_no_temporary() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.json");
        fs::write(&target, "old").unwrap();
        write_file_atomically(&target, "new").unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(names(dir.path()), ["out.json"]);
    }

    #[test]
    fn a_file_write_failing_at_the_rename_leaves_the_old_content_and_no_temporary() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        // A file cannot be renamed over a non-empty folder.
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("keep.txt"), "old").unwrap();
        let error = write_file_atomically(&target, "new").unwrap_err();
        assert!(
            matches!(&error, AtomicWriteError::Io { path, .. } if path == &target),
            "{error}"
        );
        assert!(error.to_string().contains("out"), "{error}");
        assert_eq!(fs::read_to_string(target.join("keep.txt")).unwrap(), "old");
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn a_file_dropped_without_commit_leaves_the_target_as_it_was() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("weights.safetensors");
        fs::write(&target, "old").unwrap();
        {
            let file = AtomicFile::new(&target).unwrap();
            assert_eq!(
                file.path(),
                dir.path().join(".weights.safetensors.muse-partial")
            );
            fs::write(file.path(), "half").unwrap();
        }
        assert_eq!(fs::read_to_string(&target).unwrap(), "old");
        assert_eq!(names(dir.path()), ["weights.safetensors"]);
    }

    #[test]
    fn a_file_never_written_fails_its_commit_and_leaves_the_target() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.tum");
        fs::write(&target, "old").unwrap();
        let error = AtomicFile::new(&target).unwrap().commit().unwrap_err();
        assert!(error.to_string().contains("cannot sync"), "{error}");
        assert_eq!(fs::read_to_string(&target).unwrap(), "old");
        assert_eq!(names(dir.path()), ["out.tum"]);
    }

    #[test]
    fn a_target_without_a_name_is_refused() {
        let _shared = REGISTRY.read().unwrap();
        for target in ["/", ".."] {
            let file = AtomicFile::new(Path::new(target)).unwrap_err();
            assert!(matches!(file, AtomicWriteError::NoFileName(_)), "{file}");
            let folder = StagingDir::create(Path::new(target)).unwrap_err();
            assert!(
                folder.to_string().contains("not a file or folder name"),
                "{folder}"
            );
        }
    }

    #[test]
    fn a_committed_folder_replaces_the_old_one() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("old.txt"), "old").unwrap();
        let staging = StagingDir::create(&target).unwrap();
        assert_eq!(staging.path(), dir.path().join(".out.muse-partial"));
        assert_eq!(staging.target(), target);
        fs::write(staging.path().join("new.txt"), "new").unwrap();
        staging.commit().unwrap();
        assert_eq!(names(&target), ["new.txt"]);
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn a_committed_folder_replaces_a_file_and_fills_an_absent_target() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("was_a_file");
        fs::write(&file, "old").unwrap();
        let absent = dir.path().join("a/b/absent");
        for target in [&file, &absent] {
            let staging = StagingDir::create(target).unwrap();
            fs::write(staging.path().join("new.txt"), "new").unwrap();
            staging.commit().unwrap();
            assert_eq!(names(target), ["new.txt"]);
        }
        assert_eq!(names(dir.path()), ["a", "was_a_file"]);
        assert_eq!(names(&dir.path().join("a/b")), ["absent"]);
    }

    #[test]
    fn a_dropped_staging_folder_leaves_nothing_and_keeps_the_old_one() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("old.txt"), "old").unwrap();
        {
            let staging = StagingDir::create(&target).unwrap();
            fs::create_dir(staging.path().join("mav0")).unwrap();
            fs::write(staging.path().join("mav0/half.csv"), "1,2").unwrap();
        }
        assert_eq!(names(&target), ["old.txt"]);
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn a_commit_failing_at_the_rename_puts_the_old_folder_back() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("old.txt"), "old").unwrap();
        let staging = StagingDir::create(&target).unwrap();
        // With the staging folder gone, its rename into place fails after
        // the old folder was moved aside.
        fs::remove_dir(staging.path()).unwrap();
        let error = staging.commit().unwrap_err();
        assert!(
            error
                .to_string()
                .contains("cannot move the finished folder into place"),
            "{error}"
        );
        assert_eq!(fs::read_to_string(target.join("old.txt")).unwrap(), "old");
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn a_stale_staging_folder_is_emptied_and_stale_old_folders_are_replaced() {
        let _shared = REGISTRY.read().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("old.txt"), "old").unwrap();
        for leftover in [".out.muse-partial", ".out.muse-old"] {
            fs::create_dir(dir.path().join(leftover)).unwrap();
            fs::write(dir.path().join(leftover).join("stale.txt"), "stale").unwrap();
        }
        let staging = StagingDir::create(&target).unwrap();
        assert!(names(staging.path()).is_empty());
        fs::write(staging.path().join("new.txt"), "new").unwrap();
        staging.commit().unwrap();
        assert_eq!(names(&target), ["new.txt"]);
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn remove_unfinished_removes_live_temporaries_but_not_committed_ones() {
        let _alone = REGISTRY.write().unwrap_or_else(PoisonError::into_inner);
        let dir = tempfile::tempdir().unwrap();
        let done = dir.path().join("done");
        let staging = StagingDir::create(&done).unwrap();
        staging.commit().unwrap();
        let folder = StagingDir::create(&dir.path().join("folder")).unwrap();
        fs::write(folder.path().join("half.png"), "half").unwrap();
        let file = AtomicFile::new(&dir.path().join("file.json")).unwrap();
        fs::write(file.path(), "half").unwrap();
        let removal = remove_unfinished();
        assert!(removal.failed().is_empty(), "{:?}", removal.failed());
        let mut removed = removal.removed().to_vec();
        removed.sort();
        assert_eq!(removed, [file.path(), folder.path()]);
        assert_eq!(names(dir.path()), ["done"]);
        drop(removal);
        drop((folder, file));
        assert_eq!(names(dir.path()), ["done"]);
    }
}
