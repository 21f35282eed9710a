//! The dataset builder: a corpus folder (bags + `trials.csv`) to a [`Dataset`].
//!
//! Every bag goes through the same [`Driver`] the daemon uses, at the bag's log times. Then,
//! as in the paper (section III-A):
//! - **object** trials: [`BuildOptions::object_steps`] (25) distinct random time steps from the
//!   last [`BuildOptions::object_window`] (250) frames of each trial; trials are split per
//!   object into train and test, [`BuildOptions::object_test_trials`] (5 of 30) for test;
//! - **property** trials: the frames where the hand touches the object plus a few static ones,
//!   [`BuildOptions::property_samples`] (291) per trial. A frame touches by the driver's rule
//!   ([`HandFrame::touching`]: a taxel's z above the tare, taken from the trial's first quiet
//!   window, by more than the calibration's contact threshold, 655 counts by default);
//!   a touching frame is static when no joint moved by more than [`STATIC_JOINT_EPS`]
//!   (normalised) over the last [`STATIC_WINDOW`] frames. Up to [`BuildOptions::property_static`] of the
//!   samples are static frames. Samples are split at random 90/10 into `train`/`test`, and
//!   half/half into `transfer_train`/`transfer_test`, as the paper did; and, more strictly,
//!   by whole trials into `trial_train`/`trial_test` (one sixth of each label combination's
//!   trials held out, at least one), since samples of one trial share its pose and sensor offsets.
//!
//! ## Splits
//! Each `*_train` / `*_test` pair is disjoint and covers the dataset ([`Split`] names them and
//! says what each holds):
//! - `train` / `test`: the paper's (above). Kept for reproducing its tables; for properties
//!   they split samples, so frames of one trial fall on both sides;
//! - `trial_train` / `trial_test`, both tasks: whole trials held out. Object task: the same
//!   masks as `train` / `test`. Properties: one sixth of the trials of each label combination
//!   that has two or more (at least one, at most all but one: one per combination with the
//!   paper's two trials per object);
//! - `object_train` / `object_test`, properties: whole objects held out. About one sixth of
//!   the objects (round(n / 6), at least one when there are two or more), chosen one at a time
//!   in a seeded random order: each time the object that holds out the most property levels
//!   (heaviness / softness / slipperiness x low / medium / high) not yet held out, among the
//!   objects whose removal leaves every level with at least one training object. So every
//!   level keeps a training object, and, where the count allows, has a held-out one;
//! - `hand_train` / `hand_test`, when the trials come from two or more hands: the trials of
//!   the last hand (in order of first appearance) held out. Absent for one hand.
//!
//! A trial's object is, for the object task, its label; for properties, the manifest's
//! `object` column, else the bag's `custom_data` `object`, else the trial's bag. Its hand is
//! the manifest's `hand` column, else `seed-<hand_seed>` from the bag's `custom_data`, else
//! [`DEFAULT_HAND`]. Both are kept in the dataset ([`Dataset::trial_objects`],
//! [`Dataset::trial_hands`]).
//!
//! [`build_many`] builds one dataset from several corpus folders of one task: their trials in
//! argument order, each named `<folder name>/<bag>` (the folder's path when two folders share
//! a name). One folder gives exactly what [`build`] gives.
//!
//! With [`BuildOptions::input`] grasp-relative (properties only), each trial's frames go
//! through the daemon's [`GraspReference`] in order, and only the frames it finds ready are
//! sampled, in their grasp-relative form (the taxels minus the grasp's reference frame;
//! `tactile_core::input`). The dataset records the input, and a model trained on it gets
//! grasp-relative frames wherever it runs.
//!
//! Sampling draws from a ChaCha RNG seeded with the seed and the trial's index, so a seed gives
//! the same dataset whatever the number of threads.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;

use rand::seq::{IndexedRandom, SliceRandom};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactile_bag::Bag;
use tactile_driver::{Driver, DriverConfig, DriverStats, HandFrame};
use tactile_layout::{Layout, Preset};

use crate::frames::{Event, HandMessages, HandTopics};
use crate::manifest::{Manifest, TrialLabel};
use crate::{Dataset, DatasetError, Provenance, Result, Split, Task, PROPERTY_LABELS};
use tactile_core::{GraspPhase, GraspReference, InputConfig, InputMode};

/// The hand of a trial whose manifest and bag name none.
pub const DEFAULT_HAND: &str = "default";

/// A touching frame is static when no joint moved by more than [`STATIC_JOINT_EPS`]
/// (normalised) since the frame [`STATIC_WINDOW`] frames earlier (encoder noise is well
/// below it, motion well above).
pub const STATIC_JOINT_EPS: f32 = 0.01;
pub const STATIC_WINDOW: usize = 10;

#[derive(Debug, Clone)]
pub struct BuildOptions {
    pub layout: Arc<Layout>,
    pub preset: Preset,
    pub driver: DriverConfig,
    /// Topics (default: the preset's).
    pub tactile_topic: Option<String>,
    pub joint_topic: Option<String>,
    pub seed: u64,
    pub object_steps: usize,
    pub object_window: usize,
    /// Test trials per object; `None`: one sixth of the object's trials (5 of 30), at least 1.
    pub object_test_trials: Option<usize>,
    pub property_samples: usize,
    pub property_static: usize,
    pub property_test_fraction: f64,
    /// What the samples hold: frames, or (properties) their grasp-relative form.
    pub input: InputConfig,
    /// Worker threads decoding bags (results do not depend on it).
    pub threads: usize,
}

impl BuildOptions {
    pub fn new(layout: Arc<Layout>, preset: Preset) -> BuildOptions {
        BuildOptions {
            layout,
            preset,
            driver: DriverConfig::default(),
            tactile_topic: None,
            joint_topic: None,
            seed: 1,
            object_steps: 25,
            object_window: 250,
            object_test_trials: None,
            property_samples: 291,
            property_static: 20,
            property_test_fraction: 0.1,
            input: InputConfig::default(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }

    fn sampling_rule(&self, task: Task) -> String {
        match task {
            Task::Object => format!(
                "{} random time steps from the last {} frames of each trial; per object, {} trials for test, the rest for train",
                self.object_steps,
                self.object_window,
                self.object_test_trials
                    .map_or("one sixth of the".to_string(), |n| n.to_string())
            ),
            Task::Properties => format!(
                "{} random frames per trial among those touching the object (a taxel z above the trial's first quiet-window tare by more than {} counts), up to {} of them static (no joint moved more than {} over {} frames); random {}/{} train/test split and a half/half transfer split",
                self.property_samples,
                self.driver.calibration.contact_counts,
                self.property_static,
                STATIC_JOINT_EPS,
                STATIC_WINDOW,
                100.0 - self.property_test_fraction * 100.0,
                self.property_test_fraction * 100.0
            ) + &match self.input.mode {
                InputMode::Frame => String::new(),
                InputMode::GraspRelative => format!(
                    "; only frames at least {} s after their grasp's reference, as grasp-relative frames",
                    self.input.answer_after_s
                ),
            },
        }
    }
}

/// What building saw, for the summary line.
#[derive(Debug, Clone, Default)]
pub struct BuildReport {
    pub trials: usize,
    pub frames_decoded: u64,
    pub samples: usize,
    pub split_sizes: BTreeMap<String, usize>,
    /// Driver counters over all bags.
    pub rejected: BTreeMap<&'static str, u64>,
    pub dropped: BTreeMap<&'static str, u64>,
    /// Trials that had fewer frames than wanted (bag, frames available).
    pub short_trials: Vec<(String, usize)>,
}

/// The decoded frames of one trial.
struct TrialFrames {
    /// In a grasp-relative build, the ready frames hold their grasp-relative form.
    frames: Vec<HandFrame>,
    /// Per frame, whether it may be sampled as far as the input goes: every frame for frame
    /// input; the ready ones ([`GraspPhase::Ready`]) for grasp-relative input.
    ready: Vec<bool>,
    stats: DriverStats,
    /// What its bag's metadata says about it.
    meta: BagMeta,
}

fn decode_trial(folder: &Path, bag_rel: &str, opts: &BuildOptions) -> Result<TrialFrames> {
    let path = folder.join(bag_rel);
    let bag = Bag::open(&path).map_err(|source| DatasetError::Bag {
        bag: path.clone(),
        source,
    })?;
    let tactile_topic = opts
        .tactile_topic
        .as_deref()
        .unwrap_or(&opts.preset.tactile_topic);
    let joint_topic = opts
        .joint_topic
        .as_deref()
        .unwrap_or(&opts.preset.joint_topic);
    let tactile = bag
        .topic_index(tactile_topic)
        .ok_or_else(|| DatasetError::Trial {
            bag: path.clone(),
            reason: format!("no topic {tactile_topic}"),
        })?;
    let joints = bag
        .topic_index(joint_topic)
        .ok_or_else(|| DatasetError::Trial {
            bag: path.clone(),
            reason: format!("no topic {joint_topic}"),
        })?;
    let mut driver = Driver::new(opts.layout.clone(), &opts.preset, opts.driver.clone())?;
    let mut frames = Vec::new();
    let topics = HandTopics {
        tactile,
        joints: Some(joints),
    };
    topics.check_types(&bag).map_err(|e| DatasetError::Trial {
        bag: path.clone(),
        reason: e.to_string(),
    })?;
    let read = HandMessages::here(&bag, topics).and_then(|messages| {
        let mut frame = HandFrame::zeros(&opts.layout);
        messages.drive(&mut driver, &mut frame, |event| {
            if let Event::Frame(f) = event {
                frames.push(f.clone());
            }
            ControlFlow::<()>::Continue(())
        })
    });
    read.map_err(|source| DatasetError::Bag {
        bag: path.clone(),
        source,
    })?;
    let ready = input_frames(&mut frames, &opts.input, opts.layout.map_len());
    Ok(TrialFrames {
        frames,
        ready,
        stats: driver.stats().clone(),
        meta: bag_meta(&bag),
    })
}

/// Turns a trial's frames into what the model is given ([`InputConfig`]), in place, by the
/// daemon's [`GraspReference`]; says per frame whether it may be sampled.
fn input_frames(frames: &mut [HandFrame], input: &InputConfig, map_len: usize) -> Vec<bool> {
    if input.mode == InputMode::Frame {
        return vec![true; frames.len()];
    }
    let mut grasp = GraspReference::new(*input, map_len);
    let mut relative = Vec::new();
    frames
        .iter_mut()
        .map(|f| {
            let phase = grasp.observe_into(f.stamp_ns, f.touching, &f.data, &mut relative);
            let ready = phase == GraspPhase::Ready;
            if ready {
                std::mem::swap(&mut f.data, &mut relative);
            }
            ready
        })
        .collect()
}

/// Sampled (step, frame) pairs of one trial; `ready` as [`TrialFrames::ready`].
fn sample_trial(
    task: Task,
    trial_index: usize,
    frames: &[HandFrame],
    ready: &[bool],
    opts: &BuildOptions,
) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(
        opts.seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(trial_index as u64 + 1)),
    );
    match task {
        Task::Object => {
            let start = frames.len().saturating_sub(opts.object_window);
            let mut steps: Vec<usize> = (start..frames.len()).collect();
            steps.shuffle(&mut rng);
            steps.truncate(opts.object_steps);
            steps.sort_unstable();
            steps
        }
        Task::Properties => {
            let (mut touching, mut statics) = contact_frames(frames, &opts.layout);
            touching.retain(|&i| ready[i]);
            statics.retain(|&i| ready[i]);
            let n_static = opts
                .property_static
                .min(statics.len())
                .min(opts.property_samples);
            let mut chosen: Vec<usize> = statics
                .choose_multiple(&mut rng, n_static)
                .copied()
                .collect();
            let moving: Vec<usize> = touching
                .into_iter()
                .filter(|i| !chosen.contains(i))
                .collect();
            let rest = (opts.property_samples - n_static).min(moving.len());
            chosen.extend(moving.choose_multiple(&mut rng, rest).copied());
            chosen.sort_unstable();
            chosen
        }
    }
}

/// Indices of the frames touching the object ([`HandFrame::touching`], the driver's rule), and
/// of the touching frames that are static.
pub fn contact_frames(frames: &[HandFrame], layout: &Layout) -> (Vec<usize>, Vec<usize>) {
    let mut touching = Vec::new();
    let mut statics = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        if !f.touching {
            continue;
        }
        touching.push(i);
        if i >= STATIC_WINDOW {
            let map = layout.map_len();
            let still = f.data[map..]
                .iter()
                .zip(&frames[i - STATIC_WINDOW].data[map..])
                .all(|(a, b)| (a - b).abs() <= STATIC_JOINT_EPS);
            if still {
                statics.push(i);
            }
        }
    }
    (touching, statics)
}

/// Builds a dataset from the corpus in `folder`. `progress(done, total)` is called after each
/// trial is decoded.
pub fn build(
    folder: &Path,
    opts: &BuildOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Dataset, BuildReport)> {
    build_many(&[folder], opts, progress)
}

/// Builds one dataset from several corpus folders of one task, their trials in the order
/// given (see the module docs for the trial names). `progress(done, total)` counts trials over
/// all folders.
pub fn build_many(
    folders: &[&Path],
    opts: &BuildOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Dataset, BuildReport)> {
    let corpus = Corpus::gather(folders)?;
    let task = corpus.manifest.task;
    if task == Task::Object && opts.input.mode != InputMode::Frame {
        return Err(DatasetError::Corpora(format!(
            "{} input is for properties corpora; this one is an object corpus",
            opts.input.mode
        )));
    }
    opts.input.validate().map_err(DatasetError::Corpora)?;
    let results = decode_all(&corpus, opts, progress);
    let object_labels = corpus.manifest.object_labels();
    let total = corpus.manifest.trials.len();
    let mut report = BuildReport {
        trials: total,
        ..BuildReport::default()
    };
    let mut ds = empty_dataset(&corpus, &object_labels, folders, opts);
    let want = match task {
        Task::Object => opts.object_steps,
        Task::Properties => opts.property_samples,
    };
    let mut synthetic = true;
    for (i, r) in results.into_iter().enumerate() {
        let Some(r) = r else {
            return Err(DatasetError::Trial {
                bag: corpus.trial_folders[i].join(&corpus.manifest.trials[i].bag),
                reason: "decoding worker failed".into(),
            });
        };
        let (picked, stats, meta) = r?;
        report.add_stats(&stats);
        if picked.len() < want {
            report
                .short_trials
                .push((corpus.names[i].clone(), picked.len()));
        }
        synthetic &= meta.synthetic;
        add_trial(&mut ds, &corpus, &object_labels, i, picked, meta);
    }
    ds.provenance.synthetic = synthetic && total > 0;

    let labels: Vec<&TrialLabel> = corpus.manifest.trials.iter().map(|t| &t.label).collect();
    ds.splits = make_splits(
        &SplitInput {
            task,
            labels: &labels,
            object_labels: &object_labels,
            objects: &ds.trial_objects,
            hands: &ds.trial_hands,
            sample_trial: &ds.trial,
        },
        opts,
    );
    report.samples = ds.len();
    for (k, m) in &ds.splits {
        report
            .split_sizes
            .insert(k.clone(), m.iter().filter(|b| **b).count());
    }
    Ok((ds, report))
}

/// The trials of all the corpus folders, in order.
struct Corpus<'a> {
    /// All the trials, as one manifest (its folder: the first folder's).
    manifest: Manifest,
    /// The folder of each trial.
    trial_folders: Vec<&'a Path>,
    /// The name of each trial in the dataset ([`Dataset::trials`]).
    names: Vec<String>,
}

impl<'a> Corpus<'a> {
    /// Reads the manifests of `folders`, which must hold one task.
    fn gather(folders: &[&'a Path]) -> Result<Corpus<'a>> {
        let Some(&folder) = folders.first() else {
            return Err(DatasetError::Corpora("no corpus folder given".into()));
        };
        let corpora = folders
            .iter()
            .map(|f| Manifest::load(f))
            .collect::<Result<Vec<_>>>()?;
        let task = corpora[0].task;
        if let Some((f, m)) = folders.iter().zip(&corpora).find(|(_, m)| m.task != task) {
            return Err(DatasetError::Corpora(format!(
                "{} holds {task} trials but {} holds {} trials: a dataset holds one task",
                folder.display(),
                f.display(),
                m.task
            )));
        }
        let prefixes = trial_prefixes(folders)?;
        let mut trial_folders: Vec<&Path> = Vec::new();
        let mut names: Vec<String> = Vec::new();
        let mut all_trials = Vec::new();
        for ((&f, m), prefix) in folders.iter().zip(corpora).zip(&prefixes) {
            for t in m.trials {
                trial_folders.push(f);
                names.push(match prefix {
                    Some(p) => format!("{p}/{}", t.bag),
                    None => t.bag.clone(),
                });
                all_trials.push(t);
            }
        }
        Ok(Corpus {
            manifest: Manifest {
                folder: folder.to_path_buf(),
                task,
                trials: all_trials,
            },
            trial_folders,
            names,
        })
    }
}

/// The sampled (step, frame) pairs of one trial, its driver's counters and its bag's metadata.
type Sampled = Result<(Vec<(usize, HandFrame)>, DriverStats, BagMeta)>;

/// Decodes and samples the trials on `opts.threads` workers; results land by trial index
/// (`None`: the worker died before storing it).
fn decode_all(
    corpus: &Corpus,
    opts: &BuildOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Option<Sampled>> {
    let task = corpus.manifest.task;
    let total = corpus.manifest.trials.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Sampled>>> =
        (0..total).map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..opts.threads.max(1).min(total.max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= total {
                    break;
                }
                let trial = &corpus.manifest.trials[i];
                let r = decode_trial(corpus.trial_folders[i], &trial.bag, opts).map(|t| {
                    let steps = sample_trial(task, i, &t.frames, &t.ready, opts);
                    let picked = steps
                        .into_iter()
                        .map(|s| (s, t.frames[s].clone()))
                        .collect();
                    (picked, t.stats, t.meta)
                });
                if let Ok(mut slot) = slots[i].lock() {
                    *slot = Some(r);
                }
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(d, total);
            });
        }
    });
    slots
        .into_iter()
        .map(|slot| slot.into_inner().ok().flatten())
        .collect()
}

/// The dataset of `corpus` before any sample is added: its layout, labels, trials and
/// provenance (`synthetic` false until the bags are read).
fn empty_dataset(
    corpus: &Corpus,
    object_labels: &[String],
    folders: &[&Path],
    opts: &BuildOptions,
) -> Dataset {
    let layout = &opts.layout;
    let task = corpus.manifest.task;
    let total = corpus.manifest.trials.len();
    Dataset {
        task,
        layout_name: layout.name().to_string(),
        layout_hash: layout.hash().to_string(),
        frame_len: layout.len(),
        frames: Vec::new(),
        classes: Vec::new(),
        property_levels: Vec::new(),
        label_names: match task {
            Task::Object => object_labels.to_vec(),
            Task::Properties => PROPERTY_LABELS.iter().map(|s| s.to_string()).collect(),
        },
        trial: Vec::new(),
        step: Vec::new(),
        trials: corpus.names.clone(),
        trial_objects: Vec::with_capacity(total),
        trial_hands: Vec::with_capacity(total),
        splits: BTreeMap::new(),
        provenance: Provenance {
            source: folders
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            seed: opts.seed,
            sampling: opts.sampling_rule(task),
            synthetic: false,
            calibration: opts.driver.calibration.recorded(),
            taxel_response: opts.driver.response.as_ref().map(|r| r.hand.clone()),
            input: opts.input.recorded(),
        },
    }
}

/// Adds trial `i`'s samples `picked` to `ds`, with its object and hand (manifest first, then
/// the bag's metadata `meta`, then the defaults of the module docs).
fn add_trial(
    ds: &mut Dataset,
    corpus: &Corpus,
    object_labels: &[String],
    i: usize,
    picked: Vec<(usize, HandFrame)>,
    meta: BagMeta,
) {
    let trial = &corpus.manifest.trials[i];
    for (step, frame) in picked {
        ds.frames.extend_from_slice(&frame.data);
        ds.trial.push(i as u32);
        ds.step.push(step as u32);
        match &trial.label {
            TrialLabel::Object(o) => ds
                .classes
                .push(object_labels.iter().position(|l| l == o).unwrap_or(0) as u32),
            TrialLabel::Properties(l) => ds.property_levels.push(*l),
        }
    }
    ds.trial_objects.push(match &trial.label {
        TrialLabel::Object(o) => o.clone(),
        TrialLabel::Properties(_) => trial
            .object
            .clone()
            .or(meta.object)
            .unwrap_or_else(|| corpus.names[i].clone()),
    });
    ds.trial_hands.push(
        trial
            .hand
            .clone()
            .or(meta.hand)
            .unwrap_or_else(|| DEFAULT_HAND.to_string()),
    );
}

impl BuildReport {
    /// Adds a trial's driver counters.
    fn add_stats(&mut self, stats: &DriverStats) {
        self.frames_decoded += stats.frames;
        for (k, v) in stats.rejected() {
            *self.rejected.entry(k).or_default() += v;
        }
        for (k, v) in stats.dropped() {
            *self.dropped.entry(k).or_default() += v;
        }
    }
}

/// How the trials of each folder are prefixed in [`Dataset::trials`]: not at all for one
/// folder, else by the folder's name, or its path when two folders share a name.
fn trial_prefixes(folders: &[&Path]) -> Result<Vec<Option<String>>> {
    if folders.len() == 1 {
        return Ok(vec![None]);
    }
    let unique = |v: &[String]| {
        let mut s = v.to_vec();
        s.sort();
        s.dedup();
        s.len() == v.len()
    };
    let mut names: Vec<String> = folders
        .iter()
        .map(|f| {
            f.file_name().map_or_else(
                || f.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        })
        .collect();
    if !unique(&names) {
        names = folders.iter().map(|f| f.display().to_string()).collect();
    }
    if !unique(&names) {
        let twice = names
            .iter()
            .enumerate()
            .find(|(i, n)| names[..*i].contains(n))
            .map_or_else(String::new, |(_, n)| n.clone());
        return Err(DatasetError::Corpora(format!(
            "corpus folder {twice} is given twice"
        )));
    }
    Ok(names.into_iter().map(Some).collect())
}

/// What a bag's `metadata.yaml` `custom_data` says about its trial.
#[derive(Debug, Default)]
struct BagMeta {
    /// Simulator output (`synthetic: "true"`).
    synthetic: bool,
    /// `object`.
    object: Option<String>,
    /// `seed-<hand_seed>`.
    hand: Option<String>,
}

fn bag_meta(bag: &Bag) -> BagMeta {
    let c = bag.custom_data();
    let value = |k: &str| c.get(k).map(|v| v.trim()).filter(|v| !v.is_empty());
    BagMeta {
        synthetic: value("synthetic") == Some("true"),
        object: value("object").map(str::to_string),
        hand: value("hand_seed").map(|s| format!("seed-{s}")),
    }
}

/// What the split rules look at.
struct SplitInput<'a> {
    task: Task,
    /// Per trial: its label, object and hand.
    labels: &'a [&'a TrialLabel],
    objects: &'a [String],
    hands: &'a [String],
    /// Object task: the class labels, in order of first appearance.
    object_labels: &'a [String],
    /// Per sample: its trial.
    sample_trial: &'a [u32],
}

/// The split masks, by the rules of the module docs. The paper's splits and `trial_*` draw
/// from one RNG seeded with the seed, in the order they always have (so they do not change
/// when splits are added); `object_*` from a stream of its own.
fn make_splits(input: &SplitInput, opts: &BuildOptions) -> BTreeMap<String, Vec<bool>> {
    let total = input.labels.len();
    let n = input.sample_trial.len();
    let mut splits = BTreeMap::new();
    // A held-out mask and the complement, its training split.
    let mut insert = |held: Split, test: Vec<bool>| {
        splits.insert(
            held.partner().name().to_string(),
            test.iter().map(|t| !t).collect(),
        );
        splits.insert(held.name().to_string(), test);
    };
    let per_sample = |held_trial: &[bool]| -> Vec<bool> {
        input
            .sample_trial
            .iter()
            .map(|&t| held_trial[t as usize])
            .collect()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    match input.task {
        Task::Object => {
            // Per object, choose its test trials.
            let mut test_trial = vec![false; total];
            for label in input.object_labels {
                let mut trials: Vec<usize> = (0..total)
                    .filter(|&t| matches!(input.labels[t], TrialLabel::Object(o) if o == label))
                    .collect();
                let k = opts
                    .object_test_trials
                    .unwrap_or_else(|| (trials.len() as f64 / 6.0).round().max(1.0) as usize)
                    .min(trials.len().saturating_sub(1));
                trials.shuffle(&mut rng);
                for &t in &trials[..k] {
                    test_trial[t] = true;
                }
            }
            let test = per_sample(&test_trial);
            insert(Split::TrialTest, test.clone());
            insert(Split::Test, test);
        }
        Task::Properties => {
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut rng);
            let n_test = (n as f64 * opts.property_test_fraction).round() as usize;
            let mut test = vec![false; n];
            for &i in &order[..n_test] {
                test[i] = true;
            }
            insert(Split::Test, test);
            order.shuffle(&mut rng);
            let mut ttest = vec![false; n];
            for &i in &order[..n / 2] {
                ttest[i] = true;
            }
            insert(Split::TransferTest, ttest);
            // Whole trials held out, one sixth (at least one, at most all but one) of each
            // label combination that has two or more trials, so a test sample never shares a
            // trial (and its sensor offsets and pose) with a training sample. With the paper's
            // two trials per object that is one trial per combination.
            let mut by_labels: BTreeMap<[u8; 3], Vec<usize>> = BTreeMap::new();
            for (t, label) in input.labels.iter().enumerate() {
                if let TrialLabel::Properties(l) = label {
                    by_labels.entry(*l).or_default().push(t);
                }
            }
            let mut held_out = vec![false; total];
            for trials in by_labels.values_mut() {
                if trials.len() >= 2 {
                    trials.shuffle(&mut rng);
                    let k =
                        ((trials.len() as f64 / 6.0).round() as usize).clamp(1, trials.len() - 1);
                    for &t in &trials[..k] {
                        held_out[t] = true;
                    }
                }
            }
            insert(Split::TrialTest, per_sample(&held_out));
            let mut object_rng = ChaCha8Rng::seed_from_u64(opts.seed ^ OBJECT_SPLIT_STREAM);
            let held = held_out_objects(input.objects, input.labels, &mut object_rng);
            insert(Split::ObjectTest, per_sample(&held));
        }
    }
    if let Some(held) = held_out_hand(input.hands) {
        insert(Split::HandTest, per_sample(&held));
    }
    splits
}

/// XORed into the seed for the RNG that picks the held-out objects.
const OBJECT_SPLIT_STREAM: u64 = 0x6f62_6a65_6374_5f73;

/// Per trial, whether its object is held out (`object_test`; the rule is in the module docs).
fn held_out_objects(objects: &[String], labels: &[&TrialLabel], rng: &mut ChaCha8Rng) -> Vec<bool> {
    // Each object and the property levels (bit `group * 3 + level`) of its trials.
    let mut names: Vec<&str> = Vec::new();
    let mut levels: Vec<u16> = Vec::new();
    let mut of_trial = Vec::with_capacity(objects.len());
    for (o, label) in objects.iter().zip(labels) {
        let k = names.iter().position(|n| n == o).unwrap_or_else(|| {
            names.push(o);
            levels.push(0);
            names.len() - 1
        });
        if let TrialLabel::Properties(l) = label {
            for (g, &level) in l.iter().enumerate() {
                levels[k] |= 1 << (g * 3 + level as usize);
            }
        }
        of_trial.push(k);
    }
    let n = names.len();
    let want = if n < 2 {
        0
    } else {
        ((n as f64 / 6.0).round() as usize).max(1)
    };
    let has = |m: u16, b: usize| m >> b & 1 == 1;
    let mut in_training = [0usize; 9];
    for &m in &levels {
        for (b, c) in in_training.iter_mut().enumerate() {
            *c += has(m, b) as usize;
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let mut held = vec![false; n];
    let mut held_levels = 0u16;
    for _ in 0..want {
        let mut best: Option<(u32, usize)> = None;
        for &o in &order {
            let keeps_training = (0..9).all(|b| !has(levels[o], b) || in_training[b] >= 2);
            if held[o] || !keeps_training {
                continue;
            }
            let gain = (levels[o] & !held_levels).count_ones();
            if best.is_none_or(|(g, _)| gain > g) {
                best = Some((gain, o));
            }
        }
        let Some((_, o)) = best else {
            break;
        };
        held[o] = true;
        held_levels |= levels[o];
        for (b, c) in in_training.iter_mut().enumerate() {
            *c -= has(levels[o], b) as usize;
        }
    }
    of_trial.iter().map(|&k| held[k]).collect()
}

/// Per trial, whether it is of the held-out hand (the last in order of first appearance);
/// `None` for fewer than two hands.
fn held_out_hand(hands: &[String]) -> Option<Vec<bool>> {
    let mut seen: Vec<&str> = Vec::new();
    for h in hands {
        if !seen.contains(&h.as_str()) {
            seen.push(h);
        }
    }
    let last = *seen.last()?;
    (seen.len() >= 2).then(|| hands.iter().map(|h| h == last).collect())
}

/// One dataset from several dataset files of one task, layout, calibration and sampling rule
/// (`tactile dataset --merge`): their samples in the order given, each trial named
/// `<name>/<trial>` by its part's name, the object task's labels in order of first appearance,
/// and every split drawn anew over the whole with `opts.seed` by the builder's rules (so a
/// corpus can be built a folder at a time, its bags deleted as it goes, then merged).
/// Trials without samples are left out.
pub fn merge(parts: &[(String, Dataset)], opts: &BuildOptions) -> Result<(Dataset, BuildReport)> {
    let Some((_, first)) = parts.first() else {
        return Err(DatasetError::Corpora("no datasets to merge".into()));
    };
    check_mergeable(parts)?;
    let task = first.task;
    let mut ds = Dataset {
        task,
        layout_name: first.layout_name.clone(),
        layout_hash: first.layout_hash.clone(),
        frame_len: first.frame_len,
        frames: Vec::new(),
        classes: Vec::new(),
        property_levels: Vec::new(),
        label_names: match task {
            Task::Object => Vec::new(),
            Task::Properties => first.label_names.clone(),
        },
        trial: Vec::new(),
        step: Vec::new(),
        trials: Vec::new(),
        trial_objects: Vec::new(),
        trial_hands: Vec::new(),
        splits: BTreeMap::new(),
        provenance: Provenance {
            source: parts
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            seed: opts.seed,
            sampling: first.provenance.sampling.clone(),
            synthetic: parts.iter().all(|(_, d)| d.provenance.synthetic),
            calibration: first.provenance.calibration,
            input: first.provenance.input,
            taxel_response: first.provenance.taxel_response.as_ref().map(|_| {
                let mut hands: Vec<&str> = Vec::new();
                for h in parts
                    .iter()
                    .filter_map(|(_, d)| d.provenance.taxel_response.as_deref())
                    .flat_map(|h| h.split(", "))
                {
                    if !hands.contains(&h) {
                        hands.push(h);
                    }
                }
                hands.join(", ")
            }),
        },
    };
    let mut labels: Vec<TrialLabel> = Vec::new();
    for (name, d) in parts {
        append_part(&mut ds, &mut labels, name, d)?;
    }
    let label_refs: Vec<&TrialLabel> = labels.iter().collect();
    ds.splits = make_splits(
        &SplitInput {
            task,
            labels: &label_refs,
            object_labels: &ds.label_names,
            objects: &ds.trial_objects,
            hands: &ds.trial_hands,
            sample_trial: &ds.trial,
        },
        opts,
    );
    let mut report = BuildReport {
        trials: ds.trials.len(),
        samples: ds.len(),
        ..BuildReport::default()
    };
    for (k, m) in &ds.splits {
        report
            .split_sizes
            .insert(k.clone(), m.iter().filter(|b| **b).count());
    }
    Ok((ds, report))
}

/// A merge error naming the part.
fn refuse(name: &str, reason: String) -> DatasetError {
    DatasetError::Corpora(format!("{name}: {reason}"))
}

/// Refuses parts that cannot go into one dataset: a name given twice, another task, layout,
/// calibration, input or sampling rule than the first part's, or no objects and hands per trial.
fn check_mergeable(parts: &[(String, Dataset)]) -> Result<()> {
    let Some((first_name, first)) = parts.first() else {
        return Ok(());
    };
    let mut names: Vec<&str> = Vec::new();
    for (name, d) in parts {
        if names.contains(&name.as_str()) {
            return Err(refuse(
                name,
                "named twice: the parts name their trials".into(),
            ));
        }
        names.push(name);
        let differs = |what: &str, a: &dyn std::fmt::Display, b: &dyn std::fmt::Display| {
            refuse(name, format!("{what} {a}, but {first_name} has {b}"))
        };
        if d.task != first.task {
            return Err(differs("task", &d.task, &first.task));
        }
        if d.layout_hash != first.layout_hash || d.frame_len != first.frame_len {
            return Err(differs("layout", &d.layout_name, &first.layout_name));
        }
        if d.provenance.calibration.recorded() != first.provenance.calibration.recorded() {
            return Err(differs(
                "calibration",
                &d.provenance.calibration.describe(),
                &first.provenance.calibration.describe(),
            ));
        }
        if d.provenance.input.recorded() != first.provenance.input.recorded() {
            return Err(differs(
                "input",
                &d.provenance.input.describe(),
                &first.provenance.input.describe(),
            ));
        }
        if d.provenance.taxel_response.is_some() != first.provenance.taxel_response.is_some() {
            let says = |r: &Option<String>| {
                r.as_ref().map_or_else(
                    || "no taxel response".to_string(),
                    |h| format!("the taxel response of {h}"),
                )
            };
            return Err(differs(
                "taxel counts corrected by",
                &says(&d.provenance.taxel_response),
                &says(&first.provenance.taxel_response),
            ));
        }
        if d.provenance.sampling != first.provenance.sampling {
            return Err(differs(
                "sampling",
                &d.provenance.sampling,
                &first.provenance.sampling,
            ));
        }
        if d.trial_objects.len() != d.trials.len() || d.trial_hands.len() != d.trials.len() {
            return Err(refuse(
                name,
                "has no objects and hands per trial (built before they were kept): rebuild it"
                    .into(),
            ));
        }
        let labelled = match d.task {
            Task::Object => {
                d.classes.len() == d.len()
                    && d.classes
                        .iter()
                        .all(|&c| (c as usize) < d.label_names.len())
            }
            Task::Properties => d.property_levels.len() == d.len(),
        };
        let trials_known = d.trial.iter().all(|&t| (t as usize) < d.trials.len());
        if !labelled
            || !trials_known
            || d.step.len() != d.len()
            || d.frames.len() != d.len() * d.frame_len
        {
            return Err(refuse(
                name,
                "its samples, trials, labels and frames do not line up".into(),
            ));
        }
    }
    Ok(())
}

/// Appends part `d`'s samples to `ds` (checked by [`check_mergeable`]), its trials with samples
/// to `ds`'s trials as `<name>/<trial>` and their labels to `labels`.
fn append_part(
    ds: &mut Dataset,
    labels: &mut Vec<TrialLabel>,
    name: &str,
    d: &Dataset,
) -> Result<()> {
    let broken = || {
        refuse(
            name,
            "its samples, trials, labels and frames do not line up".into(),
        )
    };
    // The merged index of each of this part's trials that has samples.
    let mut index: Vec<Option<u32>> = vec![None; d.trials.len()];
    for i in 0..d.len() {
        let t = d.trial[i] as usize;
        let slot = index.get_mut(t).ok_or_else(broken)?;
        let merged = match *slot {
            Some(m) => m,
            None => {
                let m = ds.trials.len() as u32;
                *slot = Some(m);
                let object = d.trial_objects.get(t).ok_or_else(broken)?;
                ds.trials.push(format!("{name}/{}", d.trials[t]));
                ds.trial_objects.push(object.clone());
                ds.trial_hands
                    .push(d.trial_hands.get(t).ok_or_else(broken)?.clone());
                labels.push(match ds.task {
                    Task::Object => TrialLabel::Object(object.clone()),
                    Task::Properties => {
                        TrialLabel::Properties(*d.property_levels.get(i).ok_or_else(broken)?)
                    }
                });
                m
            }
        };
        ds.frames.extend_from_slice(d.frame(i));
        ds.trial.push(merged);
        ds.step.push(*d.step.get(i).ok_or_else(broken)?);
        match ds.task {
            Task::Object => {
                let class = *d.classes.get(i).ok_or_else(broken)? as usize;
                let label = d.label_names.get(class).ok_or_else(broken)?;
                let merged_class = match ds.label_names.iter().position(|l| l == label) {
                    Some(c) => c,
                    None => {
                        ds.label_names.push(label.clone());
                        ds.label_names.len() - 1
                    }
                };
                ds.classes.push(merged_class as u32);
            }
            Task::Properties => ds
                .property_levels
                .push(*d.property_levels.get(i).ok_or_else(broken)?),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Per trial: label, object, hand; `per_trial` samples each.
    struct Corpus {
        labels: Vec<TrialLabel>,
        objects: Vec<String>,
        hands: Vec<String>,
        sample_trial: Vec<u32>,
    }

    impl Corpus {
        fn new(trials: Vec<(TrialLabel, String, String)>, per_trial: usize) -> Corpus {
            let sample_trial = (0..trials.len() as u32)
                .flat_map(|t| std::iter::repeat_n(t, per_trial))
                .collect();
            let (mut labels, mut objects, mut hands) = (Vec::new(), Vec::new(), Vec::new());
            for (l, o, h) in trials {
                labels.push(l);
                objects.push(o);
                hands.push(h);
            }
            Corpus {
                labels,
                objects,
                hands,
                sample_trial,
            }
        }

        fn splits(&self, task: Task, seed: u64) -> BTreeMap<String, Vec<bool>> {
            let labels: Vec<&TrialLabel> = self.labels.iter().collect();
            let mut object_labels: Vec<String> = Vec::new();
            for l in &self.labels {
                if let TrialLabel::Object(o) = l {
                    if !object_labels.contains(o) {
                        object_labels.push(o.clone());
                    }
                }
            }
            let mut opts = BuildOptions::new(
                Arc::new(Layout::default_layout().unwrap()),
                Layout::default_layout()
                    .unwrap()
                    .preset(tactile_layout::DEFAULT_PRESET)
                    .unwrap()
                    .clone(),
            );
            opts.seed = seed;
            make_splits(
                &SplitInput {
                    task,
                    labels: &labels,
                    objects: &self.objects,
                    hands: &self.hands,
                    object_labels: &object_labels,
                    sample_trial: &self.sample_trial,
                },
                &opts,
            )
        }

        /// Per trial: whether its samples are in `split` (all or none, else a panic).
        fn trials_in(&self, splits: &BTreeMap<String, Vec<bool>>, split: Split) -> Vec<bool> {
            let mask = &splits[split.name()];
            (0..self.labels.len() as u32)
                .map(|t| {
                    let of: Vec<bool> = (0..mask.len())
                        .filter(|&i| self.sample_trial[i] == t)
                        .map(|i| mask[i])
                        .collect();
                    assert!(
                        of.iter().all(|&b| b == of[0]),
                        "trial {t} is on both sides of {split}"
                    );
                    of[0]
                })
                .collect()
        }
    }

    /// Both halves of every pair are complements.
    fn check_pairs(splits: &BTreeMap<String, Vec<bool>>) {
        for (name, mask) in splits {
            let s = Split::parse(name).unwrap_or_else(|| panic!("unknown split {name}"));
            let other = &splits[s.partner().name()];
            assert!(mask.iter().zip(other).all(|(a, b)| a != b), "{name}");
        }
    }

    /// 30 property objects with levels spread over the 27 combinations, 2 trials each, the
    /// first 40 trials on one hand and the rest on another.
    fn property_corpus() -> Corpus {
        let mut trials = Vec::new();
        for o in 0..30u8 {
            let levels = [o % 3, (o / 3) % 3, (o / 9) % 3];
            for _ in 0..2 {
                let hand = if trials.len() < 40 {
                    "seed-1"
                } else {
                    "seed-2"
                };
                trials.push((
                    TrialLabel::Properties(levels),
                    format!("object{o}"),
                    hand.to_string(),
                ));
            }
        }
        Corpus::new(trials, 4)
    }

    #[test]
    fn whole_trials_objects_and_hands_are_held_out() {
        let c = property_corpus();
        for seed in 1..20 {
            let splits = c.splits(Task::Properties, seed);
            check_pairs(&splits);
            let names: Vec<&str> = splits.keys().map(String::as_str).collect();
            assert_eq!(
                names,
                [
                    "hand_test",
                    "hand_train",
                    "object_test",
                    "object_train",
                    "test",
                    "train",
                    "transfer_test",
                    "transfer_train",
                    "trial_test",
                    "trial_train"
                ]
            );
            // No trial on both sides of the trial, object and hand splits.
            let trial_test = c.trials_in(&splits, Split::TrialTest);
            assert!(trial_test.iter().any(|&b| b) && !trial_test.iter().all(|&b| b));
            let object_test = c.trials_in(&splits, Split::ObjectTest);
            // Held-out objects are never in training: about one sixth of them (30 / 6).
            let mut held: Vec<&str> = Vec::new();
            for (t, &h) in object_test.iter().enumerate() {
                let o = c.objects[t].as_str();
                if h && !held.contains(&o) {
                    held.push(o);
                }
            }
            assert_eq!(held.len(), 5, "seed {seed}");
            for (t, &h) in object_test.iter().enumerate() {
                assert_eq!(h, held.contains(&c.objects[t].as_str()), "seed {seed}");
            }
            // Every level of every property has training and held-out objects.
            for g in 0..3 {
                for level in 0..3 {
                    let has = |side: bool| {
                        (0..c.labels.len()).any(|t| {
                            object_test[t] == side
                                && matches!(c.labels[t], TrialLabel::Properties(l) if l[g] == level)
                        })
                    };
                    assert!(
                        has(false),
                        "seed {seed}: group {g} level {level} not trained"
                    );
                    assert!(
                        has(true),
                        "seed {seed}: group {g} level {level} not held out"
                    );
                }
            }
            // The hand split holds out the last hand, all of it.
            let hand_test = c.trials_in(&splits, Split::HandTest);
            for (t, &h) in hand_test.iter().enumerate() {
                assert_eq!(h, c.hands[t] == "seed-2");
            }
        }
        // Seeded: the same seed, the same splits; another seed, other held-out objects.
        assert_eq!(c.splits(Task::Properties, 3), c.splits(Task::Properties, 3));
        assert_ne!(
            c.splits(Task::Properties, 3)["object_test"],
            c.splits(Task::Properties, 4)["object_test"]
        );
    }

    #[test]
    fn an_objects_only_level_stays_in_training() {
        // Object 0 alone is heavy: it is never held out, whatever the seed; 12 objects, 2
        // held out.
        let mut trials = Vec::new();
        for o in 0..12u8 {
            let levels = [if o == 0 { 2 } else { o % 2 }, o % 3, (o / 3) % 3];
            trials.push((
                TrialLabel::Properties(levels),
                format!("o{o}"),
                "default".to_string(),
            ));
        }
        let c = Corpus::new(trials, 3);
        for seed in 0..40 {
            let splits = c.splits(Task::Properties, seed);
            assert!(!splits.contains_key("hand_test"), "one hand: no hand split");
            let held = c.trials_in(&splits, Split::ObjectTest);
            assert!(!held[0], "seed {seed}: the only heavy object was held out");
            assert_eq!(held.iter().filter(|&&h| h).count(), 2, "seed {seed}");
        }
        // One object: nothing to hold out.
        let c = Corpus::new(
            vec![(TrialLabel::Properties([0, 0, 0]), "o".into(), "h".into())],
            2,
        );
        let splits = c.splits(Task::Properties, 1);
        assert!(splits["object_test"].iter().all(|&b| !b));
    }

    #[test]
    fn object_task_trial_split_is_the_papers_and_hands_split_too() {
        let mut trials = Vec::new();
        for o in ["cup", "bowl", "ball"] {
            for k in 0..6 {
                let hand = if k < 3 { "a" } else { "b" };
                trials.push((
                    TrialLabel::Object(o.into()),
                    o.to_string(),
                    hand.to_string(),
                ));
            }
        }
        let c = Corpus::new(trials, 5);
        let splits = c.splits(Task::Object, 7);
        check_pairs(&splits);
        assert_eq!(splits["trial_test"], splits["test"]);
        assert_eq!(splits["trial_train"], splits["train"]);
        assert!(!splits.contains_key("object_test"));
        // One test trial per object (6 / 6).
        let test = c.trials_in(&splits, Split::Test);
        for o in ["cup", "bowl", "ball"] {
            let n = (0..test.len())
                .filter(|&t| test[t] && c.objects[t] == o)
                .count();
            assert_eq!(n, 1, "{o}");
        }
        let hand = c.trials_in(&splits, Split::HandTest);
        assert_eq!(hand, c.hands.iter().map(|h| h == "b").collect::<Vec<_>>());
    }

    #[test]
    fn several_folders_get_prefixed_unique_names() {
        let p = |s: &str| Path::new(s).to_path_buf();
        let one = [p("corpus/a")];
        let refs: Vec<&Path> = one.iter().map(|p| p.as_path()).collect();
        assert_eq!(trial_prefixes(&refs).unwrap(), vec![None]);
        let two = [p("x/a"), p("y/b")];
        let refs: Vec<&Path> = two.iter().map(|p| p.as_path()).collect();
        assert_eq!(
            trial_prefixes(&refs).unwrap(),
            vec![Some("a".into()), Some("b".into())]
        );
        let same_name = [p("x/a"), p("y/a")];
        let refs: Vec<&Path> = same_name.iter().map(|p| p.as_path()).collect();
        assert_eq!(
            trial_prefixes(&refs).unwrap(),
            vec![Some("x/a".into()), Some("y/a".into())]
        );
        let twice = [p("x/a"), p("x/a")];
        let refs: Vec<&Path> = twice.iter().map(|p| p.as_path()).collect();
        assert_eq!(
            trial_prefixes(&refs).unwrap_err().to_string(),
            "corpus folder x/a is given twice"
        );
    }
}
