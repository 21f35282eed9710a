//! Where a command's output file goes, checked before any work starts, and written so that
//! nothing the user had is lost (docs/cli.md, "Output files"):
//!
//! - a regular file, or a name not taken yet, is written beside the target and renamed over it
//!   once complete, so a failed or interrupted run leaves the old file as it was;
//! - a character or block device, a named pipe or a socket is written in place (`--out
//!   /dev/null`, `--out /dev/stdout`, a pipe to another program): never replaced by a file;
//! - a symbolic link is followed: its target file is the one replaced, the link stays;
//! - a folder, a folder that does not exist or cannot be written in, and a path that is one of
//!   the command's inputs (or inside an input folder), compared as canonical paths, are refused
//!   with one line naming the path and the reason.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Why an output path is refused, or its writing failed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{}: is a folder: give a file name", path.display())]
    IsFolder { path: PathBuf },
    #[error("{}: the folder {} does not exist", path.display(), folder.display())]
    NoFolder { path: PathBuf, folder: PathBuf },
    #[error("{}: cannot write in {}: {source}", path.display(), folder.display())]
    NotWritable {
        path: PathBuf,
        folder: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{}: is the input {}: write the output elsewhere", path.display(), input.display())]
    SameAsInput { path: PathBuf, input: PathBuf },
    #[error("{}: is inside the input folder {}: write the output elsewhere", path.display(), input.display())]
    InsideInput { path: PathBuf, input: PathBuf },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// A checked output file ([`Output::check`]).
#[derive(Debug, Clone)]
pub struct Output {
    /// As given.
    given: PathBuf,
    /// The file written: `given`, or the target of the link `given` is.
    target: PathBuf,
    /// A device, a pipe or a socket: written in place.
    in_place: bool,
}

impl Output {
    /// Checks `path` as an output of a command reading `inputs` (files or folders; those
    /// that do not exist are skipped), before any work: see the module's rules.
    pub fn check(path: &Path, inputs: &[&Path]) -> Result<Output, OutputError> {
        // What the path ends at, links followed by the kernel (so `/dev/stdout` reaches the
        // pipe or terminal behind `/proc/self/fd/1`).
        let (target, in_place) = match std::fs::metadata(path) {
            Ok(m) if m.is_dir() => {
                return Err(OutputError::IsFolder {
                    path: path.to_path_buf(),
                })
            }
            // A device, pipe or socket: opened by the name given, written in place.
            Ok(m) if !m.is_file() => (path.to_path_buf(), true),
            // A regular file: the one replaced is the file the links end at.
            Ok(_) => (
                std::fs::canonicalize(path).map_err(|source| OutputError::Io {
                    path: path.to_path_buf(),
                    source,
                })?,
                false,
            ),
            // A new name, or a link to a file not made yet.
            Err(e) if e.kind() == io::ErrorKind::NotFound => (follow_links(path)?, false),
            Err(source) => {
                return Err(OutputError::Io {
                    path: path.to_path_buf(),
                    source,
                })
            }
        };
        let output = Output {
            given: path.to_path_buf(),
            target,
            in_place,
        };
        if !output.in_place {
            output.check_folder()?;
        }
        output.check_inputs(inputs)?;
        Ok(output)
    }

    /// The path as given.
    pub fn path(&self) -> &Path {
        &self.given
    }

    /// Writes `bytes` as the whole output.
    pub fn write(&self, bytes: &[u8]) -> Result<(), OutputError> {
        let mut staged = self.stage()?;
        staged.file().write_all(bytes).map_err(|e| self.io(e))?;
        staged.commit()
    }

    /// A file to write the output into; it replaces the target only on
    /// [`StagedOutput::commit`] (dropped uncommitted, it is removed and the target is left
    /// as it was).
    pub fn stage(&self) -> Result<StagedOutput, OutputError> {
        if self.in_place {
            let file = OpenOptions::new()
                .write(true)
                .open(&self.target)
                .map_err(|e| self.io(e))?;
            return Ok(StagedOutput {
                file,
                temporary: None,
                output: self.clone(),
            });
        }
        let temporary = self.temporary_path();
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temporary)
            .map_err(|e| self.io(e))?;
        // A replaced file keeps its permissions.
        if let Ok(m) = std::fs::metadata(&self.target) {
            let _ = file.set_permissions(m.permissions());
        }
        Ok(StagedOutput {
            file,
            temporary: Some(temporary),
            output: self.clone(),
        })
    }

    fn io(&self, source: io::Error) -> OutputError {
        OutputError::Io {
            path: self.given.clone(),
            source,
        }
    }

    fn folder(&self) -> PathBuf {
        match self.target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        }
    }

    fn temporary_path(&self) -> PathBuf {
        let name = self
            .target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        self.folder()
            .join(format!(".{name}.partial-{}", std::process::id()))
    }

    /// The folder exists, and a file can be made in it.
    fn check_folder(&self) -> Result<(), OutputError> {
        let folder = self.folder();
        if !folder.is_dir() {
            return Err(OutputError::NoFolder {
                path: self.given.clone(),
                folder,
            });
        }
        let probe = self.temporary_path();
        match OpenOptions::new().write(true).create_new(true).open(&probe) {
            Ok(_) => {
                let _ = std::fs::remove_file(&probe);
                Ok(())
            }
            Err(source) => Err(OutputError::NotWritable {
                path: self.given.clone(),
                folder,
                source,
            }),
        }
    }

    fn check_inputs(&self, inputs: &[&Path]) -> Result<(), OutputError> {
        let Some(out) = canonical_target(&self.target) else {
            return Ok(());
        };
        for input in inputs {
            let Ok(canonical) = std::fs::canonicalize(input) else {
                continue;
            };
            if canonical == out {
                return Err(OutputError::SameAsInput {
                    path: self.given.clone(),
                    input: input.to_path_buf(),
                });
            }
            if canonical.is_dir() && out.starts_with(&canonical) {
                return Err(OutputError::InsideInput {
                    path: self.given.clone(),
                    input: input.to_path_buf(),
                });
            }
        }
        Ok(())
    }
}

/// An output being written ([`Output::stage`]).
#[derive(Debug)]
pub struct StagedOutput {
    file: File,
    /// The file beside the target; `None` when written in place.
    temporary: Option<PathBuf>,
    output: Output,
}

impl StagedOutput {
    pub fn file(&mut self) -> &mut File {
        &mut self.file
    }

    /// Flushes the output to disk and puts it in the target's place.
    pub fn commit(mut self) -> Result<(), OutputError> {
        self.file.flush().map_err(|e| self.output.io(e))?;
        let Some(temporary) = self.temporary.take() else {
            return Ok(());
        };
        let done = self
            .file
            .sync_all()
            .and_then(|()| std::fs::rename(&temporary, &self.output.target));
        if let Err(e) = done {
            let _ = std::fs::remove_file(&temporary);
            return Err(self.output.io(e));
        }
        Ok(())
    }
}

impl Drop for StagedOutput {
    fn drop(&mut self) {
        if let Some(temporary) = self.temporary.take() {
            let _ = std::fs::remove_file(temporary);
        }
    }
}

/// `path`, or the file a chain of links at `path` ends at (a dangling link: the file it
/// names, which writing creates).
fn follow_links(path: &Path) -> Result<PathBuf, OutputError> {
    let mut current = path.to_path_buf();
    // As the kernel does, give up on a loop after 40 links.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&current) {
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&current).map_err(|source| OutputError::Io {
                    path: path.to_path_buf(),
                    source,
                })?;
                current = match current.parent() {
                    Some(parent) if link.is_relative() => parent.join(link),
                    _ => link,
                };
            }
            _ => return Ok(current),
        }
    }
    Err(OutputError::Io {
        path: path.to_path_buf(),
        source: io::Error::other("too many levels of symbolic links"),
    })
}

/// The canonical path of a file that may not exist yet: its folder's canonical path and its
/// name.
fn canonical_target(target: &Path) -> Option<PathBuf> {
    if let Ok(c) = std::fs::canonicalize(target) {
        return Some(c);
    }
    let name = target.file_name()?;
    let folder = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    Some(std::fs::canonicalize(folder).ok()?.join(name))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_regular_file_is_replaced_only_when_complete() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        std::fs::write(&path, b"old").unwrap();
        let out = Output::check(&path, &[]).unwrap();
        let mut staged = out.stage().unwrap();
        staged.file().write_all(b"new, half").unwrap();
        drop(staged);
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        out.write(b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        // No temporary file left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_link_is_followed_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.bin");
        std::fs::write(&real, b"old").unwrap();
        let link = dir.path().join("link.bin");
        std::os::unix::fs::symlink("real.bin", &link).unwrap();
        Output::check(&link, &[]).unwrap().write(b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
    }

    #[test]
    fn refusals_name_the_path_and_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.bin");
        std::fs::write(&input, b"x").unwrap();
        let err = |p: &Path, inputs: &[&Path]| Output::check(p, inputs).unwrap_err();
        assert!(matches!(err(dir.path(), &[]), OutputError::IsFolder { .. }));
        assert!(matches!(
            err(&dir.path().join("no/such/out.bin"), &[]),
            OutputError::NoFolder { .. }
        ));
        let same = err(&input, &[input.as_path()]);
        assert!(matches!(same, OutputError::SameAsInput { .. }), "{same}");
        let inside = err(&dir.path().join("new.bin"), &[dir.path()]);
        assert!(
            matches!(inside, OutputError::InsideInput { .. }),
            "{inside}"
        );
        // The same file by another name.
        let other_name = dir.path().join(".").join("in.bin");
        assert!(matches!(
            err(&other_name, &[input.as_path()]),
            OutputError::SameAsInput { .. }
        ));
        for e in [same, inside] {
            let text = e.to_string();
            assert!(!text.contains('\n') && text.contains("in"), "{text}");
        }
    }

    #[test]
    fn a_dangling_link_makes_its_target() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("link.bin");
        std::os::unix::fs::symlink("made.bin", &link).unwrap();
        Output::check(&link, &[]).unwrap().write(b"new").unwrap();
        assert_eq!(std::fs::read(dir.path().join("made.bin")).unwrap(), b"new");
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
    }

    #[test]
    fn a_device_is_written_in_place() {
        let out = Output::check(Path::new("/dev/null"), &[]).unwrap();
        out.write(b"nothing").unwrap();
        assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
        if Path::new("/dev/full").exists() {
            let full = Output::check(Path::new("/dev/full"), &[]).unwrap();
            assert!(full.write(b"x").is_err(), "/dev/full takes no byte");
        }
    }
}
