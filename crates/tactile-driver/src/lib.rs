//! The sans-IO hand driver: raw CDR messages in, hand frames out.
//!
//! [`Driver`] takes the bytes of `xela_server_ros2/msg/SensStream` (uSkin) and
//! `sensor_msgs/msg/JointState` (Allegro) messages together with the time each was received
//! (live) or logged (bag), and makes one [`HandFrame`] per tactile message, paired with the
//! newest joint state that is no older than [`DriverConfig::max_joint_age_ns`]. It reads no
//! clock, no socket and no file: the live node, the bag tools, the fuzzers and the tests all
//! feed it the same way.
//!
//! A bad message is refused with a typed [`DriverError`] naming it and the reason, counted in
//! [`DriverStats`], and leaves the driver as it was: it never poisons later frames.
//!
//! What a frame does when a patch is missing is [`MissingPatchPolicy`]: by default the frame
//! is dropped and counted (`missing_patches`), because a patch of zeros looks to the network
//! like a patch pressed with a force far below its baseline; `ZeroFill` makes the frame anyway
//! and lists the missing patches in [`HandFrame::missing_patches`].

pub mod calibration;
mod error;
mod health;
pub mod response;
mod stats;
pub mod wire;

use std::collections::HashMap;
use std::sync::Arc;

use tactile_layout::{Layout, Preset};
use tactile_msgs::cdr::Limits;

use wire::{JointStateView, SensStreamView};

pub use calibration::{
    Calibration, CalibrationConfig, CalibrationMode, CalibrationStatus, TareRefusal,
};
pub use error::{DriverError, Input, Reason, Result};
pub use health::{DeadPatch, Health, HealthConfig, Stamp, DEFAULT_DEAD_AFTER_FRAMES};
pub use stats::DriverStats;

/// Joint states older than this (relative to the tactile message) are not paired.
pub const DEFAULT_MAX_JOINT_AGE_NS: u64 = 50_000_000;

/// What to do with a tactile message that lacks one or more patches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MissingPatchPolicy {
    /// Drop the frame and count it (`missing_patches`).
    #[default]
    Drop,
    /// Make the frame with the missing patches at 0.0, listed in the frame.
    ZeroFill,
}

/// What to do with joint names a JointState carries that the preset does not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UnknownJointPolicy {
    /// Refuse the message (`joint_unknown_name`): the hand is not the one configured.
    #[default]
    Reject,
    /// Ignore the extra joints (a joint_states topic shared with an arm, say).
    Ignore,
}

#[derive(Debug, Clone)]
pub struct DriverConfig {
    pub max_joint_age_ns: u64,
    pub missing_patch: MissingPatchPolicy,
    pub unknown_joints: UnknownJointPolicy,
    /// Bounds on lengths read from the wire.
    pub limits: Limits,
    /// When a frozen or all-zero patch counts as dead.
    pub health: HealthConfig,
    /// What is subtracted from the raw counts (default: nothing, the layout's contract).
    pub calibration: CalibrationConfig,
    /// The hand's taxel response, applied after the tare (tare mode only; see
    /// [`Calibration`]). `None`: tared counts as they are.
    pub response: Option<Arc<tactile_core::TaxelResponse>>,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            max_joint_age_ns: DEFAULT_MAX_JOINT_AGE_NS,
            missing_patch: MissingPatchPolicy::default(),
            unknown_joints: UnknownJointPolicy::default(),
            limits: Limits::default(),
            health: HealthConfig::default(),
            calibration: CalibrationConfig::default(),
            response: None,
        }
    }
}

/// One hand frame: the layout's values (880 for the default layout), normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct HandFrame {
    /// Receive time (live) or log time (bag) of the tactile message, in nanoseconds.
    pub stamp_ns: u64,
    pub data: Vec<f32>,
    /// Patches (indices into [`Layout::patches`]) that were absent and are zero; empty unless
    /// [`MissingPatchPolicy::ZeroFill`].
    pub missing_patches: Vec<usize>,
    /// Whether the hand touches something: a taxel's z above its tare by more than the
    /// calibration's contact threshold (false before the first tare; see [`Calibration`]).
    pub touching: bool,
}

impl HandFrame {
    /// A frame of zeros sized for `layout`.
    pub fn zeros(layout: &Layout) -> HandFrame {
        HandFrame {
            stamp_ns: 0,
            data: vec![0.0; layout.len()],
            missing_patches: Vec::new(),
            touching: false,
        }
    }
}

/// The newest accepted joint state, normalised.
#[derive(Debug, Clone)]
struct JointSample {
    stamp_ns: u64,
    values: Vec<f32>,
}

/// Turns tactile and joint messages into hand frames. See the crate docs.
#[derive(Debug)]
pub struct Driver {
    layout: Arc<Layout>,
    config: DriverConfig,
    /// Joint name -> canonical slot.
    joint_slots: HashMap<String, usize>,
    joint_names: Vec<String>,
    joint: Option<JointSample>,
    /// The per-taxel-axis offset, contact detection and drift tracking.
    calibration: Calibration,
    stats: DriverStats,
    health: Health,
    /// Scratch: which patches the current message filled.
    seen: Vec<bool>,
    /// Scratch: which joint slots the current message filled.
    joint_seen: Vec<bool>,
    joint_scratch: Vec<f32>,
    /// The current messages, walked into buffers kept between messages.
    tactile_view: SensStreamView,
    joint_view: JointStateView,
    /// Per name position in the JointStates seen so far, its slot (`usize::MAX`: none), so
    /// names in the same order as last time are matched without hashing.
    joint_order: Vec<usize>,
}

impl Driver {
    /// A driver for `layout` with the joint names of `preset` (one of the layout's presets).
    pub fn new(layout: Arc<Layout>, preset: &Preset, config: DriverConfig) -> Result<Driver> {
        if layout.channels().len() != 3 {
            return Err(DriverError::UnsupportedLayout {
                layout: layout.name().to_string(),
                channels: layout.channels().len(),
            });
        }
        let joint_slots = preset
            .joint_names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i))
            .collect();
        let patches = layout.patches().len();
        let joints = layout.joints().len();
        let health = Health::new(patches, config.health);
        config
            .calibration
            .validate()
            .map_err(|reason| DriverError::Calibration { reason })?;
        let mut calibration = Calibration::new(&layout, config.calibration);
        if let Some(r) = &config.response {
            calibration
                .set_response(r.clone())
                .map_err(|reason| DriverError::Calibration { reason })?;
        }
        Ok(Driver {
            config,
            joint_slots,
            joint_names: preset.joint_names.clone(),
            joint: None,
            calibration,
            stats: DriverStats::new(&layout),
            health,
            seen: vec![false; patches],
            joint_seen: vec![false; joints],
            joint_scratch: vec![0.0; joints],
            tactile_view: SensStreamView::new(),
            joint_view: JointStateView::new(),
            joint_order: Vec::new(),
            layout,
        })
    }

    pub fn layout(&self) -> &Arc<Layout> {
        &self.layout
    }

    pub fn config(&self) -> &DriverConfig {
        &self.config
    }

    pub fn stats(&self) -> &DriverStats {
        &self.stats
    }

    /// Dead patches and stamps that went backwards (see [`Health`]).
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Receive (or log) time of the newest accepted joint state.
    pub fn joint_stamp_ns(&self) -> Option<u64> {
        self.joint.as_ref().map(|j| j.stamp_ns)
    }

    /// The calibration: its settings, the tare's stamp and counters, contact.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// Turns the calibration's drift tracker on (`Some(tau_s)`) or off.
    pub fn set_drift_time_constant(&mut self, tau_s: Option<f64>) {
        self.calibration.set_drift_time_constant(tau_s);
    }

    /// Tares now from the newest quiet window of complete messages; refused, with the reason,
    /// while the hand touches something or moves. Returns the stamp of the tare.
    pub fn request_tare(&mut self) -> std::result::Result<u64, TareRefusal> {
        self.calibration.request_tare(&self.layout)
    }

    /// Sets the per-taxel offset (raw counts, one per hand-map value; padding ignored) as the
    /// tare, as if taken at `stamp_ns`, instead of waiting for a quiet window.
    pub fn set_tare(&mut self, baseline: &[f32], stamp_ns: u64) -> Result<()> {
        if baseline.len() != self.layout.map_len() {
            return Err(DriverError::TareLength {
                expected: self.layout.map_len(),
                got: baseline.len(),
            });
        }
        self.calibration.set_offset_map(baseline, stamp_ns);
        Ok(())
    }

    /// Feeds one message; tactile messages may give a frame.
    pub fn on_message(
        &mut self,
        input: Input,
        stamp_ns: u64,
        cdr: &[u8],
    ) -> Result<Option<HandFrame>> {
        match input {
            Input::Tactile => self.on_tactile(stamp_ns, cdr).map(Some),
            Input::Joints => self.on_joint_state(stamp_ns, cdr).map(|()| None),
        }
    }

    /// Feeds one `sensor_msgs/msg/JointState` received or logged at `stamp_ns`.
    pub fn on_joint_state(&mut self, stamp_ns: u64, cdr: &[u8]) -> Result<()> {
        self.stats.joint_messages += 1;
        let result = self.decode_joint_state(stamp_ns, cdr);
        if let Err(e) = &result {
            self.stats.count(e);
        }
        result
    }

    /// Feeds one `xela_server_ros2/msg/SensStream` received or logged at `stamp_ns`.
    pub fn on_tactile(&mut self, stamp_ns: u64, cdr: &[u8]) -> Result<HandFrame> {
        let mut frame = HandFrame::zeros(&self.layout);
        self.on_tactile_into(stamp_ns, cdr, &mut frame)?;
        Ok(frame)
    }

    /// Like [`Driver::on_tactile`], filling a frame the caller owns (no frame allocation).
    /// On error `out` holds no meaningful frame.
    pub fn on_tactile_into(
        &mut self,
        stamp_ns: u64,
        cdr: &[u8],
        out: &mut HandFrame,
    ) -> Result<()> {
        self.stats.tactile_messages += 1;
        let result = self.make_frame(stamp_ns, cdr, out);
        match &result {
            Ok(()) => self.stats.frames += 1,
            Err(e) => self.stats.count(e),
        }
        result
    }

    /// Feeds one `sensor_msgs/msg/JointState` already read into `view` (by a
    /// [`wire::JointStateSeed`] under a ros2-client subscription); `decoded` says whether it
    /// could be, and is counted as [`Driver::on_joint_state`] counts a refused message.
    pub fn on_joint_state_view(
        &mut self,
        stamp_ns: u64,
        decoded: tactile_msgs::cdr::Result<()>,
        view: &JointStateView,
    ) -> Result<()> {
        self.stats.joint_messages += 1;
        let result = decoded
            .map_err(|source| DriverError::Cdr {
                input: Input::Joints,
                source,
            })
            .and_then(|()| self.apply_joint_state(stamp_ns, view));
        if let Err(e) = &result {
            self.stats.count(e);
        }
        result
    }

    /// Like [`Driver::on_tactile_into`], from a `SensStream` already read into `view` (by a
    /// [`wire::SensStreamSeed`] under a ros2-client subscription); `decoded` says whether it
    /// could be.
    pub fn on_tactile_view_into(
        &mut self,
        stamp_ns: u64,
        decoded: tactile_msgs::cdr::Result<()>,
        view: &SensStreamView,
        out: &mut HandFrame,
    ) -> Result<()> {
        self.stats.tactile_messages += 1;
        let result = decoded
            .map_err(|source| DriverError::Cdr {
                input: Input::Tactile,
                source,
            })
            .and_then(|()| self.frame_from_view(stamp_ns, view, out));
        match &result {
            Ok(()) => self.stats.frames += 1,
            Err(e) => self.stats.count(e),
        }
        result
    }

    fn decode_joint_state(&mut self, stamp_ns: u64, cdr: &[u8]) -> Result<()> {
        // Taken out and put back (an empty view allocates nothing), so that applying it can
        // borrow the driver.
        let mut view = std::mem::take(&mut self.joint_view);
        let result = view
            .parse(cdr, &self.config.limits)
            .map_err(|source| DriverError::Cdr {
                input: Input::Joints,
                source,
            })
            .and_then(|()| self.apply_joint_state(stamp_ns, &view));
        self.joint_view = view;
        result
    }

    fn apply_joint_state(&mut self, stamp_ns: u64, msg: &JointStateView) -> Result<()> {
        if msg.name_count() != msg.positions().len() {
            return Err(DriverError::JointLengths {
                names: msg.name_count(),
                positions: msg.positions().len(),
            });
        }
        self.joint_seen.fill(false);
        self.joint_order.resize(msg.name_count(), usize::MAX);
        let mut out_of_range = 0u64;
        for (i, (name, &q)) in msg.names().zip(msg.positions()).enumerate() {
            let hint = self.joint_order[i];
            let slot = match self.joint_names.get(hint) {
                Some(n) if n == name => hint,
                _ => match self.joint_slots.get(name) {
                    Some(&slot) => {
                        self.joint_order[i] = slot;
                        slot
                    }
                    None => match self.config.unknown_joints {
                        UnknownJointPolicy::Reject => {
                            return Err(DriverError::JointUnknown {
                                name: name.to_string(),
                            })
                        }
                        UnknownJointPolicy::Ignore => continue,
                    },
                },
            };
            if self.joint_seen[slot] {
                return Err(DriverError::JointDuplicate {
                    name: name.to_string(),
                });
            }
            if !q.is_finite() {
                return Err(DriverError::JointNotFinite {
                    name: name.to_string(),
                    value: q,
                });
            }
            let joint = &self.layout.joints()[slot];
            // A finite position so large that it overflows f32 once normalised (|q| beyond
            // ~1e38 rad; found by the `driver` fuzz target) is as unusable as an infinite one.
            let normalised = joint.normalise(q);
            if !normalised.is_finite() {
                return Err(DriverError::JointNotFinite {
                    name: name.to_string(),
                    value: q,
                });
            }
            if !joint.in_range(q) {
                out_of_range += 1;
            }
            self.joint_seen[slot] = true;
            self.joint_scratch[slot] = normalised;
        }
        if let Some(slot) = self.joint_seen.iter().position(|s| !s) {
            return Err(DriverError::JointMissing {
                name: self.joint_names[slot].clone(),
            });
        }
        self.stats.joints_out_of_range += out_of_range;
        self.health.observe_joints(stamp_ns, &msg.stamp);
        match &mut self.joint {
            Some(sample) => {
                sample.stamp_ns = stamp_ns;
                sample.values.copy_from_slice(&self.joint_scratch);
            }
            None => {
                self.joint = Some(JointSample {
                    stamp_ns,
                    values: self.joint_scratch.clone(),
                })
            }
        }
        self.stats.joint_states_accepted += 1;
        Ok(())
    }

    fn make_frame(&mut self, stamp_ns: u64, cdr: &[u8], out: &mut HandFrame) -> Result<()> {
        let mut view = std::mem::take(&mut self.tactile_view);
        let result = view
            .parse(cdr, &self.config.limits)
            .map_err(|source| DriverError::Cdr {
                input: Input::Tactile,
                source,
            })
            .and_then(|()| self.frame_from_view(stamp_ns, &view, out));
        self.tactile_view = view;
        result
    }

    fn frame_from_view(
        &mut self,
        stamp_ns: u64,
        msg: &SensStreamView,
        out: &mut HandFrame,
    ) -> Result<()> {
        let layout = &*self.layout;
        if out.data.len() != layout.len() {
            out.data.resize(layout.len(), 0.0);
        }
        out.data[..layout.map_len()].fill(0.0);
        out.missing_patches.clear();
        out.stamp_ns = stamp_ns;
        self.seen.fill(false);

        let full_scale = layout.normalisation().taxel_full_scale as f32;
        let plane = layout.plane_len();
        for sensor in msg.sensors() {
            let Some(p) = layout.patch_for_sensor_pos(sensor.sensor_pos) else {
                return Err(DriverError::UnknownSensorPos {
                    sensor_pos: sensor.sensor_pos,
                });
            };
            if self.seen[p] {
                return Err(DriverError::DuplicateSensorPos {
                    sensor_pos: sensor.sensor_pos,
                    patch: layout.patches()[p].name.clone(),
                });
            }
            let patch = &layout.patches()[p];
            let taxels = msg.taxels(sensor);
            if taxels.len() != patch.taxels() {
                return Err(DriverError::TaxelCount {
                    sensor_pos: sensor.sensor_pos,
                    patch: patch.name.clone(),
                    expected: patch.taxels(),
                    got: taxels.len(),
                });
            }
            self.seen[p] = true;
            for (taxel, &cell) in taxels.iter().zip(&patch.taxel_cells) {
                let cell = cell as usize;
                out.data[cell] = f32::from(taxel.x);
                out.data[plane + cell] = f32::from(taxel.y);
                out.data[2 * plane + cell] = f32::from(taxel.z);
            }
        }

        self.health.observe_tactile(stamp_ns, msg);
        for sensor in msg.sensors() {
            if let Some(p) = layout.patch_for_sensor_pos(sensor.sensor_pos) {
                self.health.observe_patch(p, msg.taxels(sensor));
            }
        }

        let missing = self.seen.iter().filter(|s| !**s).count();
        self.calibration
            .observe(stamp_ns, &out.data[..layout.map_len()], missing == 0);
        out.touching = missing == 0 && self.calibration.status().touching;
        if missing > 0 {
            let first = self.seen.iter().position(|s| !s).unwrap_or(0);
            if self.config.missing_patch == MissingPatchPolicy::Drop {
                return Err(DriverError::MissingPatches {
                    missing,
                    first: layout.patches()[first].name.clone(),
                });
            }
            out.missing_patches.extend(
                self.seen
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| !**s)
                    .map(|(i, _)| i),
            );
            for &p in &out.missing_patches {
                self.stats.patch_missing[p] += 1;
            }
        }

        let joint = match &self.joint {
            None => return Err(DriverError::NoJointState),
            Some(j) => j,
        };
        let age = stamp_ns.abs_diff(joint.stamp_ns);
        if age > self.config.max_joint_age_ns {
            return Err(DriverError::StaleJointState {
                age_ns: age,
                limit_ns: self.config.max_joint_age_ns,
            });
        }
        if !self.calibration.ready() {
            return Err(DriverError::Uncalibrated {
                need: self.calibration.config().window_frames,
            });
        }

        self.calibration
            .apply(layout, &mut out.data[..layout.map_len()], &self.seen);
        for v in &mut out.data[..layout.map_len()] {
            *v /= full_scale;
        }
        out.data[layout.map_len()..].copy_from_slice(&joint.values);
        Ok(())
    }
}

#[cfg(test)]
mod tests;
