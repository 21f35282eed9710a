//! Per-value standardisation of frames with the mean and spread over a set of samples (the
//! training split): `(value - shift) * scale`. The MS-CNN's input layer and the comparison
//! classifiers all fit theirs here; [`StandardiseRule`] says how each computes the spread
//! and treats values that do not vary, so each keeps the numbers it always had.
//!
//! Sums run in `f64`, over the samples in the order given and, within a sample, value by
//! value; the shift is the mean rounded to `f32`, the scale `1 / spread` rounded to `f32`.

use crate::Dataset;

/// How the spread (standard deviation) of a value is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spread {
    /// `sqrt(max(0, mean of squares - square of the mean))`, the sums taken in one pass (the
    /// MS-CNN's input standardisation).
    OnePass,
    /// `sqrt(mean of the squared deviations from the mean)`, from a second pass (the
    /// comparison classifiers').
    Deviations,
}

/// How a standardisation is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StandardiseRule {
    pub spread: Spread,
    /// A value whose spread is not above this does not vary (up to rounding)...
    pub min_spread: f64,
    /// ... and gets this scale.
    pub constant_scale: f32,
    /// The values before this index are left as they are (shift 0, scale 1).
    pub first: usize,
}

impl StandardiseRule {
    /// The MS-CNN's: one pass, values from `first` on, scale 1 below a spread of 1e-6.
    pub fn network(first: usize) -> StandardiseRule {
        StandardiseRule {
            spread: Spread::OnePass,
            min_spread: 1e-6,
            constant_scale: 1.0,
            first,
        }
    }

    /// The comparison classifiers' (`tactile-baselines`): deviations, every value, scale 1
    /// below a spread of 1e-6 (a taxel step is 1/65535).
    pub fn baselines() -> StandardiseRule {
        StandardiseRule {
            spread: Spread::Deviations,
            min_spread: 1e-6,
            constant_scale: 1.0,
            first: 0,
        }
    }

    /// The dataset's measuring-stick classifiers (`tactile_dataset::baseline`): deviations,
    /// every value, scale 0 (the value is dropped) below a spread of 1e-9.
    pub fn measuring_stick() -> StandardiseRule {
        StandardiseRule {
            spread: Spread::Deviations,
            min_spread: 1e-9,
            constant_scale: 0.0,
            first: 0,
        }
    }
}

/// Per-value shift and scale, `frame_len` each.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardisation {
    pub shift: Vec<f32>,
    pub scale: Vec<f32>,
}

impl Standardisation {
    /// Fits `rule` to the samples `idx` of `data`.
    pub fn fit(data: &Dataset, idx: &[usize], rule: &StandardiseRule) -> Standardisation {
        let n = data.frame_len;
        let count = idx.len().max(1) as f64;
        let mut sum = vec![0f64; n];
        let mut second = vec![0f64; n];
        match rule.spread {
            Spread::OnePass => {
                for &i in idx {
                    for (j, &v) in data.frame(i).iter().enumerate() {
                        sum[j] += v as f64;
                        second[j] += v as f64 * v as f64;
                    }
                }
            }
            Spread::Deviations => {
                for &i in idx {
                    for (s, &v) in sum.iter_mut().zip(data.frame(i)) {
                        *s += v as f64;
                    }
                }
                let mean: Vec<f64> = sum.iter().map(|s| s / count).collect();
                for &i in idx {
                    for ((d, &v), m) in second.iter_mut().zip(data.frame(i)).zip(&mean) {
                        *d += (v as f64 - m).powi(2);
                    }
                }
            }
        }
        let mut shift = vec![0f32; n];
        let mut scale = vec![1f32; n];
        for j in rule.first.min(n)..n {
            let mean = sum[j] / count;
            let spread = match rule.spread {
                Spread::OnePass => (second[j] / count - mean * mean).max(0.0).sqrt(),
                Spread::Deviations => (second[j] / count).sqrt(),
            };
            shift[j] = mean as f32;
            scale[j] = if spread > rule.min_spread {
                (1.0 / spread) as f32
            } else {
                rule.constant_scale
            };
        }
        Standardisation { shift, scale }
    }

    /// Sample `i` of `data` standardised, appended to `out`.
    pub fn apply_into(&self, data: &Dataset, i: usize, out: &mut Vec<f32>) {
        out.extend(
            data.frame(i)
                .iter()
                .zip(&self.shift)
                .zip(&self.scale)
                .map(|((v, m), s)| (v - m) * s),
        );
    }

    /// The samples `idx` of `data` standardised, sample-major.
    pub fn apply(&self, data: &Dataset, idx: &[usize]) -> Vec<f32> {
        let mut out = Vec::with_capacity(idx.len() * data.frame_len);
        for &i in idx {
            self.apply_into(data, i, &mut out);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn data(frames: Vec<f32>, frame_len: usize) -> Dataset {
        let n = frames.len() / frame_len;
        Dataset {
            task: crate::Task::Object,
            layout_name: "t".into(),
            layout_hash: "h".into(),
            frame_len,
            frames,
            classes: vec![0; n],
            property_levels: Vec::new(),
            label_names: vec!["a".into()],
            trial: vec![0; n],
            step: vec![0; n],
            trials: vec!["t".into()],
            trial_objects: Vec::new(),
            trial_hands: Vec::new(),
            splits: BTreeMap::new(),
            provenance: crate::Provenance::default(),
        }
    }

    #[test]
    fn rules_shift_scale_and_treat_constant_values_as_told() {
        // Value 0 varies (1, 3: mean 2, spread 1), value 1 is constant, value 2 varies.
        let d = data(vec![1.0, 5.0, 0.0, 3.0, 5.0, 4.0, 100.0, 100.0, 100.0], 3);
        let idx = [0, 1];
        for rule in [StandardiseRule::network(0), StandardiseRule::baselines()] {
            let s = Standardisation::fit(&d, &idx, &rule);
            assert_eq!(s.shift, vec![2.0, 5.0, 2.0]);
            assert_eq!(s.scale, vec![1.0, 1.0, 0.5]);
            assert_eq!(s.apply(&d, &[1]), vec![1.0, 0.0, 1.0]);
        }
        let s = Standardisation::fit(&d, &idx, &StandardiseRule::measuring_stick());
        assert_eq!(s.scale, vec![1.0, 0.0, 0.5]);
        // Values before `first` are left alone.
        let s = Standardisation::fit(&d, &idx, &StandardiseRule::network(2));
        assert_eq!(
            (s.shift, s.scale),
            (vec![0.0, 0.0, 2.0], vec![1.0, 1.0, 0.5])
        );
        // No samples: nothing to fit, the values keep their scale.
        let s = Standardisation::fit(&d, &[], &StandardiseRule::baselines());
        assert_eq!(s.scale, vec![1.0; 3]);
    }
}
