//! Fitting a hand's taxel response ([`TaxelResponse`]) from a recording of known loads.
//!
//! The recording alternates rest and loads (each step a time range and the force on every
//! taxel, in newtons, in the taxel's frame). Per step, each taxel axis's raw counts are
//! averaged over the step's middle ([`SETTLE_NS`] after its start to [`TAIL_NS`] before its
//! end); a load's tared response is its mean less the mean of the rest steps on either side of
//! it (their mean: the offset drifts with temperature during the recording). Per taxel, the
//! least-squares 3x3 matrix `M` with `response = M force` over the loads is its sensitivity
//! and crosstalk; the correction is `diag(reference) M^-1`, which makes its counts those of a
//! reference taxel.

// 3x3 matrix arithmetic reads as its formulas with indices.
#![allow(clippy::needless_range_loop)]

use tactile_core::TaxelResponse;
use tactile_layout::Layout;

/// A step's first 0.3 s are not averaged (the load settles).
pub const SETTLE_NS: u64 = 300_000_000;
/// Nor its last 0.1 s.
pub const TAIL_NS: u64 = 100_000_000;

/// One step of a known-load recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownLoad {
    pub start_ns: u64,
    pub end_ns: u64,
    /// N on every taxel (x, y shear, z normal); zero: rest.
    pub force: [f32; 3],
}

/// Why a taxel response cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("the loads give no rest step before load step {step}: a load's response is taken against the rest around it")]
    NoRestBefore { step: usize },
    #[error("step {step} ({start_ns}-{end_ns} ns) holds no frame in its middle")]
    EmptyStep {
        step: usize,
        start_ns: u64,
        end_ns: u64,
    },
    #[error(
        "the loads do not span x, y and z (three independent forces are needed; {loads} load steps given)"
    )]
    Degenerate { loads: usize },
    #[error("{patch} taxel {taxel} does not respond to the loads (its response matrix is singular: {reason})")]
    DeadTaxel {
        patch: String,
        taxel: usize,
        reason: String,
    },
}

/// Accumulates a recording's frames per step; [`ResponseFit::finish`] fits.
#[derive(Debug, Clone)]
pub struct ResponseFit {
    loads: Vec<KnownLoad>,
    /// Per taxel (the layout's order), its x, y, z map indices.
    cells: Vec<[usize; 3]>,
    names: Vec<(String, usize)>,
    /// Per step: frames averaged, and the sums per taxel axis.
    frames: Vec<u64>,
    sums: Vec<Vec<[f64; 3]>>,
}

/// What a fit measured, for the file's `fit` and for people.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitSummary {
    pub taxels: usize,
    pub load_steps: usize,
    pub frames_averaged: u64,
    /// Per axis, the median and the 5th and 95th percentile of the taxels' sensitivities
    /// (the diagonal of `M`) relative to the reference.
    pub relative_sensitivity: [[f64; 3]; 3],
    /// The largest crosstalk found (off-diagonal of `M`, relative to its row's diagonal).
    pub largest_crosstalk: f64,
    /// RMS of the fit's residual over the loads, relative to the RMS response.
    pub residual_relative: f64,
}

impl ResponseFit {
    /// A fit for `layout` over `loads` (a 3-channel layout; the driver checks it).
    pub fn new(layout: &Layout, loads: Vec<KnownLoad>) -> ResponseFit {
        let mut cells = Vec::new();
        let mut names = Vec::new();
        for (p, patch) in layout.patches().iter().enumerate() {
            for k in 0..patch.taxel_cells.len() {
                cells.push([0, 1, 2].map(|a| layout.taxel_index(p, k, a)));
                names.push((patch.name.clone(), k));
            }
        }
        let n = cells.len();
        ResponseFit {
            frames: vec![0; loads.len()],
            sums: vec![vec![[0.0; 3]; n]; loads.len()],
            loads,
            cells,
            names,
        }
    }

    /// Adds one complete frame's raw counts (the hand map) stamped `stamp_ns`.
    pub fn add(&mut self, stamp_ns: u64, raw_map: &[f32]) {
        let Some(step) = self.loads.iter().position(|l| {
            stamp_ns >= l.start_ns.saturating_add(SETTLE_NS)
                && stamp_ns.saturating_add(TAIL_NS) < l.end_ns
        }) else {
            return;
        };
        self.frames[step] += 1;
        for (sum, idx) in self.sums[step].iter_mut().zip(&self.cells) {
            for a in 0..3 {
                sum[a] += f64::from(raw_map.get(idx[a]).copied().unwrap_or(0.0));
            }
        }
    }

    /// The taxel response, with what was measured.
    pub fn finish(
        &self,
        hand: &str,
        reference: [f32; 3],
    ) -> Result<(TaxelResponse, FitSummary), FitError> {
        for (step, (l, &f)) in self.loads.iter().zip(&self.frames).enumerate() {
            if f == 0 {
                return Err(FitError::EmptyStep {
                    step,
                    start_ns: l.start_ns,
                    end_ns: l.end_ns,
                });
            }
        }
        let is_rest = |l: &KnownLoad| l.force == [0.0; 3];
        let mean = |step: usize, t: usize| -> [f64; 3] {
            let n = self.frames[step] as f64;
            let s = self.sums[step][t];
            [s[0] / n, s[1] / n, s[2] / n]
        };
        // Each load step with the rest steps just before and (when there is one) after it.
        let mut load_steps = Vec::new();
        for (i, l) in self.loads.iter().enumerate() {
            if is_rest(l) {
                continue;
            }
            let before = (0..i).rev().find(|&j| is_rest(&self.loads[j]));
            let after = (i + 1..self.loads.len()).find(|&j| is_rest(&self.loads[j]));
            let Some(before) = before else {
                return Err(FitError::NoRestBefore { step: i });
            };
            load_steps.push((i, before, after));
        }
        // F F^T over the loads.
        let mut fft = [[0.0f64; 3]; 3];
        for &(i, _, _) in &load_steps {
            let f = self.loads[i].force.map(f64::from);
            for a in 0..3 {
                for b in 0..3 {
                    fft[a][b] += f[a] * f[b];
                }
            }
        }
        let Some(fft_inv) = invert(&fft) else {
            return Err(FitError::Degenerate {
                loads: load_steps.len(),
            });
        };
        let mut taxels = Vec::with_capacity(self.cells.len());
        let mut sens: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        let mut largest_crosstalk = 0.0f64;
        let (mut res2, mut resp2) = (0.0f64, 0.0f64);
        for t in 0..self.cells.len() {
            // Y F^T, with Y each load's tared response.
            let mut yft = [[0.0f64; 3]; 3];
            let mut responses = Vec::with_capacity(load_steps.len());
            for &(i, before, after) in &load_steps {
                let m = mean(i, t);
                let r0 = mean(before, t);
                let r1 = after.map_or(r0, |j| mean(j, t));
                let y = [
                    m[0] - 0.5 * (r0[0] + r1[0]),
                    m[1] - 0.5 * (r0[1] + r1[1]),
                    m[2] - 0.5 * (r0[2] + r1[2]),
                ];
                let f = self.loads[i].force.map(f64::from);
                for a in 0..3 {
                    for b in 0..3 {
                        yft[a][b] += y[a] * f[b];
                    }
                }
                responses.push((y, f));
            }
            let m = mul(&yft, &fft_inv);
            for (y, f) in &responses {
                for a in 0..3 {
                    let fit: f64 = (0..3).map(|b| m[a][b] * f[b]).sum();
                    res2 += (y[a] - fit).powi(2);
                    resp2 += y[a].powi(2);
                }
            }
            let (patch, taxel) = &self.names[t];
            let dead = |reason: String| FitError::DeadTaxel {
                patch: patch.clone(),
                taxel: *taxel,
                reason,
            };
            for a in 0..3 {
                if m[a][a].is_nan() || m[a][a] <= 0.0 {
                    return Err(dead(format!(
                        "axis {} gives {:.1} counts per newton",
                        ['x', 'y', 'z'][a],
                        m[a][a]
                    )));
                }
                sens[a].push(m[a][a] / f64::from(reference[a]));
                for b in 0..3 {
                    if a != b {
                        largest_crosstalk = largest_crosstalk.max((m[a][b] / m[a][a]).abs());
                    }
                }
            }
            let Some(inv) = invert(&m) else {
                return Err(dead("determinant 0".into()));
            };
            let mut corr = [[0.0f32; 3]; 3];
            for a in 0..3 {
                for b in 0..3 {
                    corr[a][b] = (f64::from(reference[a]) * inv[a][b]) as f32;
                }
            }
            if let Some(v) = corr
                .iter()
                .flatten()
                .find(|v| !v.is_finite() || v.abs() > tactile_core::response::MAX_ENTRY)
            {
                return Err(dead(format!("its correction would hold {v}")));
            }
            taxels.push(corr);
        }
        let pct = |v: &mut Vec<f64>| -> [f64; 3] {
            if v.is_empty() {
                return [0.0; 3];
            }
            v.sort_by(|a, b| a.total_cmp(b));
            let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
            [at(0.5), at(0.05), at(0.95)]
        };
        let [mut sx, mut sy, mut sz] = sens;
        let summary = FitSummary {
            taxels: self.cells.len(),
            load_steps: load_steps.len(),
            frames_averaged: self.frames.iter().sum(),
            relative_sensitivity: [pct(&mut sx), pct(&mut sy), pct(&mut sz)],
            largest_crosstalk,
            residual_relative: (res2 / resp2.max(f64::MIN_POSITIVE)).sqrt(),
        };
        let response = TaxelResponse {
            format: tactile_core::response::FORMAT.to_string(),
            hand: hand.to_string(),
            reference_counts_per_newton: reference,
            taxels,
            fit: serde_json::json!({
                "method": "least squares over known loads, tared against the rest around each",
                "loads": self.loads.iter().map(|l| l.force).collect::<Vec<_>>(),
                "summary": summary,
            }),
        };
        Ok((response, summary))
    }
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// The inverse of a 3x3 matrix, `None` when it is singular (relative to its size).
pub fn invert(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    let scale = m.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    if !det.is_finite() || det.abs() <= 1e-9 * scale.powi(3) {
        return None;
    }
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            // The adjugate is the transposed cofactor matrix.
            out[j][i] = c(i, j) / det;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_of_a_known_matrix() {
        let m = [[2.0, 0.1, -0.3], [0.05, 1.5, 0.2], [0.12, -0.06, 3.0]];
        let inv = invert(&m).unwrap();
        let p = mul(&m, &inv);
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((p[i][j] - want).abs() < 1e-12, "{p:?}");
            }
        }
        assert!(invert(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]]).is_none());
    }
}
