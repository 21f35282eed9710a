//! Why a message was refused or a frame was not made.

use tactile_msgs::cdr::CdrError;

/// Which input a message came on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Input {
    /// `xela_server_ros2/msg/SensStream`
    Tactile,
    /// `sensor_msgs/msg/JointState`
    Joints,
}

impl Input {
    pub fn type_name(self) -> &'static str {
        match self {
            Input::Tactile => "xela_server_ros2/msg/SensStream",
            Input::Joints => "sensor_msgs/msg/JointState",
        }
    }
}

impl std::fmt::Display for Input {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.type_name())
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    #[error("{input}: undecodable CDR: {source}")]
    Cdr {
        input: Input,
        #[source]
        source: CdrError,
    },
    #[error("SensStream: sensor_pos {sensor_pos} is not in the layout")]
    UnknownSensorPos { sensor_pos: u8 },
    #[error("SensStream: sensor_pos {sensor_pos} ({patch}) appears twice")]
    DuplicateSensorPos { sensor_pos: u8, patch: String },
    #[error(
        "SensStream: sensor_pos {sensor_pos} ({patch}) has {got} taxels, the layout has {expected}"
    )]
    TaxelCount {
        sensor_pos: u8,
        patch: String,
        expected: usize,
        got: usize,
    },
    #[error("SensStream: {missing} patch(es) missing, first {first}; frame dropped")]
    MissingPatches { missing: usize, first: String },
    #[error("no joint state received yet; frame dropped")]
    NoJointState,
    #[error("newest joint state is {age_ns} ns away from the tactile message (limit {limit_ns} ns); frame dropped")]
    StaleJointState { age_ns: u64, limit_ns: u64 },
    #[error("JointState: joint {name:?} is not in the preset")]
    JointUnknown { name: String },
    #[error("JointState: joint {name:?} is missing")]
    JointMissing { name: String },
    #[error("JointState: joint {name:?} appears twice")]
    JointDuplicate { name: String },
    #[error("JointState: joint {name:?} position is {value}")]
    JointNotFinite { name: String, value: f64 },
    #[error("JointState: {names} names but {positions} positions")]
    JointLengths { names: usize, positions: usize },
    #[error("not calibrated yet: the tare waits for {need} quiet complete tactile messages with no contact; frame dropped")]
    Uncalibrated { need: usize },
    #[error("{reason}")]
    Calibration { reason: String },
    #[error("tare has {got} values, the hand map has {expected}")]
    TareLength { expected: usize, got: usize },
    #[error("layout {layout} has {channels} channels; uSkin taxels give 3 (x, y, z)")]
    UnsupportedLayout { layout: String, channels: usize },
}

pub type Result<T> = std::result::Result<T, DriverError>;

/// The reason of a [`DriverError`], as counted. `as_str` gives the counter's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Reason {
    TactileCdr,
    JointCdr,
    UnknownSensorPos,
    DuplicateSensorPos,
    TaxelCount,
    MissingPatches,
    NoJointState,
    StaleJointState,
    JointUnknown,
    JointMissing,
    JointDuplicate,
    JointNotFinite,
    JointLengths,
    Uncalibrated,
    Config,
}

impl Reason {
    pub const ALL: [Reason; 15] = [
        Reason::TactileCdr,
        Reason::JointCdr,
        Reason::UnknownSensorPos,
        Reason::DuplicateSensorPos,
        Reason::TaxelCount,
        Reason::MissingPatches,
        Reason::NoJointState,
        Reason::StaleJointState,
        Reason::JointUnknown,
        Reason::JointMissing,
        Reason::JointDuplicate,
        Reason::JointNotFinite,
        Reason::JointLengths,
        Reason::Uncalibrated,
        Reason::Config,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Reason::TactileCdr => "tactile_cdr",
            Reason::JointCdr => "joint_cdr",
            Reason::UnknownSensorPos => "unknown_sensor_pos",
            Reason::DuplicateSensorPos => "duplicate_sensor_pos",
            Reason::TaxelCount => "taxel_count",
            Reason::MissingPatches => "missing_patches",
            Reason::NoJointState => "no_joint_state",
            Reason::StaleJointState => "stale_joint_state",
            Reason::JointUnknown => "joint_unknown_name",
            Reason::JointMissing => "joint_missing_name",
            Reason::JointDuplicate => "joint_duplicate_name",
            Reason::JointNotFinite => "joint_not_finite",
            Reason::JointLengths => "joint_length_mismatch",
            Reason::Uncalibrated => "uncalibrated",
            Reason::Config => "config",
        }
    }

    /// True when the message itself was bad (rejected); false when a good tactile message
    /// made no frame (dropped).
    pub fn is_rejection(self) -> bool {
        !matches!(
            self,
            Reason::MissingPatches
                | Reason::NoJointState
                | Reason::StaleJointState
                | Reason::Uncalibrated
        )
    }

    pub(crate) fn index(self) -> usize {
        self as usize
    }
}

impl DriverError {
    pub fn reason(&self) -> Reason {
        match self {
            DriverError::Cdr {
                input: Input::Tactile,
                ..
            } => Reason::TactileCdr,
            DriverError::Cdr {
                input: Input::Joints,
                ..
            } => Reason::JointCdr,
            DriverError::UnknownSensorPos { .. } => Reason::UnknownSensorPos,
            DriverError::DuplicateSensorPos { .. } => Reason::DuplicateSensorPos,
            DriverError::TaxelCount { .. } => Reason::TaxelCount,
            DriverError::MissingPatches { .. } => Reason::MissingPatches,
            DriverError::NoJointState => Reason::NoJointState,
            DriverError::StaleJointState { .. } => Reason::StaleJointState,
            DriverError::JointUnknown { .. } => Reason::JointUnknown,
            DriverError::JointMissing { .. } => Reason::JointMissing,
            DriverError::JointDuplicate { .. } => Reason::JointDuplicate,
            DriverError::JointNotFinite { .. } => Reason::JointNotFinite,
            DriverError::JointLengths { .. } => Reason::JointLengths,
            DriverError::Uncalibrated { .. } => Reason::Uncalibrated,
            DriverError::TareLength { .. }
            | DriverError::UnsupportedLayout { .. }
            | DriverError::Calibration { .. } => Reason::Config,
        }
    }
}
