//! The dataset file: frames, labels, trial ids, split masks and metadata in one safetensors
//! file (see [`Dataset::save`] for the tensors and metadata it holds). The builder that makes
//! one from trial bags is `tactile_dataset::build`.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use crate::calibration::CalibrationConfig;
use crate::input::{InputConfig, InputMode};
use crate::safetensors_io;
use crate::split::Split;
use crate::{Task, PROPERTY_LABELS};

/// Version of the dataset file format, in its metadata as `format`.
pub const FORMAT: &str = "tactile-dataset/1";

/// Why a dataset file could not be read or written, or a split not found in it.
#[derive(Debug, thiserror::Error)]
pub enum DatasetFileError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
    #[error("{path}: not a dataset file: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("no split {name:?} in this dataset (its splits: {known})")]
    UnknownSplit { name: String, known: String },
}

pub type Result<T> = std::result::Result<T, DatasetFileError>;

/// The names of the splits the builder can write ([`Split`] says what each holds; see
/// `tactile_dataset::build` for the rules).
pub const SPLITS: [&str; Split::ALL.len()] = {
    let mut names = [""; Split::ALL.len()];
    let mut i = 0;
    while i < names.len() {
        names[i] = Split::ALL[i].name();
        i += 1;
    }
    names
};

/// Where the samples came from and how they were drawn.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Provenance {
    /// The corpus folder the bags were read from.
    pub source: String,
    pub seed: u64,
    /// The sampling rule, in words.
    pub sampling: String,
    /// Whether the corpus is synthetic (simulator output) rather than recorded on a hand.
    pub synthetic: bool,
    /// How the driver calibrated the taxels (metadata `calibration`, JSON; absent in files
    /// from before calibration was recorded, which were all raw).
    #[serde(default)]
    pub calibration: CalibrationConfig,
    /// What the samples hold: the frames, or their grasp-relative form (metadata `input`,
    /// JSON; absent in files from before it was recorded, which held frames).
    #[serde(default)]
    pub input: InputConfig,
    /// The hands whose taxel response the driver applied after the tare (metadata
    /// `taxel_response`, their names joined by ", "); `None`: tared counts as they are.
    #[serde(default)]
    pub taxel_response: Option<String>,
}

/// A dataset: frames, labels, trial ids, split masks and metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub task: Task,
    pub layout_name: String,
    pub layout_hash: String,
    /// Values per frame (880 for the default layout).
    pub frame_len: usize,
    /// `len() * frame_len` values, sample-major.
    pub frames: Vec<f32>,
    /// Object task: the class index of each sample, into `label_names`.
    /// Properties task: empty.
    pub classes: Vec<u32>,
    /// Properties task: per sample the level (0 low, 1 medium, 2 high) of each of the three
    /// groups. Object task: empty.
    pub property_levels: Vec<[u8; 3]>,
    /// Object task: the class labels. Properties task: [`PROPERTY_LABELS`].
    pub label_names: Vec<String>,
    /// Trial (index into `trials`) and time step within the trial of each sample.
    pub trial: Vec<u32>,
    pub step: Vec<u32>,
    /// Bag of each trial, relative to the corpus folder (prefixed by the folder's name when
    /// the dataset was built from several folders).
    pub trials: Vec<String>,
    /// The object of each trial (as `trials`), or empty (a file from before they were kept).
    pub trial_objects: Vec<String>,
    /// The hand of each trial (as `trials`), or empty (a file from before they were kept).
    pub trial_hands: Vec<String>,
    /// Split name -> membership of each sample.
    pub splits: BTreeMap<String, Vec<bool>>,
    pub provenance: Provenance,
}

impl Dataset {
    pub fn len(&self) -> usize {
        self.trial.len()
    }

    pub fn is_empty(&self) -> bool {
        self.trial.is_empty()
    }

    /// The values of sample `i`.
    pub fn frame(&self, i: usize) -> &[f32] {
        &self.frames[i * self.frame_len..(i + 1) * self.frame_len]
    }

    /// The object of trial `t` (None for a file without trial objects).
    pub fn trial_object(&self, t: usize) -> Option<&str> {
        self.trial_objects.get(t).map(String::as_str)
    }

    /// The hand of trial `t` (None for a file without trial hands).
    pub fn trial_hand(&self, t: usize) -> Option<&str> {
        self.trial_hands.get(t).map(String::as_str)
    }

    /// The nine 0/1 property targets of sample `i` (properties task).
    pub fn property_targets(&self, i: usize) -> [f32; 9] {
        let mut t = [0.0; 9];
        if let Some(levels) = self.property_levels.get(i) {
            for (g, &l) in levels.iter().enumerate() {
                t[g * 3 + l as usize] = 1.0;
            }
        }
        t
    }

    /// Number of outputs a network for this dataset has.
    pub fn outputs(&self) -> usize {
        match self.task {
            Task::Object => self.label_names.len(),
            Task::Properties => PROPERTY_LABELS.len(),
        }
    }

    /// Writes the dataset as a safetensors file. Tensors: `frames` F32 `[N, frame_len]`,
    /// `classes` U32 `[N]` (object) or `property_levels` U8 `[N, 3]` (properties), `trial`
    /// U32 `[N]`, `step` U32 `[N]`, and one U8 `[N]` mask per split named `split.<name>`.
    /// Metadata: `format`, `task`, `layout`, `layout_hash`, `frame_len`, `labels` (JSON
    /// array), `trials` (JSON array of bags), `source`, `seed`, `sampling`, `synthetic`, and
    /// (when known) `trial_objects` and `trial_hands` (JSON arrays, one name per trial).
    pub fn save(&self, path: &Path) -> Result<()> {
        Ok(crate::output::Output::check(path, &[])?.write(&self.to_bytes())?)
    }

    /// The bytes of the dataset file [`Dataset::save`] writes (deterministic).
    pub fn to_bytes(&self) -> Vec<u8> {
        use safetensors_io::TensorOut;
        let n = self.len();
        let mut tensors = vec![TensorOut::f32(
            "frames",
            vec![n, self.frame_len],
            &self.frames,
        )];
        let levels: Vec<u8> = self.property_levels.iter().flatten().copied().collect();
        match self.task {
            Task::Object => tensors.push(TensorOut::u32("classes", vec![n], &self.classes)),
            Task::Properties => tensors.push(TensorOut::u8("property_levels", vec![n, 3], &levels)),
        }
        tensors.push(TensorOut::u32("trial", vec![n], &self.trial));
        tensors.push(TensorOut::u32("step", vec![n], &self.step));
        let masks: Vec<(String, Vec<u8>)> = self
            .splits
            .iter()
            .map(|(k, m)| (format!("split.{k}"), m.iter().map(|&b| b as u8).collect()))
            .collect();
        for (k, m) in &masks {
            tensors.push(TensorOut::u8(k.clone(), vec![n], m));
        }
        let mut meta = BTreeMap::new();
        meta.insert("format".to_string(), FORMAT.to_string());
        meta.insert("task".into(), self.task.to_string());
        meta.insert("layout".into(), self.layout_name.clone());
        meta.insert("layout_hash".into(), self.layout_hash.clone());
        meta.insert("frame_len".into(), self.frame_len.to_string());
        meta.insert("labels".into(), json(&self.label_names));
        meta.insert("trials".into(), json(&self.trials));
        meta.insert("source".into(), self.provenance.source.clone());
        meta.insert("seed".into(), self.provenance.seed.to_string());
        meta.insert("sampling".into(), self.provenance.sampling.clone());
        meta.insert("synthetic".into(), self.provenance.synthetic.to_string());
        meta.insert(
            "calibration".into(),
            json(&self.provenance.calibration.recorded()),
        );
        if self.provenance.input.mode != InputMode::Frame {
            meta.insert("input".into(), json(&self.provenance.input.recorded()));
        }
        if let Some(r) = &self.provenance.taxel_response {
            meta.insert("taxel_response".into(), r.clone());
        }
        if !self.trial_objects.is_empty() {
            meta.insert("trial_objects".into(), json(&self.trial_objects));
        }
        if !self.trial_hands.is_empty() {
            meta.insert("trial_hands".into(), json(&self.trial_hands));
        }
        safetensors_io::serialize(&tensors, &meta)
    }

    /// Reads a dataset file written by [`Dataset::save`], checking every tensor's type and
    /// shape against the metadata.
    pub fn load(path: &Path) -> Result<Dataset> {
        let bytes = std::fs::read(path).map_err(|source| DatasetFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Dataset::from_bytes(&bytes, path)
    }

    /// Parses dataset bytes; `path` names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Dataset> {
        let (st, meta) = safetensors_io::parse(bytes).map_err(|reason| bad(path, reason))?;
        let meta = Metadata { meta, path };
        let head = Head::read(&meta)?;
        let samples = Samples::read(&st, &head, path)?;
        let splits = read_splits(&st, samples.trial.len(), path)?;
        Ok(Dataset {
            task: head.task,
            layout_name: meta.get("layout")?,
            layout_hash: meta.get("layout_hash")?,
            frame_len: head.frame_len,
            frames: samples.frames,
            classes: samples.classes,
            property_levels: samples.property_levels,
            label_names: head.label_names,
            trial: samples.trial,
            step: samples.step,
            trials: head.trials,
            trial_objects: head.trial_objects,
            trial_hands: head.trial_hands,
            splits,
            provenance: meta.provenance(head.seed)?,
        })
    }
}

/// A dataset file that is not one, and why.
fn bad(path: &Path, reason: String) -> DatasetFileError {
    DatasetFileError::Format {
        path: path.to_path_buf(),
        reason,
    }
}

/// A dataset file's `__metadata__`, and the file it is read from (for errors).
struct Metadata<'a> {
    meta: HashMap<String, String>,
    path: &'a Path,
}

impl Metadata<'_> {
    fn bad(&self, reason: String) -> DatasetFileError {
        bad(self.path, reason)
    }

    /// The value of key `k`, which must be there.
    fn get(&self, k: &str) -> Result<String> {
        self.meta
            .get(k)
            .cloned()
            .ok_or_else(|| self.bad(format!("metadata has no {k:?}")))
    }

    /// The optional one-name-per-trial list `k` (files from before it was kept have none).
    fn per_trial(&self, k: &str, trials: usize) -> Result<Vec<String>> {
        let Some(text) = self.meta.get(k) else {
            return Ok(Vec::new());
        };
        let v: Vec<String> =
            serde_json::from_str(text).map_err(|e| self.bad(format!("{k}: {e}")))?;
        if v.len() != trials {
            return Err(self.bad(format!("{k} has {} names for {trials} trials", v.len())));
        }
        Ok(v)
    }

    /// The provenance keys, with the `seed` already read.
    fn provenance(&self, seed: u64) -> Result<Provenance> {
        Ok(Provenance {
            source: self.get("source")?,
            seed,
            sampling: self.get("sampling")?,
            synthetic: self.get("synthetic")? == "true",
            calibration: match self.meta.get("calibration") {
                None => CalibrationConfig::default(),
                Some(text) => serde_json::from_str(text)
                    .map_err(|e| self.bad(format!("metadata calibration: {e}")))?,
            },
            input: match self.meta.get("input") {
                None => InputConfig::default(),
                Some(text) => InputConfig::from_recorded(text)
                    .map_err(|e| self.bad(format!("metadata input: {e}")))?,
            },
            taxel_response: self.meta.get("taxel_response").cloned(),
        })
    }
}

/// The metadata the tensors are checked against, read in this order (the first missing or
/// bad key is the one reported).
struct Head {
    task: Task,
    frame_len: usize,
    label_names: Vec<String>,
    trials: Vec<String>,
    seed: u64,
    trial_objects: Vec<String>,
    trial_hands: Vec<String>,
}

impl Head {
    fn read(meta: &Metadata) -> Result<Head> {
        let format = meta.get("format")?;
        if format != FORMAT {
            return Err(meta.bad(format!("format {format:?}, this build reads {FORMAT:?}")));
        }
        let task_s = meta.get("task")?;
        let task =
            Task::parse(&task_s).ok_or_else(|| meta.bad(format!("unknown task {task_s:?}")))?;
        let frame_len: usize = meta
            .get("frame_len")?
            .parse()
            .map_err(|_| meta.bad("frame_len is not a number".into()))?;
        let label_names: Vec<String> = serde_json::from_str(&meta.get("labels")?)
            .map_err(|e| meta.bad(format!("labels: {e}")))?;
        let trials: Vec<String> = serde_json::from_str(&meta.get("trials")?)
            .map_err(|e| meta.bad(format!("trials: {e}")))?;
        let seed = meta
            .get("seed")?
            .parse()
            .map_err(|_| meta.bad("seed is not a number".into()))?;
        let trial_objects = meta.per_trial("trial_objects", trials.len())?;
        let trial_hands = meta.per_trial("trial_hands", trials.len())?;
        Ok(Head {
            task,
            frame_len,
            label_names,
            trials,
            seed,
            trial_objects,
            trial_hands,
        })
    }
}

/// The per-sample tensors.
struct Samples {
    frames: Vec<f32>,
    trial: Vec<u32>,
    step: Vec<u32>,
    classes: Vec<u32>,
    property_levels: Vec<[u8; 3]>,
}

impl Samples {
    fn read(st: &safetensors::SafeTensors<'_>, head: &Head, path: &Path) -> Result<Samples> {
        use safetensors::Dtype;
        let tensor = |name: &str, dtype: Dtype, shape: &[usize]| {
            let t = st
                .tensor(name)
                .map_err(|_| bad(path, format!("no tensor {name:?}")))?;
            if t.dtype() != dtype || t.shape() != shape {
                return Err(bad(
                    path,
                    format!(
                        "tensor {name:?} is {:?} {:?}, expected {dtype:?} {shape:?}",
                        t.dtype(),
                        t.shape()
                    ),
                ));
            }
            Ok(t.data())
        };
        let n = st
            .tensor("trial")
            .map_err(|_| bad(path, "no tensor \"trial\"".into()))?
            .shape()
            .first()
            .copied()
            .unwrap_or(0);
        let frames = f32s(tensor("frames", Dtype::F32, &[n, head.frame_len])?);
        let trial = u32s(tensor("trial", Dtype::U32, &[n])?);
        let step = u32s(tensor("step", Dtype::U32, &[n])?);
        if let Some(t) = trial.iter().find(|&&t| t as usize >= head.trials.len()) {
            return Err(bad(
                path,
                format!("trial id {t} out of range ({} trials)", head.trials.len()),
            ));
        }
        let (classes, property_levels) = match head.task {
            Task::Object => {
                let c = u32s(tensor("classes", Dtype::U32, &[n])?);
                if let Some(k) = c.iter().find(|&&k| k as usize >= head.label_names.len()) {
                    return Err(bad(
                        path,
                        format!("class {k} out of range ({} labels)", head.label_names.len()),
                    ));
                }
                (c, Vec::new())
            }
            Task::Properties => {
                let raw = tensor("property_levels", Dtype::U8, &[n, 3])?;
                if raw.iter().any(|&l| l > 2) {
                    return Err(bad(path, "property level above 2".into()));
                }
                let levels = raw.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
                (Vec::new(), levels)
            }
        };
        Ok(Samples {
            frames,
            trial,
            step,
            classes,
            property_levels,
        })
    }
}

/// The `split.<name>` masks of `n` samples.
fn read_splits(
    st: &safetensors::SafeTensors<'_>,
    n: usize,
    path: &Path,
) -> Result<BTreeMap<String, Vec<bool>>> {
    let mut splits = BTreeMap::new();
    for (name, view) in st.tensors() {
        if let Some(split) = name.strip_prefix("split.") {
            if view.dtype() != safetensors::Dtype::U8 || view.shape() != [n] {
                return Err(bad(path, format!("split {split:?} is not U8 [{n}]")));
            }
            splits.insert(
                split.to_string(),
                view.data().iter().map(|&b| b != 0).collect(),
            );
        }
    }
    Ok(splits)
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn u32s(b: &[u8]) -> Vec<u32> {
    b.chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Protocol;

    fn sample(task: Task) -> Dataset {
        let n = 6;
        Dataset {
            task,
            layout_name: "allegro-uskin".into(),
            layout_hash: "sha256:0123456789abcdef".into(),
            frame_len: 4,
            frames: (0..n * 4).map(|i| i as f32 * 0.25).collect(),
            classes: if task == Task::Object {
                vec![0, 1, 2, 0, 1, 2]
            } else {
                vec![]
            },
            property_levels: if task == Task::Properties {
                vec![
                    [0, 1, 2],
                    [2, 2, 2],
                    [0, 0, 0],
                    [1, 1, 1],
                    [2, 0, 1],
                    [0, 2, 1],
                ]
            } else {
                vec![]
            },
            label_names: match task {
                Task::Object => vec!["a".into(), "b".into(), "c".into()],
                Task::Properties => PROPERTY_LABELS.iter().map(|s| s.to_string()).collect(),
            },
            trial: vec![0, 0, 1, 1, 2, 2],
            step: vec![3, 4, 5, 6, 7, 8],
            trials: vec!["t0".into(), "t1".into(), "t2".into()],
            trial_objects: vec!["a".into(), "b".into(), "a".into()],
            trial_hands: vec!["seed-1".into(), "seed-1".into(), "seed-2".into()],
            splits: BTreeMap::from([
                (
                    "train".to_string(),
                    vec![true, true, true, true, false, false],
                ),
                (
                    "test".to_string(),
                    vec![false, false, false, false, true, true],
                ),
            ]),
            provenance: Provenance {
                source: "corpus".into(),
                seed: 9,
                sampling: "rule".into(),
                synthetic: true,
                calibration: CalibrationConfig::new(crate::CalibrationMode::Tare),
                input: InputConfig::new(InputMode::GraspRelative),
                taxel_response: Some("seed-4".into()),
            },
        }
    }

    #[test]
    fn save_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        for task in [Task::Object, Task::Properties] {
            let d = sample(task);
            let p = dir.path().join(format!("{task}.safetensors"));
            d.save(&p).unwrap();
            let back = Dataset::load(&p).unwrap();
            assert_eq!(back, d);
            assert_eq!(back.split("test").unwrap(), vec![4, 5]);
            assert_eq!(back.frame(1), &[1.0, 1.25, 1.5, 1.75]);
        }
        let d = sample(Task::Properties);
        assert_eq!(d.property_targets(0), [1., 0., 0., 0., 1., 0., 0., 0., 1.]);
        assert_eq!(d.trial_object(2), Some("a"));
        assert_eq!(d.trial_hand(2), Some("seed-2"));
    }

    #[test]
    fn files_without_trial_objects_and_hands_still_load() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("old.safetensors");
        let mut d = sample(Task::Object);
        d.trial_objects.clear();
        d.trial_hands.clear();
        d.save(&p).unwrap();
        let back = Dataset::load(&p).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.trial_object(0), None);
        assert_eq!(back.trial_hand(0), None);
        // A list of the wrong length is refused.
        let mut d = sample(Task::Object);
        d.trial_hands.pop();
        d.save(&p).unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(e.contains("trial_hands has 2 names for 3 trials"), "{e}");
    }

    #[test]
    fn unknown_split_names_list_the_datasets_splits() {
        let d = sample(Task::Object);
        assert_eq!(d.split("test").unwrap(), vec![4, 5]);
        let e = d.split("tset").unwrap_err().to_string();
        assert_eq!(
            e,
            "no split \"tset\" in this dataset (its splits: test, train; or all, every sample)"
        );
        assert_eq!(SPLITS[5], "trial_test");
        // No trial_* pair: the trial protocol falls back to the paper's, saying so.
        let c = d.default_splits(Protocol::Trial, false);
        assert_eq!((c.train, c.heldout), (Split::Train, Split::Test));
        assert!(c.fallback.unwrap().contains("trial_test"));
        let mut d = d;
        d.splits
            .insert("trial_train".into(), d.splits["train"].clone());
        d.splits
            .insert("trial_test".into(), d.splits["test"].clone());
        let c = d.default_splits(Protocol::Trial, true);
        assert_eq!(
            (c.train, c.heldout, c.fallback),
            (Split::TrialTrain, Split::TrialTest, None)
        );
        let c = d.default_splits(Protocol::Paper, true);
        assert_eq!(
            (c.train, c.heldout),
            (Split::TransferTrain, Split::TransferTest)
        );
        // An empty held-out trial split (too few trials) also falls back.
        d.splits.insert("trial_test".into(), vec![false; 6]);
        let c = d.default_splits(Protocol::Trial, false);
        assert!(c.fallback.unwrap().contains("is empty"));
    }

    #[test]
    fn corrupt_files_are_refused_with_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.safetensors");
        sample(Task::Object).save(&p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        for cut in [0, 7, 8, 50, bytes.len() - 1] {
            let err = Dataset::from_bytes(&bytes[..cut], &p)
                .unwrap_err()
                .to_string();
            assert!(err.contains("d.safetensors"), "{err}");
        }
    }
}
