//! The paper's metrics (section IV).
//!
//! - Recognition (IV-A): accuracy as the mean and variance over 10 draws of 1 500 random test
//!   samples; per-class error rates (IV-B, Fig. 7); the confusion matrix.
//! - Properties (IV-D, IV-G): accuracy averaged over the nine outputs at threshold 0.5; ROC
//!   AUC per label (Fig. 11), which is exactly 0.500 when a network gives every sample the
//!   same score for a label (the degenerate case the paper explains). Beside them, not the
//!   paper's: the answers the daemon publishes, one level per property, scored against each
//!   sample's levels, with what always answering the most frequent level scores.
//!
//! Percentages are in percent (0..100) as in the paper's tables; variances in percent².

use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tactile_core::Dataset;

use crate::model::Model;
use crate::properties::{property_answer, PROPERTY_GROUPS, PROPERTY_LEVELS};
use crate::{ModelError, Result, Task};

/// Draws and draw size of the paper's recognition accuracy.
pub const DRAWS: usize = 10;
pub const DRAW_SIZE: usize = 1500;

/// Accuracy over random draws of a test set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Draws {
    pub draws: usize,
    /// Samples per draw (1 500, or the whole set when it is smaller).
    pub size: usize,
    pub mean_percent: f64,
    /// Population variance of the draws' accuracies, percent².
    pub variance_percent2: f64,
    pub accuracies_percent: Vec<f64>,
}

/// Mean and variance of the accuracy over `draws` random subsets of `size` samples (without
/// replacement within a draw), from per-sample scores in 0..=1 (1 = correct).
pub fn draw_accuracy(scores: &[f64], draws: usize, size: usize, seed: u64) -> Draws {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let size = size.min(scores.len());
    let mut acc = Vec::with_capacity(draws);
    for _ in 0..draws {
        if size == 0 {
            acc.push(0.0);
            continue;
        }
        let s: f64 = sample(&mut rng, scores.len(), size)
            .iter()
            .map(|i| scores[i])
            .sum();
        acc.push(100.0 * s / size as f64);
    }
    let mean = acc.iter().sum::<f64>() / acc.len().max(1) as f64;
    let var = acc.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / acc.len().max(1) as f64;
    Draws {
        draws,
        size,
        mean_percent: mean,
        variance_percent2: var,
        accuracies_percent: acc,
    }
}

/// Resamplings of [`trial_bootstrap`].
pub const BOOTSTRAP_DRAWS: usize = 2000;

/// An accuracy's spread when whole trials are resampled.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialBootstrap {
    pub trials: usize,
    pub draws: usize,
    /// The accuracy over every trial's outputs, as scored.
    pub accuracy_percent: f64,
    /// The 2.5th, 50th and 97.5th percentiles of the resampled accuracies.
    pub low_percent: f64,
    pub median_percent: f64,
    pub high_percent: f64,
}

/// The spread of an accuracy pooled over trials' frames, from `trials` (outputs right,
/// outputs scored) each: `draws` resamplings of as many whole trials with replacement, each
/// pooled as the accuracy is. The frames of one grasp are far from independent, so a draw of
/// frames understates how far another set of trials may fall; this one treats the trial as
/// the unit. Trials with nothing scored are left out. Seeded.
pub fn trial_bootstrap(trials: &[(u64, u64)], draws: usize, seed: u64) -> TrialBootstrap {
    let trials: Vec<(u64, u64)> = trials.iter().copied().filter(|t| t.1 > 0).collect();
    let pooled = |right: u64, scored: u64| 100.0 * right as f64 / scored.max(1) as f64;
    let (right, scored) = trials.iter().fold((0, 0), |(r, s), t| (r + t.0, s + t.1));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut acc: Vec<f64> = (0..if trials.is_empty() { 0 } else { draws })
        .map(|_| {
            let (mut r, mut s) = (0, 0);
            for _ in 0..trials.len() {
                let t = trials[rng.random_range(0..trials.len())];
                r += t.0;
                s += t.1;
            }
            pooled(r, s)
        })
        .collect();
    acc.sort_by(f64::total_cmp);
    let at = |q: f64| {
        if acc.is_empty() {
            return pooled(right, scored);
        }
        acc[((q * (acc.len() - 1) as f64).round() as usize).min(acc.len() - 1)]
    };
    TrialBootstrap {
        trials: trials.len(),
        draws: acc.len(),
        accuracy_percent: pooled(right, scored),
        low_percent: at(0.025),
        median_percent: at(0.5),
        high_percent: at(0.975),
    }
}

/// Area under the ROC curve of `scores` for the binary `positive` labels (ties count one
/// half, i.e. the trapezoidal ROC through every distinct threshold). `None` when one of the
/// classes is absent. Constant scores give exactly 0.5.
pub fn roc_auc(scores: &[f32], positive: &[bool]) -> Option<f64> {
    let n = scores.len().min(positive.len());
    let np = positive[..n].iter().filter(|&&p| p).count();
    let nn = n - np;
    if np == 0 || nn == 0 {
        return None;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    // Mann-Whitney U with average ranks for ties.
    let mut rank_sum = 0.0;
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && scores[order[j + 1]] == scores[order[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        rank_sum += avg * order[i..=j].iter().filter(|&&k| positive[k]).count() as f64;
        i = j + 1;
    }
    let (np, nn) = (np as f64, nn as f64);
    Some((rank_sum - np * (np + 1.0) / 2.0) / (np * nn))
}

/// One class of a recognition evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassError {
    pub label: String,
    pub samples: usize,
    pub errors: usize,
    /// Percent of this class's samples recognised as another class (`null` if none).
    pub error_percent: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectEval {
    pub samples: usize,
    /// Accuracy over the whole set, percent.
    pub accuracy_percent: f64,
    /// The paper's figure: 10 draws of 1 500.
    pub draws: Draws,
    pub per_class: Vec<ClassError>,
    /// `confusion[true][predicted]`, in label order.
    pub confusion: Vec<Vec<u32>>,
    pub labels: Vec<String>,
}

/// One property label.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelEval {
    pub label: String,
    pub positives: usize,
    /// Percent correct at threshold 0.5.
    pub accuracy_percent: f64,
    /// ROC AUC (`null` when the set has only one class for this label).
    pub auc: Option<f64>,
}

/// One property's answers as the daemon publishes them
/// ([`crate::properties::property_answer`]: the level whose output is the largest of the
/// three) against each sample's level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnswerEval {
    /// `heaviness`, `softness` or `slipperiness`.
    pub property: String,
    /// Percent of samples answered with their level.
    pub accuracy_percent: f64,
    /// Percent of samples at the most frequent level: what always answering it scores.
    pub majority_percent: f64,
    /// `confusion[level][answered]`, low / medium / high.
    pub confusion: [[u32; 3]; 3],
    /// Expected calibration error of the published confidence, percent: over
    /// [`CONFIDENCE_BINS`] equal bins of confidence, the sample-weighted gap between the mean
    /// confidence and the share right. 0 when "80 %" answers are right 80 % of the time.
    pub calibration_error_percent: f64,
    /// The bins behind it (a reliability diagram), those with samples.
    pub reliability: Vec<ReliabilityBin>,
}

/// Bins of [`AnswerEval::reliability`].
pub const CONFIDENCE_BINS: usize = 10;

/// Published answers whose confidence fell in `[lower, lower + 1 / CONFIDENCE_BINS)`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReliabilityBin {
    pub lower: f64,
    pub samples: usize,
    /// Mean confidence of its answers, percent.
    pub confidence_percent: f64,
    /// Percent of its answers that are right.
    pub accuracy_percent: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PropertyEval {
    pub samples: usize,
    /// Accuracy averaged over the nine outputs at threshold 0.5, percent (the paper's).
    pub accuracy_percent: f64,
    /// The same over 10 draws of 1 500 samples.
    pub draws: Draws,
    pub per_label: Vec<LabelEval>,
    /// Per property, the published answers.
    pub answers: Vec<AnswerEval>,
    /// Percent of samples whose three answers are all their levels.
    pub all_answers_percent: f64,
}

/// The evaluation of a model on a dataset split.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "task", rename_all = "lowercase")]
pub enum Evaluation {
    Object(ObjectEval),
    Properties(PropertyEval),
}

impl Evaluation {
    /// The headline accuracy (percent, whole set).
    pub fn accuracy_percent(&self) -> f64 {
        match self {
            Evaluation::Object(e) => e.accuracy_percent,
            Evaluation::Properties(e) => e.accuracy_percent,
        }
    }

    /// The metrics as stored in a model file's `metrics`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
}

impl std::fmt::Display for Evaluation {
    /// A human summary: the headline numbers, then per class (error rates and the confusion
    /// matrix) or per label (accuracy and AUC).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Evaluation::Object(e) => {
                writeln!(
                    f,
                    "recognition: {:.2} % of {} samples; {} draws of {}: mean {:.2} %, variance {:.2}",
                    e.accuracy_percent, e.samples, e.draws.draws, e.draws.size,
                    e.draws.mean_percent, e.draws.variance_percent2
                )?;
                writeln!(
                    f,
                    "  {:>3}  {:<24} {:>7} {:>7}  confusion (predicted ->)",
                    "#", "class", "samples", "error"
                )?;
                for (i, c) in e.per_class.iter().enumerate() {
                    let err = c
                        .error_percent
                        .map_or_else(|| "-".to_string(), |p| format!("{p:.1} %"));
                    let row: Vec<String> = e.confusion[i].iter().map(|v| v.to_string()).collect();
                    writeln!(
                        f,
                        "  {:>3}  {:<24} {:>7} {:>7}  {}",
                        i,
                        c.label,
                        c.samples,
                        err,
                        row.join(" ")
                    )?;
                }
                Ok(())
            }
            Evaluation::Properties(e) => {
                writeln!(
                    f,
                    "properties: {:.2} % (mean over the nine outputs at 0.5) of {} samples; {} draws of {}: mean {:.2} %, variance {:.2}",
                    e.accuracy_percent, e.samples, e.draws.draws, e.draws.size,
                    e.draws.mean_percent, e.draws.variance_percent2
                )?;
                writeln!(
                    f,
                    "  {:<20} {:>9} {:>9} {:>6}",
                    "label", "positives", "accuracy", "AUC"
                )?;
                for l in &e.per_label {
                    let auc = l.auc.map_or_else(|| "-".to_string(), |a| format!("{a:.3}"));
                    writeln!(
                        f,
                        "  {:<20} {:>9} {:>7.2} % {:>6}",
                        l.label, l.positives, l.accuracy_percent, auc
                    )?;
                }
                writeln!(
                    f,
                    "answers (one level per property, as published): all three right {:.2} %",
                    e.all_answers_percent
                )?;
                writeln!(
                    f,
                    "  {:<13} {:>9} {:>9} {:>10}  level: answered low / medium / high",
                    "property", "right", "majority", "conf. err"
                )?;
                for a in &e.answers {
                    let rows: Vec<String> = a
                        .confusion
                        .iter()
                        .zip(PROPERTY_LEVELS)
                        .map(|(r, level)| format!("{level}: {} {} {}", r[0], r[1], r[2]))
                        .collect();
                    writeln!(
                        f,
                        "  {:<13} {:>7.2} % {:>7.2} % {:>8.2} %  {}",
                        a.property,
                        a.accuracy_percent,
                        a.majority_percent,
                        a.calibration_error_percent,
                        rows.join(", ")
                    )?;
                }
                Ok(())
            }
        }
    }
}

/// Probabilities of `model` for the samples `idx` of `data`, in batches of `batch`.
pub fn predict_samples(
    model: &Model,
    data: &Dataset,
    idx: &[usize],
    batch: usize,
) -> Result<Vec<Vec<f32>>> {
    let mut out = Vec::with_capacity(idx.len());
    let mut frames = Vec::new();
    for chunk in idx.chunks(batch.max(1)) {
        frames.clear();
        for &i in chunk {
            frames.extend_from_slice(data.frame(i));
        }
        out.extend(model.predict_batch(&frames)?);
    }
    Ok(out)
}

/// Evaluates `model` on the samples `idx` of `data` (e.g. `data.split("test")`); `seed`
/// chooses the draws.
pub fn evaluate(model: &Model, data: &Dataset, idx: &[usize], seed: u64) -> Result<Evaluation> {
    let layout_hash = model.info.layout_hash.clone();
    if data.layout_hash != layout_hash {
        return Err(ModelError::Dataset {
            what: "layout hash",
            expected: layout_hash,
            found: data.layout_hash.clone(),
        });
    }
    model
        .info
        .check_calibration(&data.provenance.calibration, "the dataset")?;
    model
        .info
        .check_taxel_response(data.provenance.taxel_response.as_deref(), "the dataset")?;
    model
        .info
        .check_input(&data.provenance.input, "the dataset")?;
    if data.task != model.task() {
        return Err(ModelError::Dataset {
            what: "task",
            expected: model.task().to_string(),
            found: data.task.to_string(),
        });
    }
    if data.task == Task::Object && data.label_names != model.labels() {
        return Err(ModelError::Dataset {
            what: "labels",
            expected: model.labels().join(","),
            found: data.label_names.join(","),
        });
    }
    if data.frame_len != model.frame_len() {
        return Err(ModelError::Dataset {
            what: "frame length",
            expected: model.frame_len().to_string(),
            found: data.frame_len.to_string(),
        });
    }
    if let Some(&i) = idx.iter().find(|&&i| i >= data.len()) {
        return Err(ModelError::Dataset {
            what: "sample index",
            expected: format!("< {}", data.len()),
            found: i.to_string(),
        });
    }
    let probs = predict_samples(model, data, idx, 500)?;
    Ok(match data.task {
        Task::Object => {
            let predicted: Vec<usize> = probs
                .iter()
                .map(|p| {
                    p.iter()
                        .enumerate()
                        .max_by(|a, b| a.1.total_cmp(b.1))
                        .map_or(0, |(i, _)| i)
                })
                .collect();
            let truth: Vec<usize> = idx.iter().map(|&i| data.classes[i] as usize).collect();
            Evaluation::Object(object_eval(&predicted, &truth, model.labels(), seed))
        }
        Task::Properties => {
            let targets: Vec<[f32; 9]> = idx.iter().map(|&i| data.property_targets(i)).collect();
            Evaluation::Properties(property_eval(&probs, &targets, model.labels(), seed))
        }
    })
}

/// Recognition metrics from predicted and true class indices.
pub fn object_eval(
    predicted: &[usize],
    truth: &[usize],
    labels: &[String],
    seed: u64,
) -> ObjectEval {
    let k = labels.len();
    let mut confusion = vec![vec![0u32; k]; k];
    for (&p, &t) in predicted.iter().zip(truth) {
        if p < k && t < k {
            confusion[t][p] += 1;
        }
    }
    let scores: Vec<f64> = predicted
        .iter()
        .zip(truth)
        .map(|(p, t)| if p == t { 1.0 } else { 0.0 })
        .collect();
    let n = scores.len();
    let per_class = (0..k)
        .map(|c| {
            let samples: usize = confusion[c].iter().map(|&v| v as usize).sum();
            let errors = samples - confusion[c][c] as usize;
            ClassError {
                label: labels[c].clone(),
                samples,
                errors,
                error_percent: (samples > 0).then(|| 100.0 * errors as f64 / samples as f64),
            }
        })
        .collect();
    ObjectEval {
        samples: n,
        accuracy_percent: 100.0 * scores.iter().sum::<f64>() / n.max(1) as f64,
        draws: draw_accuracy(&scores, DRAWS, DRAW_SIZE, seed),
        per_class,
        confusion,
        labels: labels.to_vec(),
    }
}

/// Property metrics from sigmoid scores and 0/1 targets.
pub fn property_eval(
    probs: &[Vec<f32>],
    targets: &[[f32; 9]],
    labels: &[String],
    seed: u64,
) -> PropertyEval {
    let n = probs.len().min(targets.len());
    let scores: Vec<f64> = (0..n)
        .map(|i| {
            (0..9)
                .filter(|&l| {
                    (probs[i].get(l).copied().unwrap_or(0.0) > 0.5) == (targets[i][l] > 0.5)
                })
                .count() as f64
                / 9.0
        })
        .collect();
    let per_label = (0..9)
        .map(|l| {
            let s: Vec<f32> = (0..n)
                .map(|i| probs[i].get(l).copied().unwrap_or(0.0))
                .collect();
            let t: Vec<bool> = (0..n).map(|i| targets[i][l] > 0.5).collect();
            let ok = (0..n).filter(|&i| (s[i] > 0.5) == t[i]).count();
            LabelEval {
                label: labels.get(l).cloned().unwrap_or_default(),
                positives: t.iter().filter(|&&p| p).count(),
                accuracy_percent: 100.0 * ok as f64 / n.max(1) as f64,
                auc: roc_auc(&s, &t),
            }
        })
        .collect();
    let (answers, all_answers_percent) = answer_eval(&probs[..n], &targets[..n]);
    PropertyEval {
        samples: n,
        accuracy_percent: 100.0 * scores.iter().sum::<f64>() / n.max(1) as f64,
        draws: draw_accuracy(&scores, DRAWS, DRAW_SIZE, seed),
        per_label,
        answers,
        all_answers_percent,
    }
}

/// The published answers ([`property_answer`]) against the targets' levels: per property,
/// and the percent of samples with all three right.
fn answer_eval(probs: &[Vec<f32>], targets: &[[f32; 9]]) -> (Vec<AnswerEval>, f64) {
    let mut confusion = [[[0u32; 3]; 3]; 3];
    // Per property and bin: answers, their confidences summed, right answers.
    let mut bins = [[(0usize, 0f64, 0usize); CONFIDENCE_BINS]; 3];
    let mut all_right = 0usize;
    let mut counted = 0usize;
    for (p, t) in probs.iter().zip(targets) {
        let Some(answer) = property_answer(p) else {
            continue;
        };
        counted += 1;
        let mut right = 0;
        for (g, cm) in confusion.iter_mut().enumerate() {
            let level = (0..3)
                .max_by(|&a, &b| t[g * 3 + a].total_cmp(&t[g * 3 + b]))
                .unwrap_or(0);
            let answered = answer.levels[g].min(2);
            cm[level][answered] += 1;
            right += usize::from(level == answered);
            let c = f64::from(answer.confidences[g]).clamp(0.0, 1.0);
            let b = ((c * CONFIDENCE_BINS as f64) as usize).min(CONFIDENCE_BINS - 1);
            let bin = &mut bins[g][b];
            bin.0 += 1;
            bin.1 += c;
            bin.2 += usize::from(level == answered);
        }
        all_right += usize::from(right == 3);
    }
    let pct = |k: usize| 100.0 * k as f64 / counted.max(1) as f64;
    let answers = confusion
        .iter()
        .zip(PROPERTY_GROUPS)
        .zip(&bins)
        .map(|((cm, property), bins)| {
            let right: u32 = (0..3).map(|k| cm[k][k]).sum();
            let majority = cm.iter().map(|r| r.iter().sum::<u32>()).max().unwrap_or(0);
            let reliability: Vec<ReliabilityBin> = bins
                .iter()
                .enumerate()
                .filter(|(_, b)| b.0 > 0)
                .map(|(k, &(n, conf, ok))| ReliabilityBin {
                    lower: k as f64 / CONFIDENCE_BINS as f64,
                    samples: n,
                    confidence_percent: 100.0 * conf / n as f64,
                    accuracy_percent: 100.0 * ok as f64 / n as f64,
                })
                .collect();
            let calibration_error_percent = reliability
                .iter()
                .map(|b| b.samples as f64 * (b.confidence_percent - b.accuracy_percent).abs())
                .sum::<f64>()
                / counted.max(1) as f64;
            AnswerEval {
                property: property.to_string(),
                accuracy_percent: pct(right as usize),
                majority_percent: pct(majority as usize),
                confusion: *cm,
                calibration_error_percent,
                reliability,
            }
        })
        .collect();
    (answers, pct(all_right))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_known_cases() {
        let t = [false, false, true, true];
        assert_eq!(roc_auc(&[0.1, 0.2, 0.8, 0.9], &t), Some(1.0));
        assert_eq!(roc_auc(&[0.9, 0.8, 0.2, 0.1], &t), Some(0.0));
        // The paper's degenerate case: the network gives every sample the same score.
        assert_eq!(roc_auc(&[0.0; 4], &t), Some(0.5));
        assert_eq!(roc_auc(&[1e-7; 4], &t), Some(0.5));
        // sklearn: roc_auc_score([0,0,1,1], [0.1,0.4,0.35,0.8]) == 0.75
        assert_eq!(roc_auc(&[0.1, 0.4, 0.35, 0.8], &t), Some(0.75));
        // Ties across classes count one half: [0, 1, 1] vs scores [0.5, 0.5, 0.9] -> 0.75
        assert_eq!(roc_auc(&[0.5, 0.5, 0.9], &[false, true, true]), Some(0.75));
        assert_eq!(roc_auc(&[0.1, 0.2], &[true, true]), None);
    }

    #[test]
    fn draws_of_a_perfect_and_a_half_classifier() {
        let all = vec![1.0; 2500];
        let d = draw_accuracy(&all, 10, 1500, 1);
        assert_eq!(
            (d.mean_percent, d.variance_percent2, d.size),
            (100.0, 0.0, 1500)
        );
        let half: Vec<f64> = (0..2500).map(|i| (i % 2) as f64).collect();
        let d = draw_accuracy(&half, 10, 1500, 1);
        assert!((d.mean_percent - 50.0).abs() < 3.0);
        assert!(d.variance_percent2 > 0.0);
        assert_eq!(draw_accuracy(&half, 10, 1500, 1), d, "seeded");
    }

    #[test]
    fn trial_bootstrap_spreads_by_trial() {
        // Ten trials all right and ten all wrong, 100 outputs each: 50 % pooled, and the
        // resampled trials spread it by about 100 * sqrt(0.25 / 20) = 11 points a standard
        // deviation, where 2 000 independent outputs would spread it by about 1.
        let mut trials = vec![(100, 100); 10];
        trials.extend(vec![(0, 100); 10]);
        let b = trial_bootstrap(&trials, 2000, 1);
        assert_eq!((b.trials, b.draws), (20, 2000));
        assert!((b.accuracy_percent - 50.0).abs() < 1e-9);
        assert!((b.median_percent - 50.0).abs() <= 5.0, "{b:?}");
        assert!(b.low_percent < 35.0 && b.high_percent > 65.0, "{b:?}");
        assert!(b.low_percent > 15.0 && b.high_percent < 85.0, "{b:?}");
        assert_eq!(trial_bootstrap(&trials, 2000, 1), b, "seeded");
        // Every trial alike: no spread. Unscored trials are left out.
        let same = trial_bootstrap(&[(9, 10), (9, 10), (0, 0)], 500, 2);
        assert_eq!(same.trials, 2);
        assert!((same.low_percent - 90.0).abs() < 1e-9 && (same.high_percent - 90.0).abs() < 1e-9);
        let none = trial_bootstrap(&[], 500, 2);
        assert_eq!(
            (none.trials, none.draws, none.accuracy_percent),
            (0, 0, 0.0)
        );
    }

    #[test]
    fn confusion_and_class_errors() {
        let labels: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let e = object_eval(&[0, 1, 1, 2, 0], &[0, 1, 2, 2, 1], &labels, 1);
        assert_eq!(
            e.confusion,
            vec![vec![1, 0, 0], vec![1, 1, 0], vec![0, 1, 1]]
        );
        assert_eq!(e.per_class[1].errors, 1);
        assert_eq!(e.per_class[2].error_percent, Some(50.0));
        assert!((e.accuracy_percent - 60.0).abs() < 1e-9);
    }

    #[test]
    fn property_accuracy_is_the_mean_over_nine_outputs() {
        let labels: Vec<String> = (0..9).map(|i| format!("l{i}")).collect();
        let mut t = [0.0f32; 9];
        t[0] = 1.0;
        t[3] = 1.0;
        t[6] = 1.0;
        let p = vec![vec![0.9, 0.1, 0.1, 0.9, 0.1, 0.1, 0.1, 0.1, 0.1]]; // one of nine wrong
        let e = property_eval(&p, &[t], &labels, 1);
        assert!((e.accuracy_percent - 100.0 * 8.0 / 9.0).abs() < 1e-9);
        assert_eq!(e.per_label[6].accuracy_percent, 0.0);
        assert_eq!(e.per_label[0].auc, None, "one sample: a single class");
    }

    /// The published answers: the largest output of each property, scored against the
    /// level; the nine-output measure can be high where the answers are wrong.
    #[test]
    fn answers_are_the_largest_output_of_each_property() {
        let labels: Vec<String> = (0..9).map(|i| format!("l{i}")).collect();
        let target = |levels: [usize; 3]| {
            let mut t = [0.0f32; 9];
            for (g, l) in levels.iter().enumerate() {
                t[g * 3 + l] = 1.0;
            }
            t
        };
        let targets = [target([0, 1, 2]), target([2, 1, 0]), target([0, 0, 0])];
        let probs = vec![
            // All three right, though no output of slipperiness is above 0.5.
            vec![0.9, 0.1, 0.0, 0.2, 0.7, 0.1, 0.1, 0.2, 0.4],
            // Heaviness answered medium for high; the rest right.
            vec![0.0, 0.6, 0.5, 0.0, 0.8, 0.0, 0.9, 0.0, 0.0],
            // Every output below 0.5: seven of nine outputs right, one of three answers.
            vec![0.3, 0.4, 0.0, 0.1, 0.2, 0.0, 0.2, 0.1, 0.0],
        ];
        let e = property_eval(&probs, &targets, &labels, 1);
        let h = &e.answers[0];
        assert_eq!(h.property, "heaviness");
        assert_eq!(h.confusion, [[1, 1, 0], [0, 0, 0], [0, 1, 0]]);
        assert!((h.accuracy_percent - 100.0 / 3.0).abs() < 1e-9);
        assert!((h.majority_percent - 200.0 / 3.0).abs() < 1e-9);
        assert_eq!(e.answers[1].confusion, [[0, 1, 0], [0, 2, 0], [0, 0, 0]]);
        assert_eq!(e.answers[2].confusion, [[2, 0, 0], [0, 0, 0], [0, 0, 1]]);
        assert!((e.all_answers_percent - 100.0 / 3.0).abs() < 1e-9);
        // Heaviness said 90 % (right), 6/11 and 4/7 (both wrong): bins 0.9 and 0.5.
        let want = 100.0 * ((1.0 - 0.9) + 6.0 / 11.0 + 4.0 / 7.0) / 3.0;
        assert!((h.calibration_error_percent - want).abs() < 1e-3, "{h:?}");
        assert_eq!(h.reliability.len(), 2);
        assert_eq!((h.reliability[0].lower, h.reliability[0].samples), (0.5, 2));
        assert_eq!(h.reliability[1].accuracy_percent, 100.0);
        let text = Evaluation::Properties(e).to_string();
        assert!(text.contains("all three right 33.33 %"), "{text}");
        assert!(text.contains("heaviness       33.33 %   66.67 %"), "{text}");
    }
}
