//! Cross-implementation tests against PyPI `rosbags`, code nobody here wrote: messages it
//! serialises and bags it writes are read by this project with identical values, and bags this
//! project writes are read by rosbags with identical messages.

mod common;

use std::sync::Arc;

use serde_json::Value;
use tactile_bag::{Bag, BagWriter, TopicSpec, WriteOptions};
use tactile_driver::{Driver, DriverConfig};
use tactile_layout::Layout;
use tactile_msgs::cdr::Endian;
use tactile_msgs::sensor_msgs::msg::JointState;
use tactile_msgs::std_msgs;
use tactile_msgs::xela_server_ros2::msg::{Forces, SensStream, SensorFull, Taxel};
use tactile_msgs::RosMessage;

fn rosbags_fixture(storage: &str) -> (tempfile::TempDir, Vec<Value>) {
    let dir = tempfile::tempdir().unwrap();
    common::run_python(
        "make_rosbags_fixture.py",
        &[
            dir.path().to_str().unwrap(),
            "--storage",
            storage,
            "--messages",
            "30",
        ],
    );
    let expected: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("expected.json")).unwrap())
            .unwrap();
    (dir, expected)
}

fn check_rosbags_messages_decode_identically(storage: &str) {
    let (dir, expected) = rosbags_fixture(storage);
    let bag = Bag::open(dir.path().join("bag")).unwrap();
    assert_eq!(bag.storage().to_string(), storage);
    let messages: Vec<_> = bag.messages().unwrap().map(|m| m.unwrap()).collect();
    assert_eq!(messages.len(), expected.len());
    for (m, e) in messages.iter().zip(&expected) {
        let topic = &bag.topics()[m.topic].name;
        assert_eq!(topic, e["topic"].as_str().unwrap());
        assert_eq!(m.log_time_ns, e["log_time_ns"].as_u64().unwrap());
        let little = e["little_endian"].as_bool().unwrap();
        assert_eq!(
            m.data[1],
            if little { 1 } else { 0 },
            "encapsulation of {topic}"
        );
        if topic == "/joint_states" {
            let js = JointState::decode_cdr(&m.data).unwrap();
            assert_eq!(js.header.frame_id, e["frame_id"].as_str().unwrap());
            assert_eq!(js.header.stamp.sec as u64, e["stamp_sec"].as_u64().unwrap());
            assert_eq!(
                js.header.stamp.nanosec as u64,
                e["stamp_nanosec"].as_u64().unwrap()
            );
            let names: Vec<&str> = e["name"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap())
                .collect();
            assert_eq!(js.name, names);
            let pos: Vec<f64> = e["position"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(js.position, pos);
            let vel: Vec<f64> = e["velocity"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(js.velocity, vel);
            assert!(js.effort.is_empty());
        } else {
            let s = SensStream::decode_cdr(&m.data).unwrap();
            let es = e["sensors"].as_array().unwrap();
            assert_eq!(s.sensors.len(), es.len());
            for (sensor, es) in s.sensors.iter().zip(es) {
                assert_eq!(sensor.sensor_pos as u64, es["sensor_pos"].as_u64().unwrap());
                assert_eq!(sensor.message as u64, es["message"].as_u64().unwrap());
                assert_eq!(sensor.time, es["time"].as_f64().unwrap());
                assert_eq!(sensor.model, es["model"].as_str().unwrap());
                let taxels: Vec<Taxel> = es["taxels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|t| Taxel {
                        x: t[0].as_u64().unwrap() as u16,
                        y: t[1].as_u64().unwrap() as u16,
                        z: t[2].as_u64().unwrap() as u16,
                    })
                    .collect();
                assert_eq!(sensor.taxels, taxels);
                let forces: Vec<Forces> = es["forces"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|f| Forces {
                        x: f[0].as_f64().unwrap() as f32,
                        y: f[1].as_f64().unwrap() as f32,
                        z: f[2].as_f64().unwrap() as f32,
                    })
                    .collect();
                assert_eq!(sensor.forces, forces);
            }
        }
    }

    // The same messages through the driver: every frame made, values where the layout says.
    let layout = Arc::new(Layout::default_layout().unwrap());
    let preset = layout.preset("allegro-ros2").unwrap().clone();
    let mut driver = Driver::new(layout.clone(), &preset, DriverConfig::default()).unwrap();
    let mut frames = Vec::new();
    for m in &messages {
        if bag.topics()[m.topic].name == "/xServTopic" {
            frames.push(driver.on_tactile(m.log_time_ns, &m.data).unwrap());
        } else {
            driver.on_joint_state(m.log_time_ns, &m.data).unwrap();
        }
    }
    let tactile: Vec<&Value> = expected
        .iter()
        .filter(|e| e["topic"] == "/xServTopic")
        .collect();
    let joints: Vec<&Value> = expected
        .iter()
        .filter(|e| e["topic"] == "/joint_states")
        .collect();
    assert_eq!(frames.len(), tactile.len());
    for ((f, e), j) in frames.iter().zip(&tactile).zip(&joints) {
        for es in e["sensors"].as_array().unwrap() {
            let p = layout
                .patch_for_sensor_pos(es["sensor_pos"].as_u64().unwrap() as u8)
                .unwrap();
            for (k, t) in es["taxels"].as_array().unwrap().iter().enumerate() {
                for axis in 0..3 {
                    let raw = t[axis].as_u64().unwrap() as f32;
                    assert_eq!(f.data[layout.taxel_index(p, k, axis)], raw / 65535.0);
                }
            }
        }
        for (name, q) in j["name"]
            .as_array()
            .unwrap()
            .iter()
            .zip(j["position"].as_array().unwrap())
        {
            let slot = preset
                .joint_names
                .iter()
                .position(|n| n == name.as_str().unwrap())
                .unwrap();
            assert_eq!(
                f.data[864 + slot],
                layout.joints()[slot].normalise(q.as_f64().unwrap())
            );
        }
    }
    assert_eq!(
        driver.stats().rejected_total() + driver.stats().dropped_total(),
        0
    );

    // And through the CLI: one JSON line per frame, nothing rejected.
    let out = common::tactile()
        .args(["frames", dir.path().join("bag").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), frames.len());
    for (l, f) in lines.iter().zip(&frames) {
        assert_eq!(l["stamp_ns"].as_u64().unwrap(), f.stamp_ns);
        let v: Vec<f32> = l["frame"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(v, f.data);
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("frames: {} made", frames.len())),
        "{stderr}"
    );
    assert!(stderr.contains("rejected: 0 (none)"), "{stderr}");
}

#[test]
fn rosbags_mcap_bag_decodes_identically() {
    check_rosbags_messages_decode_identically("mcap");
}

#[test]
fn rosbags_sqlite3_bag_decodes_identically() {
    check_rosbags_messages_decode_identically("sqlite3");
}

fn sample_stream(i: u32) -> SensStream {
    SensStream {
        sensors: (1..=15u8)
            .map(|pos| SensorFull {
                message: i,
                time: 1.25 + i as f64,
                model: format!("uSPa{pos}"),
                sensor_pos: pos,
                taxels: (0..16u16)
                    .map(|k| Taxel {
                        x: 30_000 + k + i as u16,
                        y: 31_000 + pos as u16,
                        z: 32_000 + k * 7,
                    })
                    .collect(),
                forces: if i.is_multiple_of(2) {
                    Vec::new()
                } else {
                    vec![Forces {
                        x: 0.5,
                        y: -0.25,
                        z: 3.0,
                    }]
                },
            })
            .collect(),
    }
}

#[test]
fn rosbags_reads_a_bag_this_project_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("written");
    let mut w = BagWriter::create(&path, WriteOptions::default()).unwrap();
    let xs = w
        .add_topic(TopicSpec {
            name: "/xServTopic".into(),
            type_name: SensStream::TYPE_NAME.into(),
            message_definition: SensStream::DEFINITION.into(),
            offered_qos_profiles: tactile_bag::default_qos_profile_yaml(false),
        })
        .unwrap();
    let js = w
        .add_topic(TopicSpec {
            name: "/joint_states".into(),
            type_name: JointState::TYPE_NAME.into(),
            message_definition: JointState::DEFINITION.into(),
            offered_qos_profiles: tactile_bag::default_qos_profile_yaml(true),
        })
        .unwrap();
    let ss = w
        .add_topic(TopicSpec {
            name: "/chatter".into(),
            type_name: std_msgs::msg::String::TYPE_NAME.into(),
            message_definition: std_msgs::msg::String::DEFINITION.into(),
            offered_qos_profiles: tactile_bag::default_qos_profile_yaml(true),
        })
        .unwrap();
    let t0 = 1_765_000_000_000_000_000u64;
    let mut written = Vec::new();
    for i in 0..20u32 {
        let t = t0 + i as u64 * 33_000_000;
        let joint = JointState {
            header: std_msgs::msg::Header {
                stamp: tactile_msgs::builtin_interfaces::msg::Time {
                    sec: 12,
                    nanosec: i,
                },
                frame_id: "palm".into(),
            },
            name: vec!["ah_joint10".into(), "ah_joint11".into()],
            position: vec![0.1 * i as f64, -0.2],
            velocity: vec![],
            effort: vec![1.5],
        };
        let endian = if i % 3 == 0 {
            Endian::Big
        } else {
            Endian::Little
        };
        w.write(js, t, &joint.encode_cdr(endian)).unwrap();
        w.write(xs, t + 1_000, &sample_stream(i).encode_cdr(Endian::Little))
            .unwrap();
        if i % 4 == 0 {
            let s = std_msgs::msg::String {
                data: format!("hello {i} ü"),
            };
            w.write(ss, t + 2_000, &s.encode_cdr(Endian::Little))
                .unwrap();
        }
        written.push((t, joint));
    }
    w.finish().unwrap();

    let out = common::run_python("dump_bag.py", &[path.to_str().unwrap()]);
    let mut lines = out
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap());
    let head = lines.next().unwrap();
    assert_eq!(head["bag"]["message_count"], 45);
    assert_eq!(head["bag"]["topics"]["/xServTopic"]["count"], 20);
    assert_eq!(head["bag"]["topics"]["/joint_states"]["count"], 20);
    assert_eq!(head["bag"]["topics"]["/chatter"]["count"], 5);
    assert_eq!(
        head["bag"]["topics"]["/xServTopic"]["type"],
        "xela_server_ros2/msg/SensStream"
    );
    let rest: Vec<Value> = lines.collect();
    assert_eq!(rest.len(), 45);
    let mut seen_stream = 0;
    let mut seen_joint = 0;
    let mut seen_string = 0;
    for l in &rest {
        let m = &l["message"];
        match l["topic"].as_str().unwrap() {
            "/xServTopic" => {
                let i = seen_stream as u32;
                let want = sample_stream(i);
                assert_eq!(
                    l["log_time_ns"].as_u64().unwrap(),
                    t0 + i as u64 * 33_000_000 + 1_000
                );
                let sensors = m["sensors"].as_array().unwrap();
                assert_eq!(sensors.len(), 15);
                for (s, w) in sensors.iter().zip(&want.sensors) {
                    assert_eq!(s["sensor_pos"].as_u64().unwrap(), w.sensor_pos as u64);
                    assert_eq!(s["model"].as_str().unwrap(), w.model);
                    assert_eq!(s["time"].as_f64().unwrap(), w.time);
                    assert_eq!(s["message"].as_u64().unwrap(), w.message as u64);
                    for (t, wt) in s["taxels"].as_array().unwrap().iter().zip(&w.taxels) {
                        assert_eq!(t["x"].as_u64().unwrap(), wt.x as u64);
                        assert_eq!(t["y"].as_u64().unwrap(), wt.y as u64);
                        assert_eq!(t["z"].as_u64().unwrap(), wt.z as u64);
                    }
                    assert_eq!(s["forces"].as_array().unwrap().len(), w.forces.len());
                }
                seen_stream += 1;
            }
            "/joint_states" => {
                let (t, want) = &written[seen_joint];
                assert_eq!(l["log_time_ns"].as_u64().unwrap(), *t);
                assert_eq!(m["header"]["frame_id"], "palm");
                assert_eq!(
                    m["header"]["stamp"]["nanosec"].as_u64().unwrap(),
                    want.header.stamp.nanosec as u64
                );
                let pos: Vec<f64> = m["position"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect();
                assert_eq!(pos, want.position);
                assert_eq!(m["effort"][0].as_f64().unwrap(), 1.5);
                assert_eq!(m["name"][1], "ah_joint11");
                seen_joint += 1;
            }
            "/chatter" => {
                assert_eq!(
                    m["data"].as_str().unwrap(),
                    format!("hello {} ü", seen_string * 4)
                );
                seen_string += 1;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!((seen_stream, seen_joint, seen_string), (20, 20, 5));
}
