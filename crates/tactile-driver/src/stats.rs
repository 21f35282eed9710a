//! Counters of what the driver saw, made and refused.

use std::collections::BTreeMap;

use tactile_layout::Layout;

use crate::{DriverError, Reason};

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DriverStats {
    pub tactile_messages: u64,
    pub joint_messages: u64,
    pub frames: u64,
    pub joint_states_accepted: u64,
    /// Joint positions outside the layout's limits (kept, not clamped).
    pub joints_out_of_range: u64,
    /// Per [`Reason`] (by `Reason::index`).
    by_reason: [u64; Reason::ALL.len()],
    /// Per patch: frames made with the patch missing (zero-filled).
    pub patch_missing: Vec<u64>,
}

impl DriverStats {
    pub fn new(layout: &Layout) -> DriverStats {
        DriverStats {
            patch_missing: vec![0; layout.patches().len()],
            ..DriverStats::default()
        }
    }

    pub(crate) fn count(&mut self, e: &DriverError) {
        self.by_reason[e.reason().index()] += 1;
    }

    pub fn count_of(&self, reason: Reason) -> u64 {
        self.by_reason[reason.index()]
    }

    /// Messages refused because they were bad, by reason name (non-zero only).
    pub fn rejected(&self) -> BTreeMap<&'static str, u64> {
        self.select(true)
    }

    /// Good tactile messages that made no frame, by reason name (non-zero only).
    pub fn dropped(&self) -> BTreeMap<&'static str, u64> {
        self.select(false)
    }

    pub fn rejected_total(&self) -> u64 {
        self.rejected().values().sum()
    }

    pub fn dropped_total(&self) -> u64 {
        self.dropped().values().sum()
    }

    fn select(&self, rejection: bool) -> BTreeMap<&'static str, u64> {
        Reason::ALL
            .iter()
            .filter(|r| r.is_rejection() == rejection && **r != Reason::Config)
            .filter_map(|r| {
                let n = self.by_reason[r.index()];
                (n > 0).then(|| (r.as_str(), n))
            })
            .collect()
    }
}
