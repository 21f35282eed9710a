//! The DDS test harness shared by ros.rs and faults.rs: scripts in a private network
//! namespace (`unshare -n`, loopback only) or, where namespaces are not allowed, on
//! loopback in a domain of their own; untrained models; the JSON line a script prints.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU16, Ordering};
use std::sync::OnceLock;

use serde_json::Value;

use crate::common::{python, repo_root};

pub const OBJECTS: [&str; 3] = ["powder_can", "baseball", "bowl"];

pub fn netns_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let ok = Command::new("unshare")
            .args(["-n", "sh", "-c", "ip link set lo up"])
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            eprintln!(
                "warning: no private network namespace (unshare -n failed): the DDS tests run on \
                 loopback in domains of their own, where other DDS traffic on this machine can \
                 reach them"
            );
        }
        ok
    })
}

/// Runs a bash script in a private network namespace (or, failing that, on loopback in a
/// domain of its own). The script sees $TACTILE, $PY, $PYDIR, $ROOT, $TACTILE_IF.
pub fn run_isolated(script: &str, dir: &Path) -> (bool, String, String) {
    static NEXT_DOMAIN: AtomicU16 = AtomicU16::new(0);
    let mut env: Vec<(&str, String)> = vec![
        ("TACTILE", env!("CARGO_BIN_EXE_tactile").to_string()),
        ("PY", python().display().to_string()),
        (
            "PYDIR",
            repo_root().join("tests/python").display().to_string(),
        ),
        ("ROOT", repo_root().display().to_string()),
        (
            "TACTILE_LOG",
            "warn,rustdds=off,ros2_client=error".to_string(),
        ),
    ];
    let prelude;
    let mut cmd = if netns_available() {
        prelude = "set -euo pipefail\nip link set lo up\n";
        env.push(("ROS_DOMAIN_ID", "0".into()));
        env.push(("TACTILE_IF", String::new()));
        let mut c = Command::new("unshare");
        c.args(["-n", "bash", "-c"]);
        c
    } else {
        prelude = "set -euo pipefail\n";
        let d = 150 + (std::process::id() as u16 % 40) + NEXT_DOMAIN.fetch_add(1, Ordering::SeqCst);
        env.push(("ROS_DOMAIN_ID", d.to_string()));
        env.push(("TACTILE_IF", "--interface loopback".into()));
        env.push(("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST".into()));
        env.push((
            "CYCLONEDDS_URI",
            "<CycloneDDS><Domain><General><Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces></General></Domain></CycloneDDS>".into(),
        ));
        let mut c = Command::new("bash");
        c.arg("-c");
        c
    };
    cmd.arg(format!("{prelude}{script}"))
        .current_dir(dir)
        .envs(env);
    let out = cmd.output().expect("run test script");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Untrained object (labels [`OBJECTS`]) and properties models in `dir`.
pub fn random_models(dir: &Path) -> (PathBuf, PathBuf) {
    random_models_calibrated(dir, tactile_driver::CalibrationConfig::default())
}

/// The same, recorded as trained on frames calibrated by `calibration` (the daemon then
/// calibrates its frames so).
pub fn random_models_calibrated(
    dir: &Path,
    calibration: tactile_driver::CalibrationConfig,
) -> (PathBuf, PathBuf) {
    use tactile_model::{Arch, Model, NetConfig};
    let layout = tactile_layout::Layout::default_layout().unwrap();
    let dev = candle_core::Device::Cpu;
    let labels: Vec<String> = OBJECTS.iter().map(|s| s.to_string()).collect();
    let obj = dir.join("random-object.safetensors");
    let props = dir.join("random-properties.safetensors");
    let mut m = Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, labels.len()),
        tactile_dataset::Task::Object,
        labels,
        1,
        &dev,
    )
    .unwrap();
    m.info.calibration = calibration;
    m.save(&obj).unwrap();
    let mut m = Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, 9),
        tactile_dataset::Task::Properties,
        tactile_dataset::PROPERTY_LABELS
            .iter()
            .map(|s| s.to_string())
            .collect(),
        2,
        &dev,
    )
    .unwrap();
    m.info.calibration = calibration;
    m.save(&props).unwrap();
    (obj, props)
}

pub fn last_json(stdout: &str) -> Value {
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON line in:\n{stdout}"));
    serde_json::from_str(line).unwrap()
}

/// Tactile messages in the demo recording's bags (all of them, or one).
pub fn demo_tactile_messages(only: Option<&str>) -> u64 {
    let dir = repo_root().join("models/demo");
    let m = tactile_dataset::Manifest::load(&dir).unwrap();
    m.trials
        .iter()
        .filter(|t| only.is_none_or(|o| o == t.bag))
        .map(|t| {
            let b = tactile_bag::Bag::open(dir.join(&t.bag)).unwrap();
            let i = b.topic_index("/xServTopic").unwrap();
            b.topics()[i].message_count
        })
        .sum()
}
