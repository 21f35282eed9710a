//! The experiment behind docs/results.md's "grasp-relative frames": what a properties model
//! gains when it sees the change since a frame from before the lift instead of the frame.
//!
//! From a properties dataset built with many samples per trial (`tactile dataset DIR --out
//! IN --samples-per-trial 300`), it writes two datasets of the same samples:
//! - PLAIN: the frames as they are;
//! - RELATIVE: every taxel value minus the same taxel's value in the trial's reference
//!   sample (the joints as they are).
//!
//! A trial's reference is its first sample at least 30 frames (0.3 s at 100 Hz) after its
//! first touching sample: a frame of the fingertips' grip before the object is lifted (the
//! simulator's lift begins 0.5-1.3 s after contact, docs/data.md). The kept samples lie at
//! least 20 frames after the reference, KEEP per trial drawn at random (seeded). Trials
//! without such samples are left out.
//!
//! ```text
//! cargo run --release -p tactile-model --example grasp_relative -- IN PLAIN RELATIVE KEEP
//! ```
//!
//! It is the experiment that led to the pipeline, kept to reproduce its figures: `tactile
//! dataset --input grasp-relative` builds such datasets from bags, through the reference rule
//! the daemon applies (`tactile_core::input`, which takes the reference from every frame, not
//! from the dataset's samples as this example does).

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use tactile_core::{Dataset, Task};
use tactile_layout::Layout;

/// Frames between a trial's first touching sample and its reference.
const REFERENCE_AFTER: u32 = 30;
/// Frames between the reference and the first sample kept.
const KEPT_AFTER: u32 = 20;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, plain, relative, keep] = args.as_slice() else {
        bail!("usage: grasp_relative IN PLAIN RELATIVE KEEP (dataset files and samples per trial)");
    };
    let keep: usize = keep
        .parse()
        .with_context(|| format!("KEEP {keep:?} is not a count"))?;
    let data = Dataset::load(&PathBuf::from(input))?;
    if data.task != Task::Properties {
        bail!("{input} is not a properties dataset");
    }
    let map = Layout::default_layout()?.map_len().min(data.frame_len);
    let mut trials: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, &t) in data.trial.iter().enumerate() {
        trials.entry(t).or_default().push(i);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    // (sample, its trial's reference sample)
    let mut chosen: Vec<(usize, usize)> = Vec::new();
    for mut ids in trials.into_values() {
        ids.sort_by_key(|&i| data.step[i]);
        let Some(first) = ids.first().map(|&i| data.step[i]) else {
            continue;
        };
        let Some(&reference) = ids
            .iter()
            .find(|&&i| data.step[i] >= first + REFERENCE_AFTER)
        else {
            continue;
        };
        let after = data.step[reference] + KEPT_AFTER;
        let mut later: Vec<usize> = ids
            .iter()
            .copied()
            .filter(|&i| data.step[i] >= after)
            .collect();
        later.shuffle(&mut rng);
        later.truncate(keep);
        later.sort_unstable();
        chosen.extend(later.into_iter().map(|i| (i, reference)));
    }
    for (out, subtract) in [(plain, false), (relative, true)] {
        let mut d = data.clone();
        d.frames = Vec::with_capacity(chosen.len() * data.frame_len);
        for &(i, r) in &chosen {
            let (f, rf) = (data.frame(i), data.frame(r));
            if subtract {
                d.frames
                    .extend(f[..map].iter().zip(&rf[..map]).map(|(x, y)| x - y));
                d.frames.extend_from_slice(&f[map..]);
            } else {
                d.frames.extend_from_slice(f);
            }
        }
        d.property_levels = chosen
            .iter()
            .map(|&(i, _)| data.property_levels[i])
            .collect();
        d.trial = chosen.iter().map(|&(i, _)| data.trial[i]).collect();
        d.step = chosen.iter().map(|&(i, _)| data.step[i]).collect();
        d.splits = data
            .splits
            .iter()
            .map(|(k, m)| (k.clone(), chosen.iter().map(|&(i, _)| m[i]).collect()))
            .collect();
        d.save(&PathBuf::from(out))?;
        eprintln!("grasp_relative: wrote {out} ({} samples)", d.len());
    }
    Ok(())
}
