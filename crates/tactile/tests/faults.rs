//! Faults over DDS while valid frames keep flowing (issue 7), injected by publishers nobody
//! here wrote (rclpy / Fast DDS for JointState, Cyclone DDS for SensStream; see
//! tests/python/fault_inject.py), and model hot reload. Each test runs in a private network
//! namespace (tests/netns); the daemon must keep running, every output must be the correct
//! prediction of a valid frame (recomputed here from the frames sent), and every drop or
//! rejection must show in `/diagnostics` with its reason.

mod common;
mod netns;

use std::collections::BTreeMap;
use std::path::Path;

use netns::{last_json, random_models, run_isolated, OBJECTS};
use serde_json::Value;
use tactile_msgs::cdr::Endian;
use tactile_msgs::sensor_msgs::msg::JointState;
use tactile_msgs::xela_server_ros2::msg::{SensStream, SensorFull, Taxel};
use tactile_msgs::RosMessage;

/// The joint positions fault_inject.py sends with every valid joint state.
fn joint_state_cdr() -> Vec<u8> {
    let names = [1, 2, 3, 0]
        .iter()
        .flat_map(|f| (0..4).map(move |j| format!("ah_joint{f}{j}")))
        .collect();
    JointState {
        name: names,
        position: (0..16).map(|k| 0.1 + 0.01 * k as f64).collect(),
        ..Default::default()
    }
    .encode_cdr(Endian::Little)
}

/// A valid frame as sent: `{"taxels": {"1": [[x, y, z] x16], ...}}` -> SensStream CDR.
fn sens_stream_cdr(frame: &Value) -> Vec<u8> {
    let tax = frame["taxels"].as_object().unwrap();
    let mut sensors: Vec<SensorFull> = tax
        .iter()
        .map(|(pos, v)| SensorFull {
            sensor_pos: pos.parse().unwrap(),
            taxels: v
                .as_array()
                .unwrap()
                .iter()
                .map(|t| {
                    let c = |i: usize| t[i].as_u64().unwrap() as u16;
                    Taxel {
                        x: c(0),
                        y: c(1),
                        z: c(2),
                    }
                })
                .collect(),
            ..Default::default()
        })
        .collect();
    sensors.sort_by_key(|s| s.sensor_pos);
    SensStream { sensors }.encode_cdr(Endian::Little)
}

/// Expected (object probabilities by label, nine property probabilities) of each sent
/// frame, through the project's driver and forward pass.
fn expected_predictions(
    valid: &[Value],
    object: &Path,
    properties: &Path,
) -> Vec<(BTreeMap<String, f32>, Vec<f32>)> {
    let layout = std::sync::Arc::new(tactile_layout::Layout::default_layout().unwrap());
    let preset = layout.preset("allegro-ros2").unwrap().clone();
    let mut driver =
        tactile_driver::Driver::new(layout.clone(), &preset, Default::default()).unwrap();
    let config = tactile_ros::NodeConfig {
        object_model: Some(object.to_path_buf()),
        properties_model: Some(properties.to_path_buf()),
        ..Default::default()
    };
    let models = config.load_models(&layout).unwrap();
    let labels = models.object.as_ref().unwrap().model.labels().to_vec();
    driver.on_joint_state(1, &joint_state_cdr()).unwrap();
    valid
        .iter()
        .map(|f| {
            let frame = driver.on_tactile(1, &sens_stream_cdr(f)).unwrap();
            let (o, p) = models.predict(&frame.data).unwrap();
            (labels.iter().cloned().zip(o.unwrap()).collect(), p.unwrap())
        })
        .collect()
}

fn close(a: f32, b: f64) -> bool {
    (a as f64 - b).abs() <= 1e-5
}

/// Every received inference is the prediction of a sent frame, in sending order (frames
/// dropped in between are skipped). Returns the index of the sent frame of each.
fn match_in_order(
    received: &[Value],
    expected: &[(BTreeMap<String, f32>, Vec<f32>)],
) -> Vec<usize> {
    let mut j = 0;
    let mut at = Vec::new();
    for (n, r) in received.iter().enumerate() {
        let obj = r["object"].as_object().unwrap();
        let props: Vec<f64> = r["properties"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let same = |e: &(BTreeMap<String, f32>, Vec<f32>)| {
            e.0.len() == obj.len()
                && e.0.iter().all(|(l, &p)| {
                    obj.get(l)
                        .and_then(Value::as_f64)
                        .is_some_and(|q| close(p, q))
                })
                && e.1.len() == props.len()
                && e.1.iter().zip(&props).all(|(&a, &b)| close(a, b))
        };
        while j < expected.len() && !same(&expected[j]) {
            j += 1;
        }
        assert!(
            j < expected.len(),
            "inference {n} ({}) is no sent frame's prediction",
            r["phase"]
        );
        at.push(j);
        j += 1;
    }
    at
}

fn num(d: &Value, key: &str) -> u64 {
    d["values"][key].as_str().map_or(0, |s| s.parse().unwrap())
}

#[test]
fn faults_over_dds_keep_the_daemon_serving_and_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let script = format!(
        r#"
timeout 240 "$TACTILE" run $TACTILE_IF --queue-depth 64 --object-model {obj} --properties-model {props} 2> run.err &
pid=$!
timeout 220 "$PY" "$PYDIR/fault_inject.py" --timeout 60 > faults.json 2> faults.err || {{ cat faults.err >&2; exit 1; }}
kill -INT $pid
wait $pid
cat run.err >&2
"#,
        obj = obj.display(),
        props = props.display()
    );
    let (ok, _out, err) = run_isolated(&script, dir.path());
    assert!(
        ok,
        "script failed (the daemon must survive every fault):\n{err}"
    );
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("faults.json")).unwrap())
            .unwrap();
    let injected = &v["injected"];
    let inj = |k: &str| injected[k].as_u64().unwrap_or(0);
    let diags = v["diagnostics"].as_array().unwrap();
    let last = diags.last().expect("diagnostics received");
    eprintln!("injected: {injected}");
    eprintln!("final /diagnostics: {}", last["values"]);

    // Rejections, each with its reason.
    assert_eq!(
        num(last, "decode_errors.tactile_cdr"),
        inj("tactile_random_bytes")
    );
    assert_eq!(
        num(last, "dds_read_errors") + num(last, "decode_errors.joint_cdr"),
        inj("joint_random_bytes"),
        "random JointState bytes are refused by RustDDS (bad encapsulation) or the decoder"
    );
    assert_eq!(num(last, "decode_errors.taxel_count"), inj("taxel_count"));
    assert_eq!(
        num(last, "decode_errors.unknown_sensor_pos"),
        inj("unknown_sensor_pos")
    );
    assert_eq!(
        num(last, "decode_errors.duplicate_sensor_pos"),
        inj("duplicate_sensor_pos")
    );
    assert_eq!(
        num(last, "decode_errors.joint_not_finite"),
        inj("joint_nan") + inj("joint_inf")
    );
    for k in [
        "tactile_random_bytes",
        "joint_random_bytes",
        "taxel_count",
        "unknown_sensor_pos",
        "duplicate_sensor_pos",
        "joint_nan",
        "joint_inf",
    ] {
        assert!(inj(k) > 0, "{k} injected");
    }

    // Every tactile message made a frame, was dropped or was refused, and every frame was
    // published or dropped from the full queue.
    let valid = v["valid"].as_array().unwrap();
    let tactile_sent = valid.len() as u64
        + inj("tactile_random_bytes")
        + inj("taxel_count")
        + inj("unknown_sensor_pos")
        + inj("duplicate_sensor_pos");
    assert_eq!(num(last, "tactile_messages"), tactile_sent);
    let frames = num(last, "frames_made");
    let driver_drops = num(last, "dropped_total") - num(last, "dropped.queue_full");
    let tactile_rejects: u64 = [
        "tactile_cdr",
        "taxel_count",
        "unknown_sensor_pos",
        "duplicate_sensor_pos",
    ]
    .iter()
    .map(|r| num(last, &format!("decode_errors.{r}")))
    .sum();
    assert_eq!(frames + driver_drops + tactile_rejects, tactile_sent);
    assert_eq!(
        num(last, "frames_published") + num(last, "dropped.queue_full"),
        frames
    );

    // The joint stream stopped: stale frames dropped and reported, then automatic recovery.
    assert!(
        num(last, "dropped.stale_joint_state") >= 100,
        "{}",
        last["values"]
    );
    assert!(
        diags
            .iter()
            .any(|d| d["phase"] == "joint_stall" || d["phase"] == "joint_resume")
            && diags.iter().any(|d| d["message"]
                .as_str()
                .unwrap()
                .contains("joint stream stale")),
        "a stale joint stream is reported"
    );
    // Every output is the correct prediction of a valid frame, in order; none is lost.
    let inference = v["inference"].as_array().unwrap();
    let expected = expected_predictions(valid, &obj, &props);
    let at = match_in_order(inference, &expected);
    assert_eq!(
        inference.len() as u64,
        num(last, "frames_published"),
        "every published frame arrived"
    );
    // Outputs per phase of the frame they were computed from.
    let in_phase = |p: &str| at.iter().filter(|&&j| valid[j]["phase"] == p).count();
    let per_phase: Vec<String> = v["phases"]
        .as_object()
        .unwrap()
        .keys()
        .map(|p| format!("{p}={}", in_phase(p)))
        .collect();
    eprintln!("outputs per phase: {}", per_phase.join(" "));
    assert!(
        in_phase("joint_resume") > 0,
        "frames again once joint states return"
    );
    assert!(
        in_phase("joint_stall") as u64
            + num(last, "dropped.stale_joint_state")
            + num(last, "dropped.queue_full")
            >= 150,
        "the stalled frames were dropped as stale (a few within the age limit are served)"
    );

    // Dead patches, named, and their recovery.
    let dead_seen = diags.iter().position(|d| {
        d["values"]["patches_dead"] == "middle.p1:frozen,thumb.p1:zero"
            && d["message"]
                .as_str()
                .unwrap()
                .contains("dead patches: middle.p1:frozen,thumb.p1:zero")
    });
    let dead_seen = dead_seen.expect("a frozen and a zero patch reported dead by name");
    assert!(
        diags[dead_seen..]
            .iter()
            .any(|d| d["phase"] != "dead_patch" && d["values"]["patches_dead"] == ""),
        "the patches are live again once they change"
    );

    // Stamps that jump back: counted, warned about, and the frames still served.
    assert_eq!(
        num(last, "stamps_backwards.tactile_message"),
        inj("tactile_time_backwards")
    );
    assert_eq!(
        num(last, "stamps_backwards.joint_header"),
        inj("joint_header_backwards")
    );
    assert!(diags.iter().any(|d| d["message"]
        .as_str()
        .unwrap()
        .contains("stamps went backwards")));
    assert!(in_phase("stamps_backwards") > 0);

    // The burst: a bounded queue (drops, if any, counted), and the daemon serves on.
    assert!(last["values"]["dropped.queue_full"].is_string());
    assert!(in_phase("tail") > 0, "served after the burst");
    assert!(
        in_phase("dead_patch") > 0 && in_phase("random_bytes") > 0 && in_phase("sensor_pos") > 0
    );
    eprintln!(
        "{} valid frames sent, {} frames made, {} published and checked against recomputed predictions; dropped: {}",
        valid.len(), frames, at.len(), last["values"]
            .as_object().unwrap().iter().filter(|(k, _)| k.starts_with("dropped.")).map(|(k, v)| format!("{k}={}", v.as_str().unwrap())).collect::<Vec<_>>().join(" ")
    );
    assert!(
        err.contains("tactile run: "),
        "the daemon printed its totals on SIGINT:\n{err}"
    );
    let _ = OBJECTS;
    let _ = last_json;
}

/// An untrained object model over [`OBJECTS`] (like `random_models`, another seed).
fn object_model(path: &Path, seed: u64) {
    let layout = tactile_layout::Layout::default_layout().unwrap();
    let labels: Vec<String> = OBJECTS.iter().map(|s| s.to_string()).collect();
    tactile_model::Model::new_random(
        &layout,
        tactile_model::NetConfig::new(tactile_model::Arch::IV, labels.len()),
        tactile_dataset::Task::Object,
        labels,
        seed,
        &candle_core::Device::Cpu,
    )
    .unwrap()
    .save(path)
    .unwrap();
}

/// The id the daemon gives a model file (`<stem>@<sha256 prefix>`).
fn model_id(path: &Path) -> String {
    let layout = tactile_layout::Layout::default_layout().unwrap();
    tactile_model::LoadedModel::load(path, &layout, tactile_dataset::Task::Object)
        .unwrap()
        .id
}

#[test]
fn hot_reload_swaps_models_between_frames_with_no_frame_lost() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (a, props) = random_models(d);
    let (b, c) = (d.join("b/object.safetensors"), d.join("c.safetensors"));
    std::fs::create_dir(d.join("b")).unwrap();
    object_model(&b, 3);
    object_model(&c, 4);
    let serving = d.join("object.safetensors");
    std::fs::copy(&a, &serving).unwrap();
    let bytes = std::fs::read(&a).unwrap();
    std::fs::write(d.join("truncated.safetensors"), &bytes[..bytes.len() / 3]).unwrap();
    let (id_a, id_b, id_c) = (model_id(&serving), model_id(&b), model_id(&c));
    // steady2: the served file replaced by B, then SIGHUP (reloaded: B);
    // steady3: replaced by a truncated file, SIGHUP (refused: B keeps serving), and the
    //          parameter set to the truncated file (refused, with the reason);
    // steady4: the parameter set to C (loaded: C).
    let script = format!(
        r#"
# SIGHUP goes to tactile itself (GNU timeout forwards only the first one it gets): the
# inner shell writes its pid and becomes tactile.
timeout 200 bash -c 'echo $$ > tactile.pid; exec "$0" "$@"' "$TACTILE" run $TACTILE_IF --queue-depth 100000 --object-model {serving} --properties-model {props} 2> run.err &
pid=$!
for _ in $(seq 200); do [ -s tactile.pid ] && break; sleep 0.05; done
tpid=$(cat tactile.pid)
timeout 180 "$PY" "$PYDIR/fault_inject.py" --timeout 60 --phases warmup,steady1,steady2,steady3,until:param_bad.json,steady4,until:param_ok.json,tail \
  --at "steady2=cp {b} new.tmp && mv new.tmp {serving} && kill -HUP $tpid" \
  --at "steady3=cp truncated.safetensors new.tmp && mv new.tmp {serving} && kill -HUP $tpid; timeout 60 '$PY' '$PYDIR/set_param.py' /tactile object_model $PWD/truncated.safetensors > param_bad.json" \
  --at "steady4=timeout 60 '$PY' '$PYDIR/set_param.py' /tactile object_model {c} > param_ok.json" \
  > reload.json 2> reload.err || {{ cat reload.err >&2; exit 1; }}
kill -INT $pid
wait $pid
cat run.err >&2
"#,
        serving = serving.display(),
        props = props.display(),
        b = b.display(),
        c = c.display(),
    );
    let (ok, _out, err) = run_isolated(&script, d);
    assert!(ok, "script failed:\n{err}");
    eprintln!("{err}");
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("reload.json")).unwrap()).unwrap();
    let read = |n: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(d.join(n)).unwrap()).unwrap()
    };
    let (bad, good) = (read("param_bad.json"), read("param_ok.json"));
    assert_eq!(bad["successful"], false, "{bad}");
    assert!(
        bad["reason"]
            .as_str()
            .unwrap()
            .contains("truncated.safetensors"),
        "{bad}"
    );
    assert_eq!(good["successful"], true, "{good}");

    let inference = v["inference"].as_array().unwrap();
    let diags = v["diagnostics"].as_array().unwrap();
    let last = diags.last().unwrap();
    eprintln!("final /diagnostics: {}", last["values"]);
    // No frame lost: every frame made was published and arrived.
    assert_eq!(num(last, "dropped.queue_full"), 0);
    assert_eq!(num(last, "frames_published"), num(last, "frames_made"));
    assert_eq!(inference.len() as u64, num(last, "frames_made"));
    let valid = v["valid"].as_array().unwrap();
    // (a frame whose joint state came too late or not at all is dropped by the driver and
    // counted; on a loaded machine a few are)
    assert_eq!(
        valid.len() as u64,
        num(last, "frames_made") + num(last, "dropped_total")
    );
    // The models in use, frame by frame: A, then B, then C; never back, never mixed.
    let ids: Vec<&str> = inference
        .iter()
        .map(|i| i["object_model_id"].as_str().unwrap())
        .collect();
    let mut runs: Vec<(&str, usize)> = Vec::new();
    for id in &ids {
        match runs.last_mut() {
            Some((last, n)) if last == id => *n += 1,
            _ => runs.push((id, 1)),
        }
    }
    eprintln!("models served, in order: {runs:?}");
    let order: Vec<&str> = runs.iter().map(|r| r.0).collect();
    assert_eq!(
        order,
        [id_a.as_str(), id_b.as_str(), id_c.as_str()],
        "{runs:?}"
    );
    // Each output is the prediction of its model on its frame.
    let exp: BTreeMap<&str, _> = [(&id_a, &a), (&id_b, &b), (&id_c, &c)]
        .into_iter()
        .map(|(id, m)| (id.as_str(), expected_predictions(valid, m, &props)))
        .collect();
    let mut j = 0;
    for (n, r) in inference.iter().enumerate() {
        let e = &exp[r["object_model_id"].as_str().unwrap()];
        let k = match_in_order(std::slice::from_ref(r), &e[j..])[0];
        assert!(
            k <= num(last, "dropped_total") as usize,
            "output {n} is the prediction of frame {} (skipped {k})",
            j + k
        );
        j += k + 1;
    }
    // Reported: two reloads done, two refused with the file named, model id in use.
    assert_eq!(num(last, "model_reloads"), 2);
    assert_eq!(num(last, "model_reload_failures"), 2);
    assert!(last["values"]["model_reload_error"]
        .as_str()
        .unwrap()
        .contains("truncated.safetensors"));
    assert_eq!(last["values"]["object_model"], id_c.as_str());
    assert!(diags.iter().any(|d| d["level"] == 1
        && d["message"]
            .as_str()
            .unwrap()
            .contains("model reload (SIGHUP) refused")));
}
