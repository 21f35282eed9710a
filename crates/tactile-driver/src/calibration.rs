//! Per-taxel, per-axis calibration of uSkin's raw counts.
//!
//! Every taxel axis of a uSkin patch reads tens of thousands of counts with no load, and that
//! offset differs from taxel to taxel, from hand to hand, and moves with temperature and
//! mounting. [`Calibration`] estimates it and, in [`CalibrationMode::Tare`], subtracts it:
//!
//! - **Quiet window.** The last [`CalibrationConfig::window_frames`] complete tactile messages
//!   are kept (raw counts, in place). The window is *quiet* when no taxel axis varied by more
//!   than [`CalibrationConfig::quiet_counts`] (max - min) over it: nothing is being pressed,
//!   released or rubbed.
//! - **Tare.** The offset is the window's per-value mean. The first one is taken by itself at
//!   the first quiet window; later ones on request ([`Calibration::request_tare`], the
//!   daemon's `~/tare` service), which is refused while the hand touches something or moves.
//! - **Contact.** Once tared, a frame *touches* when any taxel's z (normal) count rises above
//!   its offset by more than [`CalibrationConfig::contact_counts`]. z counts rise with
//!   pressure, so a taxel whose z falls below its offset by as much says that the tare was
//!   taken under load (the one case a quiet window cannot tell from an idle hand: a still
//!   grasp at start-up); it is counted ([`CalibrationStatus::below_tare`]) and a new tare fixes
//!   it.
//! - **Drift.** With [`CalibrationConfig::drift_time_constant_s`] set, every frame that does not
//!   touch pulls the offset towards the frame by `dt / tau` (a first-order low-pass filter with
//!   time constant tau, in frame-stamp time), following temperature drift between grasps.
//!
//! - **Response.** With a hand's [`TaxelResponse`] set ([`Calibration::set_response`]),
//!   each tared taxel's x, y, z are then multiplied by its 3x3 matrix: the counts a reference
//!   taxel (the file's sensitivity per axis, no crosstalk) would give for the same force. The
//!   matrices come from known loads (`tactile sim-rig`, `tactile fit-response`); a quiet
//!   window cannot measure them. Tare mode only: a raw count holds the baseline, which a
//!   gain must not scale.
//!
//! In [`CalibrationMode::Raw`] (the paper's normalisation, raw / full scale) the same
//! estimate is kept for contact detection, but nothing is subtracted and frames flow before
//! the first tare.
//!
//! Nothing here allocates once built: the window, the offset and the scratch are sized for the
//! layout at construction.

use std::sync::Arc;

use tactile_core::TaxelResponse;
use tactile_layout::Layout;

pub use tactile_core::calibration::{
    CalibrationConfig, CalibrationMode, DEFAULT_CONTACT_COUNTS, DEFAULT_QUIET_COUNTS,
    DEFAULT_WINDOW_FRAMES,
};

/// Why a tare was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TareRefusal {
    #[error(
        "only {have} of the {need} complete tactile messages a tare averages over have arrived"
    )]
    NotEnoughFrames { have: usize, need: usize },
    #[error("the hand is touching: {patch} taxel {taxel} z is {rise:.0} counts above its tare (contact at {limit:.0})")]
    Touching {
        patch: String,
        taxel: usize,
        rise: f32,
        limit: f32,
    },
    #[error("the hand is moving: {patch} taxel {taxel} {axis} varied by {range:.0} counts over the last {frames} messages (quiet below {limit:.0})")]
    Moving {
        patch: String,
        taxel: usize,
        axis: char,
        range: f32,
        frames: usize,
        limit: f32,
    },
}

/// Where the calibration stands, for diagnostics and the tare service.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CalibrationStatus {
    pub config: CalibrationConfig,
    /// Frame stamp of the current tare; `None` before the first.
    pub tare_stamp_ns: Option<u64>,
    /// Tares taken (the first, automatic one included).
    pub tares_taken: u64,
    /// Tare requests refused.
    pub tares_refused: u64,
    /// The newest refusal, as text.
    pub last_refusal: Option<String>,
    /// Whether the newest complete frame touched.
    pub touching: bool,
    /// Frames that touched, since construction.
    pub frames_touching: u64,
    /// Frames with a taxel's z below its tare by more than the contact threshold: the tare was
    /// taken under load.
    pub below_tare: u64,
    /// Of those, the frames since the current tare (a new tare sets it to 0).
    pub below_current_tare: u64,
    /// Frame stamp of the newest complete frame.
    pub last_stamp_ns: Option<u64>,
}

/// The calibration state for one hand. See the module docs.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Hand-map index of each active taxel value, channel-major: x values, then y, then z.
    values: Vec<u32>,
    /// Per value: (patch, taxel within the patch, axis), for refusal messages.
    names: Vec<(u16, u16, u8)>,
    /// Where the z values start in `values`.
    z_start: usize,
    /// `rows` rows of `values.len()` raw counts.
    window: Vec<f32>,
    /// Rows of the window: `window_frames`, at least 2.
    rows: usize,
    window_filled: usize,
    window_next: usize,
    /// The offset, over the whole hand map (zero at padding).
    offset_map: Vec<f32>,
    /// Its `config` is the calibration's settings.
    status: CalibrationStatus,
    /// The hand's taxel response (one matrix per taxel, the layout's order), when one is set.
    response: Option<Arc<TaxelResponse>>,
}

impl Calibration {
    pub fn new(layout: &Layout, config: CalibrationConfig) -> Calibration {
        let plane = layout.plane_len();
        let channels = layout.channels().len();
        let mut values = Vec::new();
        let mut names = Vec::new();
        for c in 0..channels {
            for (p, patch) in layout.patches().iter().enumerate() {
                for (k, &cell) in patch.taxel_cells.iter().enumerate() {
                    values.push((c * plane + cell as usize) as u32);
                    names.push((p as u16, k as u16, c as u8));
                }
            }
        }
        let per_channel = values.len() / channels.max(1);
        let z_start = per_channel * 2.min(channels.saturating_sub(1));
        let window_frames = config.window_frames.max(2);
        Calibration {
            window: vec![0.0; window_frames * values.len()],
            rows: window_frames,
            window_filled: 0,
            window_next: 0,
            offset_map: vec![0.0; layout.map_len()],
            z_start,
            values,
            names,
            status: CalibrationStatus {
                config,
                ..CalibrationStatus::default()
            },
            response: None,
        }
    }

    /// Sets the hand's taxel response (see the module docs); refused, with the reason, outside
    /// tare mode or when it does not hold one matrix per taxel of the layout.
    pub fn set_response(
        &mut self,
        response: Arc<TaxelResponse>,
    ) -> std::result::Result<(), String> {
        if self.config().mode != CalibrationMode::Tare {
            return Err(format!(
                "a taxel response corrects tared counts; the calibration is {} (use tare)",
                self.config().mode
            ));
        }
        response.validate()?;
        response.check_taxels(self.taxels())?;
        self.response = Some(response);
        Ok(())
    }

    /// The hand whose taxel response is applied, if one is.
    pub fn response_hand(&self) -> Option<&str> {
        self.response.as_deref().map(|r| r.hand.as_str())
    }

    /// Taxels of the layout (values per channel).
    fn taxels(&self) -> usize {
        self.values.len() / 3
    }

    pub fn config(&self) -> &CalibrationConfig {
        &self.status.config
    }

    pub fn status(&self) -> &CalibrationStatus {
        &self.status
    }

    pub fn is_tared(&self) -> bool {
        self.status.tare_stamp_ns.is_some()
    }

    /// Turns the drift tracker on (`Some(tau)`) or off at run time.
    pub fn set_drift_time_constant(&mut self, tau_s: Option<f64>) {
        self.status.config.drift_time_constant_s = tau_s;
    }

    /// Sets the offset from a whole hand map of raw counts (padding ignored), as if tared at
    /// `stamp_ns`.
    pub fn set_offset_map(&mut self, map: &[f32], stamp_ns: u64) {
        for &i in &self.values {
            let i = i as usize;
            self.offset_map[i] = map.get(i).copied().unwrap_or(0.0);
        }
        self.tared_at(stamp_ns);
    }

    /// Observes one tactile message's raw counts (`map`: the hand map, raw counts as f32).
    /// `complete`: every patch was present (only complete messages enter the window, touch
    /// or drift the offset). Takes the first tare by itself at the first quiet window.
    pub fn observe(&mut self, stamp_ns: u64, map: &[f32], complete: bool) {
        if !complete {
            return;
        }
        let n = self.values.len();
        let row = self.window_next * n;
        for (w, &i) in self.window[row..row + n].iter_mut().zip(&self.values) {
            *w = map[i as usize];
        }
        self.window_next = (self.window_next + 1) % self.window_rows();
        self.window_filled = (self.window_filled + 1).min(self.window_rows());
        let previous = self.status.last_stamp_ns.replace(stamp_ns);

        if !self.is_tared() {
            if self.window_filled == self.window_rows() && self.quiet_violation().is_none() {
                self.take_tare(stamp_ns);
            }
            self.status.touching = false;
            return;
        }
        let limit = self.config().contact_counts;
        let mut touching = false;
        let mut below = false;
        for &i in &self.values[self.z_start..] {
            let d = map[i as usize] - self.offset_map[i as usize];
            touching |= d > limit;
            below |= d < -limit;
        }
        self.status.touching = touching;
        self.status.frames_touching += u64::from(touching);
        self.status.below_tare += u64::from(below);
        self.status.below_current_tare += u64::from(below);
        if let (Some(tau), false) = (self.config().drift_time_constant_s, touching) {
            let dt_s = previous.map_or(0.0, |p| stamp_ns.saturating_sub(p) as f64 * 1e-9);
            let alpha = (dt_s / tau).min(1.0) as f32;
            if alpha > 0.0 {
                for &i in &self.values {
                    let o = &mut self.offset_map[i as usize];
                    *o += alpha * (map[i as usize] - *o);
                }
            }
        }
    }

    /// Whether a frame should be made yet: in tare mode only once tared.
    pub fn ready(&self) -> bool {
        self.config().mode == CalibrationMode::Raw || self.is_tared()
    }

    /// Subtracts the offset from `map` (raw counts) in tare mode, at the cells of present
    /// patches (`seen[p]`); padding and missing patches stay 0.
    pub fn apply(&self, layout: &Layout, map: &mut [f32], seen: &[bool]) {
        if self.config().mode != CalibrationMode::Tare || !self.is_tared() {
            return;
        }
        if seen.iter().all(|s| *s) {
            for (v, o) in map.iter_mut().zip(&self.offset_map) {
                *v -= o;
            }
        } else {
            let plane = layout.plane_len();
            for (p, patch) in layout.patches().iter().enumerate() {
                if !seen.get(p).copied().unwrap_or(false) {
                    continue;
                }
                for c in 0..layout.channels().len() {
                    for &cell in &patch.taxel_cells {
                        let i = c * plane + cell as usize;
                        map[i] -= self.offset_map[i];
                    }
                }
            }
        }
        if let Some(response) = &self.response {
            let n = self.taxels();
            for (t, m) in response.taxels.iter().enumerate() {
                let patch = usize::from(self.names[t].0);
                if !seen.get(patch).copied().unwrap_or(false) {
                    continue;
                }
                let idx = [
                    self.values[t] as usize,
                    self.values[n + t] as usize,
                    self.values[2 * n + t] as usize,
                ];
                let v = [map[idx[0]], map[idx[1]], map[idx[2]]];
                for (row, &i) in m.iter().zip(&idx) {
                    map[i] = row[0] * v[0] + row[1] * v[1] + row[2] * v[2];
                }
            }
        }
    }

    /// A tare now, from the window of the newest complete messages, unless the hand touches
    /// something (by the current tare) or the window is not quiet.
    pub fn request_tare(&mut self, layout: &Layout) -> std::result::Result<u64, TareRefusal> {
        let result = self.check_tare(layout);
        match &result {
            Ok(stamp) => self.take_tare(*stamp),
            Err(e) => {
                self.status.tares_refused += 1;
                self.status.last_refusal = Some(e.to_string());
            }
        }
        result
    }

    fn check_tare(&self, layout: &Layout) -> std::result::Result<u64, TareRefusal> {
        let need = self.window_rows();
        let stamp = match self.status.last_stamp_ns {
            Some(s) if self.window_filled == need => s,
            _ => {
                return Err(TareRefusal::NotEnoughFrames {
                    have: self.window_filled,
                    need,
                })
            }
        };
        if self.is_tared() {
            // The newest row of the window is the newest frame.
            let n = self.values.len();
            let newest = (self.window_next + need - 1) % need;
            let row = &self.window[newest * n..(newest + 1) * n];
            let worst = (self.z_start..n)
                .map(|k| (k, row[k] - self.offset_map[self.values[k] as usize]))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, rise)) = worst {
                if rise > self.config().contact_counts {
                    let (patch, taxel, _) = self.name_of(layout, k);
                    return Err(TareRefusal::Touching {
                        patch,
                        taxel,
                        rise,
                        limit: self.config().contact_counts,
                    });
                }
            }
        }
        if let Some((k, range)) = self.quiet_violation() {
            let (patch, taxel, axis) = self.name_of(layout, k);
            return Err(TareRefusal::Moving {
                patch,
                taxel,
                axis,
                range,
                frames: need,
                limit: self.config().quiet_counts,
            });
        }
        Ok(stamp)
    }

    fn window_rows(&self) -> usize {
        self.rows
    }

    /// The value that varies most over the window, when it varies more than quiet allows.
    fn quiet_violation(&self) -> Option<(usize, f32)> {
        let n = self.values.len();
        let rows = self.window_rows();
        let mut worst: Option<(usize, f32)> = None;
        for k in 0..n {
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for r in 0..rows {
                let v = self.window[r * n + k];
                lo = lo.min(v);
                hi = hi.max(v);
            }
            let range = hi - lo;
            if range > self.config().quiet_counts && worst.is_none_or(|(_, w)| range > w) {
                worst = Some((k, range));
            }
        }
        worst
    }

    fn take_tare(&mut self, stamp_ns: u64) {
        let n = self.values.len();
        let rows = self.window_rows();
        for (k, &i) in self.values.iter().enumerate() {
            let sum: f32 = (0..rows).map(|r| self.window[r * n + k]).sum();
            self.offset_map[i as usize] = sum / rows as f32;
        }
        self.tared_at(stamp_ns);
    }

    fn tared_at(&mut self, stamp_ns: u64) {
        self.status.tare_stamp_ns = Some(stamp_ns);
        self.status.tares_taken += 1;
        self.status.below_current_tare = 0;
        self.status.touching = false;
    }

    fn name_of(&self, layout: &Layout, k: usize) -> (String, usize, char) {
        let (p, taxel, axis) = self.names[k];
        let patch = layout
            .patches()
            .get(p as usize)
            .map_or_else(|| format!("patch {p}"), |p| p.name.clone());
        let axis = ['x', 'y', 'z'].get(axis as usize).copied().unwrap_or('?');
        (patch, taxel as usize, axis)
    }
}
