//! Sensor health the driver sees in the messages it accepts: dead patches and time stamps
//! that go backwards.
//!
//! A live uSkin patch always shows noise, so a patch whose taxels are identical in
//! [`HealthConfig::dead_after_frames`] consecutive messages is *frozen* (a stuck driver or a
//! cut cable replaying its last value), and one whose taxels are all zero that long is
//! *zero* (no power, or a disconnected board). Either makes the patch *dead*; it is live
//! again as soon as one message changes (or un-zeroes) it. Frames are still made from dead
//! patches: the state is reported (`/diagnostics`), not acted on.
//!
//! Stamps: the receive (or log) time the caller passes, the `time` of the `SensorFull`s of
//! a SensStream and the header stamp of a JointState are each expected to increase; each
//! step back is counted. Pairing uses the receive time by its distance, so a step back
//! changes no frame; the counts tell a clock jump, a restarted publisher or a second
//! publisher on the same topic.

use tactile_msgs::builtin_interfaces::msg::Time;
use tactile_msgs::xela_server_ros2::msg::Taxel;

use crate::wire::SensStreamView;

/// Frames of identical (or all-zero) taxels after which a patch counts as dead.
pub const DEFAULT_DEAD_AFTER_FRAMES: u32 = 50;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HealthConfig {
    /// Consecutive messages with a patch frozen or all zero before it is reported dead
    /// (at the uSkin's 100 Hz, 50 frames is half a second).
    pub dead_after_frames: u32,
}

impl Default for HealthConfig {
    fn default() -> Self {
        HealthConfig {
            dead_after_frames: DEFAULT_DEAD_AFTER_FRAMES,
        }
    }
}

/// Why a patch is dead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DeadPatch {
    /// Every taxel identical to the previous message's, for the whole window.
    Frozen,
    /// Every taxel axis 0, for the whole window.
    Zero,
}

impl DeadPatch {
    pub fn as_str(self) -> &'static str {
        match self {
            DeadPatch::Frozen => "frozen",
            DeadPatch::Zero => "zero",
        }
    }
}

#[derive(Debug, Clone, Default)]
struct PatchTrack {
    last: Vec<Taxel>,
    /// Consecutive messages identical to the one before.
    same_run: u32,
    /// Consecutive messages with every value 0.
    zero_run: u32,
    /// Times the patch went from live to dead.
    deaths: u64,
    dead: Option<DeadPatch>,
}

/// Which stamp went backwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stamp {
    /// The receive (live) or log (bag) time of a tactile message.
    TactileReceive,
    /// The receive or log time of a joint state.
    JointReceive,
    /// The newest `SensorFull.time` of a SensStream.
    TactileMessage,
    /// `header.stamp` of a JointState.
    JointHeader,
}

impl Stamp {
    pub const ALL: [Stamp; 4] = [
        Stamp::TactileReceive,
        Stamp::JointReceive,
        Stamp::TactileMessage,
        Stamp::JointHeader,
    ];
    /// The counter's name (`/diagnostics` key `stamps_backwards.<name>`).
    pub fn as_str(self) -> &'static str {
        match self {
            Stamp::TactileReceive => "tactile_receive",
            Stamp::JointReceive => "joint_receive",
            Stamp::TactileMessage => "tactile_message",
            Stamp::JointHeader => "joint_header",
        }
    }
}

/// Dead-patch and stamp-order tracking (see the module docs).
#[derive(Debug, Clone)]
pub struct Health {
    config: HealthConfig,
    patches: Vec<PatchTrack>,
    /// Last value of each [`Stamp`] (ns; `SensorFull.time` as ns too), and steps back.
    last_stamp: [Option<u64>; 4],
    backwards: [u64; 4],
}

impl Health {
    pub fn new(patches: usize, config: HealthConfig) -> Health {
        Health {
            config,
            patches: vec![PatchTrack::default(); patches],
            last_stamp: [None; 4],
            backwards: [0; 4],
        }
    }

    /// One patch's taxels of an accepted message.
    pub(crate) fn observe_patch(&mut self, patch: usize, taxels: &[Taxel]) {
        let window = self.config.dead_after_frames.max(1);
        let Some(t) = self.patches.get_mut(patch) else {
            return;
        };
        let zero = taxels.iter().all(|x| x.x == 0 && x.y == 0 && x.z == 0);
        t.zero_run = if zero {
            t.zero_run.saturating_add(1)
        } else {
            0
        };
        if t.last.as_slice() == taxels {
            t.same_run = t.same_run.saturating_add(1);
        } else {
            t.same_run = 0;
            t.last.clear();
            t.last.extend_from_slice(taxels);
        }
        let now = if t.zero_run >= window {
            Some(DeadPatch::Zero)
        } else if t.same_run >= window {
            Some(DeadPatch::Frozen)
        } else {
            None
        };
        if now.is_some() && t.dead.is_none() {
            t.deaths += 1;
        }
        t.dead = now;
    }

    /// Patches dead now, with why: `(patch index, reason)`, by index.
    pub fn dead_patches(&self) -> Vec<(usize, DeadPatch)> {
        self.patches
            .iter()
            .enumerate()
            .filter_map(|(i, t)| t.dead.map(|d| (i, d)))
            .collect()
    }

    /// Times each patch went dead since the driver started (by patch index).
    pub fn patch_deaths(&self) -> Vec<u64> {
        self.patches.iter().map(|t| t.deaths).collect()
    }

    pub(crate) fn observe_stamp(&mut self, which: Stamp, ns: u64) {
        let i = which as usize;
        if let Some(last) = self.last_stamp[i] {
            if ns < last {
                self.backwards[i] += 1;
            }
        }
        self.last_stamp[i] = Some(ns);
    }

    pub(crate) fn observe_tactile(&mut self, receive_ns: u64, msg: &SensStreamView) {
        self.observe_stamp(Stamp::TactileReceive, receive_ns);
        let newest = msg
            .sensors()
            .iter()
            .map(|s| s.time)
            .filter(|t| t.is_finite() && *t >= 0.0)
            .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.max(t))));
        if let Some(t) = newest {
            // Seconds to ns; saturates far beyond any real clock.
            self.observe_stamp(Stamp::TactileMessage, (t * 1e9) as u64);
        }
    }

    pub(crate) fn observe_joints(&mut self, receive_ns: u64, header_stamp: &Time) {
        self.observe_stamp(Stamp::JointReceive, receive_ns);
        let s = header_stamp;
        if s.sec != 0 || s.nanosec != 0 {
            let ns = i128::from(s.sec) * 1_000_000_000 + i128::from(s.nanosec);
            self.observe_stamp(Stamp::JointHeader, ns.clamp(0, i128::from(u64::MAX)) as u64);
        }
    }

    /// Steps back of a stamp since the driver started.
    pub fn stamps_backwards(&self, which: Stamp) -> u64 {
        self.backwards[which as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn taxels(v: u16) -> Vec<Taxel> {
        (0..16)
            .map(|i| Taxel {
                x: v,
                y: v + i,
                z: v,
            })
            .collect()
    }

    #[test]
    fn frozen_and_zero_patches_die_and_recover() {
        let mut h = Health::new(
            2,
            HealthConfig {
                dead_after_frames: 3,
            },
        );
        for i in 0..3u16 {
            h.observe_patch(0, &taxels(100));
            h.observe_patch(
                1,
                &taxels(0)
                    .iter()
                    .map(|_| Taxel::default())
                    .collect::<Vec<_>>(),
            );
            assert!(h.dead_patches().iter().all(|&(p, _)| p == 1) || i < 2);
        }
        // Patch 0: 3 identical after the first; patch 1: 3 zero messages.
        assert_eq!(h.dead_patches(), vec![(1, DeadPatch::Zero)]);
        h.observe_patch(0, &taxels(100));
        assert_eq!(
            h.dead_patches(),
            vec![(0, DeadPatch::Frozen), (1, DeadPatch::Zero)]
        );
        h.observe_patch(0, &taxels(101));
        h.observe_patch(1, &taxels(5));
        assert!(
            h.dead_patches().is_empty(),
            "one changed message revives a patch"
        );
        assert_eq!(h.patch_deaths(), vec![1, 1]);
    }

    #[test]
    fn stamps_backwards_are_counted() {
        let mut h = Health::new(0, HealthConfig::default());
        for ns in [10, 20, 15, 30, 30, 5] {
            h.observe_stamp(Stamp::JointHeader, ns);
        }
        assert_eq!(h.stamps_backwards(Stamp::JointHeader), 2);
        assert_eq!(h.stamps_backwards(Stamp::TactileReceive), 0);
    }
}
