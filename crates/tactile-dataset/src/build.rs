//! The dataset builder: a corpus folder (bags + `trials.csv`) to a [`Dataset`].
//!
//! Every bag goes through the same [`Driver`] the daemon uses, at the bag's log times. Then,
//! as in the paper (section III-A):
//! - **object** trials: [`BuildOptions::object_steps`] (25) distinct random time steps from the
//!   last [`BuildOptions::object_window`] (250) frames of each trial; trials are split per
//!   object into train and test, [`BuildOptions::object_test_trials`] (5 of 30) for test;
//! - **property** trials: the frames where the hand touches the object plus a few static ones,
//!   [`BuildOptions::property_samples`] (291) per trial. A frame touches when any taxel's z
//!   value rises above its baseline (the median of the trial's first
//!   [`BASELINE_FRAMES`] frames) by more than [`BuildOptions::contact_threshold`] of full scale;
//!   a touching frame is static when no joint moved by more than [`STATIC_JOINT_EPS`]
//!   (normalised) over the last [`STATIC_WINDOW`] frames. Up to [`BuildOptions::property_static`] of the
//!   samples are static frames. Samples are split at random 90/10 into `train`/`test`, and
//!   half/half into `transfer_train`/`transfer_test`, as the paper did; and, more strictly,
//!   by whole trials into `trial_train`/`trial_test` (one trial of each label combination
//!   held out), since samples of one trial share its pose and sensor offsets.
//!
//! Sampling draws from a ChaCha RNG seeded with the seed and the trial's index, so a seed gives
//! the same dataset whatever the number of threads.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use rand::seq::{IndexedRandom, SliceRandom};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactile_bag::Bag;
use tactile_driver::{Driver, DriverConfig, DriverStats, HandFrame};
use tactile_layout::{Layout, Preset};

use crate::manifest::{Manifest, TrialLabel};
use crate::{Dataset, DatasetError, Provenance, Result, Task, PROPERTY_LABELS};

/// Frames at the start of a property trial whose median is the no-contact baseline.
pub const BASELINE_FRAMES: usize = 20;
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
    /// Fraction of full scale a taxel's z must rise above its baseline to count as touching.
    pub contact_threshold: f32,
    pub property_test_fraction: f64,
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
            contact_threshold: 0.01,
            property_test_fraction: 0.1,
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
                "{} random frames per trial among those touching the object (a taxel z above its baseline, the median of the first {} frames, by more than {} of full scale), up to {} of them static (no joint moved more than {} over {} frames); random {}/{} train/test split and a half/half transfer split",
                self.property_samples,
                BASELINE_FRAMES,
                self.contact_threshold,
                self.property_static,
                STATIC_JOINT_EPS,
                STATIC_WINDOW,
                100.0 - self.property_test_fraction * 100.0,
                self.property_test_fraction * 100.0
            ),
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
    frames: Vec<HandFrame>,
    stats: DriverStats,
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
    let messages = bag
        .messages_filtered(&[tactile, joints])
        .map_err(|source| DatasetError::Bag {
            bag: path.clone(),
            source,
        })?;
    for m in messages {
        let m = m.map_err(|source| DatasetError::Bag {
            bag: path.clone(),
            source,
        })?;
        if m.topic == tactile {
            if let Ok(f) = driver.on_tactile(m.log_time_ns, &m.data) {
                frames.push(f);
            }
        } else {
            let _ = driver.on_joint_state(m.log_time_ns, &m.data);
        }
    }
    Ok(TrialFrames {
        frames,
        stats: driver.stats().clone(),
    })
}

/// Sampled (step, frame) pairs of one trial.
fn sample_trial(
    task: Task,
    trial_index: usize,
    frames: &[HandFrame],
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
            let (touching, statics) = contact_frames(frames, &opts.layout, opts.contact_threshold);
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

/// Indices of the frames touching the object, and of the touching frames that are static.
pub fn contact_frames(
    frames: &[HandFrame],
    layout: &Layout,
    threshold: f32,
) -> (Vec<usize>, Vec<usize>) {
    let plane = layout.plane_len();
    let z = 2 * plane;
    let mut cells: Vec<usize> = layout
        .patches()
        .iter()
        .flat_map(|p| p.taxel_cells.iter().map(|&c| c as usize))
        .collect();
    cells.sort_unstable();
    let k = BASELINE_FRAMES.min(frames.len());
    let baseline: Vec<f32> = cells
        .iter()
        .map(|&c| {
            let mut v: Vec<f32> = frames[..k].iter().map(|f| f.data[z + c]).collect();
            v.sort_by(f32::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(0.0)
        })
        .collect();
    let mut touching = Vec::new();
    let mut statics = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let touches = cells
            .iter()
            .zip(&baseline)
            .any(|(&c, &b)| f.data[z + c] - b > threshold);
        if !touches {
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
    let manifest = Manifest::load(folder)?;
    let task = manifest.task;
    let total = manifest.trials.len();

    // Decode and sample the trials on `threads` workers; results land by trial index.
    let done = std::sync::atomic::AtomicUsize::new(0);
    let next = std::sync::atomic::AtomicUsize::new(0);
    type Sampled = Result<(Vec<(usize, HandFrame)>, DriverStats)>;
    let slots: Vec<std::sync::Mutex<Option<Sampled>>> =
        (0..total).map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..opts.threads.max(1).min(total.max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= total {
                    break;
                }
                let trial = &manifest.trials[i];
                let r = decode_trial(folder, &trial.bag, opts).map(|t| {
                    let steps = sample_trial(task, i, &t.frames, opts);
                    let picked = steps
                        .into_iter()
                        .map(|s| (s, t.frames[s].clone()))
                        .collect();
                    (picked, t.stats)
                });
                if let Ok(mut slot) = slots[i].lock() {
                    *slot = Some(r);
                }
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(d, total);
            });
        }
    });
    let results = slots
        .into_iter()
        .map(|slot| slot.into_inner().ok().flatten());

    let layout = &opts.layout;
    let object_labels = manifest.object_labels();
    let mut report = BuildReport {
        trials: total,
        ..BuildReport::default()
    };
    let mut ds = Dataset {
        task,
        layout_name: layout.name().to_string(),
        layout_hash: layout.hash().to_string(),
        frame_len: layout.len(),
        frames: Vec::new(),
        classes: Vec::new(),
        property_levels: Vec::new(),
        label_names: match task {
            Task::Object => object_labels.clone(),
            Task::Properties => PROPERTY_LABELS.iter().map(|s| s.to_string()).collect(),
        },
        trial: Vec::new(),
        step: Vec::new(),
        trials: manifest.trials.iter().map(|t| t.bag.clone()).collect(),
        splits: BTreeMap::new(),
        provenance: Provenance {
            source: folder.display().to_string(),
            seed: opts.seed,
            sampling: opts.sampling_rule(task),
            synthetic: false,
        },
    };
    let want = match task {
        Task::Object => opts.object_steps,
        Task::Properties => opts.property_samples,
    };
    let mut synthetic = true;
    for (i, r) in results.enumerate() {
        let trial = &manifest.trials[i];
        let (picked, stats) = match r {
            Some(r) => r?,
            None => {
                return Err(DatasetError::Trial {
                    bag: folder.join(&trial.bag),
                    reason: "decoding worker failed".into(),
                })
            }
        };
        report.frames_decoded += stats.frames;
        for (k, v) in stats.rejected() {
            *report.rejected.entry(k).or_default() += v;
        }
        for (k, v) in stats.dropped() {
            *report.dropped.entry(k).or_default() += v;
        }
        if picked.len() < want {
            report.short_trials.push((trial.bag.clone(), picked.len()));
        }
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
        synthetic &= is_synthetic(&folder.join(&trial.bag));
    }
    ds.provenance.synthetic = synthetic && total > 0;

    let n = ds.len();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    match task {
        Task::Object => {
            // Per object, choose its test trials.
            let mut test_trial = vec![false; total];
            for (c, _) in object_labels.iter().enumerate() {
                let mut trials: Vec<usize> = (0..total)
                    .filter(|&t| matches!(&manifest.trials[t].label, TrialLabel::Object(o) if *o == object_labels[c]))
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
            let test: Vec<bool> = ds.trial.iter().map(|&t| test_trial[t as usize]).collect();
            ds.splits
                .insert("train".into(), test.iter().map(|t| !t).collect());
            ds.splits.insert("test".into(), test);
        }
        Task::Properties => {
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut rng);
            let n_test = (n as f64 * opts.property_test_fraction).round() as usize;
            let mut test = vec![false; n];
            for &i in &order[..n_test] {
                test[i] = true;
            }
            ds.splits
                .insert("train".into(), test.iter().map(|t| !t).collect());
            ds.splits.insert("test".into(), test);
            order.shuffle(&mut rng);
            let mut ttest = vec![false; n];
            for &i in &order[..n / 2] {
                ttest[i] = true;
            }
            ds.splits
                .insert("transfer_train".into(), ttest.iter().map(|t| !t).collect());
            ds.splits.insert("transfer_test".into(), ttest);
            // A stricter split the paper did not use: whole trials held out, one per label
            // combination that has two or more, so a test sample never shares a trial (and
            // its sensor offsets and pose) with a training sample.
            let mut by_labels: BTreeMap<[u8; 3], Vec<usize>> = BTreeMap::new();
            for (t, trial) in manifest.trials.iter().enumerate() {
                if let TrialLabel::Properties(l) = &trial.label {
                    by_labels.entry(*l).or_default().push(t);
                }
            }
            let mut held_out = vec![false; total];
            for trials in by_labels.values_mut() {
                if trials.len() >= 2 {
                    trials.shuffle(&mut rng);
                    held_out[trials[0]] = true;
                }
            }
            let ttest: Vec<bool> = ds.trial.iter().map(|&t| held_out[t as usize]).collect();
            ds.splits
                .insert("trial_train".into(), ttest.iter().map(|t| !t).collect());
            ds.splits.insert("trial_test".into(), ttest);
        }
    }
    report.samples = n;
    for (k, m) in &ds.splits {
        report
            .split_sizes
            .insert(k.clone(), m.iter().filter(|b| **b).count());
    }
    Ok((ds, report))
}

/// Whether a bag says in its metadata that it is simulator output.
fn is_synthetic(bag: &Path) -> bool {
    Bag::open(bag)
        .map(|b| b.custom_data().get("synthetic").map(String::as_str) == Some("true"))
        .unwrap_or(false)
}
