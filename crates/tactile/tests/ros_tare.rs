//! The daemon's taxel calibration over DDS, from peers nobody here wrote (see
//! tests/python/tare_io.py): tare-calibrated models, an idle hand then a pressed one; the
//! `~/tare` service (std_srvs/srv/Trigger, called by rclpy), the calibration values of
//! `/diagnostics`, the drift parameter set at run time; and the per-property answers of
//! `/tactile/inference` and `/tactile/properties`. In a private network namespace
//! (tests/netns), every process under `timeout`.

mod common;
mod netns;

use netns::{last_json, random_models, random_models_calibrated, run_isolated};
use serde_json::Value;

fn tare_models(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    random_models_calibrated(
        dir,
        tactile_driver::CalibrationConfig::new(tactile_driver::CalibrationMode::Tare),
    )
}

fn values(d: &Value) -> &serde_json::Map<String, Value> {
    d["values"].as_object().unwrap()
}

fn val<'a>(d: &'a Value, key: &str) -> &'a str {
    values(d)
        .get(key)
        .and_then(Value::as_str)
        .unwrap_or_else(|| panic!("/diagnostics has no {key}: {d}"))
}

/// Runs the daemon (extra `run` arguments) with tare_io.py against node `node`.
fn run_tare_io(dir: &std::path::Path, run_args: &str, node: &str) -> (Value, String) {
    run_tare_io_with(dir, run_args, node, "")
}

/// [`run_tare_io`] with extra tare_io.py arguments.
fn run_tare_io_with(
    dir: &std::path::Path,
    run_args: &str,
    node: &str,
    io_args: &str,
) -> (Value, String) {
    let script = format!(
        r#"
TACTILE_LOG=info,rustdds=off,ros2_client=error timeout 120 "$TACTILE" run $TACTILE_IF {run_args} 2> run.err &
pid=$!
timeout 100 "$PY" "$PYDIR/tare_io.py" --node {node} --timeout 60 {io_args} > tare.json 2> tare.err || {{ cat tare.err >&2; cat tare.json >&2; kill -INT $pid; cat run.err >&2; exit 1; }}
kill -INT $pid
wait $pid
cat run.err >&2
cat tare.json
"#
    );
    let (ok, out, err) = run_isolated(&script, dir);
    assert!(ok, "script failed:\n{err}\n{out}");
    (last_json(&out), err)
}

#[test]
fn tare_service_answers_from_the_driver_and_diagnostics_show_it() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = tare_models(dir.path());
    // A hand's taxel response, fitted from a simulated rig, applied after the tare.
    let rig = dir.path().join("rig");
    let response = dir.path().join("hand1.json");
    for args in [
        vec!["sim-rig".into(), "--out".into(), rig.display().to_string()],
        vec![
            "fit-response".into(),
            rig.display().to_string(),
            "--out".into(),
            response.display().to_string(),
        ],
    ] {
        let out = common::tactile().args(&args).output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // The node renamed: the service follows the node's name (~/tare).
    let (v, err) = run_tare_io(
        dir.path(),
        &format!(
            "--object-model {} --properties-model {} --ros-args -r __node:=hand -p diagnostics_period_s:=0.25 -p taxel_response:={}",
            obj.display(),
            props.display(),
            response.display()
        ),
        "/hand",
    );
    // Idle: taken; the message names the stamp.
    assert_eq!(v["idle"]["success"], true, "{}", v["idle"]);
    let m = v["idle"]["message"].as_str().unwrap();
    assert!(m.starts_with("tare taken at "), "{m}");
    // Pressed: refused, and says the hand touches.
    assert_eq!(v["pressed"]["success"], false, "{}", v["pressed"]);
    let m = v["pressed"]["message"].as_str().unwrap();
    assert!(m.contains("touching"), "{m}");
    assert!(m.contains("index"), "the pressed patch is named: {m}");
    // The drift tracker set at run time.
    assert_eq!(v["set_drift"]["successful"], true, "{}", v["set_drift"]);

    let diags = v["diagnostics"].as_array().unwrap();
    let idle: Vec<&Value> = diags
        .iter()
        .filter(|d| d["phase"] == "idle" && val(d, "calibration_tared") == "true")
        .collect();
    let d = idle.first().expect("a diagnostics message once tared");
    assert_eq!(val(d, "calibration_mode"), "tare");
    assert!(val(d, "calibration_tare_age_s").parse::<f64>().unwrap() >= 0.0);
    assert!(val(d, "calibration_tares_taken").parse::<u64>().unwrap() >= 1);
    assert_eq!(val(d, "calibration_touching"), "false");
    assert_eq!(val(d, "calibration_below_tare"), "0");
    assert_eq!(val(d, "calibration_drift_tau_s"), "off");
    assert_eq!(val(d, "calibration_taxel_response"), "hand seed-1");
    assert!(
        val(d, "calibration_last_tare").starts_with("taken at "),
        "{d}"
    );
    let pressed: Vec<&Value> = diags
        .iter()
        .filter(|d| d["phase"] == "pressed" && val(d, "calibration_tares_refused") != "0")
        .collect();
    let d = pressed
        .last()
        .expect("a diagnostics message after the refusal");
    assert_eq!(
        val(d, "calibration_tares_taken"),
        "2",
        "automatic + requested"
    );
    assert_eq!(val(d, "calibration_tares_refused"), "1");
    assert_eq!(val(d, "calibration_touching"), "true");
    assert!(
        val(d, "calibration_frames_touching")
            .parse::<u64>()
            .unwrap()
            > 0
    );
    assert!(
        val(d, "calibration_last_tare").starts_with("refused: the hand is touching"),
        "{d}"
    );
    assert!(!d["message"].as_str().unwrap().contains("not tared"), "{d}");
    let d = diags.last().unwrap();
    assert_eq!(val(d, "calibration_drift_tau_s"), "30");
    // Frames before the first tare are dropped (tare mode) and counted.
    let totals = err
        .lines()
        .find(|l| l.starts_with("tactile run:"))
        .unwrap_or_else(|| panic!("{err}"));
    // The first 4 messages (the fifth completes the first quiet window), less any that came
    // before the first joint state (counted as that).
    let uncalibrated: u64 = totals
        .split("\"uncalibrated\": ")
        .nth(1)
        .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{totals}"));
    assert!((1..=4).contains(&uncalibrated), "{totals}");
    assert!(
        err.contains("tare taken (automatic"),
        "the first tare is logged: {err}"
    );
}

#[test]
fn raw_models_tare_for_contact_and_say_so() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let (v, _) = run_tare_io(
        dir.path(),
        &format!(
            "--object-model {} --properties-model {} --ros-args -p diagnostics_period_s:=0.25",
            obj.display(),
            props.display()
        ),
        "/tactile",
    );
    assert_eq!(v["idle"]["success"], true, "{}", v["idle"]);
    let m = v["idle"]["message"].as_str().unwrap();
    assert!(m.contains("calibration mode raw"), "{m}");
    assert_eq!(v["pressed"]["success"], false, "{}", v["pressed"]);
    let d = v["diagnostics"].as_array().unwrap().last().unwrap();
    assert_eq!(val(d, "calibration_mode"), "raw");
    // Raw frames flow before any tare: nothing is dropped as uncalibrated.
    assert!(
        !values(d).contains_key("dropped.uncalibrated") || val(d, "dropped.uncalibrated") == "0"
    );
}

#[test]
fn inference_carries_one_level_per_property_and_properties_sum_to_one() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = tare_models(dir.path());
    let (v, _) = run_tare_io(
        dir.path(),
        &format!(
            "--object-model {} --properties-model {}",
            obj.display(),
            props.display()
        ),
        "/tactile",
    );
    let inference = v["inference"].as_array().unwrap();
    assert!(inference.len() > 50, "{} inferences", inference.len());
    let mut levels_by_stamp = std::collections::BTreeMap::new();
    for m in inference {
        let names: Vec<&str> = m["property_names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap())
            .collect();
        assert_eq!(names, tactile_dataset::PROPERTY_GROUPS);
        let p: Vec<f64> = m["property_probabilities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(p.len(), 9);
        let levels = m["property_levels"].as_array().unwrap();
        let conf = m["property_confidences"].as_array().unwrap();
        assert_eq!((levels.len(), conf.len()), (3, 3));
        let mut want_levels = Vec::new();
        for g in 0..3 {
            let three = &p[g * 3..g * 3 + 3];
            let best = (0..3).fold(0, |b, k| if three[k] > three[b] { k } else { b });
            let level = tactile_dataset::PROPERTY_LEVELS[best];
            assert_eq!(levels[g], level, "{m}");
            let c = conf[g].as_f64().unwrap();
            let want = three[best] / three.iter().sum::<f64>();
            assert!((c - want).abs() < 1e-5, "confidence {c}, want {want}: {m}");
            assert!((1.0 / 3.0 - 1e-6..=1.0 + 1e-6).contains(&c), "{c}");
            want_levels.push(level);
        }
        levels_by_stamp.insert(m["stamp_ns"].as_u64().unwrap(), want_levels);
    }
    let properties = v["properties"].as_array().unwrap();
    assert!(properties.len() > 50);
    let mut matched = 0;
    for m in properties {
        let res = m["results"].as_array().unwrap();
        let ids: Vec<&str> = res.iter().map(|r| r[0].as_str().unwrap()).collect();
        assert_eq!(ids, tactile_dataset::PROPERTY_LABELS, "contract order");
        let scores: Vec<f64> = res.iter().map(|r| r[1].as_f64().unwrap()).collect();
        for g in 0..3 {
            let three = &scores[g * 3..g * 3 + 3];
            let sum: f64 = three.iter().sum();
            assert!((sum - 1.0).abs() < 1e-5, "property {g} sums to {sum}: {m}");
            // The top result of each property is its level in the inference of the frame.
            if let Some(levels) = levels_by_stamp.get(&m["stamp_ns"].as_u64().unwrap()) {
                let best = (0..3).fold(0, |b, k| if three[k] > three[b] { k } else { b });
                assert_eq!(tactile_dataset::PROPERTY_LEVELS[best], levels[g]);
                matched += 1;
            }
        }
    }
    assert!(
        matched > 150,
        "{matched} properties matched to an inference"
    );
}

#[test]
fn a_grasp_relative_properties_model_answers_once_its_grasp_is_ready() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = tare_models(dir.path());
    let layout = tactile_layout::Layout::default_layout().unwrap();
    let mut m = tactile_model::Model::load(&props, &layout).unwrap();
    m.info.input = tactile_core::InputConfig::new(tactile_core::InputMode::GraspRelative);
    let relative = dir.path().join("relative-properties.safetensors");
    m.save(&relative).unwrap();
    let (v, _) = run_tare_io_with(
        dir.path(),
        &format!(
            "--object-model {} --properties-model {}",
            obj.display(),
            relative.display()
        ),
        "/tactile",
        "--hold 3.0",
    );
    let inference = v["inference"].as_array().unwrap();
    let stamp = |m: &Value| m["stamp_ns"].as_u64().unwrap();
    let answered = |m: &Value| !m["property_probabilities"].as_array().unwrap().is_empty();
    // Every frame gets its object answer; the properties only once the press is a grasp
    // past its reference: 0.3 s to the reference, 1.5 s more to the first answer (the
    // default `properties_answer_after_s`).
    assert!(inference.len() > 100, "{} inferences", inference.len());
    for m in inference {
        assert_eq!(m["property_names"].as_array().unwrap().len(), 3, "{m}");
        let n = if answered(m) { (9, 3) } else { (0, 0) };
        assert_eq!(
            m["property_probabilities"].as_array().unwrap().len(),
            n.0,
            "{m}"
        );
        assert_eq!(m["property_levels"].as_array().unwrap().len(), n.1, "{m}");
        assert_eq!(
            m["property_confidences"].as_array().unwrap().len(),
            n.1,
            "{m}"
        );
    }
    let idle: Vec<&Value> = inference.iter().filter(|m| m["phase"] == "idle").collect();
    assert!(idle.len() > 20, "{} idle inferences", idle.len());
    assert!(
        idle.iter().all(|m| !answered(m)),
        "an idle frame was answered"
    );
    let pressed_from = inference
        .iter()
        .filter(|m| m["phase"] != "idle")
        .map(stamp)
        .min()
        .unwrap();
    let answers: Vec<u64> = inference
        .iter()
        .filter(|m| answered(m))
        .map(stamp)
        .collect();
    assert!(answers.len() > 50, "{} frames answered", answers.len());
    let first = answers.iter().min().unwrap();
    // The phase is the reader's when a message arrives, a few frames after it was sent.
    assert!(
        *first >= pressed_from + 1_750_000_000,
        "first answer {} ms after the press",
        (*first as i64 - pressed_from as i64) / 1_000_000
    );
    // `/tactile/properties` carries the answered frames only.
    let properties = v["properties"].as_array().unwrap();
    assert!(properties.len() > 50, "{}", properties.len());
    // `/diagnostics` counts the grasps and the answered frames.
    let d = v["diagnostics"].as_array().unwrap().last().unwrap();
    assert!(
        val(d, "properties_grasps").parse::<u64>().unwrap() >= 1,
        "{d}"
    );
    assert!(
        val(d, "properties_answered").parse::<u64>().unwrap() > 0,
        "{d}"
    );
    assert!(
        ["idle", "settling", "referenced", "ready"].contains(&val(d, "properties_grasp_phase")),
        "{d}"
    );
    assert_eq!(val(d, "properties_answer_after_s"), "1.5", "{d}");
    // A period that ended on an answered frame says how many frames its estimate holds.
    let estimates = v["diagnostics"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|d| {
            values(d)
                .get("properties_estimate_frames")?
                .as_str()?
                .parse::<u64>()
                .ok()
        })
        .max()
        .unwrap();
    assert!(estimates >= 1, "{estimates} frames in the grasp's estimate");
    let unanswered: std::collections::BTreeSet<u64> = inference
        .iter()
        .filter(|m| !answered(m))
        .map(stamp)
        .collect();
    for m in properties {
        assert!(!unanswered.contains(&stamp(m)), "a frame not answered: {m}");
        assert!(stamp(m) >= *first, "before the first answer: {m}");
    }
}
