//! The bundled models: they load against the layout, say what they are, and score on a
//! freshly simulated test set (another seed than they were trained on) what their metadata
//! recorded, within a stated tolerance.

mod common;

use std::path::PathBuf;

use tactile_dataset::{Dataset, Task, PROPERTY_LABELS};
use tactile_layout::Layout;
use tactile_model::{evaluate, Arch, Model};

fn bundled(name: &str) -> PathBuf {
    common::repo_root().join("models").join(name)
}

/// Recorded and re-measured accuracy may differ by this many percentage points: the fresh set
/// is two trials per object (1 000 samples), and errors come in whole trials (2.5 points
/// each), so this allows three more or fewer misread trials than the recorded rate predicts.
const TOLERANCE_POINTS: f64 = 7.5;

/// The accuracy the bundled models must have reached on the simulator's test splits.
const TARGET_PERCENT: f64 = 95.0;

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
    let names: Vec<String> = tactile_sim::object_names(Task::Object)
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(obj.labels(), &names[..]);
    assert!(
        recorded_accuracy(&obj) >= TARGET_PERCENT,
        "recognition {:.2} %",
        recorded_accuracy(&obj)
    );

    let props = Model::load(&bundled("ms-cnn-iv-properties.safetensors"), &layout).unwrap();
    assert_eq!(props.task(), Task::Properties);
    assert_eq!(props.labels(), PROPERTY_LABELS.map(String::from));
    assert_eq!(
        props.info.transfer_from.as_deref(),
        Some("ms-cnn-iv-object.safetensors")
    );
    assert!(
        recorded_accuracy(&props) >= TARGET_PERCENT,
        "properties {:.2} %",
        recorded_accuracy(&props)
    );
}

#[test]
fn bundled_object_model_scores_as_recorded_on_fresh_trials() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    let out = common::tactile()
        .args([
            "sim", "--task", "object", "--trials", "2", "--seed", "20261213", "--out",
        ])
        .arg(&corpus)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = tmp.path().join("fresh.safetensors");
    let out = common::tactile()
        .arg("dataset")
        .arg(&corpus)
        .arg("--out")
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let data = Dataset::load(&file).unwrap();
    let layout = Layout::default_layout().unwrap();
    let model = Model::load(&bundled("ms-cnn-iv-object.safetensors"), &layout).unwrap();
    let all: Vec<usize> = (0..data.len()).collect();
    let e = evaluate(&model, &data, &all, 1).unwrap();
    let recorded = recorded_accuracy(&model);
    let fresh = e.accuracy_percent();
    eprintln!("bundled object model: recorded {recorded:.2} %, fresh trials {fresh:.2} %");
    assert!(
        (fresh - recorded).abs() <= TOLERANCE_POINTS,
        "fresh {fresh:.2} % vs recorded {recorded:.2} %"
    );
}
