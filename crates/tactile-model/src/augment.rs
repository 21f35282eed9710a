//! Training-time augmentation by virtual hands: each training sample is seen through one of a
//! pool of drawn taxel sensitivities and crosstalks, as if a different physical hand had
//! measured it.
//!
//! A tared frame still holds its hand's per-taxel, per-axis sensitivity and the crosstalk of
//! the normal force into the shear axes, which idle frames cannot measure (docs/layout.md).
//! A model trained on a few hands learns their particular sensitivities; drawing new ones at
//! every step asks it for features that hold on any hand. Per map cell, with `g` log-normal
//! around 1 (`gain_sigma`) and `c` normal around 0 (`crosstalk_sigma`), in the frame's own
//! normalised units:
//!
//! ```text
//! x' = g_x (x + c_x z)    y' = g_y (y + c_y z)    z' = g_z z
//! ```
//!
//! The joints are left as they are, and so is every held-out sample: the held-out loss that
//! selects the epoch is measured on frames as recorded.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// How many virtual hands a training run draws: each sample picks one at random.
pub const VIRTUAL_HANDS: usize = 256;

/// The spread of the virtual hands; both zero (the default) is no augmentation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Augment {
    /// Standard deviation of the log of each taxel axis's sensitivity factor.
    pub gain_sigma: f32,
    /// Standard deviation of the share of a taxel's normal value added to each shear axis.
    pub crosstalk_sigma: f32,
}

impl Augment {
    pub fn is_off(&self) -> bool {
        self.gain_sigma == 0.0 && self.crosstalk_sigma == 0.0
    }

    /// Why these settings cannot be used, if they cannot.
    pub fn problem(&self) -> Option<String> {
        for (name, v) in [
            ("gain sigma", self.gain_sigma),
            ("crosstalk sigma", self.crosstalk_sigma),
        ] {
            if !v.is_finite() || !(0.0..=1.0).contains(&v) {
                return Some(format!("augmentation {name} is {v}; it must lie in 0..=1"));
            }
        }
        None
    }
}

/// The drawn virtual hands of one training run, and the draw of which one sees each sample.
pub(crate) struct VirtualHands {
    /// Per hand, per map cell: gains x, y, z and crosstalks x, y.
    hands: Vec<Vec<[f32; 5]>>,
    map_len: usize,
    frame_len: usize,
    rng: ChaCha8Rng,
}

impl VirtualHands {
    /// `map_len` values of each `frame_len`-value frame are the hand map (cells of x, y, z).
    /// None when `augment` is off.
    pub(crate) fn new(
        augment: Augment,
        map_len: usize,
        frame_len: usize,
        seed: u64,
    ) -> Option<VirtualHands> {
        if augment.is_off() || augment.problem().is_some() {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_a06a_e17e_d5a1);
        let gain = Normal::new(0.0f32, augment.gain_sigma).ok()?;
        let cross = Normal::new(0.0f32, augment.crosstalk_sigma).ok()?;
        let cells = map_len.min(frame_len) / 3;
        let hands = (0..VIRTUAL_HANDS)
            .map(|_| {
                (0..cells)
                    .map(|_| {
                        [
                            gain.sample(&mut rng).exp(),
                            gain.sample(&mut rng).exp(),
                            gain.sample(&mut rng).exp(),
                            cross.sample(&mut rng),
                            cross.sample(&mut rng),
                        ]
                    })
                    .collect()
            })
            .collect();
        Some(VirtualHands {
            hands,
            map_len: cells * 3,
            frame_len,
            rng,
        })
    }

    /// Sees every frame of `frames` (whole frames of `frame_len` values) through a hand drawn
    /// from the pool.
    pub(crate) fn apply(&mut self, frames: &mut [f32]) {
        for frame in frames.chunks_exact_mut(self.frame_len) {
            let hand = &self.hands[self.rng.random_range(0..self.hands.len())];
            let map = &mut frame[..self.map_len];
            for (v, [gx, gy, gz, cx, cy]) in map.chunks_exact_mut(3).zip(hand) {
                let z = v[2];
                v[0] = gx * (v[0] + cx * z);
                v[1] = gy * (v[1] + cy * z);
                v[2] = gz * z;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_draws_no_hands() {
        assert!(VirtualHands::new(Augment::default(), 6, 8, 1).is_none());
    }

    #[test]
    fn a_virtual_hand_scales_the_map_and_leaves_the_joints() {
        let augment = Augment {
            gain_sigma: 0.3,
            crosstalk_sigma: 0.0,
        };
        let mut hands = VirtualHands::new(augment, 6, 8, 1).unwrap();
        let frame = [1.0f32, 2.0, 3.0, -1.0, 0.5, 2.0, 0.7, -0.2];
        let mut seen = frame.repeat(50);
        hands.apply(&mut seen);
        let mut differ = 0;
        for f in seen.chunks_exact(8) {
            // Joints as recorded.
            assert_eq!(&f[6..], &frame[6..]);
            for (a, b) in f[..6].iter().zip(&frame[..6]) {
                // The same sign, a factor within a wide log-normal band.
                let ratio = a / b;
                assert!(ratio > 0.2 && ratio < 5.0, "{a} from {b}");
                differ += usize::from((ratio - 1.0).abs() > 1e-3);
            }
        }
        assert!(differ > 250, "{differ} of 300 values changed");
    }

    #[test]
    fn crosstalk_moves_normal_into_shear_only() {
        let augment = Augment {
            gain_sigma: 0.0,
            crosstalk_sigma: 0.1,
        };
        let mut hands = VirtualHands::new(augment, 3, 3, 7).unwrap();
        // No shear: what shear appears is the normal's crosstalk; the normal is untouched.
        let mut seen = [0.0f32, 0.0, 1.0].repeat(100);
        hands.apply(&mut seen);
        let mut spread = 0.0;
        for v in seen.chunks_exact(3) {
            assert_eq!(v[2], 1.0);
            spread += v[0] * v[0] + v[1] * v[1];
        }
        let rms = (spread / 200.0).sqrt();
        assert!(rms > 0.05 && rms < 0.2, "crosstalk rms {rms}");
    }

    #[test]
    fn the_same_seed_draws_the_same_hands() {
        let augment = Augment {
            gain_sigma: 0.3,
            crosstalk_sigma: 0.05,
        };
        let frame = [0.4f32, -0.3, 0.9, 0.1];
        let run = |seed| {
            let mut h = VirtualHands::new(augment, 3, 4, seed).unwrap();
            let mut f = frame.repeat(10);
            h.apply(&mut f);
            f
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn out_of_range_settings_are_named() {
        let bad = Augment {
            gain_sigma: -0.1,
            crosstalk_sigma: 0.0,
        };
        let msg = bad.problem().unwrap();
        assert!(msg.contains("gain sigma") && msg.contains("-0.1"), "{msg}");
        assert!(Augment::default().problem().is_none());
    }
}
