//! Calibrated confidence for the properties model: one temperature per property, folded into
//! the output layer (temperature scaling, Guo et al., "On calibration of modern neural
//! networks", ICML 2017).
//!
//! The daemon publishes, per property, a level and a confidence: the level's output divided by
//! the sum of the property's three ([`crate::properties`]). A network selected on held-out
//! trials is still sure of itself where it should not be: on new grasps of new objects, its
//! answers of 90 % or more were right about 76 % of the time for slipperiness
//! (docs/results.md). Dividing each property's three logits by a temperature `T` (fitted on
//! held-out samples to the published confidence's log-likelihood of the right level) keeps
//! every decision: the sign of each logit (the nine outputs at 0.5), the order of a property's
//! three (its level), every label's ROC AUC. Only how sure the answer says it is changes.
//!
//! The division is folded into the output layer's weights and biases, so the file keeps its
//! layout and every forward (packed, candle, saliency, bench) gives the calibrated outputs.
//! The file records the temperatures (`confidence_temperature`).

use candle_core::Tensor;

use crate::arch::{Output, ParamId, ParamKind};
use crate::model::Model;
use crate::properties::property_answer;
use crate::{ModelError, Result, Task};
use tactile_core::Dataset;

/// Temperatures tried: log-spaced from [`MIN_TEMPERATURE`] to [`MAX_TEMPERATURE`], each 2.5 %
/// above the last.
pub const TEMPERATURE_STEPS: usize = 241;
pub const MIN_TEMPERATURE: f32 = 0.05;
pub const MAX_TEMPERATURE: f32 = 20.0;

/// Mean negative log-likelihood of the right levels, per property, when the nine logits of
/// every sample are divided by `t` and published as the daemon publishes them
/// ([`property_answer`]'s normalised scores).
fn mean_nll(output: Output, logits: &[f32], levels: &[[u8; 3]], t: f32) -> [f64; 3] {
    // A properties model's softmax is per property, never over all nine.
    let output = match output {
        Output::Softmax => Output::GroupSoftmax { group: 3 },
        o => o,
    };
    let mut sum = [0f64; 3];
    let mut v = [0f32; 9];
    for (z, level) in logits.chunks_exact(9).zip(levels) {
        for (x, &l) in v.iter_mut().zip(z) {
            *x = l / t;
        }
        output.apply(&mut v);
        let Some(answer) = property_answer(&v) else {
            continue;
        };
        for (g, s) in sum.iter_mut().enumerate() {
            // A level past high is never the answer.
            let p = match answer.scores[g * 3..g * 3 + 3].get(usize::from(level[g])) {
                Some(&p) => f64::from(p),
                None => 0.0,
            };
            *s -= p.max(1e-12).ln();
        }
    }
    let n = levels.len().min(logits.len() / 9).max(1) as f64;
    sum.map(|s| s / n)
}

/// What fitting found for one property.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub temperature: f32,
    /// Mean negative log-likelihood of the right level before (T = 1) and after.
    pub nll_before: f64,
    pub nll_after: f64,
}

/// Per property, the temperature of [`TEMPERATURE_STEPS`] that gives the published confidence
/// the highest likelihood of the right levels. `logits`: nine per sample; `levels`: each
/// sample's level per property. None without samples.
pub fn fit_temperatures(output: Output, logits: &[f32], levels: &[[u8; 3]]) -> Option<[Fit; 3]> {
    if levels.is_empty() || logits.len() < levels.len() * 9 {
        return None;
    }
    let ratio = (MAX_TEMPERATURE / MIN_TEMPERATURE).ln() / (TEMPERATURE_STEPS - 1) as f32;
    let grid: Vec<f32> = (0..TEMPERATURE_STEPS)
        .map(|k| MIN_TEMPERATURE * (ratio * k as f32).exp())
        .collect();
    let before = mean_nll(output, logits, levels, 1.0);
    let mut fits = before.map(|nll| Fit {
        temperature: 1.0,
        nll_before: nll,
        nll_after: nll,
    });
    for &t in &grid {
        for (fit, nll) in fits.iter_mut().zip(mean_nll(output, logits, levels, t)) {
            if nll < fit.nll_after {
                (fit.temperature, fit.nll_after) = (t, nll);
            }
        }
    }
    Some(fits)
}

/// The logits of `model` for the samples `idx` of `data`, nine (or the model's outputs) per
/// sample, in batches of `batch`.
pub fn logits_of(model: &Model, data: &Dataset, idx: &[usize], batch: usize) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(idx.len() * model.labels().len());
    let mut frames = Vec::new();
    for chunk in idx.chunks(batch.max(1)) {
        frames.clear();
        for &i in chunk {
            frames.extend_from_slice(data.frame(i));
        }
        let x = Tensor::from_slice(&frames, (chunk.len(), data.frame_len), model.device())?;
        out.extend(model.logits(&x)?.flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(out)
}

/// `model` with each property's outputs divided by its temperature in `t`, folded into the
/// output layer; the file records the product with any temperatures it already had.
pub fn with_temperatures(model: &Model, t: [f32; 3]) -> Result<Model> {
    if model.task() != Task::Properties {
        return Err(ModelError::Train {
            reason: format!(
                "confidence temperatures are per property: a {} model has none",
                model.task()
            ),
        });
    }
    if let Some(bad) = t.iter().find(|v| !v.is_finite() || **v <= 0.0) {
        return Err(ModelError::Train {
            reason: format!("a confidence temperature of {bad}: each must be finite and above 0"),
        });
    }
    let mut tensors = model.tensors().clone();
    for (id, per_row) in [
        (ParamId::Out(ParamKind::Weight), true),
        (ParamId::Out(ParamKind::Bias), false),
    ] {
        let name = id.to_string();
        let Some(old) = tensors.get(&name) else {
            return Err(ModelError::Train {
                reason: format!("the model has no tensor {name}"),
            });
        };
        let dims = old.dims().to_vec();
        let mut v = old.flatten_all()?.to_vec1::<f32>()?;
        let row = if per_row {
            dims.get(1).copied().unwrap_or(1)
        } else {
            1
        };
        for (o, chunk) in v.chunks_mut(row).enumerate() {
            let scale = 1.0 / t[(o / 3).min(2)];
            for x in chunk {
                *x *= scale;
            }
        }
        tensors.insert(name, Tensor::from_vec(v, dims.as_slice(), model.device())?);
    }
    let mut info = model.info.clone();
    let before = info.confidence_temperature.unwrap_or([1.0; 3]);
    info.confidence_temperature = Some([before[0] * t[0], before[1] * t[1], before[2] * t[2]]);
    Model::from_tensors(info, model.plan().clone(), tensors, model.device())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A network that says 96 % (sigmoids of 6 and -4) of answers right 70 % of the time: the
    /// fit cools it down and raises the likelihood.
    #[test]
    fn an_overconfident_network_is_cooled() {
        let mut logits = Vec::new();
        let mut levels = Vec::new();
        for i in 0..1000usize {
            let level = (i % 3) as u8;
            let answered = if i % 10 < 7 { level } else { (level + 1) % 3 };
            let mut z = [-4.0f32; 9];
            for g in 0..3 {
                z[g * 3 + usize::from(answered)] = 6.0;
            }
            logits.extend_from_slice(&z);
            levels.push([level; 3]);
        }
        let fits = fit_temperatures(Output::Sigmoid, &logits, &levels).unwrap();
        for f in fits {
            assert!(f.temperature > 1.5, "{f:?}");
            assert!(f.nll_after < f.nll_before, "{f:?}");
        }
        // Softmax heads go through the same published score.
        let fits = fit_temperatures(Output::GroupSoftmax { group: 3 }, &logits, &levels).unwrap();
        assert!(fits[0].temperature > 1.5, "{:?}", fits[0]);
        assert!(fit_temperatures(Output::Sigmoid, &[], &[]).is_none());
    }

    /// A network whose answers are right when it says so is left near 1.
    #[test]
    fn a_calibrated_network_keeps_its_temperature() {
        // Published confidence of the answer: sigmoid(a) / (sigmoid(a) + 2 sigmoid(-b)).
        let mut logits = Vec::new();
        let mut levels = Vec::new();
        let z = [2.0f32, -2.0, -2.0, 2.0, -2.0, -2.0, 2.0, -2.0, -2.0];
        let mut scores = z;
        Output::Sigmoid.apply(&mut scores);
        let p = f64::from(property_answer(&scores).unwrap().scores[0]);
        let n = 1000;
        let right = (p * n as f64).round() as usize;
        for i in 0..n {
            logits.extend_from_slice(&z);
            let level = if i < right { 0 } else { 1 + (i % 2) as u8 };
            levels.push([level; 3]);
        }
        let fits = fit_temperatures(Output::Sigmoid, &logits, &levels).unwrap();
        for f in fits {
            assert!((f.temperature - 1.0).abs() < 0.06, "{f:?}");
        }
    }
}
