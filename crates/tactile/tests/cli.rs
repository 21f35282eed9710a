//! The command line as a user runs it: `bag info` on bags rosbag2 itself wrote, `layout`,
//! and one-line errors for bags that cannot be read.

mod common;

use serde_json::Value;

fn bag_info(rel: &str) -> Value {
    let out = common::tactile()
        .args(["bag", "info", "--json"])
        .arg(common::upstream(rel))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{rel}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn counts(info: &Value) -> Vec<(String, u64)> {
    info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["name"].as_str().unwrap().to_string(),
                t["message_count"].as_u64().unwrap(),
            )
        })
        .collect()
}

/// Counts from the fixtures' README (as read by PyPI rosbags).
#[test]
fn bag_info_counts_match_the_upstream_readme() {
    for (rel, storage) in [("mcap/talker", "mcap"), ("sqlite3/talker", "sqlite3")] {
        let info = bag_info(rel);
        assert_eq!(info["storage"], storage);
        assert_eq!(info["message_count"], 20, "{rel}");
        let mut c = counts(&info);
        c.sort();
        assert_eq!(
            c,
            vec![
                ("/parameter_events".to_string(), 0),
                ("/rosout".to_string(), 10),
                ("/topic".to_string(), 10)
            ],
            "{rel}"
        );
    }
    for (rel, storage) in [("mcap/cdr_test", "mcap"), ("sqlite3/cdr_test", "sqlite3")] {
        let info = bag_info(rel);
        assert_eq!(info["storage"], storage);
        assert_eq!(info["message_count"], 7, "{rel}");
        let mut c = counts(&info);
        c.sort();
        assert_eq!(
            c,
            vec![
                ("/array_topic".to_string(), 4),
                ("/test_topic".to_string(), 3)
            ],
            "{rel}"
        );
    }
    let wbag = bag_info("mcap/wbag");
    assert_eq!(wbag["message_count"], 6074);
    assert_eq!(wbag["files"].as_array().unwrap().len(), 5);
    assert_eq!(wbag["topics"].as_array().unwrap().len(), 8);
    assert_eq!(counts(&wbag).iter().map(|(_, n)| n).sum::<u64>(), 6074);
}

#[test]
fn bag_info_reads_single_files_too() {
    for rel in ["mcap/talker/talker.mcap", "sqlite3/talker/talker.db3"] {
        let info = bag_info(rel);
        let total: u64 = counts(&info).iter().map(|(_, n)| n).sum();
        assert_eq!(total, 20, "{rel}");
    }
}

#[test]
fn bag_info_table_names_every_topic() {
    let out = common::tactile()
        .args(["bag", "info"])
        .arg(common::upstream("mcap/cdr_test"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("Storage:    mcap"), "{text}");
    assert!(text.contains("test_msgs/msg/BasicTypes"), "{text}");
    assert!(text.contains("/array_topic"), "{text}");
}

#[test]
fn unreadable_bags_fail_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"\x89MCAP0\r\nthis is not an mcap file").unwrap();
    let missing = dir.path().join("no-such-bag");
    for (cmd, path) in [("info", &garbage), ("info", &missing)] {
        let out = common::tactile()
            .args(["bag", cmd])
            .arg(path)
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with("tactile: error: "), "{err}");
        assert!(
            err.contains(path.file_name().unwrap().to_str().unwrap()),
            "{err}"
        );
    }
    let out = common::tactile()
        .arg("frames")
        .arg(&missing)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(String::from_utf8(out.stderr).unwrap().lines().count(), 1);
}

#[test]
fn frames_names_the_missing_topic() {
    let out = common::tactile()
        .arg("frames")
        .arg(common::upstream("mcap/talker"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("no topic /xServTopic"), "{err}");
    assert!(err.contains("/rosout"), "{err}");
}

#[test]
fn layout_json_describes_every_index() {
    let out = common::tactile()
        .args(["layout", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["name"], "allegro-uskin");
    assert_eq!(v["len"], 880);
    assert!(v["hash"].as_str().unwrap().starts_with("sha256:"));
    let entries = v["entries"].as_array().unwrap();
    assert_eq!(entries.len(), 880);
    let kinds = |k: &str| entries.iter().filter(|e| e["kind"] == k).count();
    assert_eq!(
        (kinds("taxel"), kinds("pad"), kinds("joint")),
        (720, 144, 16)
    );
    // Index 288 + 1*16 + 1: channel y, row 1, col 1 = index fingertip taxel 0.
    let e = &entries[288 + 17];
    assert_eq!(e["kind"], "taxel");
    assert_eq!(e["axis"], "y");
    assert_eq!(e["patch"], "index.tip");
    assert_eq!(e["sensor_pos"], 1);
    assert_eq!(e["taxel"], 0);
    assert_eq!((e["row"].as_u64(), e["col"].as_u64()), (Some(1), Some(1)));
    let j = &entries[879];
    assert_eq!(j["kind"], "joint");
    assert_eq!(j["slot"], 15);
    assert_eq!(j["name"], "ah_joint03");
    assert_eq!(j["finger"], "thumb");
    let legacy = common::tactile()
        .args(["layout", "--json", "--preset", "allegro-legacy"])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&legacy.stdout).unwrap();
    assert_eq!(v["entries"][879]["name"], "joint_15.0");
    assert_eq!(
        v["hash"],
        serde_json::from_slice::<Value>(&out.stdout).unwrap()["hash"]
    );
}
