//! The bodies of the fuzz targets of `fuzz/` (cargo-fuzz, libFuzzer), one function per
//! target, over every decoder that reads outside input: the CDR codec (every message type),
//! the driver, the bag readers (MCAP, sqlite3, `metadata.yaml`), the label manifest and the
//! model-file loader.
//!
//! Each function takes arbitrary bytes and must return without panicking, whatever they
//! are; where a decoder accepts its input, it also checks a property (re-encoding is stable,
//! a loaded model predicts probabilities). The same functions replay `fuzz/seeds/` and
//! `fuzz/regressions/` in `cargo test` (tests/replay.rs), so CI checks every input the
//! fuzzers ever tripped on without running a fuzzer. See docs/reliability.md.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use tactile_bag::{Bag, ReadOptions};
use tactile_driver::{Driver, DriverConfig, Input, MissingPatchPolicy, UnknownJointPolicy};
use tactile_layout::Layout;
use tactile_msgs::cdr::{Endian, Limits};
use tactile_msgs::RosMessage;

/// A fuzz target: its name (the file in `fuzz/fuzz_targets/`) and its body.
pub struct Target {
    pub name: &'static str,
    pub run: fn(&[u8]),
}

/// Every target, in the order `fuzz/run.sh` runs them.
pub const TARGETS: &[Target] = &[
    Target {
        name: "cdr_sens_stream",
        run: cdr_sens_stream,
    },
    Target {
        name: "cdr_joint_state",
        run: cdr_joint_state,
    },
    Target {
        name: "cdr_messages",
        run: cdr_messages,
    },
    Target {
        name: "driver",
        run: driver,
    },
    Target {
        name: "bag_mcap",
        run: bag_mcap,
    },
    Target {
        name: "bag_sqlite",
        run: bag_sqlite,
    },
    Target {
        name: "bag_metadata",
        run: bag_metadata,
    },
    Target {
        name: "manifest",
        run: manifest,
    },
    Target {
        name: "model_file",
        run: model_file,
    },
];

/// The target called `name`.
pub fn target(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}

/// Limits of the fuzzed readers: tighter than the defaults, so that libFuzzer's
/// `-malloc_limit_mb` catches any allocation a length in the input drives past them.
pub const CDR_LIMITS: Limits = Limits {
    max_sequence_len: 1 << 16,
    max_string_len: 1 << 16,
};

/// Bag limits of the fuzzed readers (see [`CDR_LIMITS`]).
pub fn bag_options() -> ReadOptions {
    ReadOptions {
        max_record_len: 8 << 20,
        max_bag_files: 64,
        max_metadata_len: 1 << 20,
        reorder_window_bytes: 8 << 20,
    }
}

fn layout() -> &'static Arc<Layout> {
    static LAYOUT: OnceLock<Arc<Layout>> = OnceLock::new();
    LAYOUT.get_or_init(|| Arc::new(Layout::default_layout().expect("the built-in layout")))
}

/// Decodes, and where the bytes decode, checks that encoding is stable:
/// `encode(decode(encode(m))) == encode(m)` (bytes, so NaN values compare too).
fn round_trip<M: RosMessage>(data: &[u8]) {
    if let Ok(m) = M::decode_cdr_with(data, &CDR_LIMITS) {
        let once = m.encode_cdr(Endian::Little);
        let again = M::decode_cdr_with(&once, &CDR_LIMITS).unwrap_or_else(|e| {
            panic!("{}: re-encoded message does not decode: {e}", M::TYPE_NAME)
        });
        assert_eq!(
            again.encode_cdr(Endian::Little),
            once,
            "{}: unstable encoding",
            M::TYPE_NAME
        );
    }
}

/// `xela_server_ros2/msg/SensStream` from raw CDR; the driver's walk
/// (`tactile_driver::wire`) must accept exactly what the generated decoder accepts, refuse
/// the rest with the same error, and read the same fields; and its serde seed (what the
/// daemon's subscription runs) must accept and refuse what the walk does, reading the same.
pub fn cdr_sens_stream(data: &[u8]) {
    use tactile_msgs::xela_server_ros2::msg::SensStream;
    round_trip::<SensStream>(data);
    let mut view = tactile_driver::wire::SensStreamView::new();
    let walked = view.parse(data, &CDR_LIMITS);
    let filled = std::sync::Arc::new(std::sync::Mutex::new(
        tactile_driver::wire::SensStreamView::new(),
    ));
    let seeded = through_seed(
        data,
        tactile_driver::wire::SensStreamSeed::new(filled.clone(), CDR_LIMITS),
    );
    seed_agrees(&walked, seeded, || {
        let f = filled.lock().unwrap_or_else(|e| e.into_inner());
        assert_eq!(
            f.sensors().len(),
            view.sensors().len(),
            "seed: sensor count"
        );
        for (a, b) in view.sensors().iter().zip(f.sensors()) {
            assert_eq!(
                (a.sensor_pos, a.time.to_bits()),
                (b.sensor_pos, b.time.to_bits()),
                "seed: sensor"
            );
            assert_eq!(view.taxels(a), f.taxels(b), "seed: taxels");
        }
    });
    match (SensStream::decode_cdr_with(data, &CDR_LIMITS), walked) {
        (Ok(m), Ok(())) => {
            assert_eq!(view.sensors().len(), m.sensors.len(), "walk: sensor count");
            for (v, s) in view.sensors().iter().zip(&m.sensors) {
                assert_eq!(v.sensor_pos, s.sensor_pos, "walk: sensor_pos");
                assert_eq!(v.time.to_bits(), s.time.to_bits(), "walk: time");
                assert_eq!(view.taxels(v), &s.taxels[..], "walk: taxels");
            }
        }
        (Err(a), Err(b)) => assert_eq!(a, b, "walk: another error"),
        (owned, walked) => panic!("walk disagrees: decoder {owned:?}, walk {walked:?}"),
    }
}

/// A payload through one of the driver's serde seeds on RustDDS's CDR deserializer, in the
/// header's byte order, as a ros2-client subscription runs it; `None` for a header the
/// deserializer is never given (not plain CDR) or no header at all.
fn through_seed<S>(data: &[u8], seed: S) -> Option<tactile_msgs::cdr::Result<()>>
where
    S: for<'de> serde::de::DeserializeSeed<'de, Value = tactile_driver::wire::Decoded>,
{
    use byteorder::{BigEndian, LittleEndian};
    let body = data.get(4..)?;
    let decoded = match data.get(..2)? {
        [0, 0] => seed.deserialize(&mut cdr_encoding::CdrDeserializer::<BigEndian>::new(body)),
        [0, 1] => seed.deserialize(&mut cdr_encoding::CdrDeserializer::<LittleEndian>::new(
            body,
        )),
        _ => return None,
    };
    Some(
        decoded
            .expect("the seed never fails towards the deserializer")
            .0,
    )
}

/// The serde seed agrees with the walk: both accept (then `same` compares) or both refuse.
fn seed_agrees(
    walked: &tactile_msgs::cdr::Result<()>,
    filled: Option<tactile_msgs::cdr::Result<()>>,
    same: impl FnOnce(),
) {
    match (walked, filled) {
        (_, None) | (Err(_), Some(Err(_))) => {}
        (Ok(()), Some(Ok(()))) => same(),
        (w, Some(f)) => panic!("seed disagrees with the walk: walk {w:?}, seed {f:?}"),
    }
}

/// `sensor_msgs/msg/JointState` from raw CDR; the driver's walk against the generated
/// decoder, as for `cdr_sens_stream`.
pub fn cdr_joint_state(data: &[u8]) {
    use tactile_msgs::sensor_msgs::msg::JointState;
    round_trip::<JointState>(data);
    let mut view = tactile_driver::wire::JointStateView::new();
    let walked = view.parse(data, &CDR_LIMITS);
    let filled = std::sync::Arc::new(std::sync::Mutex::new(
        tactile_driver::wire::JointStateView::new(),
    ));
    let seeded = through_seed(
        data,
        tactile_driver::wire::JointStateSeed::new(filled.clone(), CDR_LIMITS),
    );
    seed_agrees(&walked, seeded, || {
        let f = filled.lock().unwrap_or_else(|e| e.into_inner());
        assert_eq!(f.stamp, view.stamp, "seed: stamp");
        assert!(f.names().eq(view.names()), "seed: names");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(f.positions()),
            bits(view.positions()),
            "seed: positions"
        );
        assert_eq!(
            (f.velocity_len, f.effort_len),
            (view.velocity_len, view.effort_len),
            "seed: lengths"
        );
    });
    match (JointState::decode_cdr_with(data, &CDR_LIMITS), walked) {
        (Ok(m), Ok(())) => {
            assert_eq!(view.stamp, m.header.stamp, "walk: stamp");
            assert!(
                view.names().eq(m.name.iter().map(String::as_str)),
                "walk: names"
            );
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(view.positions()), bits(&m.position), "walk: positions");
            assert_eq!(view.velocity_len, m.velocity.len(), "walk: velocity");
            assert_eq!(view.effort_len, m.effort.len(), "walk: effort");
        }
        (Err(a), Err(b)) => assert_eq!(a, b, "walk: another error"),
        (owned, walked) => panic!("walk disagrees: decoder {owned:?}, walk {walked:?}"),
    }
}

/// Every generated message type: the first byte picks the type, the rest is the CDR.
pub fn cdr_messages(data: &[u8]) {
    use ::tactile_msgs::*;
    let Some((&pick, cdr)) = data.split_first() else {
        return;
    };
    match pick % 16 {
        0 => round_trip::<builtin_interfaces::msg::Time>(cdr),
        1 => round_trip::<diagnostic_msgs::msg::DiagnosticArray>(cdr),
        2 => round_trip::<diagnostic_msgs::msg::DiagnosticStatus>(cdr),
        3 => round_trip::<diagnostic_msgs::msg::KeyValue>(cdr),
        4 => round_trip::<rosgraph_msgs::msg::Clock>(cdr),
        5 => round_trip::<sensor_msgs::msg::JointState>(cdr),
        6 => round_trip::<std_msgs::msg::Header>(cdr),
        7 => round_trip::<std_msgs::msg::String>(cdr),
        8 => round_trip::<vision_msgs::msg::Classification>(cdr),
        9 => round_trip::<vision_msgs::msg::ObjectHypothesis>(cdr),
        10 => round_trip::<xela_server_ros2::msg::Forces>(cdr),
        11 => round_trip::<xela_server_ros2::msg::SensStream>(cdr),
        12 => round_trip::<xela_server_ros2::msg::SensorFull>(cdr),
        13 => round_trip::<xela_server_ros2::msg::Taxel>(cdr),
        14 => round_trip::<::tactile_msgs::tactile_msgs::msg::HandFrame>(cdr),
        _ => round_trip::<::tactile_msgs::tactile_msgs::msg::TactileInference>(cdr),
    }
}

/// The driver fed a sequence of messages. Input: one policy byte, then records of
/// `[kind, stamp step, len lo, len hi, bytes...]` (kind even: SensStream, odd: JointState;
/// the stamp advances by `step` ms, or goes back when `step >= 200`). The policy's bits choose
/// the missing-patch and unknown-joint policies, the preset, the tare calibration, its drift
/// tracker, a tare request after every message and a taxel response.
pub fn driver(data: &[u8]) {
    let Some((&policy, mut rest)) = data.split_first() else {
        return;
    };
    let preset = match layout().preset(if policy & 4 == 0 {
        "allegro-ros2"
    } else {
        "allegro-legacy"
    }) {
        Ok(p) => p.clone(),
        Err(_) => return,
    };
    let config = DriverConfig {
        missing_patch: if policy & 1 == 0 {
            MissingPatchPolicy::Drop
        } else {
            MissingPatchPolicy::ZeroFill
        },
        unknown_joints: if policy & 2 == 0 {
            UnknownJointPolicy::Reject
        } else {
            UnknownJointPolicy::Ignore
        },
        limits: CDR_LIMITS,
        // Bit 3: the tare calibration; bit 4: with its drift tracker; bit 5 (below): a tare
        // request after every message.
        calibration: tactile_driver::CalibrationConfig {
            drift_time_constant_s: (policy & 16 != 0).then_some(0.5),
            ..tactile_driver::CalibrationConfig::new(if policy & 8 == 0 {
                tactile_driver::CalibrationMode::Raw
            } else {
                tactile_driver::CalibrationMode::Tare
            })
        },
        // Bit 6, with the tare: a taxel response, its matrices far from the identity.
        response: (policy & 72 == 72).then(|| {
            let taxels = layout().patches().iter().map(|p| p.taxel_cells.len()).sum();
            let mut r =
                tactile_core::TaxelResponse::identity("fuzz", taxels, [8000.0, 8000.0, 16000.0]);
            for (t, m) in r.taxels.iter_mut().enumerate() {
                m[0][2] = -0.1 * (t % 3) as f32;
                m[1][1] = 1.0 + 0.01 * t as f32;
            }
            std::sync::Arc::new(r)
        }),
        ..DriverConfig::default()
    };
    let Ok(mut driver) = Driver::new(layout().clone(), &preset, config) else {
        return;
    };
    let mut stamp: u64 = 1_700_000_000_000_000_000;
    let mut messages = 0u64;
    while rest.len() >= 4 {
        let (kind, step) = (rest[0], rest[1]);
        let len = usize::from(u16::from_le_bytes([rest[2], rest[3]]));
        let body = &rest[4..];
        let msg = &body[..len.min(body.len())];
        rest = &body[msg.len()..];
        stamp = if step >= 200 {
            stamp.saturating_sub(u64::from(step - 200) * 1_000_000)
        } else {
            stamp.saturating_add(u64::from(step) * 1_000_000)
        };
        let input = if kind % 2 == 0 {
            Input::Tactile
        } else {
            Input::Joints
        };
        if let Ok(Some(frame)) = driver.on_message(input, stamp, msg) {
            assert_eq!(frame.data.len(), layout().len(), "frame size");
            assert!(
                frame.data.iter().all(|v| v.is_finite()),
                "a frame value is not finite"
            );
        }
        if policy & 32 != 0 {
            // Refused or taken, never a panic; a refusal is one line.
            if let Err(e) = driver.request_tare() {
                assert!(!e.to_string().contains('\n'), "one-line refusal");
            }
        }
        messages += 1;
    }
    let s = driver.stats();
    assert_eq!(
        s.tactile_messages + s.joint_messages,
        messages,
        "every message counted"
    );
    assert!(s.frames <= s.tactile_messages);
}

/// A scratch folder of this process (one per process: libFuzzer runs one input at a time).
fn scratch() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = if Path::new("/dev/shm").is_dir() {
            PathBuf::from("/dev/shm")
        } else {
            std::env::temp_dir()
        };
        let d = base.join(format!("tactile-fuzz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch folder");
        d
    })
    .clone()
}

/// Panics inside a dependency that tactile-bag catches and turns into an error, by the
/// source file they come from: the known mcap 0.26.0 unchecked subtraction (see
/// `tactile-bag/src/mcap_file.rs`, `guarded`).
const CAUGHT_UPSTREAM_PANICS: &[&str] = &["/mcap-0.26.0/src/sans_io/linear_reader.rs"];

/// libFuzzer's panic hook aborts on every panic, before any `catch_unwind` can see it; let
/// the known upstream panics unwind to tactile-bag's guard, and abort on all others.
fn let_caught_upstream_panics_unwind() {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        let abort_hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let known = info
                .location()
                .is_some_and(|l| CAUGHT_UPSTREAM_PANICS.iter().any(|f| l.file().ends_with(f)));
            if !known {
                abort_hook(info);
            }
        }));
    });
}

/// Most messages read from one input.
const MAX_MESSAGES: usize = 100_000;

/// Opens a bag and reads every message; errors are fine, panics are not. The messages are
/// read twice, by the plain iterator and read ahead on threads (chunk by chunk for one MCAP
/// file), and the two must agree: the same messages, then the same error or none.
fn read_bag(path: &Path) {
    let_caught_upstream_panics_unwind();
    let Ok(bag) = Bag::open_with(path, &bag_options()) else {
        return;
    };
    let topics = bag.topics().len();
    let Ok(messages) = bag.messages() else {
        return;
    };
    let text = |m: tactile_bag::Result<tactile_bag::Message>| m.map_err(|e| e.to_string());
    let plain: Vec<_> = messages.take(MAX_MESSAGES).map(text).collect();
    for m in plain.iter().flatten() {
        assert!(m.topic < topics, "message topic {} of {topics}", m.topic);
    }
    let bag = std::sync::Arc::new(bag);
    let Ok(ahead) = bag.read_ahead(None) else {
        panic!("read_ahead refused a bag that messages() read");
    };
    let ahead: Vec<_> = ahead.take(MAX_MESSAGES).map(text).collect();
    if ahead != plain {
        let first = ahead.iter().zip(&plain).position(|(a, p)| a != p);
        panic!(
            "read ahead and the plain reader differ: {} against {} items, first at {first:?}: {:?} against {:?}",
            ahead.len(),
            plain.len(),
            first.and_then(|i| ahead.get(i)).map(|m| m.as_ref().map(|m| m.log_time_ns)),
            first.and_then(|i| plain.get(i)).map(|m| m.as_ref().map(|m| m.log_time_ns)),
        );
    }
}

fn scratch_folder(name: &str) -> PathBuf {
    let dir = scratch().join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

/// A single `.mcap` file.
pub fn bag_mcap(data: &[u8]) {
    let dir = scratch_folder("mcap");
    let file = dir.join("fuzz.mcap");
    if std::fs::write(&file, data).is_ok() {
        read_bag(&file);
    }
}

/// A single `.db3` file.
pub fn bag_sqlite(data: &[u8]) {
    let dir = scratch_folder("sqlite");
    let file = dir.join("fuzz.db3");
    if std::fs::write(&file, data).is_ok() {
        read_bag(&file);
    }
}

/// A bag folder whose `metadata.yaml` is the input, beside an empty MCAP file named
/// `fuzz_0.mcap` and a folder `sub/` (so that paths resolve, escape, or name a folder).
pub fn bag_metadata(data: &[u8]) {
    let dir = scratch_folder("metadata");
    let _ = std::fs::create_dir(dir.join("sub"));
    let _ = std::fs::write(dir.join("fuzz_0.mcap"), MINIMAL_MCAP);
    if std::fs::write(dir.join("metadata.yaml"), data).is_ok() {
        read_bag(&dir);
    }
}

/// An MCAP file with a header, no records, and a footer (the smallest valid file).
const MINIMAL_MCAP: &[u8] = &[
    0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n', // magic
    0x01, 8, 0, 0, 0, 0, 0, 0, 0, // Header, 8 bytes:
    0, 0, 0, 0, 0, 0, 0, 0, //       profile "", library ""
    0x02, 20, 0, 0, 0, 0, 0, 0, 0, // Footer, 20 bytes:
    0, 0, 0, 0, 0, 0, 0, 0, //       summary_start 0 (no summary)
    0, 0, 0, 0, 0, 0, 0, 0, //       summary_offset_start 0
    0, 0, 0, 0, //                   summary_crc 0
    0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n',
];

/// `trials.csv` text (lossy UTF-8, as `read_to_string` would refuse non-UTF-8 before parsing).
pub fn manifest(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let folder = Path::new("/nonexistent-fuzz-folder");
    if let Ok(m) = tactile_dataset::Manifest::parse(text, folder, &folder.join("trials.csv")) {
        let again =
            tactile_dataset::Manifest::parse(&m.to_csv(), folder, &folder.join("trials.csv"))
                .unwrap_or_else(|e| panic!("a manifest's own CSV does not parse: {e}"));
        assert_eq!(again.trials.len(), m.trials.len());
    }
}

/// A model file (safetensors with `__metadata__`); a loaded model must predict one
/// probability per label for a frame of zeros.
pub fn model_file(data: &[u8]) {
    let layout = layout();
    let Ok(model) = tactile_model::Model::from_bytes(
        data,
        Path::new("fuzz.safetensors"),
        layout,
        tactile_model::Expect::default(),
        &candle_core::Device::Cpu,
    ) else {
        return;
    };
    // A file that loads was checked against the layout: a frame of the layout's size must
    // go through it.
    let p = match model.predict(&vec![0.0; layout.len()]) {
        Ok(p) => p,
        Err(e) => panic!("a model that loaded fails on a frame of the right size: {e}"),
    };
    assert_eq!(p.len(), model.labels().len(), "one output per label");
}
