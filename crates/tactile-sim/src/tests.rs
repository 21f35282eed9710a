use super::*;
use tactile_driver::{Driver, DriverConfig};

fn opts(task: Task) -> SimOptions {
    let layout = Arc::new(Layout::default_layout().unwrap());
    let preset = layout
        .preset(tactile_layout::DEFAULT_PRESET)
        .unwrap()
        .clone();
    let mut o = SimOptions::new(task, layout, preset);
    o.trials_per_object = Some(1);
    o.seed = 42;
    o
}

fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_same_seed_gives_the_same_bytes() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let c = tempfile::tempdir().unwrap();
    let mut o = opts(Task::Object);
    o.objects = Some(vec!["baseball".into(), "bottle_m_waisted".into()]);
    o.max_steps = Some(40);
    simulate(a.path(), &o, &|_| {}).unwrap();
    o.threads = 1;
    simulate(b.path(), &o, &|_| {}).unwrap();
    assert_eq!(files(a.path()), files(b.path()));
    o.seed = 43;
    simulate(c.path(), &o, &|_| {}).unwrap();
    assert_ne!(files(a.path()), files(c.path()));
}

#[test]
fn trials_decode_into_frames_without_rejections() {
    for task in [Task::Object, Task::Properties] {
        let dir = tempfile::tempdir().unwrap();
        let mut o = opts(task);
        o.objects = Some(object_names(task).into_iter().take(3).collect());
        o.max_steps = Some(if task == Task::Object { 60 } else { 700 });
        let report = simulate(dir.path(), &o, &|_| {}).unwrap();
        assert_eq!(report.trials, 3);
        let manifest = Manifest::load(dir.path()).unwrap();
        assert_eq!(manifest.task, task);
        for t in &manifest.trials {
            let bag = tactile_bag::Bag::open(dir.path().join(&t.bag)).unwrap();
            assert_eq!(
                bag.custom_data().get("synthetic").map(String::as_str),
                Some("true")
            );
            let mut d = Driver::new(o.layout.clone(), &o.preset, DriverConfig::default()).unwrap();
            let tactile = bag.topic_index("/xServTopic").unwrap();
            let mut frames = Vec::new();
            for m in bag.messages().unwrap() {
                let m = m.unwrap();
                if m.topic == tactile {
                    frames.push(d.on_tactile(m.log_time_ns, &m.data).unwrap());
                } else {
                    d.on_joint_state(m.log_time_ns, &m.data).unwrap();
                }
            }
            assert_eq!(frames.len() as u64, bag.topics()[tactile].message_count);
            assert_eq!(d.stats().rejected_total() + d.stats().dropped_total(), 0);
            // Raw counts are around baselines in the tens of thousands, and something touches.
            let last = frames.last().unwrap();
            let z = &last.data[576..864];
            let max = z.iter().cloned().fold(0.0f32, f32::max);
            assert!(max > 0.2 && max < 1.0, "{} max z {max}", t.bag);
        }
    }
}

#[test]
fn drawn_objects_make_a_labelled_corpus_and_are_refused_where_they_do_not_apply() {
    let dir = tempfile::tempdir().unwrap();
    let mut o = opts(Task::Properties);
    o.drawn_objects = Some(DrawnObjects { count: 3, seed: 5 });
    o.max_steps = Some(30);
    let report = simulate(dir.path(), &o, &|_| {}).unwrap();
    assert_eq!(report.trials, 3);
    let manifest = tactile_dataset::Manifest::load(dir.path()).unwrap();
    let drawn = drawn::drawn_property_objects(3, 5);
    for (trial, object) in manifest.trials.iter().zip(&drawn) {
        assert_eq!(trial.object.as_deref(), Some(object.spec.name.as_str()));
        assert_eq!(trial.label, TrialLabel::Properties(object.levels));
        assert_eq!(trial.bag, format!("{}_00", object.spec.name));
    }

    let mut wrong_task = opts(Task::Object);
    wrong_task.drawn_objects = o.drawn_objects;
    let empty = tempfile::tempdir().unwrap();
    let e = simulate(empty.path(), &wrong_task, &|_| {}).unwrap_err();
    assert!(matches!(e, SimError::DrawnObjects(_)), "{e}");
    o.objects = Some(vec!["sponge".into()]);
    let e = simulate(empty.path(), &o, &|_| {}).unwrap_err();
    assert!(e.to_string().starts_with("drawn objects: "), "{e}");
}

/// The rig recording, fitted by the driver's fit, gives back each taxel's sensitivity and
/// crosstalk: the correction times the taxel's true (sensitivity x crosstalk) matrix is the
/// reference's diagonal, to within the response's curvature over the small loads and noise.
#[test]
fn a_rig_recording_fits_each_taxels_true_response() {
    use tactile_driver::response::KnownLoad;
    let dir = tempfile::tempdir().unwrap();
    let mut o = opts(Task::Properties);
    o.hand_seed = 4;
    let steps = rig::write_rig(dir.path(), &o).unwrap();
    let csv = std::fs::read_to_string(dir.path().join("loads.csv")).unwrap();
    assert_eq!(csv.lines().count(), steps.len() + 1);
    assert!(csv.starts_with(rig::LOADS_HEADER));
    let loads: Vec<KnownLoad> = steps
        .iter()
        .map(|s| KnownLoad {
            start_ns: s.start_ns,
            end_ns: s.end_ns,
            force: s.force,
        })
        .collect();
    let bag = Arc::new(tactile_bag::Bag::open(dir.path().join("rig")).unwrap());
    let topics = tactile_dataset::frames::HandTopics {
        tactile: bag.topic_index(&o.preset.tactile_topic).unwrap(),
        joints: bag.topic_index(&o.preset.joint_topic),
    };
    let (fit, frames) =
        tactile_dataset::frames::fit_response(&bag, topics, &o.layout, &o.preset, loads).unwrap();
    assert!(frames > 900, "{frames} frames");
    let reference = [8_000.0f32, 8_000.0, 16_000.0];
    let (response, summary) = fit.finish("seed-4", reference).unwrap();
    assert!(summary.residual_relative < 0.02, "{summary:?}");
    let truth: Vec<sensor::TaxelSensor> = rig::hand_sensors(&o).into_iter().flatten().collect();
    assert_eq!(truth.len(), response.taxels.len());
    let (mut worst_diag, mut worst_off) = (0.0f32, 0.0f32);
    let mut raw_spread = 0.0f32;
    for (corr, t) in response.taxels.iter().zip(&truth) {
        for a in 0..3 {
            raw_spread = raw_spread.max((t.sensitivity[a] / reference[a] - 1.0).abs());
            for b in 0..3 {
                // (corr * S C)[a][b]
                let v: f32 = (0..3)
                    .map(|k| corr[a][k] * t.sensitivity[k] * t.crosstalk[k][b])
                    .sum();
                let rel = v / reference[a];
                if a == b {
                    worst_diag = worst_diag.max((rel - 1.0).abs());
                } else {
                    worst_off = worst_off.max(rel.abs());
                }
            }
        }
    }
    eprintln!(
        "hand 4: sensitivities up to {:.1} % off the reference; corrected, {:.2} %, crosstalk {:.2} %",
        100.0 * raw_spread,
        100.0 * worst_diag,
        100.0 * worst_off
    );
    // The hand's own sensitivities are off by tens of percent; corrected, a few.
    assert!(raw_spread > 0.5, "{raw_spread}");
    assert!(worst_diag < 0.05, "diagonal off by {worst_diag}");
    assert!(worst_off < 0.02, "crosstalk left {worst_off}");
}
