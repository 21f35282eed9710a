//! uSkin's raw counts: a per-taxel baseline in the tens of thousands, uncalibrated and unequal
//! sensitivity per taxel and axis, crosstalk between axes, a soft saturation of the magnetic
//! response, drift, noise, and the 16-bit range.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One taxel's fixed characteristics (the same physical hand across all trials).
#[derive(Debug, Clone, Copy)]
pub struct TaxelSensor {
    pub baseline: [f32; 3],
    /// counts per newton, per measured axis.
    pub sensitivity: [f32; 3],
    /// Row a: how much of force axis b reaches measured axis a.
    pub crosstalk: [[f32; 3]; 3],
}

/// Force per taxel (N) at which the response has fallen to half its linear value.
const SATURATION_N: f32 = 3.5;
pub const NOISE_COUNTS: f32 = 10.0;

impl TaxelSensor {
    pub fn random(rng: &mut ChaCha8Rng) -> TaxelSensor {
        let mut crosstalk = [[0.0; 3]; 3];
        for (a, row) in crosstalk.iter_mut().enumerate() {
            for (b, c) in row.iter_mut().enumerate() {
                *c = if a == b {
                    1.0
                } else if b == 2 {
                    gauss(rng, 0.12)
                } else {
                    gauss(rng, 0.06)
                };
            }
        }
        TaxelSensor {
            baseline: [
                rng.random_range(27_000.0..37_000.0),
                rng.random_range(27_000.0..37_000.0),
                rng.random_range(18_000.0..40_000.0),
            ],
            sensitivity: [
                8_000.0 * gauss(rng, 0.3).exp(),
                8_000.0 * gauss(rng, 0.3).exp(),
                16_000.0 * gauss(rng, 0.25).exp(),
            ],
            crosstalk,
        }
    }

    /// Raw counts for force `f` (N; x, y shear and z normal in the taxel's frame), on top of
    /// `offset` (drift, counts), plus `noise` (counts).
    pub fn counts(&self, f: [f32; 3], offset: [f32; 3], noise: [f32; 3]) -> [u16; 3] {
        let mut out = [0u16; 3];
        for a in 0..3 {
            let mixed: f32 = (0..3).map(|b| self.crosstalk[a][b] * f[b]).sum();
            let response = mixed / (1.0 + mixed.abs() / SATURATION_N);
            let v = self.baseline[a] + offset[a] + self.sensitivity[a] * response + noise[a];
            out[a] = v.round().clamp(0.0, 65_535.0) as u16;
        }
        out
    }
}

/// Gaussian noise source.
pub fn gauss(rng: &mut ChaCha8Rng, sigma: f32) -> f32 {
    // Box-Muller on two uniforms: deterministic and cheap.
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random::<f32>();
    sigma * (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}
