//! One answer per object property from the properties model's nine outputs.
//!
//! The model has nine independent sigmoids (`heaviness_low` ... `slipperiness_high`), so it
//! can say "slipperiness low 73 %, high 99.9 %" at once. For each property (heaviness,
//! softness, slipperiness) the daemon publishes one level and a confidence:
//!
//! - level = the argmax of the property's three outputs (the lower level on a tie);
//! - confidence = that output divided by the sum of the three, so that the three normalised
//!   scores of a property sum to 1 (`/tactile/properties` carries those scores).
//!
//! Outputs that are NaN or not above 0 count as 0 (a sigmoid is never below 0); when all
//! three of a property are 0 its scores are 1/3 each and the level is `low`.
//! [`property_answer`] is the one place this is computed (node, demo, view).

pub use tactile_core::{PROPERTY_GROUPS, PROPERTY_LEVELS};

/// The answer for one frame (or a trial's mean).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PropertyAnswer {
    /// The nine outputs normalised within each property, in the contract order: the three of
    /// a property sum to 1.
    pub scores: [f32; 9],
    /// Per property ([`PROPERTY_GROUPS`] order), the index of its level in
    /// [`PROPERTY_LEVELS`].
    pub levels: [usize; 3],
    /// Per property, the normalised score of its level.
    pub confidences: [f32; 3],
}

impl PropertyAnswer {
    /// The level's name of property `g` (`low`, `medium`, `high`).
    pub fn level_name(&self, g: usize) -> &'static str {
        PROPERTY_LEVELS[self.levels[g].min(2)]
    }

    /// `heaviness medium 81 %` for property `g`.
    pub fn describe(&self, g: usize) -> String {
        format!(
            "{} {} {:.0} %",
            PROPERTY_GROUPS[g],
            self.level_name(g),
            100.0 * self.confidences[g]
        )
    }

    /// The three properties, `heaviness medium 81 %  softness ...`.
    pub fn describe_all(&self) -> String {
        (0..3)
            .map(|g| self.describe(g))
            .collect::<Vec<_>>()
            .join("  ")
    }
}

/// The level and confidence of each property from the nine outputs `p` in the contract
/// order; `None` unless there are exactly nine. Pure, allocates nothing.
pub fn property_answer(p: &[f32]) -> Option<PropertyAnswer> {
    let p: &[f32; 9] = p.try_into().ok()?;
    let mut a = PropertyAnswer::default();
    for g in 0..3 {
        let v = |k: usize| -> f64 {
            let x = p[g * 3 + k];
            if x > 0.0 {
                // +inf counts as the largest finite value: the sum stays finite.
                f64::from(x.min(f32::MAX))
            } else {
                // Zero, negative and NaN.
                0.0
            }
        };
        let vals = [v(0), v(1), v(2)];
        let sum: f64 = vals.iter().sum();
        let mut best = 0;
        for k in 0..3 {
            a.scores[g * 3 + k] = if sum > 0.0 {
                (vals[k] / sum) as f32
            } else {
                1.0 / 3.0
            };
            if vals[k] > vals[best] {
                best = k;
            }
        }
        a.levels[g] = best;
        a.confidences[g] = a.scores[g * 3 + best];
    }
    Some(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sums_to_one(a: &PropertyAnswer) {
        for g in 0..3 {
            let s: f32 = a.scores[g * 3..g * 3 + 3].iter().sum();
            assert!((s - 1.0).abs() < 1e-6, "property {g}: {s}");
        }
    }

    #[test]
    fn level_is_the_argmax_and_confidence_its_share() {
        // The brief's example: slipperiness low 0.73, high 0.999 at once.
        let p = [0.1, 0.8, 0.1, 0.9, 0.05, 0.05, 0.73, 0.02, 0.999];
        let a = property_answer(&p).unwrap();
        assert_eq!(a.levels, [1, 0, 2]);
        assert!((a.confidences[0] - 0.8).abs() < 1e-6);
        assert!((a.confidences[1] - 0.9).abs() < 1e-6);
        assert!((a.confidences[2] - 0.999 / (0.73 + 0.02 + 0.999)).abs() < 1e-6);
        assert!((a.scores[6] - 0.73 / 1.749).abs() < 1e-6);
        sums_to_one(&a);
        assert_eq!(a.level_name(0), "medium");
        assert_eq!(a.describe(0), "heaviness medium 80 %");
        assert_eq!(
            a.describe_all(),
            "heaviness medium 80 %  softness low 90 %  slipperiness high 57 %"
        );
        // The top normalised score of each property is its level.
        for g in 0..3 {
            let s = &a.scores[g * 3..g * 3 + 3];
            assert!(s.iter().all(|&x| x <= s[a.levels[g]]));
        }
    }

    #[test]
    fn ties_go_to_the_lower_level() {
        let a = property_answer(&[0.5, 0.5, 0.1, 0.2, 0.7, 0.7, 0.4, 0.4, 0.4]).unwrap();
        assert_eq!(a.levels, [0, 1, 0]);
        assert!((a.confidences[0] - 0.5 / 1.1).abs() < 1e-6);
        assert!((a.confidences[2] - 1.0 / 3.0).abs() < 1e-6);
        sums_to_one(&a);
    }

    #[test]
    fn all_zero_gives_a_third_each_and_low() {
        let a = property_answer(&[0.0; 9]).unwrap();
        assert_eq!(a.levels, [0, 0, 0]);
        assert_eq!(a.confidences, [1.0 / 3.0; 3]);
        assert_eq!(a.scores, [1.0 / 3.0; 9]);
        sums_to_one(&a);
    }

    #[test]
    fn nan_negative_and_infinite_outputs() {
        let p = [
            f32::NAN,
            0.2,
            0.0,
            -1.0,
            f32::NAN,
            -0.0,
            f32::INFINITY,
            0.5,
            f32::INFINITY,
        ];
        let a = property_answer(&p).unwrap();
        assert_eq!(a.levels, [1, 0, 0]);
        assert_eq!(a.confidences[0], 1.0);
        assert_eq!(a.scores[..3], [0.0, 1.0, 0.0]);
        assert_eq!(a.scores[3..6], [1.0 / 3.0; 3]);
        // Two infinities share; the finite 0.5 is nothing beside them.
        assert!((a.scores[6] - 0.5).abs() < 1e-6 && (a.scores[8] - 0.5).abs() < 1e-6);
        assert!(a.scores.iter().all(|s| s.is_finite()));
        sums_to_one(&a);
    }

    #[test]
    fn only_nine_values() {
        assert!(property_answer(&[]).is_none());
        assert!(property_answer(&[0.5; 8]).is_none());
        assert!(property_answer(&[0.5; 10]).is_none());
    }
}
