//! The daemon's settings: one struct, read from a TOML file, overridden by CLI flags and by
//! ROS 2 arguments (`--ros-args -p name:=value -r from:=to -r __ns:=/x -r __node:=n`), and
//! declared as ROS 2 parameters of the node.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ros2_client::parameters::ParameterValue;
use serde::{Deserialize, Serialize};
use tactile_driver::{MissingPatchPolicy, UnknownJointPolicy};

use crate::dds::{DdsOptions, Reliability};
use crate::params::{Descriptor, Range};
use crate::{Result, RosError};

/// Subscription QoS of the inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QosChoice {
    pub reliability: Reliability,
    pub depth: usize,
}

impl Default for QosChoice {
    /// ROS `SensorDataQoS`: best effort, volatile, keep last 5.
    fn default() -> Self {
        QosChoice {
            reliability: Reliability::BestEffort,
            depth: 5,
        }
    }
}

/// How the daemon holds its models' weights for the forward pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weights {
    /// As trained (the default).
    #[default]
    F32,
    /// Rounded to bf16 and widened in the kernel, accumulating in f32: half the bytes to
    /// stream per frame. Check the accuracy per model first (`tactile bench accuracy`); for
    /// the bundled pair it moved +0.08 and +0.001 points (docs/performance.md).
    Bf16,
}

impl Weights {
    pub fn parse(s: &str) -> Option<Weights> {
        match s {
            "f32" => Some(Weights::F32),
            "bf16" => Some(Weights::Bf16),
            _ => None,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Weights::F32 => "f32",
            Weights::Bf16 => "bf16",
        }
    }
}

/// Frames that may wait for inference before the oldest is dropped. Not the inference
/// thread's speed but the receive side's stalls set it: a receive task held off the CPU for
/// a few milliseconds (4 ms measured on 2 shared cores) then hands over every frame that
/// arrived meanwhile at once. 32 absorbs that at 2 kHz (16 ms) and, at 100 Hz, bounds the
/// backlog to 320 ms should inference itself fall behind; 4 dropped 0.65 % of a 60 s run at
/// 2 kHz here, 32 none (docs/performance.md).
pub const DEFAULT_QUEUE_DEPTH: usize = 32;

/// Everything `tactile run` can be told. Field names are the ROS parameter names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeConfig {
    pub node_name: String,
    pub namespace: String,
    /// Layout: built-in name or TOML path.
    pub layout: String,
    /// Topic and joint-name preset of the layout.
    pub preset: String,
    /// Object model file; `None`: `models/*object*.safetensors` if there is one.
    pub object_model: Option<PathBuf>,
    /// Properties model file; `None`: `models/*properties*.safetensors` if there is one.
    pub properties_model: Option<PathBuf>,
    /// The hand's taxel response file (`tactile fit-response`), applied after the tare;
    /// `None`: tared counts as they are.
    pub taxel_response: Option<PathBuf>,
    /// Weights of both models as trained (`f32`) or rounded to `bf16`.
    pub weights: Weights,
    /// Tactile input topic; empty: the preset's.
    pub tactile_topic: String,
    /// Joint input topic; empty: the preset's.
    pub joint_topic: String,
    /// Newest joint state older than this (ms) is not paired.
    pub max_joint_age_ms: f64,
    pub missing_patch: MissingPatchPolicy,
    pub unknown_joints: UnknownJointPolicy,
    pub qos: QosChoice,
    pub dds: DdsOptions,
    /// Publish `tactile/hand_frame` (tactile_msgs/HandFrame) for each frame.
    pub publish_hand_frame: bool,
    /// `header.frame_id` of the outputs.
    pub frame_id: String,
    /// Frames waiting for inference; when full the oldest is dropped (counted).
    pub queue_depth: usize,
    /// Real-time priority of the inference thread: 1 to 99 runs it under `SCHED_FIFO` at that
    /// priority (needs `CAP_SYS_NICE` or an `ulimit -r` allowance; refused, it stays on the
    /// normal scheduler and `/diagnostics` says why); 0 (default) leaves it on the normal
    /// scheduler.
    pub inference_priority: u8,
    /// Period of `/diagnostics`, seconds.
    pub diagnostics_period_s: f64,
    /// `/diagnostics` says ERROR when no tactile message has come for this long (s).
    pub diagnostics_no_input_error_s: f64,
    /// `/diagnostics` says ERROR when a period's latency p99 exceeds this (ms); 0: the input's
    /// frame period (measured).
    pub diagnostics_latency_budget_ms: f64,
    /// Pictures per second (of frame time) on `tactile/hand_map` (sensor_msgs/Image, rgb8):
    /// the frame's forces on the hand; 0 publishes none.
    pub hand_map_rate_hz: f64,
    /// Draw the object model's Grad-CAM++ map beside the forces on `tactile/hand_map`.
    pub hand_map_saliency: bool,
    /// Time constant (seconds of frame time) of the calibration's drift tracker: every frame
    /// that does not touch pulls the tare towards it by dt / tau. 0 (default): off, the tare
    /// stays as taken. Settable at run time.
    pub calibration_drift_tau_s: f64,
    /// Seconds from a grasp's reference to a grasp-relative properties model's first answer
    /// (a model trained on later frames answers from those).
    pub properties_answer_after_s: f64,
    /// What a grasp-relative properties model's answer is: the mean of the grasp's logits or
    /// probabilities so far, or the frame's own outputs.
    pub properties_estimate: tactile_model::Estimate,
    /// Stamp the outputs in ROS time from `/clock` (rosgraph_msgs/msg/Clock) instead of the
    /// system clock, as rclcpp's `use_sim_time`.
    pub use_sim_time: bool,
    /// Topic remapping, resolved name -> resolved name.
    pub remap: BTreeMap<String, String>,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            node_name: "tactile".into(),
            namespace: "/".into(),
            layout: tactile_layout::DEFAULT_LAYOUT.into(),
            preset: tactile_layout::DEFAULT_PRESET.into(),
            object_model: None,
            properties_model: None,
            taxel_response: None,
            weights: Weights::default(),
            tactile_topic: String::new(),
            joint_topic: String::new(),
            max_joint_age_ms: tactile_driver::DEFAULT_MAX_JOINT_AGE_NS as f64 / 1e6,
            missing_patch: MissingPatchPolicy::default(),
            unknown_joints: UnknownJointPolicy::default(),
            qos: QosChoice::default(),
            dds: DdsOptions::default(),
            publish_hand_frame: false,
            frame_id: String::new(),
            queue_depth: DEFAULT_QUEUE_DEPTH,
            inference_priority: 0,
            diagnostics_period_s: 1.0,
            diagnostics_no_input_error_s: 2.0,
            diagnostics_latency_budget_ms: 0.0,
            hand_map_rate_hz: 0.0,
            hand_map_saliency: false,
            calibration_drift_tau_s: 0.0,
            properties_answer_after_s: tactile_model::DEFAULT_PROPERTIES_ANSWER_AFTER_S,
            properties_estimate: tactile_model::Estimate::default(),
            use_sim_time: false,
            remap: BTreeMap::new(),
        }
    }
}

impl NodeConfig {
    /// Reads a TOML config file (every key optional).
    pub fn from_toml_file(path: &Path) -> Result<NodeConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| RosError::io(path, e))?;
        NodeConfig::from_toml(&text).map_err(|reason| RosError::ConfigFile {
            path: path.to_path_buf(),
            reason,
        })
    }

    pub fn from_toml(text: &str) -> std::result::Result<NodeConfig, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Applies ROS 2 command-line arguments (everything from `--ros-args` on) as rcl does
    /// ([`crate::ros_args`]). Returns warnings to log.
    pub fn apply_ros_args(&mut self, args: &[String]) -> Result<Vec<String>> {
        crate::ros_args::RosArgs::parse(args)?.apply(self)
    }

    /// The parameters with their descriptors, each value checked against its range (as
    /// rclcpp refuses to declare a parameter whose override is outside it).
    pub fn parameter_table(&self) -> Result<Vec<(String, ParameterValue, Descriptor)>> {
        self.parameters()
            .into_iter()
            .map(|(name, value)| {
                let d = parameter_descriptor(name).ok_or_else(|| RosError::UnknownParameter {
                    name: name.to_string(),
                })?;
                if !d.range.admits(&value) {
                    return Err(RosError::parameter(
                        name,
                        format!("{value:?}"),
                        format!("outside its range {}", d.range),
                    ));
                }
                Ok((name.to_string(), value, d))
            })
            .collect()
    }

    /// Whether `name` is one of the node's parameters.
    pub fn is_parameter(name: &str) -> bool {
        NodeConfig::default()
            .parameters()
            .iter()
            .any(|(n, _)| *n == name)
    }

    /// Sets one parameter from its text value (YAML-ish: `true`, `3`, `0.5`, `"x"`).
    pub fn set_param(&mut self, name: &str, value: &str) -> Result<()> {
        let v = value.trim().trim_matches('"').trim_matches('\'');
        let bad = || RosError::parameter(name, format!("{value:?}"), "not a value it takes");
        let opt_path = |v: &str| (!v.is_empty()).then(|| PathBuf::from(v));
        match name {
            "node_name" => self.node_name = v.into(),
            "use_sim_time" => self.use_sim_time = parse_bool(v).ok_or_else(bad)?,
            "namespace" => self.namespace = v.into(),
            "layout" => self.layout = v.into(),
            "preset" => self.preset = v.into(),
            "object_model" => self.object_model = opt_path(v),
            "properties_model" => self.properties_model = opt_path(v),
            "taxel_response" => self.taxel_response = opt_path(v),
            "tactile_topic" => self.tactile_topic = v.into(),
            "joint_topic" => self.joint_topic = v.into(),
            "max_joint_age_ms" => self.max_joint_age_ms = v.parse().map_err(|_| bad())?,
            "missing_patch" => {
                self.missing_patch = match v {
                    "drop" => MissingPatchPolicy::Drop,
                    "zero-fill" | "zero_fill" => MissingPatchPolicy::ZeroFill,
                    _ => return Err(bad()),
                }
            }
            "unknown_joints" => {
                self.unknown_joints = match v {
                    "reject" => UnknownJointPolicy::Reject,
                    "ignore" => UnknownJointPolicy::Ignore,
                    _ => return Err(bad()),
                }
            }
            "qos_reliability" => {
                self.qos.reliability = Reliability::parse(v).ok_or_else(bad)?;
            }
            "qos_depth" => self.qos.depth = v.parse().map_err(|_| bad())?,
            "domain_id" => self.dds.domain_id = Some(v.parse().map_err(|_| bad())?),
            "interfaces" => {
                self.dds.interfaces = v
                    .trim_matches(|c| c == '[' || c == ']')
                    .split(',')
                    .map(|s| s.trim().trim_matches('"').trim_matches('\'').to_string())
                    .filter(|s| !s.is_empty())
                    .collect()
            }
            "publish_hand_frame" => self.publish_hand_frame = parse_bool(v).ok_or_else(bad)?,
            "frame_id" => self.frame_id = v.into(),
            "queue_depth" => self.queue_depth = v.parse().map_err(|_| bad())?,
            "inference_priority" => {
                self.inference_priority = v
                    .parse()
                    .ok()
                    .filter(|&p| p <= crate::sched::MAX_PRIORITY)
                    .ok_or_else(bad)?
            }
            "weights" => self.weights = Weights::parse(v).ok_or_else(bad)?,
            "diagnostics_period_s" => self.diagnostics_period_s = v.parse().map_err(|_| bad())?,
            DIAGNOSTICS_NO_INPUT_PARAMETER => {
                self.diagnostics_no_input_error_s = v.parse().map_err(|_| bad())?
            }
            DIAGNOSTICS_LATENCY_PARAMETER => {
                self.diagnostics_latency_budget_ms = v.parse().map_err(|_| bad())?
            }
            "hand_map_rate_hz" => self.hand_map_rate_hz = v.parse().map_err(|_| bad())?,
            "hand_map_saliency" => self.hand_map_saliency = parse_bool(v).ok_or_else(bad)?,
            "calibration_drift_tau_s" => {
                self.calibration_drift_tau_s = v
                    .parse()
                    .ok()
                    .filter(|t| drift_tau(*t).is_ok())
                    .ok_or_else(bad)?
            }
            "properties_answer_after_s" => {
                self.properties_answer_after_s = v
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s >= 0.0)
                    .ok_or_else(bad)?
            }
            "properties_estimate" => {
                self.properties_estimate = tactile_model::Estimate::parse(v).ok_or_else(bad)?
            }
            _ => {
                return Err(RosError::UnknownParameter {
                    name: name.to_string(),
                })
            }
        }
        Ok(())
    }

    /// The settings as ROS 2 parameters (declared on the node, so `ros2 param list/get`
    /// shows them).
    pub fn parameters(&self) -> Vec<(&'static str, ParameterValue)> {
        let s = |v: &str| ParameterValue::String(v.to_string());
        let p = |v: &Option<PathBuf>| {
            ParameterValue::String(
                v.as_ref()
                    .map(|p| p.display().to_string())
                    .unwrap_or_default(),
            )
        };
        vec![
            ("use_sim_time", ParameterValue::Boolean(self.use_sim_time)),
            ("layout", s(&self.layout)),
            ("preset", s(&self.preset)),
            ("object_model", p(&self.object_model)),
            ("properties_model", p(&self.properties_model)),
            ("taxel_response", p(&self.taxel_response)),
            ("weights", s(self.weights.as_str())),
            ("tactile_topic", s(&self.tactile_topic)),
            ("joint_topic", s(&self.joint_topic)),
            (
                "max_joint_age_ms",
                ParameterValue::Double(self.max_joint_age_ms),
            ),
            (
                "missing_patch",
                s(match self.missing_patch {
                    MissingPatchPolicy::Drop => "drop",
                    MissingPatchPolicy::ZeroFill => "zero-fill",
                }),
            ),
            (
                "unknown_joints",
                s(match self.unknown_joints {
                    UnknownJointPolicy::Reject => "reject",
                    UnknownJointPolicy::Ignore => "ignore",
                }),
            ),
            ("qos_reliability", s(self.qos.reliability.as_str())),
            ("qos_depth", ParameterValue::Integer(self.qos.depth as i64)),
            (
                "interfaces",
                ParameterValue::StringArray(self.dds.interfaces.clone()),
            ),
            (
                "publish_hand_frame",
                ParameterValue::Boolean(self.publish_hand_frame),
            ),
            ("frame_id", s(&self.frame_id)),
            (
                "queue_depth",
                ParameterValue::Integer(self.queue_depth as i64),
            ),
            (
                "inference_priority",
                ParameterValue::Integer(self.inference_priority as i64),
            ),
            (
                "diagnostics_period_s",
                ParameterValue::Double(self.diagnostics_period_s),
            ),
            (
                DIAGNOSTICS_NO_INPUT_PARAMETER,
                ParameterValue::Double(self.diagnostics_no_input_error_s),
            ),
            (
                DIAGNOSTICS_LATENCY_PARAMETER,
                ParameterValue::Double(self.diagnostics_latency_budget_ms),
            ),
            (
                "hand_map_rate_hz",
                ParameterValue::Double(self.hand_map_rate_hz),
            ),
            (
                "hand_map_saliency",
                ParameterValue::Boolean(self.hand_map_saliency),
            ),
            (
                DRIFT_TAU_PARAMETER,
                ParameterValue::Double(self.calibration_drift_tau_s),
            ),
            (
                "properties_answer_after_s",
                ParameterValue::Double(self.properties_answer_after_s),
            ),
            ("properties_estimate", s(self.properties_estimate.as_str())),
        ]
    }

    /// A topic name resolved against the namespace, then remapped.
    pub fn topic(&self, name: &str) -> String {
        let resolved = self.resolve(name);
        for (from, to) in &self.remap {
            if self.resolve(from) == resolved {
                return self.resolve(to);
            }
        }
        resolved
    }

    /// A name resolved as rcl does: absolute names stay, `~` is the node's fully qualified
    /// name (`~/tare` in `/left` of node `hand` is `/left/hand/tare`), others go under the
    /// namespace.
    fn resolve(&self, name: &str) -> String {
        let node = crate::dds::resolve(&self.namespace, &self.node_name);
        match name.strip_prefix('~') {
            Some("") => node,
            Some(rest) if rest.starts_with('/') => format!("{node}{rest}"),
            _ => crate::dds::resolve(&self.namespace, name),
        }
    }
}

/// What `ros2 param describe` says of each parameter: its description, whether a run-time
/// set is refused (all but the model files and the drift tracker: tactile reads the rest at
/// start), and its range. `None` for a name that is not a parameter.
pub fn parameter_descriptor(name: &str) -> Option<Descriptor> {
    let fixed = |description, range, constraints| Descriptor {
        description,
        read_only: true,
        range,
        constraints,
    };
    let int = |from, to| Range::Integer { from, to, step: 0 };
    let float = |from, to| Range::Float {
        from,
        to,
        step: 0.0,
    };
    Some(match name {
        "use_sim_time" => Descriptor {
            description: "stamp the outputs in ROS time from /clock (rosgraph_msgs/msg/Clock) instead of the system clock",
            read_only: false,
            range: Range::None,
            constraints: "",
        },
        "layout" => fixed("hand frame layout: a built-in name or a layout TOML file", Range::None, ""),
        "preset" => fixed("joint-name and topic preset of the layout", Range::None, ""),
        "object_model" | "properties_model" => Descriptor {
            description: if name == "object_model" {
                "object model file (.safetensors); a new file is loaded, checked against the layout and swapped in"
            } else {
                "properties model file (.safetensors); a new file is loaded, checked against the layout and swapped in"
            },
            read_only: false,
            range: Range::None,
            constraints: "a model file of the same task and layout; cannot be emptied at run time",
        },
        "taxel_response" => fixed(
            "the hand's taxel response file (tactile fit-response: each taxel's sensitivity and crosstalk, measured with known loads), applied after the tare; empty: none",
            Range::None,
            "",
        ),
        "weights" => fixed("weights of the forward pass", Range::None, "f32 or bf16"),
        "tactile_topic" => fixed("XELA SensStream input topic (empty: the preset's)", Range::None, ""),
        "joint_topic" => fixed("JointState input topic (empty: the preset's)", Range::None, ""),
        "max_joint_age_ms" => fixed(
            "a newest joint state older than this (ms) is not paired with a tactile message",
            float(0.0, 60_000.0),
            "",
        ),
        "missing_patch" => fixed(
            "a tactile message without every patch: drop the frame, or zero-fill the patch",
            Range::None,
            "drop or zero-fill",
        ),
        "unknown_joints" => fixed(
            "a joint state naming joints the preset lacks: reject it, or ignore those joints",
            Range::None,
            "reject or ignore",
        ),
        "qos_reliability" => fixed(
            "input QoS reliability",
            Range::None,
            "best-effort (sensor data: matches any publisher) or reliable",
        ),
        "qos_depth" => fixed("input QoS history depth", int(1, 10_000), ""),
        "interfaces" => fixed(
            "IP addresses of the network interfaces DDS uses (empty: all)",
            Range::None,
            "IP addresses or loopback",
        ),
        "publish_hand_frame" => fixed("also publish tactile/hand_frame (tactile_msgs/HandFrame)", Range::None, ""),
        "frame_id" => fixed("header.frame_id of the outputs", Range::None, ""),
        "queue_depth" => fixed(
            "frames that may wait for inference; when full the oldest is dropped (counted)",
            int(1, 1_000_000),
            "",
        ),
        "inference_priority" => fixed(
            "SCHED_FIFO priority of the inference thread (0: the normal scheduler)",
            int(0, i64::from(crate::sched::MAX_PRIORITY)),
            "needs CAP_SYS_NICE or an ulimit -r allowance; refused, /diagnostics says why",
        ),
        "diagnostics_period_s" => fixed("period of /diagnostics (s)", float(0.05, 3600.0), ""),
        DIAGNOSTICS_NO_INPUT_PARAMETER => fixed(
            "/diagnostics says ERROR when no tactile message has come for this long (s)",
            float(0.1, 3600.0),
            "",
        ),
        DIAGNOSTICS_LATENCY_PARAMETER => fixed(
            "/diagnostics says ERROR when the receive-to-publish latency p99 of a period exceeds this (ms); 0: the input's frame period",
            float(0.0, 60_000.0),
            "",
        ),
        "hand_map_rate_hz" => fixed(
            "pictures per second (of frame time) on tactile/hand_map (0: none)",
            float(0.0, 1000.0),
            "",
        ),
        "hand_map_saliency" => fixed(
            "draw the object model's Grad-CAM++ map beside the forces on tactile/hand_map",
            Range::None,
            "",
        ),
        DRIFT_TAU_PARAMETER => Descriptor {
            description: "time constant (s of frame time) of the calibration's drift tracker; 0: off",
            read_only: false,
            range: float(0.0, 1e9),
            constraints: "",
        },
        "properties_answer_after_s" => fixed(
            "seconds from a grasp's reference to a grasp-relative properties model's first answer (a model trained on later frames answers from those)",
            float(0.0, 3600.0),
            "",
        ),
        "properties_estimate" => fixed(
            "a grasp-relative properties model's answer: the mean of its logits over the grasp's answered frames so far, the mean of its probabilities, or the frame's own",
            Range::None,
            tactile_model::Estimate::NAMES,
        ),
        _ => return None,
    })
}

/// The parameter of the no-input threshold of `/diagnostics`.
pub const DIAGNOSTICS_NO_INPUT_PARAMETER: &str = "diagnostics_no_input_error_s";
/// The parameter of the latency budget of `/diagnostics`.
pub const DIAGNOSTICS_LATENCY_PARAMETER: &str = "diagnostics_latency_budget_ms";

/// The parameter of the drift tracker's time constant (changeable at run time).
pub const DRIFT_TAU_PARAMETER: &str = "calibration_drift_tau_s";

/// The driver's drift time constant from `calibration_drift_tau_s`: 0 is off (`None`), a
/// positive finite number of seconds is on; anything else is refused with the reason.
pub fn drift_tau(seconds: f64) -> std::result::Result<Option<f64>, String> {
    if seconds == 0.0 {
        Ok(None)
    } else if seconds.is_finite() && seconds > 0.0 {
        Ok(Some(seconds))
    } else {
        Err("expected a time constant in seconds (> 0), or 0 for no drift tracking".into())
    }
}

fn parse_bool(v: &str) -> Option<bool> {
    match v.to_ascii_lowercase().as_str() {
        "true" | "1" | "yes" | "on" => Some(true),
        "false" | "0" | "no" | "off" => Some(false),
        _ => None,
    }
}

impl NodeConfig {
    /// The configured models, or the bundled ones (`models/*object*.safetensors`,
    /// `models/*properties*.safetensors`) when none is configured, on the configured weights.
    pub fn load_models(&self, layout: &tactile_layout::Layout) -> Result<tactile_model::Models> {
        let (object, properties) = if self.object_model.is_none() && self.properties_model.is_none()
        {
            tactile_model::models::bundled()
        } else {
            (self.object_model.clone(), self.properties_model.clone())
        };
        if object.is_none() && properties.is_none() {
            return Err(RosError::NoModel {
                dir: tactile_model::models::bundled_dir(),
            });
        }
        let backend = match self.weights {
            Weights::F32 => tactile_model::Backend::Fast,
            Weights::Bf16 => tactile_model::Backend::FastBf16,
        };
        let answering = tactile_model::Answering {
            answer_after_s: self.properties_answer_after_s,
            estimate: self.properties_estimate,
        };
        Ok(
            tactile_model::Models::load(object.as_deref(), properties.as_deref(), layout, backend)?
                .with_answering(answering, layout)?,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_is_described_and_defaults_are_in_range() {
        let table = NodeConfig::default().parameter_table().unwrap();
        assert_eq!(table.len(), NodeConfig::default().parameters().len());
        let settable: Vec<&str> = table
            .iter()
            .filter(|(_, _, d)| !d.read_only)
            .map(|(n, _, _)| n.as_str())
            .collect();
        assert_eq!(
            settable,
            [
                "use_sim_time",
                "object_model",
                "properties_model",
                DRIFT_TAU_PARAMETER
            ]
        );
        assert!(table.iter().all(|(_, _, d)| !d.description.is_empty()));
        let mut c = NodeConfig::default();
        c.set_param("queue_depth", "0").unwrap();
        let e = c.parameter_table().unwrap_err().to_string();
        assert!(
            e.contains("queue_depth") && e.contains("1..=1000000"),
            "{e}"
        );
    }

    #[test]
    fn toml_and_ros_args() {
        let mut c = NodeConfig::from_toml(
            "namespace = \"/left\"\nmax_joint_age_ms = 20.0\n[qos]\nreliability = \"reliable\"\n[dds]\ndomain_id = 3\n",
        )
        .unwrap();
        assert_eq!(c.namespace, "/left");
        assert_eq!(c.qos.reliability, Reliability::Reliable);
        assert_eq!(c.dds.domain_id, Some(3));
        assert!(NodeConfig::from_toml("nope = 1").is_err());
        let args: Vec<String> = [
            "--ros-args",
            "-p",
            "publish_hand_frame:=true",
            "-p",
            "interfaces:=[127.0.0.1]",
            "-r",
            "__node:=hand",
            "-r",
            "/xServTopic:=/left/xServTopic",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        c.apply_ros_args(&args).unwrap();
        assert!(c.publish_hand_frame);
        assert_eq!(c.node_name, "hand");
        assert_eq!(c.dds.interfaces, vec!["127.0.0.1".to_string()]);
        assert_eq!(c.topic("/xServTopic"), "/left/xServTopic");
        assert_eq!(c.topic("tactile/object"), "/left/tactile/object");
        // `~` is the node's name: private names and remaps.
        assert_eq!(c.topic("~/tare"), "/left/hand/tare");
        c.remap.insert("~/tare".into(), "calibrate".into());
        assert_eq!(c.topic("/left/hand/tare"), "/left/calibrate");
        c.remap.remove("~/tare");
        assert!(c
            .apply_ros_args(&["--ros-args".into(), "-p".into(), "x:=1".into()])
            .is_err());
        // Model weights: from TOML, from a parameter, shown as one; a bad value refused.
        assert_eq!(c.weights, Weights::F32);
        assert_eq!(
            NodeConfig::from_toml("weights = \"bf16\"").unwrap().weights,
            Weights::Bf16
        );
        c.apply_ros_args(&["--ros-args".into(), "-p".into(), "weights:=bf16".into()])
            .unwrap();
        assert_eq!(c.weights, Weights::Bf16);
        assert!(c
            .parameters()
            .contains(&("weights", ParameterValue::String("bf16".into()))));
        assert!(c
            .apply_ros_args(&["--ros-args".into(), "-p".into(), "weights:=int8".into()])
            .is_err());
        // The inference thread's priority: 0 by default, 1-99 accepted, above refused.
        assert_eq!(c.inference_priority, 0);
        assert_eq!(
            NodeConfig::from_toml("inference_priority = 20")
                .unwrap()
                .inference_priority,
            20
        );
        let p = |v: &str| {
            vec![
                "--ros-args".into(),
                "-p".into(),
                format!("inference_priority:={v}"),
            ]
        };
        c.apply_ros_args(&p("99")).unwrap();
        assert_eq!(c.inference_priority, 99);
        assert!(c
            .parameters()
            .contains(&("inference_priority", ParameterValue::Integer(99))));
        for bad in ["100", "-1", "high"] {
            assert!(c.apply_ros_args(&p(bad)).is_err(), "{bad}");
        }
        assert_eq!(c.inference_priority, 99);
        // The drift tracker: off by default, seconds from -p, a parameter; bad values refused.
        assert_eq!(c.calibration_drift_tau_s, 0.0);
        assert_eq!(drift_tau(0.0), Ok(None));
        let d = |v: &str| {
            vec![
                "--ros-args".into(),
                "-p".into(),
                format!("calibration_drift_tau_s:={v}"),
            ]
        };
        c.apply_ros_args(&d("30.0")).unwrap();
        assert_eq!(c.calibration_drift_tau_s, 30.0);
        assert_eq!(drift_tau(c.calibration_drift_tau_s), Ok(Some(30.0)));
        assert!(c
            .parameters()
            .contains(&("calibration_drift_tau_s", ParameterValue::Double(30.0))));
        for bad in ["-1", "nan", "inf", "slow"] {
            assert!(c.apply_ros_args(&d(bad)).is_err(), "{bad}");
        }
        assert_eq!(c.calibration_drift_tau_s, 30.0);
        assert_eq!(
            NodeConfig::from_toml("calibration_drift_tau_s = 5.0")
                .unwrap()
                .calibration_drift_tau_s,
            5.0
        );
    }
}
