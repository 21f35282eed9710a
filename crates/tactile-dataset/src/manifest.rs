//! The label manifest `trials.csv` (contract).
//!
//! Beside the bags of a corpus, header first:
//! - recognition trials: `bag,object` (object = a label string);
//! - property trials: `bag,heaviness,softness,slipperiness`, each `low`, `medium` or `high`.
//!
//! `bag` is a path relative to the folder. Blank lines and lines starting with `#` are
//! skipped. Fields are plain (no quoting); a field may not contain a comma. A bad manifest
//! (missing bag, unknown column, bad value, duplicate bag) is refused naming the line.

use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};

use crate::{DatasetError, Result, Task, PROPERTY_GROUPS, PROPERTY_LEVELS};

/// The manifest's file name inside a corpus folder.
pub const FILE_NAME: &str = "trials.csv";

/// The most bytes a manifest may have (a hostile file cannot make us read gigabytes).
pub const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// What a trial is labelled with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TrialLabel {
    Object(String),
    /// Level (0 low, 1 medium, 2 high) of heaviness, softness, slipperiness.
    Properties([u8; 3]),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Trial {
    /// As written in the manifest (relative to the folder).
    pub bag: String,
    pub label: TrialLabel,
    /// 1-based line of the manifest.
    pub line: usize,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Manifest {
    pub folder: PathBuf,
    pub task: Task,
    pub trials: Vec<Trial>,
}

impl Manifest {
    /// Reads `DIR/trials.csv` and checks that every bag exists inside `DIR`.
    pub fn load(folder: &Path) -> Result<Manifest> {
        let path = folder.join(FILE_NAME);
        let io = |source| DatasetError::Io {
            path: path.clone(),
            source,
        };
        let len = std::fs::metadata(&path).map_err(io)?.len();
        if len > MAX_MANIFEST_BYTES {
            return Err(DatasetError::Manifest {
                path,
                line: 0,
                reason: format!("{len} bytes, more than the {MAX_MANIFEST_BYTES} allowed"),
            });
        }
        let text = std::fs::read_to_string(&path).map_err(io)?;
        let m = Manifest::parse(&text, folder, &path)?;
        for t in &m.trials {
            if !folder.join(&t.bag).exists() {
                return Err(DatasetError::Manifest {
                    path: path.clone(),
                    line: t.line,
                    reason: format!("bag {:?} does not exist in {}", t.bag, folder.display()),
                });
            }
        }
        Ok(m)
    }

    /// Parses manifest text; `path` names it in errors. Does not touch the file system.
    pub fn parse(text: &str, folder: &Path, path: &Path) -> Result<Manifest> {
        let err = |line: usize, reason: String| DatasetError::Manifest {
            path: path.to_path_buf(),
            line,
            reason,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
            .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
        let Some((hline, header)) = lines.next() else {
            return Err(err(1, "empty manifest: no header line".into()));
        };
        let columns: Vec<&str> = header.split(',').map(str::trim).collect();
        let task = match columns.as_slice() {
            ["bag", "object"] => Task::Object,
            ["bag", rest @ ..] if rest == PROPERTY_GROUPS => Task::Properties,
            _ => {
                let known = ["bag", "object", "heaviness", "softness", "slipperiness"];
                let reason = match columns.iter().find(|c| !known.contains(c)) {
                    Some(c) => format!("unknown column {c:?}"),
                    None => "header must be `bag,object` or `bag,heaviness,softness,slipperiness`"
                        .to_string(),
                };
                return Err(err(
                    hline,
                    format!(
                        "{reason} (expected `bag,object` or `bag,heaviness,softness,slipperiness`)"
                    ),
                ));
            }
        };
        let mut seen = HashSet::new();
        let mut trials = Vec::new();
        for (line, text) in lines {
            let fields: Vec<&str> = text.split(',').map(str::trim).collect();
            if fields.len() != columns.len() {
                return Err(err(
                    line,
                    format!("{} fields, the header has {}", fields.len(), columns.len()),
                ));
            }
            let bag = fields[0];
            check_bag_path(bag).map_err(|r| err(line, r))?;
            if !seen.insert(normalise(bag)) {
                return Err(err(line, format!("bag {bag:?} is listed twice")));
            }
            let label =
                match task {
                    Task::Object => {
                        let object = fields[1];
                        if object.is_empty() {
                            return Err(err(line, "empty object label".into()));
                        }
                        TrialLabel::Object(object.to_string())
                    }
                    Task::Properties => {
                        let mut levels = [0u8; 3];
                        for (g, value) in fields[1..].iter().enumerate() {
                            levels[g] = PROPERTY_LEVELS.iter().position(|l| l == value).ok_or_else(
                                || {
                                    err(
                                        line,
                                        format!(
                                            "{} {value:?} is not one of low, medium, high",
                                            PROPERTY_GROUPS[g]
                                        ),
                                    )
                                },
                            )? as u8;
                        }
                        TrialLabel::Properties(levels)
                    }
                };
            trials.push(Trial {
                bag: bag.to_string(),
                label,
                line,
            });
        }
        if trials.is_empty() {
            return Err(err(hline, "no trials after the header".into()));
        }
        Ok(Manifest {
            folder: folder.to_path_buf(),
            task,
            trials,
        })
    }

    /// Object labels in order of first appearance (object task).
    pub fn object_labels(&self) -> Vec<String> {
        let mut labels: Vec<String> = Vec::new();
        for t in &self.trials {
            if let TrialLabel::Object(o) = &t.label {
                if !labels.contains(o) {
                    labels.push(o.clone());
                }
            }
        }
        labels
    }

    /// Writes a manifest's text (used by the simulator and by `tactile record --label`).
    pub fn to_csv(&self) -> String {
        let mut s = match self.task {
            Task::Object => "bag,object\n".to_string(),
            Task::Properties => "bag,heaviness,softness,slipperiness\n".to_string(),
        };
        for t in &self.trials {
            s.push_str(&t.bag);
            match &t.label {
                TrialLabel::Object(o) => {
                    s.push(',');
                    s.push_str(o);
                }
                TrialLabel::Properties(l) => {
                    for level in l {
                        s.push(',');
                        s.push_str(PROPERTY_LEVELS[*level as usize]);
                    }
                }
            }
            s.push('\n');
        }
        s
    }
}

/// A bag path must stay inside the corpus folder.
fn check_bag_path(bag: &str) -> std::result::Result<(), String> {
    if bag.is_empty() {
        return Err("empty bag path".into());
    }
    let p = Path::new(bag);
    if p.is_absolute()
        || p.components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(format!(
            "bag {bag:?} must be a relative path inside the folder"
        ));
    }
    Ok(())
}

fn normalise(bag: &str) -> PathBuf {
    Path::new(bag)
        .components()
        .filter(|c| matches!(c, Component::Normal(_)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Manifest> {
        Manifest::parse(text, Path::new("corpus"), Path::new("corpus/trials.csv"))
    }

    fn err(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    #[test]
    fn object_and_property_manifests_parse() {
        let m = parse("bag,object\n# comment\ntrial_000,baseball\n\ntrial_001,bowl\r\n").unwrap();
        assert_eq!(m.task, Task::Object);
        assert_eq!(m.trials.len(), 2);
        assert_eq!(m.trials[1].label, TrialLabel::Object("bowl".into()));
        assert_eq!(m.trials[1].line, 5);
        assert_eq!(m.object_labels(), vec!["baseball", "bowl"]);
        let p = parse("bag,heaviness,softness,slipperiness\na,low,medium,high\n").unwrap();
        assert_eq!(p.trials[0].label, TrialLabel::Properties([0, 1, 2]));
        assert_eq!(parse(&p.to_csv()).unwrap(), p);
        assert_eq!(parse(&m.to_csv()).unwrap().trials.len(), 2);
    }

    #[test]
    fn bad_manifests_name_the_line() {
        assert_eq!(
            err("bag,colour\na,red\n"),
            "corpus/trials.csv line 1: unknown column \"colour\" (expected `bag,object` or `bag,heaviness,softness,slipperiness`)"
        );
        assert!(err("bag,object\na,x\na,y\n").contains("line 3: bag \"a\" is listed twice"));
        assert!(err("bag,object\na,x\n./a,y\n").contains("line 3"));
        assert!(
            err("bag,heaviness,softness,slipperiness\na,low,soft,high\n")
                .contains("line 2: softness \"soft\" is not one of low, medium, high")
        );
        assert!(err("bag,object\na,x,y\n").contains("line 2: 3 fields, the header has 2"));
        assert!(err("bag,object\n../escape,x\n").contains("relative path inside"));
        assert!(err("bag,object\n/abs,x\n").contains("relative path inside"));
        assert!(err("").contains("empty manifest"));
        assert!(err("bag,object\n").contains("no trials"));
        assert!(err("bag,object\na,\n").contains("empty object label"));
    }

    #[test]
    fn missing_bags_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("a")).unwrap();
        std::fs::write(dir.path().join(FILE_NAME), "bag,object\na,x\nb,y\n").unwrap();
        let e = Manifest::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("line 3: bag \"b\" does not exist"), "{e}");
    }
}
