//! Output folders written all at once or not at all.
//!
//! [`write_folder`] builds the folder in a hidden sibling (`.NAME.partial-PID-N`) and puts
//! it in place of `dir` in one step, so a reader (or a user after a crash, a `kill -9`, a
//! full disk) sees the previous complete folder or the new complete folder, never a half
//! one. On Linux the step is `renameat2(RENAME_EXCHANGE)`: `dir` never disappears, even
//! for a moment; elsewhere the old folder is renamed aside first. Two writers of one folder
//! at once each swap in a complete folder; the last one stays. A staging folder left by a
//! killed process is removed by the next writer of the same folder (its process is gone).
//!
//! An existing `dir` is replaced only when it is empty or holds the marker file of this
//! kind of output (`design.json` for `qforge design`), so `--out ~` cannot wipe a folder
//! of other files.

use crate::error::{Error, Result};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The parent folder of `dir` (`.` for a bare name).
fn parent_of(dir: &Path) -> &Path {
    dir.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

fn with_context(e: io::Error, what: String) -> io::Error {
    io::Error::new(e.kind(), format!("{what}: {e}"))
}

/// Whether process `pid` is running (Linux: `/proc/PID`; elsewhere assumed running).
fn alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists()
}

/// Removes staging (`.NAME.partial-PID-N`) and set-aside (`.NAME.old-PID-N`) folders of
/// `name` whose process is gone.
fn remove_stale(parent: &Path, name: &str) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let rest = file
            .strip_prefix(&format!(".{name}.partial-"))
            .or_else(|| file.strip_prefix(&format!(".{name}.old-")));
        let Some(pid) = rest.and_then(|r| r.split('-').next()?.parse::<u32>().ok()) else {
            continue;
        };
        if !alive(pid) {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Writes the folder `dir` through `fill`, which gets an empty staging folder to fill.
/// `marker`: the file that makes an existing folder this command's output (replaceable).
/// Errors name the path (exit code 2): a read-only or full location, `dir` being a file or
/// a folder of something else; nothing is left behind on an error.
pub fn write_folder(
    dir: &Path,
    marker: &str,
    fill: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let parent = parent_of(dir);
    std::fs::create_dir_all(parent).map_err(|e| {
        Error::io(
            dir,
            with_context(e, format!("cannot create the folder {}", parent.display())),
        )
    })?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            Error::Usage(format!(
                "{}: give an output folder with a name (not `..` or `/`)",
                dir.display()
            ))
        })?;
    check_replaceable(dir, marker)?;
    remove_stale(parent, &name);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = parent.join(format!(".{name}.partial-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir(&tmp).map_err(|e| {
        Error::io(
            dir,
            with_context(
                e,
                format!("cannot create the staging folder {}", tmp.display()),
            ),
        )
    })?;
    // An I/O error inside the staging folder names the file as it would be in `dir`.
    let res = fill(&tmp)
        .map_err(|e| match e {
            Error::Io { path, source } => match path.strip_prefix(&tmp) {
                Ok(rel) => Error::io(dir.join(rel), source),
                Err(_) => Error::Io { path, source },
            },
            other => other,
        })
        .and_then(|()| swap_in(&tmp, dir, parent, &name, n));
    if res.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    res
}

/// An error unless `dir` is missing, an empty folder, or a folder holding `marker`.
fn check_replaceable(dir: &Path, marker: &str) -> Result<()> {
    let Ok(meta) = std::fs::symlink_metadata(dir) else {
        return Ok(());
    };
    if !meta.is_dir() {
        return Err(Error::Usage(format!(
            "{}: exists and is not a folder; give --out a folder path (it is created, or replaced when it holds an earlier output)",
            dir.display()
        )));
    }
    let empty = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .next()
        .is_none();
    if empty || dir.join(marker).exists() {
        Ok(())
    } else {
        Err(Error::Usage(format!(
            "{}: the folder exists and is not an earlier qforge output (no {marker}); it would be replaced as a whole, so give a new or empty folder",
            dir.display()
        )))
    }
}

/// Puts the complete `tmp` in place of `dir`, and removes what was there.
fn swap_in(tmp: &Path, dir: &Path, parent: &Path, name: &str, n: usize) -> Result<()> {
    for attempt in 0..16 {
        match std::fs::rename(tmp, dir) {
            Ok(()) => return Ok(()),
            // `dir` exists (a folder, not empty): exchange, then remove the old one.
            Err(e) if dir.is_dir() => {
                match exchange(tmp, dir) {
                    Ok(true) => {
                        let _ = std::fs::remove_dir_all(tmp);
                        return Ok(());
                    }
                    Ok(false) => {}
                    Err(x) if x.kind() == io::ErrorKind::NotFound => continue,
                    Err(x) => return Err(Error::io(dir, x)),
                }
                // No exchange on this system: set the old folder aside, then rename.
                let old = parent.join(format!(".{name}.old-{}-{n}-{attempt}", std::process::id()));
                match std::fs::rename(dir, &old) {
                    Ok(()) => {}
                    Err(x) if x.kind() == io::ErrorKind::NotFound => {}
                    Err(x) => return Err(Error::io(dir, with_context(x, format!("after {e}")))),
                }
                let r = std::fs::rename(tmp, dir);
                let _ = std::fs::remove_dir_all(&old);
                if r.is_ok() {
                    return Ok(());
                }
            }
            Err(e) => return Err(Error::io(dir, e)),
        }
    }
    Err(Error::io(
        dir,
        io::Error::other("another process keeps replacing this folder; try again"),
    ))
}

/// Atomically exchanges two paths (Linux `renameat2(RENAME_EXCHANGE)`); `Ok(false)` where
/// the system has no such call.
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> io::Result<bool> {
    use rustix::fs::{renameat_with, RenameFlags, CWD};
    match renameat_with(CWD, a, CWD, b, RenameFlags::EXCHANGE) {
        Ok(()) => Ok(true),
        Err(e) if e == rustix::io::Errno::INVAL || e == rustix::io::Errno::NOSYS => Ok(false),
        Err(e) => Err(e.into()),
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> io::Result<bool> {
    Ok(false)
}

/// The staging folders of `dir` that exist now (for tests and diagnostics).
pub fn staging_folders(dir: &Path) -> Vec<PathBuf> {
    let parent = parent_of(dir);
    let Some(name) = dir.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = std::fs::read_dir(parent)
        .map(|r| {
            r.flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name().is_some_and(|f| {
                        let f = f.to_string_lossy();
                        f.starts_with(&format!(".{name}.partial-"))
                            || f.starts_with(&format!(".{name}.old-"))
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, files: &[(&str, &str)]) -> Result<()> {
        write_folder(dir, "m", |tmp| {
            for (f, t) in files {
                std::fs::write(tmp.join(f), t).map_err(|e| Error::io(tmp.join(f), e))?;
            }
            Ok(())
        })
    }

    #[test]
    fn a_folder_is_replaced_whole_and_a_failed_fill_leaves_the_old_one() {
        let t = tempfile::tempdir().unwrap();
        let out = t.path().join("out");
        write(&out, &[("m", "1"), ("a", "a")]).unwrap();
        write(&out, &[("m", "2")]).unwrap();
        assert_eq!(std::fs::read_to_string(out.join("m")).unwrap(), "2");
        assert!(!out.join("a").exists(), "the old folder's files are gone");
        let r = write_folder(&out, "m", |tmp| {
            std::fs::write(tmp.join("m"), "3").unwrap();
            Err(Error::Usage("fill failed".into()))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(out.join("m")).unwrap(), "2");
        assert!(
            staging_folders(&out).is_empty(),
            "{:?}",
            staging_folders(&out)
        );
    }

    #[test]
    fn a_file_or_a_folder_of_other_things_is_not_replaced() {
        let t = tempfile::tempdir().unwrap();
        let file = t.path().join("f");
        std::fs::write(&file, "x").unwrap();
        let e = write(&file, &[("m", "1")]).unwrap_err();
        assert!(e.to_string().contains("exists and is not a folder"), "{e}");
        let other = t.path().join("home");
        std::fs::create_dir(&other).unwrap();
        std::fs::write(other.join("thesis.tex"), "x").unwrap();
        let e = write(&other, &[("m", "1")]).unwrap_err();
        assert!(
            e.to_string()
                .contains("not an earlier qforge output (no m)"),
            "{e}"
        );
        assert!(other.join("thesis.tex").exists());
        assert_eq!(e.exit_code(), 2);
    }

    #[test]
    fn stale_staging_of_a_dead_process_is_removed() {
        let t = tempfile::tempdir().unwrap();
        let out = t.path().join("out");
        // PID 2^22 + 1 is above Linux's pid_max: no such process.
        let stale = t
            .path()
            .join(format!(".out.partial-{}-0", (1u32 << 22) + 1));
        std::fs::create_dir(&stale).unwrap();
        write(&out, &[("m", "1")]).unwrap();
        assert!(!stale.exists() || !Path::new("/proc/self").exists());
    }
}
