//! What a network is given: the calibrated hand frame as it is, or, for a properties model,
//! the change of its taxels since a reference frame of the same grasp ("grasp-relative").
//!
//! A grasp-relative frame keeps the joints and replaces every taxel value by its change since
//! the grasp's **reference**: the calibrated frame [`InputConfig::reference_after_s`] after the
//! grasp began (0.3 s by default: the fingertips' grip, before the simulator's lift starts
//! 0.5-1.3 s after contact; docs/data.md). Weight and friction show as what the lift adds to
//! that grip, and a taxel's own offset and gain error, which a tare leaves in, largely cancel
//! (docs/results.md, "grasp-relative frames").
//!
//! [`GraspReference`] is the one implementation, used by the dataset builder on a trial's
//! frames and by the daemon on the live stream, frame by frame in stamp order:
//! - a **grasp begins** at the first touching frame (the driver's contact rule,
//!   `HandFrame::touching`);
//! - the first touching frame at least `reference_after_s` later becomes its reference;
//! - a frame is **ready** (a properties model may answer on it) when it touches and lies at
//!   least [`InputConfig::answer_after_s`] after the reference: the lift has begun to show;
//! - the grasp **ends** when no frame has touched for [`InputConfig::release_s`]: the next
//!   touch starts a new grasp with a new reference.
//!
//! All times are frame-stamp times, so a dropped or skipped frame only moves the reference to
//! the next touching frame. Nothing allocates once built.

/// What a model is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputMode {
    /// The calibrated frame as it is.
    #[default]
    Frame,
    /// The joints as they are, every taxel value minus the grasp's reference.
    GraspRelative,
}

impl InputMode {
    pub fn as_str(self) -> &'static str {
        match self {
            InputMode::Frame => "frame",
            InputMode::GraspRelative => "grasp-relative",
        }
    }

    pub fn parse(s: &str) -> Option<InputMode> {
        match s {
            "frame" => Some(InputMode::Frame),
            "grasp-relative" => Some(InputMode::GraspRelative),
            _ => None,
        }
    }
}

impl std::fmt::Display for InputMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Default [`InputConfig::reference_after_s`].
pub const DEFAULT_REFERENCE_AFTER_S: f64 = 0.3;
/// Default [`InputConfig::answer_after_s`]: a dataset's samples begin 0.2 s after the
/// reference, as the bundled property model's did. The daemon answers later by default
/// (`tactile_model::DEFAULT_PROPERTIES_ANSWER_AFTER_S`).
pub const DEFAULT_ANSWER_AFTER_S: f64 = 0.2;
/// Default [`InputConfig::release_s`]: 10 frames at 100 Hz, 3 at 30 Hz.
pub const DEFAULT_RELEASE_S: f64 = 0.1;

/// What a model is given, with the grasp timing of [`InputMode::GraspRelative`] (a dataset
/// and a model record it; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputConfig {
    pub mode: InputMode,
    /// Seconds from a grasp's first touching frame to its reference.
    pub reference_after_s: f64,
    /// Seconds from the reference to the first frame a model answers on.
    pub answer_after_s: f64,
    /// Seconds without a touching frame that end a grasp.
    pub release_s: f64,
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig::new(InputMode::Frame)
    }
}

impl InputConfig {
    /// Reads what a file recorded (metadata `input`, JSON) and checks it; `Err` holds the
    /// reason.
    pub fn from_recorded(text: &str) -> std::result::Result<InputConfig, String> {
        let input: InputConfig = serde_json::from_str(text).map_err(|e| e.to_string())?;
        input.validate()?;
        Ok(input)
    }

    /// `mode` with the default timing.
    pub fn new(mode: InputMode) -> InputConfig {
        InputConfig {
            mode,
            reference_after_s: DEFAULT_REFERENCE_AFTER_S,
            answer_after_s: DEFAULT_ANSWER_AFTER_S,
            release_s: DEFAULT_RELEASE_S,
        }
    }

    /// What a file records: the timing only where it matters (a frame input is the same
    /// whatever its timing says).
    pub fn recorded(&self) -> InputConfig {
        match self.mode {
            InputMode::Frame => InputConfig::default(),
            InputMode::GraspRelative => *self,
        }
    }

    /// A one-line description, e.g. `grasp-relative (reference 0.3 s after first contact,
    /// answers from 0.2 s after it, grasp ends after 0.1 s without contact)`.
    pub fn describe(&self) -> String {
        match self.mode {
            InputMode::Frame => "frame (the calibrated frame as it is)".to_string(),
            InputMode::GraspRelative => format!(
                "grasp-relative (taxels minus the reference {} s after first contact, answers from {} s after it, grasp ends after {} s without contact)",
                self.reference_after_s, self.answer_after_s, self.release_s
            ),
        }
    }

    /// Checks the numbers; `Err` holds the reason.
    pub fn validate(&self) -> std::result::Result<(), String> {
        for (name, v) in [
            ("reference_after_s", self.reference_after_s),
            ("answer_after_s", self.answer_after_s),
            ("release_s", self.release_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "input {name} is {v}; a number of seconds, 0 or more"
                ));
            }
        }
        Ok(())
    }
}

/// Where a grasp stands after a frame ([`GraspReference::observe`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspPhase {
    /// No grasp: nothing touches (or has for the release time).
    Idle,
    /// A grasp has begun; its reference is not taken yet.
    Settling,
    /// The reference is taken; the frame is too close to it, or does not touch.
    Referenced,
    /// A model may answer on this frame.
    Ready,
}

impl GraspPhase {
    pub fn as_str(self) -> &'static str {
        match self {
            GraspPhase::Idle => "idle",
            GraspPhase::Settling => "settling",
            GraspPhase::Referenced => "referenced",
            GraspPhase::Ready => "ready",
        }
    }
}

/// The grasp state of one hand stream. See the module docs.
#[derive(Debug, Clone)]
pub struct GraspReference {
    config: InputConfig,
    /// Taxel values of the current reference (the first `map_len` values of a frame).
    reference: Vec<f32>,
    /// Stamp of the grasp's first touching frame.
    began_ns: Option<u64>,
    /// Stamp of the reference, once taken.
    reference_ns: Option<u64>,
    /// Stamp of the newest touching frame.
    last_touch_ns: u64,
    grasps: u64,
}

fn seconds_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

impl GraspReference {
    /// For frames whose first `map_len` values are taxels (the layout's hand map).
    pub fn new(config: InputConfig, map_len: usize) -> GraspReference {
        GraspReference {
            config,
            reference: vec![0.0; map_len],
            began_ns: None,
            reference_ns: None,
            last_touch_ns: 0,
            grasps: 0,
        }
    }

    /// Its rule and timing.
    pub fn config(&self) -> &InputConfig {
        &self.config
    }

    /// Grasps begun since construction.
    pub fn grasps(&self) -> u64 {
        self.grasps
    }

    /// Stamp of the current grasp's reference, if taken.
    pub fn reference_stamp_ns(&self) -> Option<u64> {
        self.reference_ns
    }

    /// Forgets the current grasp: the next touching frame begins a new one.
    fn reset(&mut self) {
        self.began_ns = None;
        self.reference_ns = None;
    }

    /// Observes one frame (stamps in order; `data` the calibrated frame) and says where the
    /// grasp stands on it.
    pub fn observe(&mut self, stamp_ns: u64, touching: bool, data: &[f32]) -> GraspPhase {
        // Time went backwards (a bag replayed again, a simulation that reset its clock): the
        // grasp and its reference belong to another stream.
        if self.began_ns.is_some() && stamp_ns < self.last_touch_ns {
            self.reset();
        }
        if self.began_ns.is_some()
            && !touching
            && stamp_ns.saturating_sub(self.last_touch_ns) >= seconds_ns(self.config.release_s)
        {
            self.reset();
        }
        if touching {
            self.last_touch_ns = stamp_ns;
        }
        let began = match self.began_ns {
            Some(b) => b,
            None if touching => {
                self.began_ns = Some(stamp_ns);
                self.grasps += 1;
                stamp_ns
            }
            None => return GraspPhase::Idle,
        };
        match self.reference_ns {
            None if touching => self.take_reference_if_due(stamp_ns, began, data),
            None => GraspPhase::Settling,
            Some(reference)
                if touching
                    && stamp_ns.saturating_sub(reference)
                        >= seconds_ns(self.config.answer_after_s) =>
            {
                GraspPhase::Ready
            }
            Some(_) => GraspPhase::Referenced,
        }
    }

    fn take_reference_if_due(&mut self, stamp_ns: u64, began: u64, data: &[f32]) -> GraspPhase {
        if stamp_ns.saturating_sub(began) < seconds_ns(self.config.reference_after_s) {
            return GraspPhase::Settling;
        }
        let n = self.reference.len().min(data.len());
        self.reference[..n].copy_from_slice(&data[..n]);
        self.reference_ns = Some(stamp_ns);
        if seconds_ns(self.config.answer_after_s) == 0 {
            GraspPhase::Ready
        } else {
            GraspPhase::Referenced
        }
    }

    /// [`GraspReference::observe`], and on a ready frame its grasp-relative form written into
    /// `out` ([`GraspReference::relative_into`]; `out` is left as it was otherwise): the step
    /// every path that feeds a grasp-relative model takes.
    pub fn observe_into(
        &mut self,
        stamp_ns: u64,
        touching: bool,
        data: &[f32],
        out: &mut Vec<f32>,
    ) -> GraspPhase {
        let phase = self.observe(stamp_ns, touching, data);
        if phase == GraspPhase::Ready {
            self.relative_into(data, out);
        }
        phase
    }

    /// Writes the grasp-relative form of `data` into `out` (resized to `data`'s length): the
    /// taxel values minus the reference, the joints as they are. Meaningful once a reference
    /// is taken; before, the reference is the last grasp's (zeros before the first).
    pub fn relative_into(&self, data: &[f32], out: &mut Vec<f32>) {
        out.clear();
        let n = self.reference.len().min(data.len());
        out.extend(data[..n].iter().zip(&self.reference).map(|(v, r)| v - r));
        out.extend_from_slice(&data[n..]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// The rule with the reference 0.3 s after first contact and answers 0.2 s after it.
    fn grasp() -> GraspReference {
        let mut c = InputConfig::new(InputMode::GraspRelative);
        c.answer_after_s = 0.2;
        GraspReference::new(c, 2)
    }

    #[test]
    fn a_grasp_takes_its_reference_and_answers_after_the_set_times() {
        let mut g = grasp();
        // 100 Hz: idle, then touching from 1.00 s on, values rising by 1 a frame.
        assert_eq!(
            g.observe(990 * MS, false, &[0.0, 0.0, 5.0]),
            GraspPhase::Idle
        );
        let mut phases = Vec::new();
        for k in 0..60u64 {
            let v = k as f32;
            phases.push(g.observe((1000 + 10 * k) * MS, true, &[v, 2.0 * v, 5.0]));
        }
        // 0.00-0.29 s settling, the reference at 0.30 s (frame 30), ready from 0.50 s.
        assert!(phases[..30].iter().all(|p| *p == GraspPhase::Settling));
        assert!(phases[30..50].iter().all(|p| *p == GraspPhase::Referenced));
        assert!(phases[50..].iter().all(|p| *p == GraspPhase::Ready));
        assert_eq!(g.reference_stamp_ns(), Some(1300 * MS));
        let mut out = Vec::new();
        g.relative_into(&[40.0, 80.0, 5.0], &mut out);
        assert_eq!(out, vec![10.0, 20.0, 5.0]);
        assert_eq!(g.grasps(), 1);
    }

    #[test]
    fn a_short_loss_of_contact_keeps_the_grasp_and_a_release_ends_it() {
        let mut g = grasp();
        for k in 0..60u64 {
            g.observe((1000 + 10 * k) * MS, true, &[k as f32, 0.0]);
        }
        // 50 ms without contact: the same grasp; the non-touching frame is not ready.
        assert_eq!(
            g.observe(1640 * MS, false, &[0.0, 0.0]),
            GraspPhase::Referenced
        );
        assert_eq!(g.observe(1650 * MS, true, &[1.0, 0.0]), GraspPhase::Ready);
        assert_eq!(g.grasps(), 1);
        // 100 ms without contact ends it; the next touch begins a new one.
        assert_eq!(
            g.observe(1700 * MS, false, &[0.0, 0.0]),
            GraspPhase::Referenced
        );
        assert_eq!(g.observe(1750 * MS, false, &[0.0, 0.0]), GraspPhase::Idle);
        assert_eq!(
            g.observe(2000 * MS, true, &[7.0, 0.0]),
            GraspPhase::Settling
        );
        assert_eq!(g.grasps(), 2);
        assert_eq!(g.reference_stamp_ns(), None);
    }

    #[test]
    fn a_grasp_released_before_its_reference_takes_none() {
        let mut g = grasp();
        g.observe(1000 * MS, true, &[1.0, 1.0]);
        assert_eq!(g.observe(1100 * MS, false, &[0.0, 0.0]), GraspPhase::Idle);
        assert_eq!(g.reference_stamp_ns(), None);
        // A non-touching frame past the reference time takes no reference either.
        for t in [2000, 2080, 2160, 2240, 2290] {
            assert_eq!(g.observe(t * MS, true, &[1.0, 1.0]), GraspPhase::Settling);
        }
        assert_eq!(
            g.observe(2350 * MS, false, &[9.0, 9.0]),
            GraspPhase::Settling
        );
        assert_eq!(
            g.observe(2360 * MS, true, &[3.0, 4.0]),
            GraspPhase::Referenced
        );
        assert_eq!(g.reference_stamp_ns(), Some(2360 * MS));
    }

    #[test]
    fn time_going_backwards_begins_a_new_grasp() {
        let mut g = grasp();
        for k in 0..60u64 {
            g.observe((5000 + 10 * k) * MS, true, &[k as f32, 0.0]);
        }
        assert_eq!(g.observe(5600 * MS, true, &[1.0, 0.0]), GraspPhase::Ready);
        // The clock starts again: no answer on the old reference.
        assert_eq!(
            g.observe(1000 * MS, true, &[2.0, 0.0]),
            GraspPhase::Settling
        );
        assert_eq!(g.grasps(), 2);
        assert_eq!(g.reference_stamp_ns(), None);
    }

    #[test]
    fn frame_input_records_no_timing() {
        let mut c = InputConfig::new(InputMode::Frame);
        c.release_s = 3.0;
        assert_eq!(c.recorded(), InputConfig::default());
        let mut r = InputConfig::new(InputMode::GraspRelative);
        r.release_s = 3.0;
        assert_eq!(r.recorded().release_s, 3.0);
        assert!(r.validate().is_ok());
        r.answer_after_s = f64::NAN;
        assert!(r.validate().unwrap_err().contains("answer_after_s"));
        assert_eq!(
            InputMode::parse("grasp-relative"),
            Some(InputMode::GraspRelative)
        );
        assert_eq!(InputMode::parse("relative"), None);
    }
}
