//! The daemon's side of the driver's taxel calibration ([`tactile_driver::Calibration`]):
//! the `~/tare` service (`std_srvs/srv/Trigger`), the log line of the first tare, and the
//! calibration part of `/diagnostics`.
//!
//! The driver lives on the receive task, so the service is served there too: its request
//! stream is one more branch of the receive loop's `select!`, and each request is answered
//! with [`Tare::request`] from the driver's state at that moment (between two tactile
//! messages), with no lock and nothing shared.

use tactile_driver::{CalibrationMode, Driver};
use tactile_msgs::diagnostic_msgs::msg::{DiagnosticArray, KeyValue};

/// The service's name relative to the node (`~/tare`: `/<ns>/<node>/tare`).
pub const TARE_SERVICE: &str = "tare";
/// Package and name of the service type, `std_srvs/srv/Trigger`.
pub const TRIGGER_TYPE: (&str, &str) = ("std_srvs", "Trigger");

/// `std_srvs/srv/Trigger` request: empty. An empty ROS structure is serialised as one
/// `uint8 structure_needs_at_least_one_member` (what rosidl generates).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for TriggerRequest {}

/// `std_srvs/srv/Trigger` response.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TriggerResponse {
    /// Whether the tare was taken.
    pub success: bool,
    /// What happened: the tare's stamp, or why it was refused.
    pub message: String,
}
impl ros2_client::Message for TriggerResponse {}

/// A frame stamp as `<seconds>.<nanoseconds>`.
fn stamp_text(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// What the node remembers about the tares, beside the driver's own counters.
#[derive(Debug, Default)]
pub struct Tare {
    /// `tares_taken` when last looked at: a change is a tare the driver took by itself.
    tares_seen: u64,
    /// The newest tare's result, one line; empty before the first.
    last_result: String,
    /// The resolved service name, for messages.
    service: String,
}

impl Tare {
    pub fn new(driver: &Driver, service: String) -> Tare {
        let s = driver.calibration().status();
        Tare {
            tares_seen: s.tares_taken,
            last_result: String::new(),
            service,
        }
    }

    /// After each tactile message: notices (and logs) a tare the driver took by itself, the
    /// first one at the first quiet window. A comparison of two counters otherwise.
    #[inline]
    pub fn after_message(&mut self, driver: &Driver) {
        if driver.calibration().status().tares_taken != self.tares_seen {
            self.noticed(driver, "automatic, the first quiet window");
        }
    }

    #[cold]
    fn noticed(&mut self, driver: &Driver, how: &str) {
        let s = driver.calibration().status();
        self.tares_seen = s.tares_taken;
        let stamp = s.tare_stamp_ns.unwrap_or(0);
        self.last_result = format!("taken at {} ({how})", stamp_text(stamp));
        tracing::info!(
            stamp = %stamp_text(stamp),
            mode = %s.config.mode,
            window = s.config.window_frames,
            tares = s.tares_taken,
            "tare taken ({how}): the mean of the last {} complete tactile messages",
            s.config.window_frames
        );
    }

    /// A `~/tare` request: a tare from the newest window, or the reason it was refused
    /// (the hand touches something, moves, or too few messages have arrived).
    pub fn request(&mut self, driver: &mut Driver) -> TriggerResponse {
        match driver.request_tare() {
            Ok(stamp) => {
                self.noticed(driver, "requested");
                let s = driver.calibration().status();
                let mut message = format!(
                    "tare taken at {} (frame stamp, s): the mean of the last {} complete tactile messages; {} tare(s) taken since start",
                    stamp_text(stamp),
                    s.config.window_frames,
                    s.tares_taken
                );
                if s.config.mode == CalibrationMode::Raw {
                    message.push_str(
                        "; calibration mode raw (the models' training frames were not tared): it sets the contact threshold only, nothing is subtracted",
                    );
                }
                TriggerResponse {
                    success: true,
                    message,
                }
            }
            Err(refusal) => {
                let message = refusal.to_string();
                tracing::info!("tare refused: {message}");
                self.last_result = format!("refused: {message}");
                TriggerResponse {
                    success: false,
                    message,
                }
            }
        }
    }

    /// Adds the calibration values to a diagnostics message and warns while tare mode has
    /// no tare yet (frames are dropped) or frames went below the current tare (it was taken
    /// under load).
    pub fn annotate(&self, msg: &mut DiagnosticArray, driver: &Driver) {
        let s = driver.calibration().status();
        let age = match (s.tare_stamp_ns, s.last_stamp_ns) {
            (Some(t), Some(l)) => format!("{:.1}", l.saturating_sub(t) as f64 / 1e9),
            _ => String::new(),
        };
        let values = [
            ("calibration_mode", s.config.mode.to_string()),
            ("calibration_tared", s.tare_stamp_ns.is_some().to_string()),
            ("calibration_tare_age_s", age),
            ("calibration_tares_taken", s.tares_taken.to_string()),
            ("calibration_tares_refused", s.tares_refused.to_string()),
            ("calibration_last_tare", self.last_result.clone()),
            ("calibration_touching", s.touching.to_string()),
            ("calibration_frames_touching", s.frames_touching.to_string()),
            ("calibration_below_tare", s.below_tare.to_string()),
            (
                "calibration_drift_tau_s",
                s.config
                    .drift_time_constant_s
                    .map_or_else(|| "off".to_string(), |t| t.to_string()),
            ),
            (
                "calibration_taxel_response",
                driver
                    .calibration()
                    .response_hand()
                    .map_or_else(|| "none".to_string(), |h| format!("hand {h}")),
            ),
        ];
        if let Some(status) = msg.status.first_mut() {
            status
                .values
                .extend(values.into_iter().map(|(k, value)| KeyValue {
                    key: k.to_string(),
                    value,
                }));
        }
        if s.config.mode == CalibrationMode::Tare && s.tare_stamp_ns.is_none() {
            crate::health::warn(
                msg,
                &format!(
                    "not tared yet: frames are dropped until {} complete tactile messages in a row are quiet (hand idle)",
                    s.config.window_frames
                ),
            );
        }
        let below = s.below_current_tare;
        if below > 0 {
            crate::health::warn(
                msg,
                &format!(
                    "tare taken under load: {below} frame(s) since it had a taxel z more than {:.0} counts below its tare; call {} with the hand idle",
                    s.config.contact_counts, self.service
                ),
            );
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::sync::Arc;
    use tactile_driver::{CalibrationConfig, DriverConfig};
    use tactile_layout::Layout;

    /// A hand's SensStream (every patch, raw counts about 30 000 with a few counts of noise;
    /// `press`: the index tip's z 3 000 counts higher) and a JointState, as CDR.
    pub(crate) fn hand_messages(layout: &Layout, k: usize, press: bool) -> (Vec<u8>, Vec<u8>) {
        use tactile_msgs::cdr::Endian;
        use tactile_msgs::sensor_msgs::msg::JointState;
        use tactile_msgs::xela_server_ros2::msg::{SensStream, SensorFull, Taxel};
        use tactile_msgs::RosMessage;
        let sensors = (1..=255u8)
            .filter_map(|pos| layout.patch_for_sensor_pos(pos).map(|p| (pos, p)))
            .map(|(pos, p)| SensorFull {
                sensor_pos: pos,
                taxels: (0..layout.patches()[p].taxels())
                    .map(|t| {
                        let noise = ((t * 7 + k * 13 + pos as usize) % 9) as u16;
                        let z = if press && p == 0 { 33_000 } else { 30_000 };
                        Taxel {
                            x: 30_000 + noise,
                            y: 29_000 + noise,
                            z: z + noise,
                        }
                    })
                    .collect(),
                ..Default::default()
            })
            .collect();
        let preset = layout.preset(tactile_layout::DEFAULT_PRESET).unwrap();
        let joints = JointState {
            name: preset.joint_names.clone(),
            position: (0..preset.joint_names.len())
                .map(|j| 0.1 + 0.01 * j as f64)
                .collect(),
            ..Default::default()
        };
        (
            SensStream { sensors }.encode_cdr(Endian::Little),
            joints.encode_cdr(Endian::Little),
        )
    }

    fn driver(mode: CalibrationMode) -> (Arc<Layout>, Driver) {
        let layout = Arc::new(Layout::default_layout().unwrap());
        let preset = layout
            .preset(tactile_layout::DEFAULT_PRESET)
            .unwrap()
            .clone();
        let d = Driver::new(
            layout.clone(),
            &preset,
            DriverConfig {
                calibration: CalibrationConfig::new(mode),
                ..DriverConfig::default()
            },
        )
        .unwrap();
        (layout, d)
    }

    fn feed(layout: &Layout, d: &mut Driver, t: &mut Tare, k: usize, press: bool) -> bool {
        let (tactile, joints) = hand_messages(layout, k, press);
        let stamp = 1_000_000_000 + k as u64 * 10_000_000;
        d.on_joint_state(stamp, &joints).unwrap();
        let ok = d.on_tactile(stamp, &tactile).is_ok();
        t.after_message(d);
        ok
    }

    fn diagnostics(t: &Tare, d: &Driver) -> DiagnosticArray {
        let mut msg = DiagnosticArray {
            status: vec![Default::default()],
            ..Default::default()
        };
        msg.status[0].message = "ok".into();
        t.annotate(&mut msg, d);
        msg
    }

    fn value<'a>(msg: &'a DiagnosticArray, key: &str) -> &'a str {
        msg.status[0]
            .values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
            .unwrap_or_else(|| panic!("no {key}"))
    }

    #[test]
    fn tare_mode_warns_until_tared_then_serves_requests() {
        let (layout, mut d) = driver(CalibrationMode::Tare);
        let mut t = Tare::new(&d, "/tactile/tare".into());
        let msg = diagnostics(&t, &d);
        assert_eq!(msg.status[0].level, 1);
        assert!(msg.status[0].message.contains("not tared yet"), "{msg:?}");
        assert_eq!(value(&msg, "calibration_mode"), "tare");
        assert_eq!(value(&msg, "calibration_tared"), "false");
        assert_eq!(value(&msg, "calibration_tare_age_s"), "");
        assert_eq!(value(&msg, "calibration_taxel_response"), "none");
        assert_eq!(value(&msg, "calibration_drift_tau_s"), "off");
        // Too few messages for a tare yet: refused, with the reason.
        feed(&layout, &mut d, &mut t, 0, false);
        let r = t.request(&mut d);
        assert!(!r.success && r.message.contains("only 1 of the 5"), "{r:?}");
        // Frames are dropped until the first quiet window, then flow.
        let made: Vec<bool> = (1..12)
            .map(|k| feed(&layout, &mut d, &mut t, k, false))
            .collect();
        assert_eq!(made.iter().filter(|m| !**m).count(), 3, "{made:?}");
        let msg = diagnostics(&t, &d);
        assert_eq!(msg.status[0].level, 0, "{msg:?}");
        assert_eq!(value(&msg, "calibration_tared"), "true");
        assert_eq!(value(&msg, "calibration_tare_age_s"), "0.1");
        assert_eq!(value(&msg, "calibration_tares_taken"), "1");
        assert_eq!(value(&msg, "calibration_tares_refused"), "1");
        assert!(value(&msg, "calibration_last_tare").starts_with("taken at 1.040000000 (automatic"));
        // Idle: a request succeeds.
        let r = t.request(&mut d);
        assert!(r.success, "{r:?}");
        assert!(
            r.message
                .starts_with("tare taken at 1.110000000 (frame stamp, s)"),
            "{r:?}"
        );
        assert!(!r.message.contains("raw"));
        // Pressed: refused, the touching taxel named.
        for k in 12..20 {
            assert!(feed(&layout, &mut d, &mut t, k, true));
        }
        let r = t.request(&mut d);
        assert!(!r.success, "{r:?}");
        assert!(
            r.message.starts_with("the hand is touching: index"),
            "{r:?}"
        );
        let msg = diagnostics(&t, &d);
        assert_eq!(value(&msg, "calibration_touching"), "true");
        assert_eq!(value(&msg, "calibration_frames_touching"), "8");
        assert_eq!(value(&msg, "calibration_tares_taken"), "2");
        assert_eq!(value(&msg, "calibration_tares_refused"), "2");
        assert!(value(&msg, "calibration_last_tare").starts_with("refused: the hand is touching"));
        assert_eq!(msg.status[0].level, 0, "touching is no problem");
    }

    #[test]
    fn a_tare_under_load_warns_until_a_new_one() {
        let (layout, mut d) = driver(CalibrationMode::Tare);
        let mut t = Tare::new(&d, "/tactile/tare".into());
        // A still grasp at start-up: the first tare is taken pressed.
        for k in 0..6 {
            feed(&layout, &mut d, &mut t, k, true);
        }
        for k in 6..16 {
            feed(&layout, &mut d, &mut t, k, false);
        }
        let msg = diagnostics(&t, &d);
        assert_eq!(value(&msg, "calibration_below_tare"), "10");
        assert_eq!(msg.status[0].level, 1);
        assert!(
            msg.status[0]
                .message
                .contains("tare taken under load: 10 frame(s)")
                && msg.status[0]
                    .message
                    .contains("call /tactile/tare with the hand idle"),
            "{msg:?}"
        );
        // Released and idle: a new tare fixes it; the total stays, the warning goes.
        assert!(t.request(&mut d).success);
        feed(&layout, &mut d, &mut t, 16, false);
        let msg = diagnostics(&t, &d);
        assert_eq!(value(&msg, "calibration_below_tare"), "10");
        assert_eq!(msg.status[0].level, 0, "{msg:?}");
    }

    #[test]
    fn raw_mode_says_the_tare_is_for_contact_only() {
        let (layout, mut d) = driver(CalibrationMode::Raw);
        let mut t = Tare::new(&d, "/tactile/tare".into());
        assert_eq!(
            diagnostics(&t, &d).status[0].level,
            0,
            "raw mode needs no tare"
        );
        for k in 0..8 {
            assert!(
                feed(&layout, &mut d, &mut t, k, false),
                "raw frames flow at once"
            );
        }
        d.set_drift_time_constant(Some(45.0));
        let r = t.request(&mut d);
        assert!(
            r.success && r.message.contains("calibration mode raw"),
            "{r:?}"
        );
        let msg = diagnostics(&t, &d);
        assert_eq!(value(&msg, "calibration_mode"), "raw");
        assert_eq!(value(&msg, "calibration_drift_tau_s"), "45");
    }

    #[test]
    fn trigger_types_follow_the_reference_srv() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../msgs/reference/std_srvs/srv/Trigger.srv");
        let text = std::fs::read_to_string(&path).unwrap();
        let fields = |part: &str| -> Vec<(String, String)> {
            part.lines()
                .map(|l| l.split('#').next().unwrap().trim())
                .filter(|l| !l.is_empty())
                .map(|l| {
                    let mut w = l.split_whitespace();
                    let ty = w.next().unwrap().to_string();
                    (ty, w.next().unwrap().to_string())
                })
                .collect()
        };
        let (request, response) = text.split_once("---").unwrap();
        assert!(fields(request).is_empty(), "an empty request");
        assert_eq!(
            fields(response),
            [
                ("bool".to_string(), "success".to_string()),
                ("string".to_string(), "message".to_string())
            ]
        );
        let r = TriggerResponse {
            success: true,
            message: "m".into(),
        };
        // Field order as serialised: success, then message.
        let json = serde_json::to_string(&r).unwrap();
        assert_eq!(json, r#"{"success":true,"message":"m"}"#);
    }

    #[test]
    fn trigger_types_encode_as_ros_does() {
        use ros2_client::dds::rustdds::no_key::SerializerAdapter;
        use ros2_client::dds::rustdds::CDRSerializerAdapter;
        fn cdr<T: serde::Serialize>(v: &T) -> Vec<u8> {
            CDRSerializerAdapter::<T>::to_bytes(v).unwrap().to_vec()
        }
        // An empty request is one byte; the response a bool then a string.
        assert_eq!(cdr(&TriggerRequest::default()), [0]);
        let resp = TriggerResponse {
            success: true,
            message: "ok".into(),
        };
        assert_eq!(cdr(&resp), [1, 0, 0, 0, 3, 0, 0, 0, b'o', b'k', 0]);
    }
}
