//! The daemon as a ROS 2 user's tools see it (tests/python/ros_citizen.py): started with the
//! command line launch_ros builds (a params file under `/**`, `__node`, `__ns`), on sim time
//! from rclpy's `/clock`, its graph entries, its described parameters, its `/rosout`. In a
//! private network namespace (tests/netns), every process under `timeout`.

mod common;
mod netns;

use netns::{last_json, random_models, run_isolated};
use serde_json::Value;

/// What `launch_ros.actions.Node(name="hand", namespace="/left", parameters=[{...}])` passes:
/// `--ros-args -r __node:=hand -r __ns:=/left --params-file FILE`, FILE holding the
/// parameters under `/**` (launch_ros' `evaluate_parameters` then `to_parameters_file`).
/// The daemon runs with the user's default logging (no `TACTILE_LOG`).
fn launch_ros_params(
    dir: &std::path::Path,
    obj: &std::path::Path,
    props: &std::path::Path,
) -> std::path::PathBuf {
    let file = dir.join("launch_params.yaml");
    std::fs::write(
        &file,
        format!(
            "/**:\n  ros__parameters:\n    object_model: {}\n    properties_model: {}\n    use_sim_time: true\n    diagnostics_period_s: 0.25\n    max_joint_age_ms: 50.0\n",
            obj.display(),
            props.display()
        ),
    )
    .unwrap();
    file
}

#[test]
fn launch_ros_command_line_sim_time_graph_parameters_and_rosout() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let other = dir.path().join("object-b.safetensors");
    std::fs::copy(&obj, &other).unwrap();
    let params = launch_ros_params(dir.path(), &obj, &props);
    let script = format!(
        r#"
TACTILE_LOG= timeout 120 "$TACTILE" run $TACTILE_IF --ros-args -r __node:=hand -r __ns:=/left --params-file {params} 2> run.err &
pid=$!
timeout 100 "$PY" "$PYDIR/ros_citizen.py" --node /left/hand --set-model {other} --timeout 60 > citizen.json 2> citizen.err || {{ cat citizen.err >&2; cat citizen.json >&2; kill -INT $pid; cat run.err >&2; exit 1; }}
kill -INT $pid
wait $pid
cat run.err >&2
cat citizen.json
"#,
        params = params.display(),
        other = other.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let v = last_json(&out);

    // Sim time: outputs stamped from /clock, not the wall clock.
    let (first, last) = (
        v["sent_clock"][0].as_u64().unwrap(),
        v["sent_clock"][1].as_u64().unwrap(),
    );
    let stamps: Vec<u64> = v["inference"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_u64().unwrap())
        .collect();
    assert!(
        stamps.len() >= 20,
        "few inferences: {}\n{err}",
        stamps.len()
    );
    for s in &stamps {
        assert!(
            (first - 20_000_000..=last).contains(s),
            "inference stamped {s}, /clock went {first}..{last}"
        );
    }
    let diags = v["diagnostics"].as_array().unwrap();
    let running: Vec<&Value> = diags
        .iter()
        .filter(|d| d["values"]["frames_published"].as_str() != Some("0"))
        .collect();
    assert!(!running.is_empty(), "{diags:?}");
    for d in &running {
        assert!(
            d["values"]["clock"]
                .as_str()
                .unwrap()
                .starts_with("ROS time from /clock"),
            "{d}"
        );
        assert!(d["stamp_ns"].as_u64().unwrap() <= last, "{d}");
    }

    // The graph: one type on /clock; the node subscribes it and its two inputs, and
    // publishes its outputs, all typed.
    let graph = &v["graph"];
    let types_of = |list: &Value, topic: &str| -> Vec<String> {
        list.as_array()
            .unwrap()
            .iter()
            .filter(|e| e[0] == topic)
            .flat_map(|e| {
                e[1].as_array()
                    .unwrap()
                    .iter()
                    .map(|t| t.as_str().unwrap().to_string())
            })
            .collect()
    };
    assert_eq!(
        types_of(&graph["topics"], "/clock"),
        ["rosgraph_msgs/msg/Clock"],
        "{graph}"
    );
    assert!(graph["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .any(|n| n[0] == "hand" && n[1] == "/left"));
    for (topic, ty) in [
        ("/clock", "rosgraph_msgs/msg/Clock"),
        ("/xServTopic", "xela_server_ros2/msg/SensStream"),
        ("/joint_states", "sensor_msgs/msg/JointState"),
    ] {
        assert_eq!(
            types_of(&graph["subscriptions"], topic),
            [ty],
            "{topic}: {graph}"
        );
    }
    for (topic, ty) in [
        (
            "/left/tactile/inference",
            "tactile_msgs/msg/TactileInference",
        ),
        ("/left/tactile/object", "vision_msgs/msg/Classification"),
        ("/left/tactile/properties", "vision_msgs/msg/Classification"),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
        ("/rosout", "rcl_interfaces/msg/Log"),
        ("/parameter_events", "rcl_interfaces/msg/ParameterEvent"),
    ] {
        assert_eq!(
            types_of(&graph["publishers"], topic),
            [ty],
            "{topic}: {graph}"
        );
    }
    for service in [
        "describe_parameters",
        "get_parameters",
        "set_parameters",
        "list_parameters",
        "tare",
    ] {
        let name = format!("/left/hand/{service}");
        assert_eq!(
            types_of(&graph["services"], &name).len(),
            1,
            "{name}: {graph}"
        );
    }

    // Parameters: described, typed, read-only where a set is refused, ranges.
    let p = v["parameters"].as_object().unwrap();
    assert!(p.len() >= 20, "{p:?}");
    for (name, d) in p {
        let text = d["description"].as_str().unwrap();
        assert!(!text.is_empty() && !text.contains("missing"), "{name}: {d}");
        assert_ne!(d["type"], 0, "{name}: {d}");
    }
    assert_eq!(p["use_sim_time"]["type"], 1);
    // The values read back (GetParameters) are the params file's and the defaults.
    let values = &v["values"];
    assert_eq!(values["use_sim_time"], true, "{values}");
    assert_eq!(values["diagnostics_period_s"], 0.25, "{values}");
    assert_eq!(values["max_joint_age_ms"], 50.0, "{values}");
    assert_eq!(
        values["object_model"],
        obj.display().to_string(),
        "{values}"
    );
    assert_eq!(values["queue_depth"], 32, "{values}");
    assert_eq!(p["queue_depth"]["read_only"], true);
    assert_eq!(p["queue_depth"]["integer_range"][0][0], 1);
    assert_eq!(p["object_model"]["read_only"], false);
    assert_eq!(p["calibration_drift_tau_s"]["read_only"], false);
    assert_eq!(
        p["calibration_drift_tau_s"]["floating_point_range"][0][0],
        0.0
    );
    let sets = &v["sets"];
    assert_eq!(sets["queue_depth"]["successful"], false, "{sets}");
    assert!(
        sets["queue_depth"]["reason"]
            .as_str()
            .unwrap()
            .contains("read-only"),
        "{sets}"
    );
    assert_eq!(sets["object_model"]["successful"], true, "{sets}");
    assert_eq!(
        sets["calibration_drift_tau_s"]["successful"], false,
        "{sets}"
    );
    assert!(
        sets["calibration_drift_tau_s"]["reason"]
            .as_str()
            .unwrap()
            .contains("range"),
        "{sets}"
    );

    // /rosout: the start-up line, with the node's logger name, file and line; stamped in
    // ROS time (0 before the first /clock, then sim time).
    let logs = v["rosout"].as_array().unwrap();
    let start = logs
        .iter()
        .find(|l| {
            l["msg"]
                .as_str()
                .unwrap()
                .starts_with("tactile node running")
        })
        .unwrap_or_else(|| panic!("no start-up line on /rosout: {logs:?}"));
    assert_eq!(start["name"], "left.hand", "{start}");
    assert_eq!(start["level"], 20);
    assert!(
        start["file"]
            .as_str()
            .unwrap()
            .ends_with("tactile-ros/src/node/setup.rs"),
        "{start}"
    );
    assert!(start["line"].as_u64().unwrap() > 0);
    assert!(start["stamp_ns"].as_u64().unwrap() <= last, "{start}");
}

#[test]
fn disabled_rosout_logs_publish_nothing_there_and_sim_time_can_be_set_at_run_time() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let script = format!(
        r#"
TACTILE_LOG= timeout 60 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --ros-args --disable-rosout-logs --log-level warn 2> run.err &
pid=$!
timeout 40 "$PY" "$PYDIR/ros_citizen.py" --node /tactile --set-model {obj} --frames 20 --timeout 30 --set-sim-time > citizen.json 2> citizen.err || {{ cat citizen.err >&2; kill -INT $pid; cat run.err >&2; exit 1; }}
kill -INT $pid
wait $pid
cat run.err >&2
cat citizen.json
"#,
        obj = obj.display(),
        props = props.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let v = last_json(&out);
    let graph = &v["graph"];
    assert!(
        !graph["publishers"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e[0] == "/rosout"),
        "{graph}"
    );
    assert_eq!(v["rosout"].as_array().unwrap().len(), 0);
    // --log-level warn: the info start-up line is not on stderr either.
    assert!(!err.contains("tactile node running"), "{err}");
    // Without use_sim_time nothing subscribes /clock; set at run time, the node subscribes
    // it and stamps in sim time from then on.
    let subscribes_clock = |g: &Value| {
        g["subscriptions"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e[0] == "/clock")
    };
    assert!(!subscribes_clock(&v["before"]), "{}", v["before"]);
    assert_eq!(
        v["before"]["set_sim_time"]["successful"], true,
        "{}",
        v["before"]
    );
    assert!(subscribes_clock(graph), "{graph}");
    let (first, last) = (
        v["sent_clock"][0].as_u64().unwrap(),
        v["sent_clock"][1].as_u64().unwrap(),
    );
    let stamps = v["inference"].as_array().unwrap();
    assert!(stamps.len() >= 5, "{}", stamps.len());
    for s in stamps {
        let s = s.as_u64().unwrap();
        assert!(
            s <= last && s + 20_000_000 >= first,
            "stamp {s}: /clock {first}..{last}"
        );
    }
}

/// The launch file is valid Python (no `launch` package can be installed here to run it;
/// the command line it makes through launch_ros is the one the first test starts).
#[test]
fn launch_file_compiles() {
    let out = std::process::Command::new(common::python())
        .args(["-m", "py_compile"])
        .arg(common::repo_root().join("launch-scripts/tactile.launch.py"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
