//! The project as a ROS 2 workspace sees it, with colcon, ament_cmake and rosidl from PyPI
//! (tests/colcon): the repository builds as a colcon workspace (msgs/tactile_msgs and
//! ament/tactile, the daemon installed where `ros2 run` looks), and rclpy alone, in the
//! colcon-built types, feeds the daemon and reads all its outputs
//! (tests/python/ros_typed.py; DDS in a private network namespace, tests/netns).

mod common;
mod netns;

use std::path::{Path, PathBuf};
use std::process::Command;

use netns::{last_json, random_models, run_isolated};
use serde_json::Value;

/// Runs one of tests/colcon's scripts; its stdout's last line (a path).
fn colcon_script(name: &str, args: &[&str]) -> PathBuf {
    let out = Command::new(common::repo_root().join("tests/colcon").join(name))
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{name} failed:\n{}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(stdout.lines().last().unwrap_or("").trim())
}

/// `PYTHONPATH` and `LD_LIBRARY_PATH` for an install prefix (what its setup.bash sets and
/// rclpy needs), as shell exports.
fn exports(prefix: &Path) -> String {
    format!(
        "export PYTHONPATH={p}/lib/python3.11/site-packages\nexport LD_LIBRARY_PATH={p}/lib\nexport AMENT_PREFIX_PATH={p}\n",
        p = prefix.display()
    )
}

#[test]
fn the_repository_builds_as_a_colcon_workspace_and_installs_the_daemon() {
    let tactile = env!("CARGO_BIN_EXE_tactile");
    let prefix = colcon_script("build-repository.sh", &[tactile]);
    // What `ros2 run tactile tactile` resolves: the ament index, then lib/<pkg>/<exe>.
    for package in ["tactile", "tactile_msgs"] {
        assert!(
            prefix
                .join("share/ament_index/resource_index/packages")
                .join(package)
                .is_file(),
            "{package} not in the ament index of {}",
            prefix.display()
        );
    }
    let exe = prefix.join("lib/tactile/tactile");
    let out = Command::new(&exe).arg("--version").output().unwrap();
    assert!(out.status.success(), "{} --version", exe.display());
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("tactile "));
    assert!(prefix
        .join("share/tactile/launch/tactile.launch.py")
        .is_file());
    // The interface package's Python types, from the rclpy venv.
    let out = Command::new(common::python())
        .args([
            "-c",
            "from tactile_msgs.msg import TactileInference, HandFrame; print(sorted(TactileInference.get_fields_and_field_types())[:3])",
        ])
        .env(
            "PYTHONPATH",
            prefix.join("lib/python3.11/site-packages"),
        )
        .env("LD_LIBRARY_PATH", prefix.join("lib"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn rclpy_feeds_the_daemon_and_reads_its_outputs_in_colcon_built_types() {
    let setup = colcon_script("build-workspace.sh", &[]);
    let prefix = setup.parent().unwrap().to_path_buf();
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let script = format!(
        r#"{exports}
timeout 120 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --ros-args -p use_sim_time:=true -p diagnostics_period_s:=0.25 2> run.err &
pid=$!
timeout 100 "$PY" "$PYDIR/ros_typed.py" --frames 100 --timeout 60 > typed.json 2> typed.err || {{ cat typed.err >&2; cat typed.json >&2; kill -INT $pid; cat run.err >&2; exit 1; }}
kill -INT $pid
wait $pid
cat run.err >&2
cat typed.json
"#,
        exports = exports(&prefix),
        obj = obj.display(),
        props = props.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let v = last_json(&out);
    let (first, last) = (
        v["sent_clock"][0].as_u64().unwrap(),
        v["sent_clock"][1].as_u64().unwrap(),
    );
    let in_sim_time = |s: &Value| {
        let s = s.as_u64().unwrap();
        s + 20_000_000 >= first && s <= last
    };
    let frames = v["frames"].as_u64().unwrap() as usize;
    // Every frame's outputs (the first frames may go before the tare: a handful).
    for topic in ["object", "properties", "inference"] {
        let msgs = v[topic].as_array().unwrap();
        assert!(
            msgs.len() + 10 >= frames && msgs.len() <= frames,
            "{topic}: {} of {frames} frames\n{err}",
            msgs.len()
        );
        for m in msgs {
            assert!(
                in_sim_time(&m["stamp_ns"]),
                "{topic} stamped {}",
                m["stamp_ns"]
            );
        }
    }
    let object = v["object"].as_array().unwrap();
    for m in object {
        let scores: Vec<f64> = m["results"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r[1].as_f64().unwrap())
            .collect();
        assert!((scores.iter().sum::<f64>() - 1.0).abs() < 1e-3, "{m}");
        assert!(scores.windows(2).all(|w| w[0] >= w[1]), "sorted: {m}");
    }
    for m in v["properties"].as_array().unwrap() {
        assert_eq!(m["results"].as_array().unwrap().len(), 9, "{m}");
    }
    for m in v["inference"].as_array().unwrap() {
        assert_eq!(m["property_names"].as_array().unwrap().len(), 3, "{m}");
        assert!(!m["object_labels"].as_array().unwrap().is_empty(), "{m}");
        assert!(!m["layout"].as_str().unwrap().is_empty(), "{m}");
        assert!(!m["object_model_id"].as_str().unwrap().is_empty(), "{m}");
        assert!(m["receive_to_publish_ns"].as_u64().unwrap() > 0, "{m}");
    }
    let diags = v["diagnostics"].as_array().unwrap();
    assert!(!diags.is_empty(), "no /diagnostics");
    let last_diag = diags.last().unwrap();
    let status = &last_diag["status"][0];
    assert!(
        status["name"].as_str().unwrap().ends_with(": inference"),
        "{status}"
    );
    assert!(
        status["values"]["clock"]
            .as_str()
            .unwrap()
            .starts_with("ROS time from /clock"),
        "{status}"
    );
    assert!(in_sim_time(&last_diag["stamp_ns"]), "{last_diag}");
}
