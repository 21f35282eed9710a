//! The short soak of CI: `launch-scripts/soak` with the test build for 20 s at 100 Hz (the
//! full soak is 10 minutes at 1 kHz with the release build; docs/reliability.md). Checks
//! that nothing is lost on the way in, every frame made is published or counted as a
//! queue drop, and resident memory stays flat after warm-up.

mod common;
mod netns;

use common::repo_root;
use netns::random_models;
use serde_json::Value;

#[test]
fn short_soak_loses_nothing_and_memory_stays_flat() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, _) = random_models(dir.path());
    let json = dir.path().join("soak.json");
    let out = std::process::Command::new("timeout")
        .arg("120")
        .arg(repo_root().join("launch-scripts/soak"))
        .args([
            "--duration",
            "20",
            "--rate",
            "100",
            "--warmup",
            "8",
            "--interval",
            "5",
        ])
        .args([
            "--queue-depth",
            "64",
            "--tactile",
            env!("CARGO_BIN_EXE_tactile"),
        ])
        .arg("--object-model")
        .arg(&obj)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{text}{err}");
    assert!(out.status.success(), "soak failed");
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let n = |k: &str| {
        r[k].as_u64()
            .unwrap_or_else(|| r[k].as_f64().unwrap() as u64)
    };
    let sent = n("sent");
    // How many a busy machine manages to send in 20 s is for the benchmarks; what arrives
    // of what was sent is checked here.
    assert!(sent > 0, "nothing sent: {r}");
    assert!(
        n("tactile_in") * 100 >= sent * 99,
        "loopback loses (almost) nothing: {r}"
    );
    let queue_full = r["dropped"]["queue_full"].as_u64().unwrap_or(0);
    assert_eq!(n("frames_out") + queue_full, n("frames_made"));
    assert_eq!(n("refused"), 0);
    let growth_kb = r["rss_growth_kb"].as_f64().unwrap();
    assert!(growth_kb < 4096.0, "RSS grew {growth_kb} kB after warm-up");
}
