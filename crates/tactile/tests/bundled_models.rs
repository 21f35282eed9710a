//! The bundled models: they load against the layout, say what they are, and score on a
//! freshly simulated test set (another seed than they were trained on) what their metadata
//! recorded, within a stated tolerance.

mod common;

use std::path::PathBuf;

use tactile_dataset::{Dataset, Task, PROPERTY_LABELS};
use tactile_layout::Layout;
use tactile_model::{evaluate, Arch, Evaluation, Model};

fn bundled(name: &str) -> PathBuf {
    common::repo_root().join("models").join(name)
}

/// The accuracy the bundled recognition model must have reached on its held-out trials.
const TARGET_PERCENT: f64 = 95.0;
/// The nine-output accuracy the bundled property model must have reached on its held-out
/// trials (answering "no" to every label scores 66.7 %).
const PROPERTIES_TARGET_PERCENT: f64 = 85.0;

/// The nine-output accuracy the bundled property model must reach on objects drawn anew:
/// the frame model bundled until 2026-12-21 scored 85.94 % there, the grasp-relative model
/// 89.42 %.
const DRAWN_THRESHOLD: f64 = 87.0;
/// Points by which each property's published answers must beat always answering its most
/// frequent level, on those objects. The model bundled until 2026-12-18 beat it by 21-22
/// points on every property there, the frame model bundled until 2026-12-21 by 28-46, the
/// grasp-relative model by 32-45.
const ANSWER_MARGIN: f64 = 25.0;

fn recorded_accuracy(m: &Model) -> f64 {
    m.info.metrics["accuracy_percent"]
        .as_f64()
        .unwrap_or_else(|| panic!("no accuracy_percent in the metrics: {}", m.info.metrics))
}

#[test]
fn bundled_models_load_and_describe_themselves() {
    let layout = Layout::default_layout().unwrap();
    let obj = Model::load(&bundled("ms-cnn-iv-object.safetensors"), &layout).unwrap();
    assert_eq!(obj.task(), Task::Object);
    assert_eq!(obj.info.arch, Arch::parse("IV").unwrap());
    assert_eq!(obj.info.layout_hash, layout.hash());
    let names: Vec<String> = tactile_sim::object_names(Task::Object);
    assert_eq!(obj.labels(), &names[..]);
    assert!(
        recorded_accuracy(&obj) >= TARGET_PERCENT,
        "recognition {:.2} %",
        recorded_accuracy(&obj)
    );

    let props = Model::load(&bundled("ms-cnn-iv-properties.safetensors"), &layout).unwrap();
    assert_eq!(props.task(), Task::Properties);
    assert_eq!(props.labels(), PROPERTY_LABELS.map(String::from));
    // Trained from a fresh initialisation: the paper's transfer scored lower on fresh trials.
    assert_eq!(props.info.transfer_from, None);
    // Given each frame's change since its grasp's reference (docs/layout.md); the object
    // model, the frames.
    assert_eq!(
        props.info.input.mode,
        tactile_core::InputMode::GraspRelative
    );
    assert_eq!(obj.info.input.mode, tactile_core::InputMode::Frame);
    // The paper's nine sigmoids (a softmax per property scored as well: docs/results.md).
    assert_eq!(
        props.info.config.property_head,
        tactile_model::PropertyHead::Sigmoid
    );
    // Both were selected on, and record, whole held-out trials.
    for m in [&obj, &props] {
        assert_eq!(m.info.metrics["split"], "trial_test", "{}", m.info.metrics);
        assert_eq!(
            m.info.calibration.mode,
            tactile_driver::CalibrationMode::Tare
        );
    }
    assert!(
        recorded_accuracy(&props) >= PROPERTIES_TARGET_PERCENT,
        "properties {:.2} %",
        recorded_accuracy(&props)
    );
}

/// Simulates a small fresh corpus (`--trials` per object, a seed and hand no bundled model
/// was trained on) and builds its dataset with the calibration and input `model` records.
fn fresh_dataset(
    tmp: &std::path::Path,
    task: &str,
    hand_seed: u64,
    seed: u64,
    trials: usize,
    sim_args: &[&str],
    model: &Model,
) -> Dataset {
    let corpus = tmp.join(format!("{task}-hand{hand_seed}-seed{seed}"));
    let out = common::tactile()
        .args(["sim", "--task", task])
        .args(sim_args)
        .args(["--trials", &trials.to_string()])
        .args(["--seed", &seed.to_string()])
        .args(["--hand-seed", &hand_seed.to_string()])
        .arg("--out")
        .arg(&corpus)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = corpus.with_extension("safetensors");
    let out = common::tactile()
        .arg("dataset")
        .arg(&corpus)
        .args(["--calibration", model.info.calibration.mode.as_str()])
        .args(["--input", model.info.input.mode.as_str()])
        .arg("--out")
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Dataset::load(&file).unwrap()
}

/// Accuracy over every sample of `data` (a fresh corpus: none of it was trained on).
fn fresh_accuracy(model: &Model, data: &Dataset) -> tactile_model::Evaluation {
    let all: Vec<usize> = (0..data.len()).collect();
    evaluate(model, data, &all, 1).unwrap()
}

/// The training hands of models/train-bundled.sh (recognition 1 and 7-10; properties 1,
/// 7-25 and 31-50); the other hands below are none of them.
const TRAINING_HANDS: [u64; 40] = [
    1, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 31, 32, 33, 34, 35,
    36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46, 47, 48, 49, 50,
];

#[test]
fn bundled_object_model_recognises_fresh_trials_of_a_training_hand() {
    let tmp = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let model = Model::load(&bundled("ms-cnn-iv-object.safetensors"), &layout).unwrap();
    // One trial per object (20 trials): each misread trial costs 5 points.
    let data = fresh_dataset(tmp.path(), "object", 1, 20261218, 1, &[], &model);
    let fresh = fresh_accuracy(&model, &data).accuracy_percent();
    eprintln!("bundled object model, fresh trials of hand 1: {fresh:.2} %");
    assert!(fresh >= 90.0, "fresh trials of hand 1: {fresh:.2} %");
}

#[test]
fn bundled_object_model_recognises_hands_it_never_saw() {
    let tmp = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let model = Model::load(&bundled("ms-cnn-iv-object.safetensors"), &layout).unwrap();
    // Another physical hand: every taxel's baseline, gain and crosstalk drawn anew. The
    // models trained on one hand with the raw normalisation scored 30-60 % here.
    for hand in [3u64, 5] {
        assert!(!TRAINING_HANDS.contains(&hand));
        let data = fresh_dataset(tmp.path(), "object", hand, 20261218 + hand, 1, &[], &model);
        let acc = fresh_accuracy(&model, &data).accuracy_percent();
        eprintln!("bundled object model, hand {hand}: {acc:.2} %");
        assert!(acc >= 90.0, "hand {hand}: {acc:.2} %");
    }
}

#[test]
fn bundled_properties_model_recognises_properties_of_fresh_trials_and_hands() {
    let tmp = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let model = Model::load(&bundled("ms-cnn-iv-properties.safetensors"), &layout).unwrap();
    // One trial of each of the 45 catalogue objects, on a training hand and on a hand never
    // seen. The model was trained on drawn objects only (models/train-bundled.sh), so every
    // one of them is an object it never saw. The models trained on the paper's per-sample
    // split scored 70 % and 55 % here, and the model trained on 37 catalogue objects 71-73 %
    // on the other 8, where answering "no" to all nine labels scores 66.7 %.
    for hand in [1u64, 4] {
        assert!(hand == 1 || !TRAINING_HANDS.contains(&hand));
        let data = fresh_dataset(
            tmp.path(),
            "properties",
            hand,
            20261218 + hand,
            1,
            &[],
            &model,
        );
        let e = fresh_accuracy(&model, &data);
        let acc = e.accuracy_percent();
        eprintln!("bundled properties model, fresh trials of hand {hand}: {acc:.2} %");
        assert!(acc >= 80.0, "hand {hand}: {acc:.2} %");
        // What the daemon publishes (`tactile eval --corpus`: every bag streamed through the
        // driver and models): from 1.5 s after the grasp's reference, the mean of the grasp's
        // logits. The model's every answered frame from 0.2 s, as published until 2026-12-22,
        // scored 89.19 / 86.32 % on these corpora, the mean of the grasp's probabilities
        // (published on 2026-12-22) 92.69 / 88.51 %, the published answers 93.03 / 88.76 %.
        let corpus = tmp
            .path()
            .join(format!("properties-hand{hand}-seed{}", 20261218 + hand));
        let published = corpus_accuracy(&corpus, &[]);
        let per_frame = corpus_accuracy(&corpus, &["--answer-after", "0.2", "--estimate", "frame"]);
        let probability_mean = corpus_accuracy(&corpus, &["--estimate", "grasp-mean-probability"]);
        eprintln!(
            "bundled properties model as published, hand {hand}: {published:.2} % (each frame from 0.2 s: {per_frame:.2} %; the mean of the probabilities: {probability_mean:.2} %)"
        );
        assert!(
            published > probability_mean,
            "hand {hand}: the logits' mean {published:.2} %, the probabilities' {probability_mean:.2} %"
        );
        let threshold = if hand == 1 {
            PUBLISHED_TARGET
        } else {
            PUBLISHED_OTHER_HAND
        };
        assert!(
            published >= threshold,
            "hand {hand}: published {published:.2} %"
        );
        assert!(
            published >= per_frame + 1.5,
            "hand {hand}: published {published:.2} %, each frame from 0.2 s {per_frame:.2} %"
        );
        // The hand's taxel response, measured with known loads (`tactile sim-rig`, then
        // `tactile fit-response`) and applied after the tare, gives every taxel the reference
        // sensitivity and no crosstalk: what hand 4's shortfall came from.
        let rig = tmp.path().join(format!("rig-hand{hand}"));
        let response = tmp.path().join(format!("rig-hand{hand}.json"));
        run_ok(
            common::tactile()
                .arg("sim-rig")
                .arg("--out")
                .arg(&rig)
                .args(["--hand-seed", &hand.to_string(), "--seed", "7"]),
        );
        run_ok(
            common::tactile()
                .arg("fit-response")
                .arg(&rig)
                .arg("--out")
                .arg(&response),
        );
        let corrected = corpus_accuracy(&corpus, &["--taxel-response", response.to_str().unwrap()]);
        eprintln!(
            "bundled properties model as published, hand {hand}, with its taxel response: {corrected:.2} %"
        );
        assert!(
            corrected >= PUBLISHED_TARGET,
            "hand {hand}: with its taxel response {corrected:.2} %"
        );
        if hand == 4 {
            assert!(
                corrected >= published + CORRECTED_GAIN_HAND_4,
                "hand 4: with its taxel response {corrected:.2} %, without {published:.2} %"
            );
        }
    }
}

/// What hand 4's taxel response adds at least to its published answers (docs/results.md:
/// 6.0 and 4.0 points on two corpora of 135 trials, 5.85 on this corpus: 88.76 -> 94.61 %).
const CORRECTED_GAIN_HAND_4: f64 = 3.0;

/// Issue 15's target for fresh trials, met on the training hand by the published answers.
const PUBLISHED_TARGET: f64 = 90.0;
/// The published answers on hand 4, the hardest of the hands measured (docs/results.md: 90.12
/// and 89.67 % on two corpora of 135 trials, 88.76 % on this corpus of 45).
const PUBLISHED_OTHER_HAND: f64 = 87.5;

/// Runs a `tactile` command that must succeed.
fn run_ok(cmd: &mut std::process::Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `tactile eval --corpus DIR --json` with the bundled properties model: its nine-output
/// accuracy over every frame it answers.
fn corpus_accuracy(corpus: &std::path::Path, args: &[&str]) -> f64 {
    let out = common::tactile()
        .args(["eval", "--json", "--model"])
        .arg(bundled("ms-cnn-iv-properties.safetensors"))
        .arg("--corpus")
        .arg(corpus)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    e["accuracy_percent"].as_f64().unwrap()
}

#[test]
fn bundled_properties_model_recognises_properties_of_objects_never_drawn_before() {
    let tmp = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let model = Model::load(&bundled("ms-cnn-iv-properties.safetensors"), &layout).unwrap();
    // 30 objects drawn from a seed no training corpus used, each with its own shape and its
    // mass, stiffness and friction inside its classes, on a hand never trained on: only what
    // the model learnt of weight, stiffness and friction carries over. The model trained on
    // the 45 catalogue objects (bundled until 2026-12-18) scored 76.10 % on this corpus and
    // 71-73 % on others like it; the drawn-object frame model 85.94 %; the grasp-relative
    // model 89.42 %.
    let hand = 3;
    assert!(!TRAINING_HANDS.contains(&hand));
    let drawn = ["--drawn-objects", "30", "--object-seed", "20261218"];
    let data = fresh_dataset(tmp.path(), "properties", hand, 20261230, 1, &drawn, &model);
    let e = fresh_accuracy(&model, &data);
    let acc = e.accuracy_percent();
    eprintln!("bundled properties model, 30 new drawn objects on hand {hand}: {acc:.2} %");
    assert!(
        acc >= DRAWN_THRESHOLD,
        "new objects, hand {hand}: {acc:.2} %"
    );
    // The answers the daemon publishes, one level per property, beat answering every object
    // with the property's most frequent level, by at least ANSWER_MARGIN points.
    let Evaluation::Properties(p) = &e else {
        panic!("a properties model gave a recognition evaluation");
    };
    for a in &p.answers {
        eprintln!(
            "  {} answered right {:.2} % (the most frequent level {:.2} %)",
            a.property, a.accuracy_percent, a.majority_percent
        );
        assert!(
            a.accuracy_percent >= a.majority_percent + ANSWER_MARGIN,
            "{}: answers right {:.2} %, always the most frequent level {:.2} %",
            a.property,
            a.accuracy_percent,
            a.majority_percent
        );
    }
}

/// `tactile calibrate` on a fresh corpus: the written model makes every decision the bundled
/// one makes (nine-output accuracy, every label's AUC, the published levels), records its
/// temperatures, and a recognition model is refused in one line.
#[test]
fn calibrate_fits_the_confidence_and_keeps_every_decision() {
    let tmp = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let path = bundled("ms-cnn-iv-properties.safetensors");
    let model = Model::load(&path, &layout).unwrap();
    let drawn = ["--drawn-objects", "12", "--object-seed", "20261219"];
    let data = fresh_dataset(tmp.path(), "properties", 5, 20261231, 1, &drawn, &model);
    let data_path = tmp.path().join("properties-hand5-seed20261231.safetensors");
    assert!(data_path.is_file());
    let out = tmp.path().join("calibrated.safetensors");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let run = common::tactile()
        .args(["calibrate", "--model", &s(&path), "--data", &s(&data_path)])
        .args(["--split", "all", "--out", &s(&out)])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    for property in ["heaviness", "softness", "slipperiness"] {
        assert!(
            err.lines()
                .any(|l| l.starts_with(&format!("calibrate: {property}"))
                    && l.contains("temperature ")),
            "{err}"
        );
    }
    let calibrated = Model::load(&out, &layout).unwrap();
    let t = calibrated
        .info
        .confidence_temperature
        .expect("temperatures recorded");
    assert!(t.iter().all(|v| *v > 0.0), "{t:?}");
    assert_eq!(model.info.confidence_temperature, None);
    let all: Vec<usize> = (0..data.len()).collect();
    let (Evaluation::Properties(a), Evaluation::Properties(b)) = (
        evaluate(&model, &data, &all, 1).unwrap(),
        evaluate(&calibrated, &data, &all, 1).unwrap(),
    ) else {
        panic!("properties models gave a recognition evaluation");
    };
    // Dividing a logit changes its side of 0 only for one within rounding of it.
    let one_output = 100.0 / (9.0 * data.len() as f64);
    assert!(
        (a.accuracy_percent - b.accuracy_percent).abs() <= one_output,
        "{} -> {}",
        a.accuracy_percent,
        b.accuracy_percent
    );
    for (la, lb) in a.per_label.iter().zip(&b.per_label) {
        let (x, y) = (la.auc.unwrap_or(0.0), lb.auc.unwrap_or(0.0));
        assert!((x - y).abs() < 1e-3, "{}: AUC {x} -> {y}", la.label);
    }
    for (aa, ab) in a.answers.iter().zip(&b.answers) {
        let moved: u32 = (0..3)
            .flat_map(|l| (0..3).map(move |k| (l, k)))
            .map(|(l, k)| aa.confusion[l][k].abs_diff(ab.confusion[l][k]))
            .sum();
        assert!(
            moved <= 2,
            "{}: {:?} -> {:?}",
            aa.property,
            aa.confusion,
            ab.confusion
        );
    }

    let object = bundled("ms-cnn-iv-object.safetensors");
    let refused = common::tactile()
        .args([
            "calibrate",
            "--model",
            &s(&object),
            "--data",
            &s(&data_path),
        ])
        .args(["--out", &s(&tmp.path().join("o.safetensors"))])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let msg = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(msg.lines().count(), 1, "{msg}");
    assert!(
        msg.contains("calibrate fits the confidence of a properties model"),
        "{msg}"
    );
}
