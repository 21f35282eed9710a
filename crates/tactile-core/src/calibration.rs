//! How the driver calibrates uSkin's raw counts: the settings, which a dataset and a model
//! record. The calibration itself (the quiet window, the tare, contact, drift) is
//! `tactile_driver::calibration`, whose module docs say what each setting does.

/// What is subtracted from a taxel's raw counts before the layout's full-scale division.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CalibrationMode {
    /// Nothing: taxel value = raw / full scale, as in the paper. The layout's default.
    #[default]
    Raw,
    /// The per-taxel-axis offset from a quiet window: (raw - offset) / full scale.
    Tare,
}

impl CalibrationMode {
    pub fn as_str(self) -> &'static str {
        match self {
            CalibrationMode::Raw => "raw",
            CalibrationMode::Tare => "tare",
        }
    }

    pub fn parse(s: &str) -> Option<CalibrationMode> {
        match s {
            "raw" => Some(CalibrationMode::Raw),
            "tare" => Some(CalibrationMode::Tare),
            _ => None,
        }
    }
}

impl std::fmt::Display for CalibrationMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Default [`CalibrationConfig::window_frames`]: 5 messages, 0.17 s at 30 Hz, 0.05 s at
/// 100 Hz. The simulator's recognition trials leave the hand idle for 0.2-0.9 s.
pub const DEFAULT_WINDOW_FRAMES: usize = 5;
/// Default [`CalibrationConfig::quiet_counts`]: the simulator's noise is 10 counts (sigma),
/// so the largest range of 5 samples over 720 values is about 60-80 counts; a contact ramping
/// up moves a taxel by thousands.
pub const DEFAULT_QUIET_COUNTS: f32 = 150.0;
/// Default [`CalibrationConfig::contact_counts`]: 1 % of the 16-bit range (655 counts, about
/// 0.04 N on a typical taxel), the dataset builder's touch rule.
pub const DEFAULT_CONTACT_COUNTS: f32 = 655.0;

/// How the driver calibrates taxels (see `tactile_driver::calibration`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CalibrationConfig {
    pub mode: CalibrationMode,
    /// Complete tactile messages a tare is averaged over (at least 2).
    pub window_frames: usize,
    /// A window is quiet when no value's max - min over it exceeds this (raw counts).
    pub quiet_counts: f32,
    /// A frame touches when a taxel's z exceeds its offset by more than this (raw counts).
    pub contact_counts: f32,
    /// Time constant of the drift tracker in seconds; `None`: the offset stays as tared.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift_time_constant_s: Option<f64>,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig::new(CalibrationMode::Raw)
    }
}

impl CalibrationConfig {
    /// The default window and thresholds with `mode`, no drift tracking.
    pub fn new(mode: CalibrationMode) -> CalibrationConfig {
        CalibrationConfig {
            mode,
            window_frames: DEFAULT_WINDOW_FRAMES,
            quiet_counts: DEFAULT_QUIET_COUNTS,
            contact_counts: DEFAULT_CONTACT_COUNTS,
            drift_time_constant_s: None,
        }
    }

    /// What a model file records (the drift tracker is a run-time choice, not part of it).
    pub fn recorded(&self) -> CalibrationConfig {
        CalibrationConfig {
            drift_time_constant_s: None,
            ..*self
        }
    }

    /// A one-line description, e.g. `tare (5-frame quiet window, quiet 150, contact 655 counts)`.
    pub fn describe(&self) -> String {
        let drift = match self.drift_time_constant_s {
            Some(t) => format!(", drift tracked with tau {t} s"),
            None => String::new(),
        };
        format!(
            "{} ({}-frame quiet window, quiet {} counts, contact {} counts{drift})",
            self.mode, self.window_frames, self.quiet_counts, self.contact_counts
        )
    }

    /// Checks the numbers; `Err` holds the reason.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.window_frames < 2 {
            return Err(format!(
                "calibration window_frames is {}; at least 2",
                self.window_frames
            ));
        }
        for (name, v) in [
            ("quiet_counts", self.quiet_counts),
            ("contact_counts", self.contact_counts),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("calibration {name} is {v}; a positive number"));
            }
        }
        if let Some(t) = self.drift_time_constant_s {
            if !(t.is_finite() && t > 0.0) {
                return Err(format!(
                    "calibration drift_time_constant_s is {t}; a positive number of seconds"
                ));
            }
        }
        Ok(())
    }
}
