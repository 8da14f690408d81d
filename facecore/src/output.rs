//! Output folders a run owns: nothing written outside them, nothing overwritten that the tool
//! did not write, no stale file of an earlier run left beside a new one.
//!
//! An [`OutputDir`] is a folder with a marker file ([`MARKER`]) naming the tool that owns it,
//! whether its last run finished, and the entries (files and folders, relative to it) that run
//! wrote. Opening one for a new run:
//! - a missing or empty folder is created and taken;
//! - a folder holding the marker of the same tool is taken, and every entry of its last run is
//!   removed first, so the new run's outputs never mix with the old ones;
//! - any other folder (files the tool did not write, another tool's marker) is refused with
//!   [`CoreError::OutputFolder`] before anything is written.
//!
//! While a run is going the marker says `"complete": false`; [`OutputDir::finish`] rewrites it
//! last, so an interrupted run is recognisable ([`OutputDir::is_complete`]) and is cleaned by
//! the next one. Every path is built by [`OutputDir::claim_file`] / [`OutputDir::claim_dir`]
//! from a relative path of plain components, and refused with [`CoreError::OutsideOutput`]
//! when it would leave the folder (`..`, an absolute path, a symbolic link on the way).
//!
//! Folders that are written whole (a synthetic capture) use [`write_staged`] instead: the
//! content is written into a fresh sibling folder and renamed into place only once complete.
//!
//! Names that become path components (labels, camera names) are checked by
//! [`check_safe_name`].

use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::image::write_atomic;

/// File name of the marker inside an output folder.
pub const MARKER: &str = ".facereanim-output.json";
/// The characters a label or camera name may hold.
pub const SAFE_NAME_CHARS: &str = "A–Z a–z 0–9 _ - .";
/// The longest label or camera name, characters.
pub const MAX_NAME_LEN: usize = 64;

/// Checks that `name` is usable as one file-name component on every platform: 1 to
/// [`MAX_NAME_LEN`] characters of [`SAFE_NAME_CHARS`], not starting with `.` (so never `.`, `..`
/// or a hidden file). `what` names it in the error (`"label"`, `"camera name"`).
///
/// # Errors
/// [`CoreError::UnsafeName`] saying which characters are allowed.
pub fn check_safe_name(what: &'static str, name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(CoreError::UnsafeName {
            what,
            name: name.escape_default().to_string(),
            allowed: SAFE_NAME_CHARS,
            max_len: MAX_NAME_LEN,
        })
    }
}

/// What the marker file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Record {
    tool: String,
    complete: bool,
    entries: Vec<String>,
}

/// An output folder owned by one run of a tool (see the module docs).
#[derive(Debug)]
pub struct OutputDir {
    root: PathBuf,
    tool: String,
    entries: Mutex<Vec<String>>,
}

/// Reads the marker of `root`, `None` when it has none.
fn read_record(root: &Path) -> Result<Option<Record>> {
    let path = root.join(MARKER);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(|e| CoreError::io(&path, e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|source| CoreError::Json { path, source })
}

fn write_record(root: &Path, record: &Record) -> Result<()> {
    let path = root.join(MARKER);
    let text = serde_json::to_string_pretty(record).map_err(|source| CoreError::Json {
        path: path.clone(),
        source,
    })?;
    write_atomic(path, text.as_bytes())
}

/// `rel` as a list of plain components, or the error naming it.
fn checked_relative(root: &Path, rel: &Path) -> Result<PathBuf> {
    let outside = || CoreError::OutsideOutput {
        root: root.to_path_buf(),
        path: rel.to_path_buf(),
    };
    let mut out = PathBuf::new();
    for c in rel.components() {
        match c {
            Component::Normal(s) if s != MARKER => out.push(s),
            Component::CurDir => {}
            _ => return Err(outside()),
        }
    }
    if out.as_os_str().is_empty() {
        return Err(outside());
    }
    // No symbolic link on the way: a link placed in the folder could point anywhere.
    let mut p = root.to_path_buf();
    for c in out.components() {
        p.push(c);
        if std::fs::symlink_metadata(&p).is_ok_and(|m| m.file_type().is_symlink()) {
            return Err(outside());
        }
    }
    Ok(out)
}

/// Whether `root` holds nothing at all.
fn is_empty_dir(root: &Path) -> Result<bool> {
    let mut it = std::fs::read_dir(root).map_err(|e| CoreError::io(root, e))?;
    Ok(it.next().is_none())
}

/// Removes a file or a folder; a missing one is fine.
fn remove_entry(path: &Path) -> Result<()> {
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return Ok(());
    };
    let r = if meta.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    };
    match r {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(CoreError::io(path, e)),
        _ => Ok(()),
    }
}

/// Checks that `root` may be taken by `tool`: missing, empty, or marked by the same tool.
/// Returns the marker's record when there is one.
fn check_ownable(root: &Path, tool: &str) -> Result<Option<Record>> {
    let refuse = |message: String| CoreError::OutputFolder {
        path: root.to_path_buf(),
        message,
    };
    match std::fs::symlink_metadata(root) {
        Err(_) => return Ok(None),
        Ok(m) if !m.is_dir() => {
            return Err(refuse(
                "exists and is not a folder; choose another path".into(),
            ));
        }
        Ok(_) => {}
    }
    match read_record(root)? {
        Some(r) if r.tool == tool => Ok(Some(r)),
        Some(r) => Err(refuse(format!(
            "it holds the output of '{}', not of '{tool}'; choose another folder",
            r.tool
        ))),
        None if is_empty_dir(root)? => Ok(None),
        None => Err(refuse(format!(
            "it holds files that '{tool}' did not write (no {MARKER}); choose a new or empty folder, \
             it is never overwritten"
        ))),
    }
}

impl OutputDir {
    /// Opens `root` for a new run of `tool` (see the module docs): creates it, or takes it over
    /// from the same tool's last run after removing everything that run wrote.
    ///
    /// # Errors
    /// [`CoreError::OutputFolder`] for a folder the tool did not create; I/O errors.
    pub fn create(root: impl AsRef<Path>, tool: &str) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let previous = check_ownable(&root, tool)?;
        std::fs::create_dir_all(&root).map_err(|e| CoreError::io(&root, e))?;
        if let Some(rec) = previous {
            for e in &rec.entries {
                // A marker edited by hand must not make us remove anything outside.
                let rel = checked_relative(&root, Path::new(e))?;
                remove_entry(&root.join(rel))?;
            }
        }
        let dir = OutputDir {
            root,
            tool: tool.to_string(),
            entries: Mutex::new(Vec::new()),
        };
        dir.write(false)?;
        Ok(dir)
    }

    fn write(&self, complete: bool) -> Result<()> {
        let entries = self
            .entries
            .lock()
            .map(|e| e.clone())
            .unwrap_or_else(|p| p.into_inner().clone());
        write_record(
            &self.root,
            &Record {
                tool: self.tool.clone(),
                complete,
                entries,
            },
        )
    }

    fn claim(&self, rel: &Path) -> Result<PathBuf> {
        let rel = checked_relative(&self.root, rel)?;
        let key = rel.to_string_lossy().replace('\\', "/");
        let added = {
            let mut e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
            let covered = e
                .iter()
                .any(|x| key == *x || key.starts_with(&format!("{x}/")));
            if !covered {
                e.push(key);
            }
            !covered
        };
        if added {
            self.write(false)?;
        }
        Ok(self.root.join(rel))
    }

    /// The folder.
    #[must_use]
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// A path under the folder for a file this run writes (`rel` relative, plain components);
    /// its parent folders are created and it is recorded for removal by the next run.
    ///
    /// # Errors
    /// [`CoreError::OutsideOutput`] when `rel` would leave the folder; I/O errors.
    pub fn claim_file(&self, rel: impl AsRef<Path>) -> Result<PathBuf> {
        let path = self.claim(rel.as_ref())?;
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| CoreError::io(parent, e))?;
        }
        Ok(path)
    }

    /// A folder under the output folder that this run owns whole: created (empty) and recorded.
    ///
    /// # Errors
    /// As [`OutputDir::claim_file`].
    pub fn claim_dir(&self, rel: impl AsRef<Path>) -> Result<PathBuf> {
        let path = self.claim(rel.as_ref())?;
        remove_entry(&path)?;
        std::fs::create_dir_all(&path).map_err(|e| CoreError::io(&path, e))?;
        Ok(path)
    }

    /// A path under the folder that this run does not own (e.g. a cache kept between runs),
    /// checked to stay inside.
    ///
    /// # Errors
    /// [`CoreError::OutsideOutput`].
    pub fn path(&self, rel: impl AsRef<Path>) -> Result<PathBuf> {
        Ok(self.root.join(checked_relative(&self.root, rel.as_ref())?))
    }

    /// Marks the run complete (the marker is the last thing written).
    ///
    /// # Errors
    /// I/O errors.
    pub fn finish(self) -> Result<()> {
        self.write(true)
    }

    /// Whether `root` holds the output of a finished run of `tool`.
    #[must_use]
    pub fn is_complete(root: impl AsRef<Path>, tool: &str) -> bool {
        matches!(read_record(root.as_ref()), Ok(Some(r)) if r.tool == tool && r.complete)
    }
}

/// Writes a whole folder `root` for `tool` by staging: checks first that `root` is missing,
/// empty or marked by `tool` (else [`CoreError::OutputFolder`], nothing written); `write` fills
/// a fresh sibling folder `.<name>.staging`; once it succeeds the marker is written there and
/// the folder renamed into place, replacing the old one. An interrupted or failed run leaves
/// `root` as it was.
///
/// # Errors
/// [`CoreError::OutputFolder`]; whatever `write` returns; I/O errors.
pub fn write_staged(
    root: impl AsRef<Path>,
    tool: &str,
    write: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let root = root.as_ref();
    check_ownable(root, tool)?;
    let name = root
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| CoreError::OutputFolder {
            path: root.to_path_buf(),
            message: "has no folder name; give a path such as out/capture".into(),
        })?;
    let parent = match root.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| CoreError::io(&parent, e))?;
    let staging = parent.join(format!(".{name}.staging"));
    let old = parent.join(format!(".{name}.old"));
    for p in [&staging, &old] {
        // Left by an interrupted run of ours (we only ever create these with our marker).
        if p.exists() {
            check_ownable(p, tool)?;
            remove_entry(p)?;
        }
    }
    std::fs::create_dir_all(&staging).map_err(|e| CoreError::io(&staging, e))?;
    let record = |complete| Record {
        tool: tool.to_string(),
        complete,
        entries: Vec::new(),
    };
    write_record(&staging, &record(false))?;
    write(&staging)?;
    write_record(&staging, &record(true))?;
    if root.exists() {
        std::fs::rename(root, &old).map_err(|e| CoreError::io(root, e))?;
    }
    std::fs::rename(&staging, root).map_err(|e| CoreError::io(root, e))?;
    remove_entry(&old)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_outside_the_safe_set_are_refused() {
        for ok in ["neutral", "smile_2", "cam-0", "a.b", "X"] {
            assert!(check_safe_name("label", ok).is_ok(), "{ok}");
        }
        let long = "a".repeat(MAX_NAME_LEN + 1);
        for bad in [
            "",
            ".",
            "..",
            "../x",
            "a/b",
            "a\\b",
            "/abs",
            ".hidden",
            "a b",
            "c:",
            "é",
            "a\0b",
            long.as_str(),
        ] {
            assert!(
                matches!(
                    check_safe_name("label", bad),
                    Err(CoreError::UnsafeName { .. })
                ),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn paths_that_leave_the_folder_are_refused() -> Result<()> {
        let tmp = tempfile::tempdir().map_err(|e| CoreError::io("tmp", e))?;
        let out = OutputDir::create(tmp.path().join("o"), "t")?;
        for bad in ["../x", "/etc/passwd", "a/../../x", "", ".", MARKER] {
            assert!(
                matches!(out.claim_file(bad), Err(CoreError::OutsideOutput { .. })),
                "{bad:?}"
            );
        }
        assert!(out.claim_file("a/./b.png")?.starts_with(out.root()));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(tmp.path(), out.root().join("link"))
                .map_err(|e| CoreError::io("link", e))?;
            assert!(matches!(
                out.claim_file("link/x.png"),
                Err(CoreError::OutsideOutput { .. })
            ));
        }
        Ok(())
    }

    #[test]
    fn a_folder_the_tool_did_not_create_is_never_taken() -> Result<()> {
        let tmp = tempfile::tempdir().map_err(|e| CoreError::io("tmp", e))?;
        let user = tmp.path().join("user");
        std::fs::create_dir_all(&user).map_err(|e| CoreError::io(&user, e))?;
        std::fs::write(user.join("precious.txt"), b"x").map_err(|e| CoreError::io(&user, e))?;
        assert!(matches!(
            OutputDir::create(&user, "t"),
            Err(CoreError::OutputFolder { .. })
        ));
        assert!(matches!(
            write_staged(&user, "t", |_| Ok(())),
            Err(CoreError::OutputFolder { .. })
        ));
        assert!(user.join("precious.txt").is_file());
        // A file where the folder should be.
        assert!(OutputDir::create(user.join("precious.txt"), "t").is_err());
        // Another tool's folder.
        let other = tmp.path().join("other");
        OutputDir::create(&other, "a")?.finish()?;
        assert!(matches!(
            OutputDir::create(&other, "b"),
            Err(CoreError::OutputFolder { .. })
        ));
        Ok(())
    }

    #[test]
    fn a_second_run_removes_what_the_first_wrote_and_keeps_the_rest() -> Result<()> {
        let tmp = tempfile::tempdir().map_err(|e| CoreError::io("tmp", e))?;
        let root = tmp.path().join("o");
        let out = OutputDir::create(&root, "t")?;
        let frames = out.claim_dir("frames")?;
        for i in 0..5 {
            std::fs::write(frames.join(format!("{i}.png")), b"x")
                .map_err(|e| CoreError::io(&frames, e))?;
        }
        std::fs::write(out.claim_file("a.gif")?, b"x").map_err(|e| CoreError::io("a", e))?;
        let cache = out.path("cache")?;
        std::fs::create_dir_all(&cache).map_err(|e| CoreError::io(&cache, e))?;
        assert!(!OutputDir::is_complete(&root, "t"), "running");
        out.finish()?;
        assert!(OutputDir::is_complete(&root, "t"));
        // The second run writes fewer frames and no GIF.
        let out = OutputDir::create(&root, "t")?;
        assert!(!root.join("a.gif").exists());
        assert!(!frames.exists());
        assert!(cache.is_dir(), "what no run claimed stays");
        let frames = out.claim_dir("frames")?;
        std::fs::write(frames.join("0.png"), b"x").map_err(|e| CoreError::io(&frames, e))?;
        // Interrupted: not finished, and the next run still cleans it.
        drop(out);
        assert!(!OutputDir::is_complete(&root, "t"));
        let _out = OutputDir::create(&root, "t")?;
        assert!(!frames.exists());
        Ok(())
    }

    #[test]
    fn a_staged_folder_appears_only_when_complete() -> Result<()> {
        let tmp = tempfile::tempdir().map_err(|e| CoreError::io("tmp", e))?;
        let root = tmp.path().join("ds");
        write_staged(&root, "t", |d| {
            std::fs::write(d.join("one"), b"1").map_err(|e| CoreError::io(d, e))
        })?;
        assert!(root.join("one").is_file());
        assert!(OutputDir::is_complete(&root, "t"));
        // A failing second write leaves the first intact.
        let r = write_staged(&root, "t", |d| {
            std::fs::write(d.join("two"), b"2").map_err(|e| CoreError::io(d, e))?;
            Err(CoreError::InvalidParameter {
                name: "x",
                message: "interrupted".into(),
            })
        });
        assert!(r.is_err());
        assert!(root.join("one").is_file() && !root.join("two").exists());
        // A successful one replaces it whole.
        write_staged(&root, "t", |d| {
            std::fs::write(d.join("two"), b"2").map_err(|e| CoreError::io(d, e))
        })?;
        assert!(!root.join("one").exists() && root.join("two").is_file());
        Ok(())
    }
}
