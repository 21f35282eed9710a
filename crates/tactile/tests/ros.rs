//! `tactile run`, `replay`, `echo`, `record` and `demo` against DDS implementations nobody here
//! wrote: rclpy (ROS 2 Jazzy from PyPI, Fast DDS) and Cyclone DDS's Python binding.
//!
//! Each test runs its processes inside a private network namespace (`unshare -n`, then
//! `ip link set lo up`): only loopback exists there, no traffic leaves the machine and tests
//! running at the same time cannot see each other. Where namespaces are not allowed (not
//! root), each test gets its own ROS_DOMAIN_ID and every participant keeps to loopback.
//! Every process runs under `timeout`, so a hang fails the test instead of stalling the run.

mod common;
mod netns;

use std::path::Path;

use common::{repo_root, upstream};
use netns::{demo_tactile_messages, last_json, random_models, run_isolated, OBJECTS};
use serde_json::Value;

#[test]
fn rclpy_and_cyclone_inputs_give_contract_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let frames = 150;
    let script = format!(
        r#"
timeout 120 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} 2> run.err &
pid=$!
timeout 100 "$PY" "$PYDIR/hand_io.py" --frames {frames} --rate 100 --timeout 60 --empty 3 > hand.json 2> hand.err || {{ cat hand.err >&2; exit 1; }}
kill -INT $pid
wait $pid
cat run.err >&2
cat hand.json
"#,
        obj = obj.display(),
        props = props.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let v = last_json(&out);
    let sent = v["sent"].as_array().unwrap();
    let objects = v["received"]["object"].as_array().unwrap();
    let properties = v["received"]["properties"].as_array().unwrap();
    assert_eq!(sent.len(), frames);
    // One output set per frame (loopback, reliable outputs, best-effort inputs: all arrive).
    assert_eq!(objects.len(), frames, "object messages; the daemon:\n{err}");
    assert_eq!(
        properties.len(),
        frames,
        "properties messages; the daemon:\n{err}"
    );
    let first_send = sent[0]["send_wall_ns"].as_u64().unwrap();
    let mut last_stamp = 0;
    let mut latencies = Vec::new();
    for (i, (o, p)) in objects.iter().zip(properties).enumerate() {
        let stamp = o["stamp_ns"].as_u64().unwrap();
        assert_eq!(stamp, p["stamp_ns"].as_u64().unwrap(), "same frame stamp");
        assert!(stamp > last_stamp, "stamps increase");
        last_stamp = stamp;
        // The frame stamp is the receive time: after the send, before the output arrived.
        let send = sent[i]["send_wall_ns"].as_u64().unwrap();
        let recv = o["recv_wall_ns"].as_u64().unwrap();
        assert!(stamp >= first_send && stamp >= send.saturating_sub(5_000_000));
        assert!(stamp <= recv, "stamp {stamp} after receive {recv}");
        latencies.push(recv.saturating_sub(send));
        assert_eq!(o["frame_id"], "");
        let res = o["results"].as_array().unwrap();
        assert_eq!(res.len(), OBJECTS.len());
        let scores: Vec<f64> = res.iter().map(|r| r[1].as_f64().unwrap()).collect();
        assert!(
            scores.windows(2).all(|w| w[0] >= w[1]),
            "sorted: {scores:?}"
        );
        assert!(
            (scores.iter().sum::<f64>() - 1.0).abs() < 1e-4,
            "softmax sums to 1"
        );
        let mut ids: Vec<&str> = res.iter().map(|r| r[0].as_str().unwrap()).collect();
        ids.sort();
        let mut want = OBJECTS.to_vec();
        want.sort();
        assert_eq!(ids, want);
        let pres = p["results"].as_array().unwrap();
        let pids: Vec<&str> = pres.iter().map(|r| r[0].as_str().unwrap()).collect();
        assert_eq!(pids, tactile_dataset::PROPERTY_LABELS);
        assert!(pres
            .iter()
            .all(|r| (0.0..=1.0).contains(&r[1].as_f64().unwrap())));
        // Each score normalised within its property: the three of a property sum to 1.
        for three in pres.chunks(3) {
            let sum: f64 = three.iter().map(|r| r[1].as_f64().unwrap()).sum();
            assert!((sum - 1.0).abs() < 1e-5, "a property sums to {sum}");
        }
    }
    latencies.sort();
    eprintln!(
        "end-to-end (Cyclone SensStream publish -> Cyclone subscriber of /tactile/object), {} frames at 100 Hz: p50 {:.2} ms p99 {:.2} ms",
        latencies.len(),
        latencies[latencies.len() / 2] as f64 / 1e6,
        latencies[latencies.len() * 99 / 100] as f64 / 1e6
    );
    // The daemon left cleanly on SIGINT and counted every frame.
    // (one joint state more than frames: the publisher sends a first one ahead)
    assert!(err.contains(&format!("{} tactile + ", frames + 3)), "{err}");
    // An all-empty SensStream decodes, but every patch is missing: dropped and counted.
    assert!(err.contains("dropped {\"missing_patches\": 3}"), "{err}");
    assert!(
        err.contains(&format!("{frames} frames, {frames} published")),
        "{err}"
    );
}

fn upstream_strings(bag: &Path) -> Vec<String> {
    use tactile_msgs::RosMessage;
    let b = tactile_bag::Bag::open(bag).unwrap();
    let t = b.topic_index("/topic").unwrap();
    b.messages_filtered(&[t])
        .unwrap()
        .map(|m| {
            tactile_msgs::std_msgs::msg::String::decode_cdr(&m.unwrap().data)
                .unwrap()
                .data
        })
        .collect()
}

#[test]
fn replay_of_upstream_bags_reaches_rclpy_untouched() {
    for rel in ["mcap/talker", "sqlite3/talker"] {
        let bag = upstream(rel);
        let want = upstream_strings(&bag);
        assert_eq!(want.len(), 10);
        let dir = tempfile::tempdir().unwrap();
        // sqlite3 bags open read-write: play a copy.
        let copy = dir.path().join("bag");
        std::fs::create_dir(&copy).unwrap();
        for e in std::fs::read_dir(&bag).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), copy.join(e.file_name())).unwrap();
        }
        let script = format!(
            r#"
timeout 60 "$PY" "$PYDIR/ros_listen.py" /topic --count {n} --timeout 45 > listen.json 2> listen.err &
lp=$!
timeout 60 "$TACTILE" replay $TACTILE_IF {bag} --rate 4 --wait-for-subscribers 1 --wait-timeout 40 --json
wait $lp
cat listen.json
"#,
            n = want.len(),
            bag = copy.display()
        );
        let (ok, out, err) = run_isolated(&script, dir.path());
        assert!(ok, "{rel}: script failed:\n{err}\n{out}");
        let got = last_json(&out);
        let data: Vec<String> = got["data"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect();
        assert_eq!(
            data, want,
            "{rel}: rclpy received exactly the bag's strings"
        );
        let report: Value = out
            .lines()
            .filter(|l| l.contains("achieved_rate"))
            .map(|l| serde_json::from_str(l).unwrap())
            .next()
            .unwrap();
        assert_eq!(report["per_topic"]["/topic"], 10);
        assert_eq!(report["per_topic"]["/rosout"], 10);
        // Timing is measured by `tactile bench`, not asserted here: the report gives it.
        let rate = report["achieved_rate"].as_f64().unwrap();
        assert!(
            rate.is_finite() && rate > 0.0,
            "{rel}: achieved rate {rate}"
        );
        assert!(
            report["lateness"]["max_ns"].as_u64().is_some(),
            "{rel}: {report}"
        );
    }
}

#[test]
fn replay_daemon_echo_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let bag = repo_root().join("models/demo/bowl_00");
    let script = format!(
        r#"
timeout 120 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --inference-priority 10 --ros-args -r __ns:=/left -p publish_hand_frame:=true 2> run.err &
rp=$!
timeout 90 "$TACTILE" echo $TACTILE_IF /left/tactile/object --json --count 20 --timeout 80 > object.jsonl &
op=$!
timeout 90 "$TACTILE" echo $TACTILE_IF /left/tactile/hand_frame --json --count 1 --timeout 80 > hand_frame.jsonl &
hp=$!
timeout 90 "$TACTILE" echo $TACTILE_IF /clock --type rosgraph_msgs/msg/Clock --json --count 5 --timeout 80 > clock.jsonl &
cp=$!
timeout 90 "$TACTILE" echo $TACTILE_IF /diagnostics --json --count 2 --timeout 80 > diag.jsonl &
dp=$!
timeout 90 "$TACTILE" echo $TACTILE_IF /left/tactile/inference --count 1 --timeout 80 > inference.yaml &
ip=$!
sleep 3
timeout 90 "$TACTILE" replay $TACTILE_IF {bag} --clock --wait-for-subscribers 2 --wait-timeout 60
wait $op $hp $cp $dp $ip
kill -TERM $rp
wait $rp
cat run.err >&2
"#,
        obj = obj.display(),
        props = props.display(),
        bag = bag.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let objects = std::fs::read_to_string(dir.path().join("object.jsonl")).unwrap();
    let lines: Vec<Value> = objects
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 20);
    for l in &lines {
        assert_eq!(l["results"].as_array().unwrap().len(), 3);
        assert!(l["header"]["stamp"]["sec"].as_i64().unwrap() > 1_600_000_000);
    }
    let diag = std::fs::read_to_string(dir.path().join("diag.jsonl")).unwrap();
    let d: Value = serde_json::from_str(diag.lines().last().unwrap()).unwrap();
    let status = &d["status"][0];
    let keys: Vec<&str> = status["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|kv| kv["key"].as_str().unwrap())
        .collect();
    for k in [
        "tactile_rate_hz",
        "joint_rate_hz",
        "frames_made",
        "dropped_total",
        "decode_errors_total",
        "latency_p50_ms",
        "latency_p99_ms",
        "latency_max_ms",
        "object_model",
        "properties_model",
        "inference_scheduling",
        "calibration_mode",
        "calibration_tared",
        "calibration_tare_age_s",
        "calibration_tares_taken",
        "calibration_tares_refused",
        "calibration_last_tare",
        "calibration_touching",
        "calibration_frames_touching",
        "calibration_below_tare",
        "calibration_drift_tau_s",
    ] {
        assert!(keys.contains(&k), "diagnostics has {k}: {keys:?}");
    }
    // `--inference-priority 10`: granted, or refused with the reason (an unprivileged run).
    let scheduling = status["values"]
        .as_array()
        .unwrap()
        .iter()
        .find(|kv| kv["key"] == "inference_scheduling")
        .and_then(|kv| kv["value"].as_str())
        .unwrap();
    assert!(
        scheduling == "SCHED_FIFO 10" || scheduling.starts_with("normal (SCHED_FIFO 10 refused: "),
        "inference_scheduling {scheduling:?}"
    );
    let hf: Value = serde_json::from_str(
        std::fs::read_to_string(dir.path().join("hand_frame.jsonl"))
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(hf["data"].as_array().unwrap().len(), 880);
    assert_eq!(hf["layout"], "allegro-uskin");
    // /clock carries the bag time (2023, the simulator's epoch), not the wall clock.
    let clock: Vec<i64> = std::fs::read_to_string(dir.path().join("clock.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["clock"]["sec"]
                .as_i64()
                .unwrap()
        })
        .collect();
    assert_eq!(clock.len(), 5);
    assert!(
        clock
            .iter()
            .all(|&s| (1_700_000_000..1_700_100_000).contains(&s)),
        "{clock:?}"
    );
    let yaml = std::fs::read_to_string(dir.path().join("inference.yaml")).unwrap();
    assert!(
        yaml.contains("object_labels:") && yaml.contains("receive_to_publish_ns:"),
        "{yaml}"
    );
    for field in [
        "property_names:",
        "property_levels:",
        "property_confidences:",
    ] {
        assert!(yaml.contains(field), "{field}: {yaml}");
    }
    assert!(yaml.trim_end().ends_with("---"), "{yaml}");
    let n = demo_tactile_messages(Some("bowl_00"));
    assert!(err.contains(&format!("{n} tactile")), "{err}");
}

#[test]
fn record_then_read_back_with_rosbags() {
    let dir = tempfile::tempdir().unwrap();
    let bag = upstream("mcap/talker");
    let want = upstream_strings(&bag);
    std::fs::write(dir.path().join("trials.csv"), "bag,object\n").unwrap();
    let script = format!(
        r#"
timeout 60 "$TACTILE" record $TACTILE_IF rec --topics /topic --type /topic:=std_msgs/msg/String --max-messages 10 --duration 50 --label object=talker --reliable &
rp=$!
timeout 60 "$TACTILE" replay $TACTILE_IF {bag} --topics /topic --rate 5 --wait-for-subscribers 1 --wait-timeout 40
wait $rp
"$TACTILE" bag info rec
"$PY" "$PYDIR/dump_bag.py" rec
"#,
        bag = bag.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    assert!(out.contains("std_msgs/msg/String"), "{out}");
    let lines: Vec<Value> = out
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[0]["bag"]["message_count"], 10, "{out}");
    let data: Vec<String> = lines[1..]
        .iter()
        .map(|l| l["message"]["data"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(data, want);
    let csv = std::fs::read_to_string(dir.path().join("trials.csv")).unwrap();
    assert_eq!(csv, "bag,object\nrec,talker\n");
}

#[test]
fn demo_runs_with_given_models() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let script = format!(
        r#"
timeout 100 "$TACTILE" demo --object-model {obj} --properties-model {props} --rate 3 --json --domain-id ${{ROS_DOMAIN_ID}}
"#,
        obj = obj.display(),
        props = props.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "demo failed:\n{err}\n{out}");
    let trial_lines = out.lines().filter(|l| l.starts_with("trial ")).count();
    assert_eq!(trial_lines, 6, "{out}");
    assert!(out.contains("summary: 6 trials, "), "{out}");
    let report = last_json(&out);
    // The first tactile message of a trial may come before any joint state of that trial
    // (then it is dropped and counted: no_joint_state / stale_joint_state).
    let total = demo_tactile_messages(None);
    let frames = report["frames"].as_u64().unwrap();
    assert!(
        frames + 10 >= total && frames <= total,
        "{frames} frames of {total}"
    );
    assert_eq!(report["node"]["tactile_messages"], total);
    let dropped: u64 = report["node"]["dropped"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| *k != "queue_full")
        .map(|(_, v)| v.as_u64().unwrap())
        .sum();
    let node_frames = report["node"]["frames"].as_u64().unwrap();
    assert_eq!(
        node_frames + dropped,
        total,
        "every message made a frame or was counted"
    );
    assert_eq!(
        report["node"]["published"].as_u64().unwrap(),
        frames,
        "every output arrived"
    );
    assert!(report["accuracy"].as_f64().is_some());
}

#[test]
fn replay_validate_exit_status_follows_the_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let script = format!(
        r#"
v="$ROOT/launch-scripts/replay-validate"
timeout 100 "$v" "$ROOT/models/demo" --threshold 0 --rate 4 --object-model {obj} --properties-model {props} > pass.txt
if timeout 100 "$v" "$ROOT/models/demo" --threshold 1.01 --rate 4 --object-model {obj} --properties-model {props} > fail.txt; then
    echo "threshold 1.01 passed" >&2; exit 1
fi
cat pass.txt fail.txt
"#,
        obj = obj.display(),
        props = props.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    assert!(out.contains("threshold 0.000: PASS"), "{out}");
    assert!(out.contains("threshold 1.010: FAIL"), "{out}");
}

#[test]
fn overload_drops_the_oldest_frames_and_counts_them() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let bag = repo_root().join("models/demo/baseball_00");
    // Queue depth 1 and the bag as fast as possible: frames come faster than inference.
    let script = format!(
        r#"
timeout 120 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --queue-depth 1 --qos reliable --qos-depth 1000 2> run.err &
rp=$!
timeout 90 "$TACTILE" replay $TACTILE_IF {bag} --rate 0 --wait-for-subscribers 2 --wait-timeout 60
sleep 2
kill -INT $rp
wait $rp
cat run.err >&2
"#,
        obj = obj.display(),
        props = props.display(),
        bag = bag.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let line = err
        .lines()
        .find(|l| l.starts_with("tactile run:"))
        .unwrap_or_else(|| panic!("{err}"));
    let num = |after: &str| -> u64 {
        let rest = &line[line.find(after).unwrap() + after.len()..];
        rest.trim_start_matches([' ', ':'])
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let frames = num("joint messages, ");
    let published = num("frames, ");
    assert!(line.contains("queue_full"), "{line}");
    let queue_full = num("\"queue_full\"");
    assert!(queue_full > 0 && published > 0, "{line}");
    assert_eq!(published + queue_full, frames, "{line}");
}

#[test]
fn settings_are_ros_parameters_seen_by_rclpy() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, _) = random_models(dir.path());
    let script = format!(
        r#"
timeout 90 "$TACTILE" run $TACTILE_IF --object-model {obj} --ros-args -p max_joint_age_ms:=20.0 -p publish_hand_frame:=true -r __node:=hand -r __ns:=/left 2> run.err &
rp=$!
timeout 60 "$PY" "$PYDIR/ros_params.py" /left/hand --set max_joint_age_ms=30
kill -INT $rp
wait $rp
"#,
        obj = obj.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let v = last_json(&out);
    let values = &v["values"];
    assert_eq!(values["max_joint_age_ms"], 20.0);
    assert_eq!(values["publish_hand_frame"], true);
    assert_eq!(values["layout"], "allegro-uskin");
    assert_eq!(values["qos_reliability"], "best-effort");
    assert_eq!(values["object_model"], obj.display().to_string());
    // Changing a setting at run time is refused, not silently ignored.
    assert_eq!(v["set"]["successful"], false, "{v}");
}
