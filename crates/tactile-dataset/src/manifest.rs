//! The label manifest `trials.csv` (contract).
//!
//! Beside the bags of a corpus, header first:
//! - recognition trials: `bag,object` (object = a label string);
//! - property trials: `bag,heaviness,softness,slipperiness`, each `low`, `medium` or `high`.
//!
//! Two optional columns, for both tasks, anywhere after `bag`:
//! - `object`: the object's name (properties; e.g. to hold whole objects out). In a
//!   recognition manifest the label already is the object: a second `object` column may be
//!   given and must then equal the label on every line;
//! - `hand`: which physical hand recorded the trial (any name, e.g. `seed-1`).
//!
//! An empty optional field, or an absent column, leaves the value to the builder: the bag's
//! `metadata.yaml` `custom_data` (`object`, `hand_seed` as `seed-<hand_seed>`, which the
//! simulator writes), else the bag path for the object and `default` for the hand.
//!
//! `bag` is a path relative to the folder. Blank lines and lines starting with `#` are
//! skipped. Fields are plain (no quoting); a field may not contain a comma. A bad manifest
//! (missing bag, unknown or repeated column, bad value, duplicate bag, an object column that
//! differs from the object label) is refused naming the line.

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
    /// The `object` column (properties task; `None` when absent or empty, and always `None`
    /// for the object task, whose label is the object).
    pub object: Option<String>,
    /// The `hand` column (`None` when absent or empty).
    pub hand: Option<String>,
}

/// Where each column of a manifest line goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Column {
    Bag,
    /// The object label (object task).
    Label,
    /// A property group (index into [`PROPERTY_GROUPS`]).
    Group(usize),
    /// The optional object column.
    Object,
    Hand,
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
        let (task, kinds) = parse_header(&columns).map_err(|r| err(hline, r))?;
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
            let mut label = None;
            let mut levels = [0u8; 3];
            let (mut object, mut hand) = (None, None);
            for (&kind, &value) in kinds.iter().zip(&fields) {
                match kind {
                    Column::Bag => {}
                    Column::Label => {
                        if value.is_empty() {
                            return Err(err(line, "empty object label".into()));
                        }
                        label = Some(value);
                    }
                    Column::Group(g) => {
                        levels[g] = PROPERTY_LEVELS
                            .iter()
                            .position(|l| *l == value)
                            .ok_or_else(|| {
                                err(
                                    line,
                                    format!(
                                        "{} {value:?} is not one of low, medium, high",
                                        PROPERTY_GROUPS[g]
                                    ),
                                )
                            })? as u8;
                    }
                    Column::Object => object = Some(value).filter(|v| !v.is_empty()),
                    Column::Hand => hand = Some(value).filter(|v| !v.is_empty()),
                }
            }
            let label = match label {
                Some(l) => {
                    // The object task's label is the object; a second object column agrees.
                    if let Some(o) = object.take().filter(|o| *o != l) {
                        return Err(err(
                            line,
                            format!("object {o:?} differs from the object label {l:?}"),
                        ));
                    }
                    TrialLabel::Object(l.to_string())
                }
                None => TrialLabel::Properties(levels),
            };
            trials.push(Trial {
                bag: bag.to_string(),
                label,
                line,
                object: object.map(str::to_string),
                hand: hand.map(str::to_string),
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

    /// Writes a manifest's text (used by the simulator). The `object` (properties) and
    /// `hand` columns are written when a trial has them.
    pub fn to_csv(&self) -> String {
        let objects = self.trials.iter().any(|t| t.object.is_some());
        let hands = self.trials.iter().any(|t| t.hand.is_some());
        let mut s = match self.task {
            Task::Object => "bag,object".to_string(),
            Task::Properties => "bag,heaviness,softness,slipperiness".to_string(),
        };
        if objects && self.task == Task::Properties {
            s.push_str(",object");
        }
        if hands {
            s.push_str(",hand");
        }
        s.push('\n');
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
                    if objects {
                        s.push(',');
                        s.push_str(t.object.as_deref().unwrap_or(""));
                    }
                }
            }
            if hands {
                s.push(',');
                s.push_str(t.hand.as_deref().unwrap_or(""));
            }
            s.push('\n');
        }
        s
    }
}

/// The task of a header and where each of its columns goes.
fn parse_header(columns: &[&str]) -> std::result::Result<(Task, Vec<Column>), String> {
    const EXPECTED: &str = "(expected `bag,object` or `bag,heaviness,softness,slipperiness`)";
    let known = [
        "bag",
        "object",
        "hand",
        "heaviness",
        "softness",
        "slipperiness",
    ];
    if let Some(c) = columns.iter().find(|c| !known.contains(c)) {
        return Err(format!("unknown column {c:?} {EXPECTED}"));
    }
    if columns.first() != Some(&"bag") {
        return Err(format!("the first column must be `bag` {EXPECTED}"));
    }
    let properties = columns.iter().any(|c| PROPERTY_GROUPS.contains(c));
    let mut kinds = Vec::with_capacity(columns.len());
    let mut labels = 0;
    for (i, &c) in columns.iter().enumerate() {
        let kind = match c {
            "bag" => Column::Bag,
            "hand" => Column::Hand,
            // The object task's first `object` column is the label, a second the optional
            // object column (which must agree with it).
            "object" if !properties && labels == 0 => {
                labels += 1;
                Column::Label
            }
            "object" => Column::Object,
            g => Column::Group(PROPERTY_GROUPS.iter().position(|p| *p == g).unwrap_or(0)),
        };
        if kinds.contains(&kind) {
            return Err(format!("column {c:?} is listed twice (column {})", i + 1));
        }
        kinds.push(kind);
    }
    if properties {
        if let Some(g) = (0..3).find(|g| !kinds.contains(&Column::Group(*g))) {
            return Err(format!(
                "no column {:?}: a property manifest has heaviness, softness and slipperiness {EXPECTED}",
                PROPERTY_GROUPS[g]
            ));
        }
        Ok((Task::Properties, kinds))
    } else if labels == 1 {
        Ok((Task::Object, kinds))
    } else {
        Err(format!("no label column {EXPECTED}"))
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
    fn object_and_hand_columns_parse_and_round_trip() {
        let p = parse(
            "bag,heaviness,softness,slipperiness,object,hand\na,low,medium,high,sponge,seed-1\nb,high,low,low,,\n",
        )
        .unwrap();
        assert_eq!(p.task, Task::Properties);
        assert_eq!(p.trials[0].object.as_deref(), Some("sponge"));
        assert_eq!(p.trials[0].hand.as_deref(), Some("seed-1"));
        // Empty fields leave the value to the bag's metadata.
        assert_eq!(
            (p.trials[1].object.as_ref(), p.trials[1].hand.as_ref()),
            (None, None)
        );
        assert_eq!(parse(&p.to_csv()).unwrap(), p);
        // Any order after `bag`.
        let q =
            parse("bag,hand,object,slipperiness,softness,heaviness\na,h2,cup,high,medium,low\n")
                .unwrap();
        assert_eq!(q.trials[0].label, TrialLabel::Properties([0, 1, 2]));
        assert_eq!(q.trials[0].hand.as_deref(), Some("h2"));
        assert_eq!(q.trials[0].object.as_deref(), Some("cup"));
        // Object task: the label is the object; a second object column agrees with it.
        let o = parse("bag,object,hand,object\na,cup,seed-2,cup\nb,bowl,,\n").unwrap();
        assert_eq!(o.task, Task::Object);
        assert_eq!(o.trials[0].label, TrialLabel::Object("cup".into()));
        assert_eq!(o.trials[0].object, None);
        assert_eq!(o.trials[0].hand.as_deref(), Some("seed-2"));
        assert_eq!(o.trials[1].hand, None);
        assert_eq!(o.to_csv(), "bag,object,hand\na,cup,seed-2\nb,bowl,\n");
        assert_eq!(parse(&o.to_csv()).unwrap(), o);
    }

    #[test]
    fn absent_object_and_hand_columns_are_none() {
        let m = parse("bag,object\na,cup\n").unwrap();
        assert_eq!(
            (m.trials[0].object.as_ref(), m.trials[0].hand.as_ref()),
            (None, None)
        );
        assert_eq!(m.to_csv(), "bag,object\na,cup\n");
        let p = parse("bag,heaviness,softness,slipperiness\na,low,low,low\n").unwrap();
        assert_eq!(
            (p.trials[0].object.as_ref(), p.trials[0].hand.as_ref()),
            (None, None)
        );
        assert_eq!(
            p.to_csv(),
            "bag,heaviness,softness,slipperiness\na,low,low,low\n"
        );
    }

    #[test]
    fn duplicate_and_mismatched_object_and_hand_columns_name_the_line() {
        assert_eq!(
            err("bag,object,hand,hand\na,cup,x,y\n"),
            "corpus/trials.csv line 1: column \"hand\" is listed twice (column 4)"
        );
        assert!(
            err("bag,heaviness,softness,slipperiness,object,object\na,low,low,low,x,y\n")
                .contains("line 1: column \"object\" is listed twice")
        );
        assert!(err("bag,object,object,object\na,x,x,x\n")
            .contains("line 1: column \"object\" is listed twice"));
        assert!(
            err("bag,heaviness,heaviness,softness,slipperiness\na,low,low,low,low\n")
                .contains("line 1: column \"heaviness\" is listed twice")
        );
        assert_eq!(
            err("# c\nbag,object,object\na,cup,cup\nb,cup,bowl\n"),
            "corpus/trials.csv line 4: object \"bowl\" differs from the object label \"cup\""
        );
        assert!(err("bag,heaviness,softness,object\na,low,low,x\n")
            .contains("line 1: no column \"slipperiness\""));
        assert!(err("bag,hand\na,x\n").contains("line 1: no label column"));
        assert!(err("hand,bag,object\nx,a,cup\n").contains("the first column must be `bag`"));
        assert!(err("bag,object,hand\na,cup\n").contains("line 2: 2 fields, the header has 3"));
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
