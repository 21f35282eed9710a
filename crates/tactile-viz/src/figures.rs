//! The figures the commands make, from models, datasets and saved evaluations: what
//! `tactile saliency`, `tactile eval --plots`, `tactile plot` and `tactile report` share.

use std::path::Path;

use tactile_core::Dataset;
use tactile_layout::Layout;
use tactile_model::eval::predict_samples;
use tactile_model::{Evaluation, Model, Task};

use crate::colour::{blue_to_red, guided, heat};
use crate::hand::{force_colours, ColourBar, HandPicture};
use crate::plots::{self, Bar, RocCurve};
use crate::saliency::{grad_cam_pp, Saliency};
use crate::{Image, Result, VizError};

/// A picture with a file stem and a caption.
pub struct Figure {
    /// File name without `.png`, e.g. `confusion`.
    pub name: String,
    pub caption: String,
    pub image: Image,
}

/// Three hand pictures side by side: the frame's forces, Grad-CAM++ (blue to red) and guided
/// Grad-CAM++ (grey with colour), titled with `what` (e.g. the sample and its true label).
/// `baseline` is subtracted from the forces shown (see [`force_colours`]).
pub fn saliency_panels(
    layout: &Layout,
    frame: &[f32],
    baseline: Option<&[f32]>,
    s: &Saliency,
    what: &str,
) -> Result<Image> {
    let pic = HandPicture::new(layout);
    let (forces, (lo, hi)) = force_colours(layout, frame, baseline);
    let force_title = if baseline.is_some() {
        format!("{what}: |force - baseline|")
    } else {
        format!("{what}: |force|")
    };
    let force_bar = ColourBar {
        map: &heat,
        low: format!("{lo:.3}"),
        high: format!("{hi:.3}"),
    };
    let input = pic.render(&force_title, &|c| forces[c], Some(&force_bar))?;
    let cam_bar = ColourBar {
        map: &blue_to_red,
        low: "0".into(),
        high: "1".into(),
    };
    let cam = pic.render(
        &format!(
            "Grad-CAM++ {} {} p={:.2}",
            s.layer_name(),
            s.label,
            s.probability
        ),
        &|c| blue_to_red(s.cam[c]),
        Some(&cam_bar),
    )?;
    let guided_pic = pic.render(
        "guided Grad-CAM++ (x, y, z = R, G, B)",
        &|c| guided(s.guided[c]),
        None,
    )?;
    Ok(Image::row(&[input, cam, guided_pic], 8, [255, 255, 255]))
}

/// One saliency figure per sample of `idx` (at most `samples`, spread evenly over `idx`);
/// `class` is the output to explain (else each sample's top output). For an object model
/// given a class, only samples of that true class are used.
pub fn saliency_figures(
    layout: &Layout,
    model: &Model,
    data: &Dataset,
    idx: &[usize],
    class: Option<usize>,
    samples: usize,
) -> Result<Vec<(usize, Saliency, Figure)>> {
    let pool: Vec<usize> = match (class, model.task()) {
        (Some(c), Task::Object) => idx
            .iter()
            .copied()
            .filter(|&i| data.classes.get(i).is_some_and(|&k| k as usize == c))
            .collect(),
        _ => idx.to_vec(),
    };
    let mean = mean_frame(data, idx);
    let mut out = Vec::new();
    for &i in &spread(&pool, samples) {
        let frame = data.frame(i);
        let truth = match model.task() {
            Task::Object => data
                .classes
                .get(i)
                .and_then(|&k| data.label_names.get(k as usize))
                .cloned()
                .unwrap_or_default(),
            Task::Properties => {
                let t = data.property_targets(i);
                tactile_core::PROPERTY_LABELS
                    .iter()
                    .zip(t)
                    .filter(|(_, v)| *v > 0.5)
                    .map(|(l, _)| *l)
                    .collect::<Vec<_>>()
                    .join(" ")
            }
        };
        let s = grad_cam_pp(model, frame, class)?;
        let what = format!("sample {i} ({truth})");
        let image = saliency_panels(layout, frame, Some(&mean), &s, &what)?;
        let caption = format!(
            "Sample {i}, true {truth}; architecture {} explains {} (p = {:.3}; top output {} p = {:.3}) at {}",
            model.info.arch,
            s.label,
            s.probability,
            model.labels()[s.predicted],
            s.predicted_probability,
            s.layer_name()
        );
        let name = format!("saliency-{i}-{}", file_safe(&s.label));
        out.push((
            i,
            s,
            Figure {
                name,
                caption,
                image,
            },
        ));
    }
    Ok(out)
}

/// The mean frame of the samples `idx` (the baseline the saliency figures show forces
/// against).
pub fn mean_frame(data: &Dataset, idx: &[usize]) -> Vec<f32> {
    let mut sum = vec![0f64; data.frame_len];
    for &i in idx {
        for (s, &v) in sum.iter_mut().zip(data.frame(i)) {
            *s += v as f64;
        }
    }
    let n = idx.len().max(1) as f64;
    sum.iter().map(|s| (s / n) as f32).collect()
}

/// At most `n` items of `pool`, evenly spread, in order.
pub fn spread<T: Copy>(pool: &[T], n: usize) -> Vec<T> {
    if n == 0 || pool.is_empty() {
        return Vec::new();
    }
    if pool.len() <= n {
        return pool.to_vec();
    }
    (0..n).map(|k| pool[k * pool.len() / n]).collect()
}

/// A label as a file-name part: ASCII letters, digits, `-` and `_` kept, the rest `_`.
pub fn file_safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The plots of one evaluation: the confusion matrix (object) or the ROC curves (properties,
/// from the model's scores on `idx`).
pub fn evaluation_figures(
    model: &Model,
    data: &Dataset,
    idx: &[usize],
    eval: &Evaluation,
    title: &str,
) -> Result<Vec<Figure>> {
    match eval {
        Evaluation::Object(e) => Ok(vec![Figure {
            name: "confusion".into(),
            caption: format!(
                "Confusion matrix, {title}: {} samples, {:.2} % recognised",
                e.samples, e.accuracy_percent
            ),
            image: plots::confusion_matrix(
                &format!("Confusion matrix: {title}"),
                &e.labels,
                &e.confusion,
            )?,
        }]),
        Evaluation::Properties(e) => {
            let probs = predict_samples(model, data, idx, 500)?;
            let targets: Vec<[f32; 9]> = idx.iter().map(|&i| data.property_targets(i)).collect();
            let mut curves = Vec::new();
            for (k, l) in e.per_label.iter().enumerate() {
                let scores: Vec<f32> = probs
                    .iter()
                    .map(|p| p.get(k).copied().unwrap_or(0.0))
                    .collect();
                let positive: Vec<bool> = targets.iter().map(|t| t[k] > 0.5).collect();
                if let Some(points) = plots::roc_points(&scores, &positive) {
                    curves.push(RocCurve {
                        label: l.label.clone(),
                        points,
                        auc: l.auc,
                    });
                }
            }
            let reliability: Vec<plots::Reliability> = e
                .answers
                .iter()
                .map(|a| plots::Reliability {
                    property: a.property.clone(),
                    bins: a
                        .reliability
                        .iter()
                        .map(|b| {
                            (
                                b.confidence_percent / 100.0,
                                b.accuracy_percent / 100.0,
                                b.samples,
                            )
                        })
                        .collect(),
                    error_percent: a.calibration_error_percent,
                })
                .collect();
            Ok(vec![
                Figure {
                    name: "roc".into(),
                    caption: format!(
                        "ROC curves per property label, {title}: {} samples, {:.2} % accuracy",
                        e.samples, e.accuracy_percent
                    ),
                    image: plots::roc_curves(
                        &format!("ROC per property label: {title}"),
                        &curves,
                    )?,
                },
                Figure {
                    name: "reliability".into(),
                    caption: format!(
                        "Reliability of the published answers, {title}: {} samples, all three levels right for {:.2} %",
                        e.samples, e.all_answers_percent
                    ),
                    image: plots::reliability_diagram(
                        &format!("Answers right against confidence: {title}"),
                        &reliability,
                    )?,
                },
            ])
        }
    }
}

/// The training curves of the log beside `model_path`, if there is one.
pub fn training_figure(log_path: &Path, title: &str) -> Result<Option<Figure>> {
    let text = match std::fs::read_to_string(log_path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(VizError::Io {
                path: log_path.to_path_buf(),
                source,
            })
        }
    };
    let epochs = plots::parse_training_log(&text, &log_path.display().to_string())?;
    let kept = epochs.iter().rev().find(|e| e.best).map_or(0, |e| e.epoch);
    Ok(Some(Figure {
        name: "training".into(),
        caption: format!(
            "Training curves, {title}: {} epochs, weights of epoch {kept} kept (best held-out loss)",
            epochs.len()
        ),
        image: plots::training_curves(&format!("Training: {title}"), &epochs)?,
    }))
}

/// A saved evaluation: the `metrics` of a model file, or a `tactile eval --json` file.
#[derive(Debug, Clone)]
pub struct SavedEvaluation {
    /// What to call it on a plot: the architecture for a model file, else the file stem.
    pub name: String,
    /// The file it came from (for errors).
    pub source: String,
    pub metrics: serde_json::Value,
}

impl SavedEvaluation {
    /// Reads `path`: a `.safetensors` model file (its metadata's metrics) or a JSON file.
    pub fn load(path: &Path, layout: &Layout) -> Result<SavedEvaluation> {
        let stem = path.file_stem().map_or_else(
            || path.display().to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        let bad = |reason: String| VizError::Input {
            what: path.display().to_string(),
            reason,
        };
        if path.extension().is_some_and(|e| e == "safetensors") {
            let m = Model::load(path, layout)?;
            if m.info.metrics.is_null() {
                return Err(bad(
                    "the model file holds no evaluation (metrics is null)".into()
                ));
            }
            return Ok(SavedEvaluation {
                name: m.info.arch.to_string(),
                source: path.display().to_string(),
                metrics: m.info.metrics.clone(),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|source| VizError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let metrics: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        if metrics.get("task").and_then(|t| t.as_str()).is_none() {
            return Err(bad("not an evaluation (no \"task\")".into()));
        }
        Ok(SavedEvaluation {
            name: stem,
            source: path.display().to_string(),
            metrics,
        })
    }

    fn number(&self, pointer: &str) -> Result<f64> {
        self.metrics
            .pointer(pointer)
            .and_then(|v| v.as_f64())
            .ok_or_else(|| VizError::Input {
                what: self.source.clone(),
                reason: format!("the evaluation has no number at {pointer}"),
            })
    }

    /// The headline bar: mean and variance over the draws.
    pub fn bar(&self) -> Result<Bar> {
        Ok(Bar {
            name: self.name.clone(),
            mean_percent: self.number("/draws/mean_percent")?,
            variance_percent2: self.number("/draws/variance_percent2")?,
        })
    }

    /// Per-class labels and error rates (object evaluations).
    pub fn class_errors(&self) -> Result<(Vec<String>, Vec<Option<f64>>)> {
        let per_class = self
            .metrics
            .get("per_class")
            .and_then(|v| v.as_array())
            .ok_or_else(|| VizError::Input {
                what: self.source.clone(),
                reason: "not a recognition evaluation (no per_class)".into(),
            })?;
        let labels = per_class
            .iter()
            .map(|c| {
                c.get("label")
                    .and_then(|l| l.as_str())
                    .unwrap_or("")
                    .to_string()
            })
            .collect();
        let errors = per_class
            .iter()
            .map(|c| c.get("error_percent").and_then(|e| e.as_f64()))
            .collect();
        Ok((labels, errors))
    }
}

/// Fig. 6: the saved evaluations side by side.
pub fn comparison_figure(evals: &[SavedEvaluation], title: &str) -> Result<Figure> {
    let bars = evals.iter().map(|e| e.bar()).collect::<Result<Vec<_>>>()?;
    let detail = bars
        .iter()
        .map(|b| format!("{} {:.2} %", b.name, b.mean_percent))
        .collect::<Vec<_>>()
        .join(", ");
    Ok(Figure {
        name: "compare".into(),
        caption: format!(
            "{title}: mean accuracy over the draws, one standard deviation ({detail})"
        ),
        image: plots::arch_comparison(title, "accuracy (%)", &bars)?,
    })
}

/// Fig. 7: per-object error rates of the saved (recognition) evaluations, which must share
/// their labels.
pub fn error_rates_figure(evals: &[SavedEvaluation], title: &str) -> Result<Figure> {
    let mut labels: Option<Vec<String>> = None;
    let mut rows = Vec::new();
    for e in evals {
        let (l, errs) = e.class_errors()?;
        match &labels {
            Some(known) if known != &l => {
                return Err(VizError::Input {
                    what: e.source.clone(),
                    reason: "its classes differ from the first evaluation's".into(),
                })
            }
            None => labels = Some(l),
            _ => {}
        }
        rows.push((e.name.clone(), errs));
    }
    let labels = labels.unwrap_or_default();
    Ok(Figure {
        name: "errors".into(),
        caption: format!("{title}: per-object error rates (%) per architecture"),
        image: plots::error_rates(title, &labels, &rows)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_picks_evenly() {
        assert_eq!(spread(&[1, 2, 3, 4, 5, 6], 3), vec![1, 3, 5]);
        assert_eq!(spread(&[1, 2], 5), vec![1, 2]);
        assert!(spread::<u8>(&[], 2).is_empty());
        assert_eq!(file_safe("bottle (L)"), "bottle__L_");
    }
}
