//! CDR round trips, golden bytes, limits and truncation for every generated message type.

use tactile_msgs::builtin_interfaces::msg::Time;
use tactile_msgs::cdr::{CdrError, Endian, Limits};
use tactile_msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use tactile_msgs::rosgraph_msgs::msg::Clock;
use tactile_msgs::sensor_msgs::msg::JointState;
use tactile_msgs::std_msgs::msg::{Header, String as StringMsg};
use tactile_msgs::tactile_msgs::msg::{HandFrame, TactileInference};
use tactile_msgs::vision_msgs::msg::{Classification, ObjectHypothesis};
use tactile_msgs::xela_server_ros2::msg::{Forces, SensStream, SensorFull, Taxel};
use tactile_msgs::RosMessage;

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: -3,
            nanosec: 999_999_999,
        },
        frame_id: frame.into(),
    }
}

fn sensor(pos: u8, n: u16) -> SensorFull {
    SensorFull {
        message: 5548,
        time: 1_695_696_620.896_769_8,
        model: "uSPa44".into(),
        sensor_pos: pos,
        taxels: (0..n)
            .map(|i| Taxel {
                x: 49331u16.wrapping_add(i),
                y: 17509,
                z: u16::MAX - i,
            })
            .collect(),
        forces: vec![Forces {
            x: -0.133,
            y: 0.5,
            z: 5.4,
        }],
    }
}

fn sens_stream() -> SensStream {
    SensStream {
        sensors: vec![sensor(1, 16), sensor(13, 24), sensor(15, 0)],
    }
}

fn joint_state() -> JointState {
    JointState {
        header: header("hand"),
        name: vec!["ah_joint00".into(), "ah_joint01".into(), "".into()],
        position: vec![0.25, -1.0, 1e-300],
        velocity: vec![f64::MAX],
        effort: vec![],
    }
}

fn tactile_inference() -> TactileInference {
    TactileInference {
        header: header(""),
        layout: "allegro-uskin".into(),
        object_model_id: "obj-1".into(),
        properties_model_id: "props-ü".into(),
        object_labels: vec!["ball".into(), "cup".into()],
        object_probabilities: vec![0.75, 0.25],
        object_class: 0,
        object_confidence: 0.75,
        property_labels: vec!["heaviness_low".into(); 9],
        property_probabilities: vec![0.1; 9],
        property_names: vec!["heaviness".into(), "softness".into(), "slipperiness".into()],
        property_levels: vec!["low".into(), "medium".into(), "high".into()],
        property_confidences: vec![0.5, 1.0 / 3.0, 0.9],
        receive_to_publish_ns: 1_234_567_890_123,
    }
}

/// Encodes in both byte orders, decodes, re-encodes, and checks that every strict prefix of
/// the encoding is an error (and never a panic).
fn check<M: RosMessage + PartialEq + std::fmt::Debug>(m: &M) {
    for endian in [Endian::Little, Endian::Big] {
        let bytes = m.encode_cdr(endian);
        let back =
            M::decode_cdr(&bytes).unwrap_or_else(|e| panic!("{} {endian:?}: {e}", M::TYPE_NAME));
        assert_eq!(&back, m, "{} {endian:?}", M::TYPE_NAME);
        assert_eq!(back.encode_cdr(endian), bytes);
        assert!(bytes.len() >= 4 + M::CDR_MIN_SIZE, "{}", M::TYPE_NAME);
        // Trailing padding is accepted.
        let mut padded = bytes.clone();
        padded.extend_from_slice(&[0, 0, 0]);
        assert_eq!(&M::decode_cdr(&padded).unwrap(), m);
        for len in 0..bytes.len() {
            assert!(
                M::decode_cdr(&bytes[..len]).is_err(),
                "{} {endian:?}: prefix of {len} of {} bytes decoded",
                M::TYPE_NAME,
                bytes.len()
            );
        }
    }
}

#[test]
fn round_trip_every_type() {
    check(&Time {
        sec: i32::MIN,
        nanosec: 7,
    });
    check(&Clock {
        clock: Time { sec: 1, nanosec: 2 },
    });
    check(&header("palm"));
    check(&StringMsg {
        data: "hello ✋".into(),
    });
    check(&joint_state());
    check(&KeyValue {
        key: "rate_hz".into(),
        value: "100".into(),
    });
    let status = DiagnosticStatus {
        level: DiagnosticStatus::WARN,
        name: "tactile: input".into(),
        message: "patch 3 stale".into(),
        hardware_id: "xela-1".into(),
        values: vec![
            KeyValue {
                key: "a".into(),
                value: "".into(),
            },
            KeyValue {
                key: "bb".into(),
                value: "ccc".into(),
            },
        ],
    };
    check(&status);
    check(&DiagnosticArray {
        header: header("x"),
        status: vec![status.clone(), DiagnosticStatus::default(), status],
    });
    let hyp = ObjectHypothesis {
        class_id: "mug".into(),
        score: 0.875,
    };
    check(&hyp);
    check(&Classification {
        header: header("y"),
        results: vec![hyp.clone(), ObjectHypothesis::default(), hyp],
    });
    check(&Taxel {
        x: 1,
        y: 2,
        z: 65535,
    });
    check(&Forces {
        x: f32::MIN,
        y: -0.0,
        z: 1.5,
    });
    check(&sensor(4, 16));
    check(&sens_stream());
    check(&HandFrame {
        header: header("hand"),
        layout: "allegro-uskin".into(),
        layout_hash: "0123abcd".into(),
        data: (0..880).map(|i| i as f32 / 880.0).collect(),
    });
    check(&tactile_inference());
    // Defaults too (all-empty sequences and strings).
    check(&SensStream::default());
    check(&TactileInference::default());
}

// The golden bytes below were written by hand from the CDR rules, and PyPI rosbags 0.11
// (`serialize_cdr`, types registered from the .msg files in msgs/) produces the same bytes.

#[test]
fn golden_sens_stream() {
    let m = SensStream {
        sensors: vec![SensorFull {
            message: 7,
            time: 0.5,
            model: "uSPa44".into(),
            sensor_pos: 3,
            taxels: vec![
                Taxel { x: 1, y: 2, z: 3 },
                Taxel {
                    x: 0xffff,
                    y: 0,
                    z: 0x1234,
                },
            ],
            forces: vec![Forces {
                x: 1.0,
                y: -1.0,
                z: 0.5,
            }],
        }],
    };
    #[rustfmt::skip]
    let le: &[u8] = &[
        0x00, 0x01, 0x00, 0x00,                         // header: CDR little endian
        0x01, 0x00, 0x00, 0x00,                         // 0: sensors count 1
        0x07, 0x00, 0x00, 0x00,                         // 4: message
        0, 0, 0, 0, 0, 0, 0xe0, 0x3f,                   // 8: time 0.5 (8-aligned in payload)
        0x07, 0x00, 0x00, 0x00,                         // 16: model length incl. NUL
        b'u', b'S', b'P', b'a', b'4', b'4', 0x00,       // 20
        0x03,                                           // 27: sensor_pos
        0x02, 0x00, 0x00, 0x00,                         // 28: taxels count
        0x01, 0x00, 0x02, 0x00, 0x03, 0x00,             // 32
        0xff, 0xff, 0x00, 0x00, 0x34, 0x12,             // 38
        0x01, 0x00, 0x00, 0x00,                         // 44: forces count
        0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x80, 0xbf, 0x00, 0x00, 0x00, 0x3f, // 48
    ];
    #[rustfmt::skip]
    let be: &[u8] = &[
        0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x01,
        0x00, 0x00, 0x00, 0x07,
        0x3f, 0xe0, 0, 0, 0, 0, 0, 0,
        0x00, 0x00, 0x00, 0x07,
        b'u', b'S', b'P', b'a', b'4', b'4', 0x00,
        0x03,
        0x00, 0x00, 0x00, 0x02,
        0x00, 0x01, 0x00, 0x02, 0x00, 0x03,
        0xff, 0xff, 0x00, 0x00, 0x12, 0x34,
        0x00, 0x00, 0x00, 0x01,
        0x3f, 0x80, 0x00, 0x00, 0xbf, 0x80, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x00,
    ];
    assert_eq!(m.encode_cdr(Endian::Little), le);
    assert_eq!(m.encode_cdr(Endian::Big), be);
    assert_eq!(SensStream::decode_cdr(le).unwrap(), m);
    assert_eq!(SensStream::decode_cdr(be).unwrap(), m);
    // Options bytes are ignored on read.
    let mut opts = le.to_vec();
    opts[2] = 0x12;
    opts[3] = 0x03;
    assert_eq!(SensStream::decode_cdr(&opts).unwrap(), m);
}

#[test]
fn golden_joint_state() {
    let m = JointState {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "abcde".into(),
        },
        name: vec!["j0".into()],
        position: vec![1.5],
        velocity: vec![-2.0],
        effort: vec![],
    };
    #[rustfmt::skip]
    let le: &[u8] = &[
        0x00, 0x01, 0x00, 0x00,             // header
        0x01, 0x00, 0x00, 0x00,             // 0: stamp.sec
        0x02, 0x00, 0x00, 0x00,             // 4: stamp.nanosec
        0x06, 0x00, 0x00, 0x00,             // 8: frame_id length
        b'a', b'b', b'c', b'd', b'e', 0x00, // 12
        0x00, 0x00,                         // 18: padding to 4
        0x01, 0x00, 0x00, 0x00,             // 20: name count
        0x03, 0x00, 0x00, 0x00,             // 24: "j0" length
        b'j', b'0', 0x00,                   // 28
        0x00,                               // 31: padding to 4
        0x01, 0x00, 0x00, 0x00,             // 32: position count
        0x00, 0x00, 0x00, 0x00,             // 36: padding to 8 (relative to after the header)
        0, 0, 0, 0, 0, 0, 0xf8, 0x3f,       // 40: 1.5
        0x01, 0x00, 0x00, 0x00,             // 48: velocity count
        0x00, 0x00, 0x00, 0x00,             // 52: padding to 8
        0, 0, 0, 0, 0, 0, 0x00, 0xc0,       // 56: -2.0
        0x00, 0x00, 0x00, 0x00,             // 64: effort count
    ];
    assert_eq!(m.encode_cdr(Endian::Little), le);
    assert_eq!(JointState::decode_cdr(le).unwrap(), m);
}

#[test]
fn huge_counts_are_rejected_without_allocating() {
    // A SensStream with one sensor claiming 10^9 taxels.
    let mut bytes = SensStream {
        sensors: vec![SensorFull::default()],
    }
    .encode_cdr(Endian::Little);
    let at = bytes.len() - 8; // taxels count, then forces count
    bytes[at..at + 4].copy_from_slice(&1_000_000_000u32.to_le_bytes());
    assert_eq!(
        SensStream::decode_cdr(&bytes),
        Err(CdrError::SequenceTooLong {
            len: 1_000_000_000,
            limit: 1 << 20
        })
    );
    // Even with no limits the remaining bytes bound the count before any allocation.
    let open = Limits {
        max_sequence_len: u32::MAX,
        max_string_len: u32::MAX,
    };
    assert!(matches!(
        SensStream::decode_cdr_with(&bytes, &open),
        Err(CdrError::Truncated { .. })
    ));
    // The outer sequence too.
    let bytes = [0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff];
    assert!(matches!(
        SensStream::decode_cdr_with(&bytes, &open),
        Err(CdrError::Truncated { .. })
    ));
    // Tighter limits apply.
    let tight = Limits {
        max_sequence_len: 2,
        max_string_len: 3,
    };
    assert_eq!(
        SensStream::decode_cdr_with(&sens_stream().encode_cdr(Endian::Big), &tight),
        Err(CdrError::SequenceTooLong { len: 3, limit: 2 })
    );
    assert_eq!(
        JointState::decode_cdr_with(&joint_state().encode_cdr(Endian::Little), &tight),
        Err(CdrError::StringTooLong { len: 4, limit: 3 })
    );
}

#[test]
fn encapsulations() {
    let mut bytes = joint_state().encode_cdr(Endian::Little);
    bytes[1] = 0x09;
    assert_eq!(
        JointState::decode_cdr(&bytes),
        Err(CdrError::Xcdr2Unsupported { id: 9 })
    );
    bytes[1] = 0x03;
    assert_eq!(
        JointState::decode_cdr(&bytes),
        Err(CdrError::BadEncapsulation { id: 3 })
    );
    // An all-zero payload (seen from DDS) is a valid, empty SensStream.
    assert_eq!(
        SensStream::decode_cdr(&[0, 1, 0, 0, 0, 0, 0, 0]).unwrap(),
        SensStream::default()
    );
}

#[test]
fn corrupted_input_never_panics() {
    // Deterministic byte flips over valid encodings: every outcome is Ok or Err, not a panic.
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let inputs = [
        sens_stream().encode_cdr(Endian::Little),
        joint_state().encode_cdr(Endian::Big),
        tactile_inference().encode_cdr(Endian::Little),
    ];
    for input in &inputs {
        for _ in 0..2000 {
            let mut b = input.clone();
            for _ in 0..1 + next() % 4 {
                let i = 4 + (next() as usize) % (b.len() - 4);
                b[i] = next() as u8;
            }
            let _ = SensStream::decode_cdr(&b);
            let _ = JointState::decode_cdr(&b);
            let _ = TactileInference::decode_cdr(&b);
            let _ = DiagnosticArray::decode_cdr(&b);
        }
    }
}

#[test]
fn serde_field_order_follows_the_msg() {
    fn order<M: RosMessage + serde::Serialize + Default>() {
        let json = serde_json::to_string(&M::default()).unwrap();
        let mut last = 0;
        for (name, _) in M::FIELDS {
            let at = json
                .find(&format!("\"{name}\":"))
                .unwrap_or_else(|| panic!("{}: {name} missing in {json}", M::TYPE_NAME));
            assert!(at >= last, "{}: {name} out of order", M::TYPE_NAME);
            last = at;
        }
    }
    order::<SensorFull>();
    order::<JointState>();
    order::<TactileInference>();
    order::<DiagnosticStatus>();
}
