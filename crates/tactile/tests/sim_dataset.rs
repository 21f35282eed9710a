//! The dataset pipeline end to end through the CLI: `tactile sim` writes trial bags that
//! PyPI rosbags reads and the driver decodes without a rejection, and `tactile dataset`
//! samples and splits them as the paper did.

mod common;

use std::path::Path;

use serde_json::Value;
use tactile_dataset::{Dataset, Task};

/// Runs `tactile args`, which must succeed; its stdout and stderr.
fn run_ok_output(args: &[&str]) -> (String, String) {
    let out = common::tactile().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "tactile {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// Runs `tactile args`, which must succeed; its stderr.
fn run_ok(args: &[&str]) -> String {
    run_ok_output(args).1
}

/// Runs `tactile args`, which must fail with a one-line message; that line.
fn run_refused(args: &[&str]) -> String {
    let out = common::tactile().args(args).output().unwrap();
    assert!(!out.status.success(), "tactile {args:?} succeeded");
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    err
}

fn sim(dir: &Path, task: &str, objects: &str, trials: &str, extra: &[&str]) {
    let d = dir.to_str().unwrap();
    let mut args = vec![
        "sim",
        "--task",
        task,
        "--out",
        d,
        "--objects",
        objects,
        "--trials",
        trials,
        "--seed",
        "5",
    ];
    args.extend_from_slice(extra);
    let err = run_ok(&args);
    assert!(err.contains("synthetic"), "{err}");
}

/// A trial bag's frames through the driver, calibrated as `ds` records: the frames the dataset
/// builder sampled from.
fn trial_frames(
    layout: &std::sync::Arc<tactile_layout::Layout>,
    bag: &Path,
    ds: &Dataset,
) -> Vec<tactile_driver::HandFrame> {
    let preset = layout.preset("allegro-ros2").unwrap().clone();
    let bag = tactile_bag::Bag::open(bag).unwrap();
    let tactile = bag.topic_index("/xServTopic").unwrap();
    let config = tactile_driver::DriverConfig {
        calibration: ds.provenance.calibration,
        ..Default::default()
    };
    let mut d = tactile_driver::Driver::new(layout.clone(), &preset, config).unwrap();
    let mut frames = Vec::new();
    for m in bag.messages().unwrap() {
        let m = m.unwrap();
        if m.topic == tactile {
            if let Ok(f) = d.on_tactile(m.log_time_ns, &m.data) {
                frames.push(f);
            }
        } else {
            d.on_joint_state(m.log_time_ns, &m.data).unwrap();
        }
    }
    frames
}

#[test]
fn recognition_corpus_to_dataset_counts_and_splits() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    sim(
        &corpus,
        "object",
        "baseball,bowl,tuna_can",
        "6",
        &["--max-steps", "260"],
    );
    let csv = std::fs::read_to_string(corpus.join("trials.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some("bag,object,hand"));
    assert_eq!(csv.lines().count(), 1 + 18);

    let file = tmp.path().join("obj.safetensors");
    let err = run_ok(&[
        "dataset",
        corpus.to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    assert!(err.contains("450 object samples from 18 trials"), "{err}");
    let ds = Dataset::load(&file).unwrap();
    assert_eq!(ds.task, Task::Object);
    assert_eq!(ds.len(), 18 * 25);
    assert_eq!(ds.frame_len, 880);
    // Labels in the order the manifest first names them: the catalogue (paper) order.
    assert_eq!(ds.label_names, vec!["tuna_can", "bowl", "baseball"]);
    assert!(ds.provenance.synthetic);
    assert_eq!(
        ds.layout_hash,
        tactile_layout::Layout::default_layout().unwrap().hash()
    );
    // One sixth of each object's trials (1 of 6) is the test split, whole trials at a time.
    let test = ds.split("test").unwrap();
    let train = ds.split("train").unwrap();
    assert_eq!((train.len(), test.len()), (375, 75));
    // The held-out trial split is the same; one hand: no hand split; objects are the labels.
    assert_eq!(ds.splits["trial_test"], ds.splits["test"]);
    assert_eq!(ds.splits["trial_train"], ds.splits["train"]);
    assert!(!ds.splits.contains_key("hand_test") && !ds.splits.contains_key("object_test"));
    assert_eq!(ds.trial_objects[0], "tuna_can");
    assert!(ds.trial_hands.iter().all(|h| h == "seed-1"));
    for c in 0..3u32 {
        let mut test_trials: Vec<u32> = test
            .iter()
            .filter(|&&i| ds.classes[i] == c)
            .map(|&i| ds.trial[i])
            .collect();
        test_trials.dedup();
        assert_eq!(test_trials.len(), 1, "class {c}");
        assert!(train.iter().all(|&i| ds.trial[i] != test_trials[0]));
    }
    // 25 distinct steps per trial, all from its last 250 frames: 256 frames of the 260
    // messages, since the first 4 wait for the tare's 5-message quiet window.
    for t in 0..18u32 {
        let mut steps: Vec<u32> = (0..ds.len())
            .filter(|&i| ds.trial[i] == t)
            .map(|i| ds.step[i])
            .collect();
        steps.dedup();
        assert_eq!(steps.len(), 25);
        assert!(steps.iter().all(|s| (6..256).contains(s)), "{steps:?}");
    }
    // The same seed gives the same dataset file, byte for byte.
    let again = tmp.path().join("again.safetensors");
    run_ok(&[
        "dataset",
        corpus.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
        "--seed",
        "3",
        "--threads",
        "1",
    ]);
    assert_eq!(
        std::fs::read(&file).unwrap(),
        std::fs::read(&again).unwrap()
    );

    // The simulator's bags decode without a rejection or a drop.
    let bag = corpus.join("bowl_02");
    let out = common::tactile()
        .args(["frames", bag.to_str().unwrap(), "--count-only"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("frames: 260 made from 260"), "{err}");
    assert!(
        err.contains("rejected: 0 (none)") && err.contains("dropped: 0 (none)"),
        "{err}"
    );
}

#[test]
fn property_corpus_to_dataset_counts_and_splits() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    sim(&corpus, "properties", "sponge,metal_box", "2", &[]);
    let csv = std::fs::read_to_string(corpus.join("trials.csv")).unwrap();
    assert_eq!(
        csv.lines().next(),
        Some("bag,heaviness,softness,slipperiness,object,hand")
    );
    assert!(csv.contains("sponge_00,low,high,low"), "{csv}");
    assert!(csv.contains("metal_box_01,high,low,high"), "{csv}");
    let file = tmp.path().join("prop.safetensors");
    run_ok(&[
        "dataset",
        corpus.to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
    ]);
    let ds = Dataset::load(&file).unwrap();
    assert_eq!(ds.task, Task::Properties);
    assert_eq!(ds.len(), 4 * 291);
    assert_eq!(
        ds.split("test").unwrap().len(),
        (4.0f64 * 291.0 * 0.1).round() as usize
    );
    assert_eq!(
        ds.split("train").unwrap().len() + ds.split("test").unwrap().len(),
        ds.len()
    );
    assert_eq!(
        ds.split("transfer_train").unwrap().len(),
        ds.len() - ds.len() / 2
    );
    assert_eq!(ds.split("transfer_test").unwrap().len(), ds.len() / 2);
    let sponge = (0..ds.len())
        .find(|&i| ds.trials[ds.trial[i] as usize].starts_with("sponge"))
        .unwrap();
    assert_eq!(
        ds.property_targets(sponge),
        [1., 0., 0., 0., 0., 1., 1., 0., 0.]
    );
    // Every sample is a frame where the hand touches the object, by the documented rule.
    let layout = std::sync::Arc::new(tactile_layout::Layout::default_layout().unwrap());
    for (t, name) in ds.trials.iter().enumerate() {
        let frames = trial_frames(&layout, &corpus.join(name), &ds);
        let (touching, statics) = tactile_dataset::build::contact_frames(&frames, &layout);
        assert!(
            touching.len() > 291 && touching.len() < frames.len() - 100,
            "{name}: {}",
            touching.len()
        );
        assert!(!statics.is_empty(), "{name}: the hold at the end is static");
        let steps: Vec<usize> = (0..ds.len())
            .filter(|&i| ds.trial[i] == t as u32)
            .map(|i| ds.step[i] as usize)
            .collect();
        assert_eq!(steps.len(), 291);
        assert!(steps.iter().all(|s| touching.contains(s)), "{name}");
        assert!(
            steps.iter().filter(|s| statics.contains(s)).count() >= 10,
            "{name}"
        );
    }
}

#[test]
fn rosbags_reads_the_simulators_bags() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    sim(&corpus, "object", "clipper", "1", &["--max-steps", "30"]);
    let bag = corpus.join("clipper_00");
    let out = common::run_python("dump_bag.py", &[bag.to_str().unwrap()]);
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[0]["bag"]["topics"]["/xServTopic"]["count"], 30);
    assert_eq!(
        lines[0]["bag"]["topics"]["/xServTopic"]["type"],
        "xela_server_ros2/msg/SensStream"
    );
    let ours = tactile_bag::Bag::open(&bag).unwrap();
    let tactile = ours.topic_index("/xServTopic").unwrap();
    let mine: Vec<tactile_bag::Message> = ours
        .messages()
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.topic == tactile)
        .collect();
    let theirs: Vec<&Value> = lines[1..]
        .iter()
        .filter(|l| l["topic"] == "/xServTopic")
        .collect();
    assert_eq!(mine.len(), theirs.len());
    use tactile_msgs::RosMessage;
    for (m, l) in mine.iter().zip(theirs) {
        assert_eq!(m.log_time_ns, l["log_time_ns"].as_u64().unwrap());
        let s = tactile_msgs::xela_server_ros2::msg::SensStream::decode_cdr(&m.data).unwrap();
        let ls = l["message"]["sensors"].as_array().unwrap();
        assert_eq!(s.sensors.len(), ls.len());
        for (a, b) in s.sensors.iter().zip(ls) {
            assert_eq!(a.sensor_pos as u64, b["sensor_pos"].as_u64().unwrap());
            for (ta, tb) in a.taxels.iter().zip(b["taxels"].as_array().unwrap()) {
                assert_eq!(ta.z as u64, tb["z"].as_u64().unwrap());
                assert_eq!(ta.x as u64, tb["x"].as_u64().unwrap());
            }
        }
    }
    let joints: Vec<&Value> = lines[1..]
        .iter()
        .filter(|l| l["topic"] == "/joint_states")
        .collect();
    assert!(joints.len() >= 90, "{}", joints.len());
    assert_eq!(joints[0]["message"]["name"][0], "ah_joint10");
}

#[test]
fn bad_corpora_name_the_line() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path();
    let out_dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(corpus.join("a")).unwrap();
    std::fs::write(
        corpus.join("trials.csv"),
        "bag,object\na,ball\nmissing,ball\n",
    )
    .unwrap();
    let out = common::tactile()
        .args([
            "dataset",
            corpus.to_str().unwrap(),
            "--out",
            // Beside the corpus: an output inside an input folder is refused.
            out_dir.path().join("x.safetensors").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("trials.csv line 3: bag \"missing\" does not exist"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn several_corpus_folders_make_one_dataset_with_a_held_out_hand() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("hand1"), tmp.path().join("hand2"));
    // Two objects share their levels: one of them can be held out.
    let objects = "sponge,plastic_apple,plastic_lemon";
    sim(&a, "properties", objects, "2", &[]);
    sim(&b, "properties", objects, "1", &["--hand-seed", "2"]);
    // The second folder's manifest without the object and hand columns: the bags' metadata
    // names them.
    let csv = std::fs::read_to_string(b.join("trials.csv")).unwrap();
    let bare: String = csv
        .lines()
        .map(|l| l.split(',').take(4).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    std::fs::write(b.join("trials.csv"), bare).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let one = tmp.path().join("one.safetensors");
    let both = tmp.path().join("both.safetensors");
    run_ok(&["dataset", &s(&a), "--out", &s(&one)]);
    let err = run_ok(&["dataset", &s(&a), &s(&b), "--out", &s(&both)]);
    assert!(err.contains("from 9 trials"), "{err}");
    assert!(err.contains("hand_test "), "{err}");
    let one = Dataset::load(&one).unwrap();
    let ds = Dataset::load(&both).unwrap();
    // Trials in argument order, named by their folder; one folder keeps the bag names.
    assert_eq!(one.trials[0], "plastic_apple_00");
    assert_eq!(ds.trials[0], "hand1/plastic_apple_00");
    assert_eq!(ds.trials[6], "hand2/plastic_apple_00");
    // From the first folder's object column and from the second's bag metadata.
    assert_eq!(ds.trial_objects[4], "sponge");
    assert_eq!(ds.trial_objects[8], "sponge");
    assert_eq!(ds.trial_hands[0], "seed-1");
    assert_eq!(ds.trial_hands[8], "seed-2");
    // The first folder's trials are sampled as when it is alone.
    let n = one.len();
    assert_eq!(&ds.frames[..n * ds.frame_len], &one.frames[..]);
    assert_eq!(&ds.step[..n], &one.step[..]);
    // The hand split holds out the second hand, the object split whole objects.
    for (i, &t) in ds.trial.iter().enumerate() {
        assert_eq!(ds.splits["hand_test"][i], t >= 6, "sample {i}");
    }
    let held: Vec<&str> = (0..ds.len())
        .filter(|&i| ds.splits["object_test"][i])
        .map(|i| ds.trial_objects[ds.trial[i] as usize].as_str())
        .collect();
    assert!(!held.is_empty());
    assert!(
        !held.contains(&"sponge"),
        "the only soft object stays in training"
    );
    for i in 0..ds.len() {
        let o = ds.trial_objects[ds.trial[i] as usize].as_str();
        assert_eq!(ds.splits["object_test"][i], held.contains(&o));
    }
    assert!(!one.splits.contains_key("hand_test"));

    // Folders of different tasks: one line naming both.
    let c = tmp.path().join("objects");
    sim(&c, "object", "bowl", "1", &["--max-steps", "30"]);
    let x = s(&tmp.path().join("x.safetensors"));
    let err = run_refused(&["dataset", &s(&a), &s(&c), "--out", &x]);
    assert!(
        err.contains(&s(&a)) && err.contains(&s(&c)) && err.contains("one task"),
        "{err}"
    );

    // The same corpus a folder at a time, then merged: the parts' samples in order, and the
    // splits the builder draws over both folders at once.
    let two = tmp.path().join("two.safetensors");
    run_ok(&["dataset", &s(&b), "--out", &s(&two)]);
    let merged = tmp.path().join("merged.safetensors");
    let one_path = tmp.path().join("one.safetensors");
    let err = run_ok(&[
        "dataset",
        "--merge",
        &s(&one_path),
        &s(&two),
        "--out",
        &s(&merged),
    ]);
    assert!(err.contains("from 9 trials (merged from 2 files)"), "{err}");
    let two = Dataset::load(&two).unwrap();
    let m = Dataset::load(&merged).unwrap();
    assert_eq!(m.len(), one.len() + two.len());
    assert_eq!(&m.frames[..n * m.frame_len], &one.frames[..]);
    assert_eq!(&m.frames[n * m.frame_len..], &two.frames[..]);
    assert_eq!(m.trials[0], "one/plastic_apple_00");
    assert_eq!(m.trials[6], "two/plastic_apple_00");
    assert_eq!(m.trial_objects, ds.trial_objects);
    assert_eq!(m.trial_hands, ds.trial_hands);
    assert_eq!(m.splits, ds.splits);
    // Parts of different tasks: one line naming the part and what differs.
    let objects_file = tmp.path().join("objects.safetensors");
    run_ok(&["dataset", &s(&c), "--out", &s(&objects_file)]);
    let err = run_refused(&[
        "dataset",
        "--merge",
        &s(&one_path),
        &s(&objects_file),
        "--out",
        &x,
    ]);
    assert!(
        err.contains("objects: task object, but one has properties"),
        "{err}"
    );
}

#[test]
fn training_and_eval_default_to_held_out_trials() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    sim(
        &corpus,
        "object",
        "baseball,bowl",
        "6",
        &["--max-steps", "260"],
    );
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let data = tmp.path().join("obj.safetensors");
    run_ok(&["dataset", &s(&corpus), "--out", &s(&data)]);
    let model = tmp.path().join("m.safetensors");
    let train = [
        "train", "--task", "object", "--arch", "IV", "--epochs", "1", "--data",
    ];
    let err = run_ok(&[&train[..], &[&s(&data), "--out", &s(&model)]].concat());
    assert!(
        err.contains("250 trial_train / 50 trial_test samples (whole trials held out)"),
        "{err}"
    );
    let eval = |extra: &[&str]| {
        let out = common::tactile()
            .args(["eval", "--model", &s(&model), "--data", &s(&data)])
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let out = eval(&[]);
    let first = out.lines().next().unwrap();
    assert!(
        first.ends_with("(trial_test: whole trials held out, 50 samples)"),
        "{first}"
    );
    let j: Value = serde_json::from_str(&eval(&["--json"])).unwrap();
    assert_eq!(j["split"], "trial_test");
    assert_eq!(j["split_description"], "whole trials held out");
    let paper = eval(&["--protocol", "paper"]);
    assert!(
        paper
            .lines()
            .next()
            .unwrap()
            .contains("(test: whole trials held out per object"),
        "{paper}"
    );
    // An unknown split: one line listing the dataset's splits.
    let out = common::tactile()
        .args(["eval", "--model", &s(&model), "--data", &s(&data)])
        .args(["--split", "validation"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("no split \"validation\"")
            && err.contains("its splits: test, train, trial_test, trial_train"),
        "{err}"
    );
    // An old dataset without trial_* splits: the paper's, with a warning.
    let mut old = Dataset::load(&data).unwrap();
    old.splits.retain(|k, _| !k.starts_with("trial_"));
    let old_path = tmp.path().join("old.safetensors");
    old.save(&old_path).unwrap();
    let out = common::tactile()
        .args(["eval", "--model", &s(&model), "--data", &s(&old_path)])
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("warning: split trial_test or trial_train is missing"),
        "{err}"
    );
    assert!(String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .contains("(test: "));
    // `all` (every sample) overlaps any other split: training on it, or stopping on it, is
    // refused in one line naming a sample in both.
    for pair in [["all", "trial_test"], ["trial_train", "all"]] {
        let err = run_refused(
            &[
                &train[..],
                &[&s(&data), "--out", &s(&model)],
                &["--split-train", pair[0], "--split-heldout", pair[1]],
            ]
            .concat(),
        );
        assert!(
            err.contains(&format!("is in both {} and {}", pair[0], pair[1])),
            "{err}"
        );
    }
}

#[test]
fn drawn_objects_make_a_corpus_that_eval_scores_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let corpus = tmp.path().join("drawn");
    let drawn = [
        "--task",
        "properties",
        "--drawn-objects",
        "4",
        "--object-seed",
        "9",
    ];
    let err = run_ok(
        &[
            &["sim", "--out", &s(&corpus)][..],
            &drawn,
            &["--trials", "1", "--max-steps", "1000", "--seed", "5"],
        ]
        .concat(),
    );
    assert!(err.contains("wrote 4 synthetic properties trials"), "{err}");
    let csv = std::fs::read_to_string(corpus.join("trials.csv")).unwrap();
    let objects: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(4).unwrap())
        .collect();
    assert_eq!(
        objects,
        [
            "drawn_9_0000",
            "drawn_9_0001",
            "drawn_9_0002",
            "drawn_9_0003"
        ]
    );
    // --list names the same objects, with what they are made of.
    let (list, _) = run_ok_output(&[&["sim", "--list"][..], &drawn].concat());
    assert_eq!(list.lines().count(), 4, "{list}");
    for (line, name) in list.lines().zip(&objects) {
        assert!(line.starts_with(&format!("{name} heaviness ")), "{line}");
        assert!(line.contains(" g, conform "), "{line}");
    }

    let data = tmp.path().join("drawn.safetensors");
    let model = common::repo_root().join("models/ms-cnn-iv-properties.safetensors");
    // Samples as the bundled model takes them (its input: docs/layout.md).
    let layout = tactile_layout::Layout::default_layout().unwrap();
    let input = tactile_model::Model::load(&model, &layout)
        .unwrap()
        .info
        .input;
    run_ok(&[
        "dataset",
        &s(&corpus),
        "--out",
        &s(&data),
        "--samples-per-trial",
        "5",
        "--input",
        input.mode.as_str(),
    ]);
    let (json, _) = run_ok_output(&[
        "eval",
        "--model",
        &s(&model),
        "--data",
        &s(&data),
        "--split",
        "all",
        "--json",
    ]);
    let j: Value = serde_json::from_str(&json).unwrap();
    assert_eq!(j["split"], "all");
    assert_eq!(
        j["split_description"],
        "every sample, for a fresh corpus none of which was trained on"
    );
    assert_eq!(j["samples"], 20, "{j}");

    // Drawn objects are property objects, and do not mix with named ones.
    for bad in [
        vec!["sim", "--task", "object", "--drawn-objects", "3"],
        vec![
            "sim",
            "--task",
            "properties",
            "--drawn-objects",
            "3",
            "--objects",
            "sponge",
        ],
    ] {
        let out = common::tactile()
            .args(&bad)
            .arg("--out")
            .arg(tmp.path().join("refused"))
            .output()
            .unwrap();
        assert!(!out.status.success(), "{bad:?}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(
            err.contains("--task properties") || err.contains("cannot be used with"),
            "{err}"
        );
    }
    assert!(!tmp.path().join("refused").exists());
}

#[test]
fn grasp_relative_samples_are_the_change_since_each_grasps_reference() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    sim(&corpus, "properties", "sponge,metal_box", "1", &[]);
    let file = tmp.path().join("rel.safetensors");
    let c = corpus.to_str().unwrap();
    let f = file.to_str().unwrap();
    let err = run_ok(&[
        "dataset",
        c,
        "--out",
        f,
        "--samples-per-trial",
        "40",
        "--input",
        "grasp-relative",
    ]);
    assert!(err.contains("80 properties samples"), "{err}");
    let ds = Dataset::load(&file).unwrap();
    let input = ds.provenance.input;
    assert_eq!(input.mode, tactile_core::InputMode::GraspRelative);
    assert!(
        ds.provenance.sampling.contains("grasp's reference"),
        "{}",
        ds.provenance.sampling
    );
    // An independent reading of the rule (tactile_core::input): each trial's frames as the
    // driver makes them; the grasp begins at its first touching frame; the reference is the
    // first touching frame 0.3 s later; samples touch and lie 0.2 s or more after it, and
    // hold their taxels minus the reference's, their joints as they are.
    let layout = std::sync::Arc::new(tactile_layout::Layout::default_layout().unwrap());
    let map = layout.map_len();
    for (t, name) in ds.trials.iter().enumerate() {
        let frames = trial_frames(&layout, &corpus.join(name), &ds);
        let first = frames.iter().position(|f| f.touching).unwrap();
        let began = frames[first].stamp_ns;
        let reference = (first..frames.len())
            .find(|&i| frames[i].touching && frames[i].stamp_ns >= began + 300_000_000)
            .unwrap();
        // The simulator's contact holds from first touch to the end of the lift.
        assert!(
            frames[first..reference].iter().all(|f| f.touching),
            "{name}"
        );
        let r = &frames[reference];
        let samples: Vec<usize> = (0..ds.len()).filter(|&i| ds.trial[i] == t as u32).collect();
        assert_eq!(samples.len(), 40, "{name}");
        for i in samples {
            let frame = &frames[ds.step[i] as usize];
            assert!(frame.touching, "{name} step {}", ds.step[i]);
            assert!(
                frame.stamp_ns >= r.stamp_ns + 200_000_000,
                "{name} step {}",
                ds.step[i]
            );
            let sample = ds.frame(i);
            for (k, (v, (f, r))) in sample[..map]
                .iter()
                .zip(frame.data.iter().zip(&r.data))
                .enumerate()
            {
                assert!(
                    (v - (f - r)).abs() < 1e-6,
                    "{name} step {} value {k}",
                    ds.step[i]
                );
            }
            assert_eq!(&sample[map..], &frame.data[map..], "{name} joints");
        }
    }
    // The bundled properties model's weights, recorded as trained on this dataset's input
    // (grasp-relative, sampled from 0.2 s), take one of the two inputs and are refused the
    // other.
    let plain = tmp.path().join("plain.safetensors");
    run_ok(&[
        "dataset",
        c,
        "--out",
        plain.to_str().unwrap(),
        "--samples-per-trial",
        "40",
    ]);
    let bundled = tactile_model::models::bundled_dir().join("ms-cnn-iv-properties.safetensors");
    let mut early = tactile_model::Model::load(&bundled, &layout).unwrap();
    early.info.input = input;
    let model = tmp.path().join("early-properties.safetensors");
    early.save(&model).unwrap();
    let m = model.to_str().unwrap();
    let evals: Vec<_> = [f, plain.to_str().unwrap()]
        .iter()
        .map(|d| {
            common::tactile()
                .args(["eval", "--model", m, "--data", d, "--split", "all"])
                .output()
                .unwrap()
        })
        .collect();
    assert_eq!(evals.iter().filter(|o| o.status.success()).count(), 1);
    let refused = evals.iter().find(|o| !o.status.success()).unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("input mismatch: the model was trained on"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    // `--answer-after 1.0` samples from 1.0 s after each reference; a model trained from
    // 0.2 s takes those frames, and a model trained from 1.0 s is refused the 0.2 s dataset.
    let late = tmp.path().join("late.safetensors");
    run_ok(&[
        "dataset",
        c,
        "--out",
        late.to_str().unwrap(),
        "--samples-per-trial",
        "40",
        "--input",
        "grasp-relative",
        "--answer-after",
        "1.0",
    ]);
    let late_ds = Dataset::load(&late).unwrap();
    assert_eq!(late_ds.provenance.input.answer_after_s, 1.0);
    for (t, name) in late_ds.trials.iter().enumerate() {
        let frames = trial_frames(&layout, &corpus.join(name), &late_ds);
        let first = frames.iter().position(|f| f.touching).unwrap();
        let began = frames[first].stamp_ns;
        let reference = frames[first..]
            .iter()
            .find(|f| f.touching && f.stamp_ns >= began + 300_000_000)
            .unwrap()
            .stamp_ns;
        let steps: Vec<u32> = (0..late_ds.len())
            .filter(|&i| late_ds.trial[i] == t as u32)
            .map(|i| late_ds.step[i])
            .collect();
        assert_eq!(steps.len(), 40, "{name}");
        for s in steps {
            assert!(
                frames[s as usize].stamp_ns >= reference + 1_000_000_000,
                "{name} step {s}"
            );
        }
    }
    run_ok(&[
        "eval",
        "--model",
        m,
        "--data",
        late.to_str().unwrap(),
        "--split",
        "all",
    ]);
    let mut trained_late = tactile_model::Model::load(&model, &layout).unwrap();
    trained_late.info.input = late_ds.provenance.input;
    let trained_late_path = tmp.path().join("late-properties.safetensors");
    trained_late.save(&trained_late_path).unwrap();
    let err = run_refused(&[
        "eval",
        "--model",
        trained_late_path.to_str().unwrap(),
        "--data",
        f,
        "--split",
        "all",
    ]);
    assert!(err.contains("input mismatch"), "{err}");
    assert!(err.contains("answers from 1 s after it"), "{err}");
    let err = run_refused(&[
        "dataset",
        c,
        "--out",
        tmp.path().join("x.safetensors").to_str().unwrap(),
        "--answer-after",
        "1.0",
    ]);
    assert!(err.contains("only a grasp-relative input"), "{err}");
    // `tactile infer` runs a grasp-relative model as the daemon does: properties on the
    // frames its grasp finds ready, none on the others, and says where the grasp stood.
    let relative_path = model.clone();
    let bag = corpus.join(&ds.trials[0]);
    let (lines, _) = run_ok_output(&[
        "infer",
        bag.to_str().unwrap(),
        "--model",
        relative_path.to_str().unwrap(),
        "--jsonl",
    ]);
    let lines: Vec<Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let phases: Vec<&str> = lines.iter().map(|l| l["grasp"].as_str().unwrap()).collect();
    for (l, phase) in lines.iter().zip(&phases) {
        assert_eq!(l["properties"].is_array(), *phase == "ready", "{l}");
        assert_eq!(l["property_answers"].is_array(), *phase == "ready", "{l}");
    }
    let first_ready = phases.iter().position(|p| *p == "ready").unwrap();
    assert_eq!(phases[0], "idle");
    assert!(phases[..first_ready].contains(&"settling"), "{phases:?}");
    assert!(phases[..first_ready].contains(&"referenced"), "{phases:?}");
    assert!(phases.iter().filter(|p| **p == "ready").count() > 100);
    // `tactile eval --corpus` scores what infer publishes: every answered frame of both
    // trials, against their levels in trials.csv, recomputed here from infer's lines.
    let manifest = tactile_dataset::Manifest::load(&corpus).unwrap();
    let (mut right, mut outputs) = (0u64, 0u64);
    let mut trial_percents = Vec::new();
    for trial in &manifest.trials {
        let (right_before, outputs_before) = (right, outputs);
        let tactile_dataset::TrialLabel::Properties(levels) = trial.label else {
            panic!("a property corpus gave {:?}", trial.label);
        };
        let mut target = [false; 9];
        for (g, &level) in levels.iter().enumerate() {
            target[3 * g + usize::from(level)] = true;
        }
        let bag = corpus.join(&trial.bag);
        let (text, _) = run_ok_output(&[
            "infer",
            bag.to_str().unwrap(),
            "--model",
            relative_path.to_str().unwrap(),
            "--jsonl",
        ]);
        for l in text.lines() {
            let l: Value = serde_json::from_str(l).unwrap();
            let Some(p) = l["properties"].as_array() else {
                continue;
            };
            for (v, t) in p.iter().zip(target) {
                right += u64::from((v.as_f64().unwrap() > 0.5) == t);
                outputs += 1;
            }
        }
        trial_percents
            .push(100.0 * (right - right_before) as f64 / (outputs - outputs_before) as f64);
    }
    let (json, _) = run_ok_output(&[
        "eval",
        "--model",
        relative_path.to_str().unwrap(),
        "--corpus",
        c,
        "--json",
    ]);
    let e: Value = serde_json::from_str(&json).unwrap();
    assert_eq!(e["samples"].as_u64().unwrap() * 9, outputs, "{e}");
    let expected = 100.0 * right as f64 / outputs as f64;
    let got = e["accuracy_percent"].as_f64().unwrap();
    assert!((got - expected).abs() < 1e-6, "{got} against {expected}");
    // Whole trials resampled: of two trials, a quarter of the draws are the worse one twice
    // and a quarter the better one twice, so 95 % of draws span exactly the two trials'
    // own accuracies.
    let spread = &e["trial_bootstrap"];
    assert_eq!(spread["trials"].as_u64(), Some(2), "{e}");
    assert!((spread["accuracy_percent"].as_f64().unwrap() - expected).abs() < 1e-6);
    let (worse, better) = (
        trial_percents[0].min(trial_percents[1]),
        trial_percents[0].max(trial_percents[1]),
    );
    assert!(
        (spread["low_percent"].as_f64().unwrap() - worse).abs() < 1e-6,
        "{spread} {trial_percents:?}"
    );
    assert!(
        (spread["high_percent"].as_f64().unwrap() - better).abs() < 1e-6,
        "{spread} {trial_percents:?}"
    );
    let by_time = e["by_seconds_after_reference"].as_array().unwrap();
    assert_eq!(by_time[0]["from_s"].as_f64(), Some(1.5), "{e}");
    assert_eq!(
        by_time
            .iter()
            .map(|b| b["frames"].as_u64().unwrap())
            .sum::<u64>(),
        outputs / 9
    );
    // The frame's own outputs instead of the grasp's mean: the same frames, other answers.
    let (own, _) = run_ok_output(&[
        "eval",
        "--model",
        relative_path.to_str().unwrap(),
        "--corpus",
        c,
        "--json",
        "--estimate",
        "frame",
    ]);
    let own: Value = serde_json::from_str(&own).unwrap();
    assert_eq!(own["samples"], e["samples"]);
    assert_ne!(own["per_label"], e["per_label"]);
    // An object corpus is refused the input.
    let objects = tmp.path().join("objects");
    sim(&objects, "object", "clipper", "1", &["--max-steps", "30"]);
    let err = run_refused(&[
        "dataset",
        objects.to_str().unwrap(),
        "--out",
        tmp.path().join("o.safetensors").to_str().unwrap(),
        "--input",
        "grasp-relative",
    ]);
    assert!(
        err.contains("grasp-relative input is for properties corpora"),
        "{err}"
    );
}

/// `tactile sim-rig` and `tactile fit-response`: a hand's taxel response from known loads;
/// `dataset --taxel-response` corrects the frames with it and records the hand; bad
/// recordings and misplaced options are refused in one line.
#[test]
fn a_rig_recording_gives_the_taxel_response_the_driver_applies() {
    let tmp = tempfile::tempdir().unwrap();
    let rig = tmp.path().join("rig");
    let r = rig.to_str().unwrap();
    let err = run_ok(&["sim-rig", "--hand-seed", "4", "--out", r]);
    assert!(
        err.contains("6 loads") && err.contains("synthetic"),
        "{err}"
    );
    let json = tmp.path().join("hand4.json");
    let j = json.to_str().unwrap();
    let err = run_ok(&["fit-response", r, "--out", j]);
    assert!(err.contains("240 taxels of hand seed-4"), "{err}");
    let response = tactile_core::TaxelResponse::load(&json).unwrap();
    assert_eq!(response.hand, "seed-4");
    assert_eq!(response.taxels.len(), 240);
    // Far from the identity: the hand's sensitivities scatter by tens of percent.
    let off = response
        .taxels
        .iter()
        .map(|m| (m[0][0] - 1.0).abs())
        .fold(0.0f32, f32::max);
    assert!(off > 0.3, "{off}");
    // Not written into the recording it reads.
    let inside = rig.join("x.json");
    let e = run_refused(&["fit-response", r, "--out", inside.to_str().unwrap()]);
    assert!(e.contains("inside the input folder"), "{e}");

    // A property corpus of hand 4, with and without the response: the same samples, the
    // taxels corrected, the hand recorded.
    let corpus = tmp.path().join("props");
    sim(
        &corpus,
        "properties",
        "plastic_apple",
        "1",
        &["--hand-seed", "4"],
    );
    let c = corpus.to_str().unwrap();
    let plain = tmp.path().join("plain.safetensors");
    let corrected = tmp.path().join("corrected.safetensors");
    run_ok(&["dataset", c, "--out", plain.to_str().unwrap()]);
    run_ok(&[
        "dataset",
        c,
        "--out",
        corrected.to_str().unwrap(),
        "--taxel-response",
        j,
    ]);
    let (p, q) = (
        Dataset::load(&plain).unwrap(),
        Dataset::load(&corrected).unwrap(),
    );
    assert_eq!(p.provenance.taxel_response, None);
    assert_eq!(q.provenance.taxel_response.as_deref(), Some("seed-4"));
    assert_eq!(p.len(), q.len());
    assert_ne!(p.frames, q.frames);
    // Merging corrected with uncorrected hands is refused.
    let e = run_refused(&[
        "dataset",
        "--merge",
        plain.to_str().unwrap(),
        corrected.to_str().unwrap(),
        "--out",
        tmp.path().join("m.safetensors").to_str().unwrap(),
    ]);
    assert!(e.contains("taxel"), "{e}");
    // Raw calibration cannot take one.
    let e = run_refused(&[
        "dataset",
        c,
        "--calibration",
        "raw",
        "--taxel-response",
        j,
        "--out",
        tmp.path().join("raw.safetensors").to_str().unwrap(),
    ]);
    assert!(e.contains("tared counts"), "{e}");

    // Bad recordings name the file and the line; a bad reference is refused.
    let loads = rig.join("loads.csv");
    let good = std::fs::read_to_string(&loads).unwrap();
    std::fs::write(&loads, good.replacen(",0.1\n", ",heavy\n", 1)).unwrap();
    let e = run_refused(&[
        "fit-response",
        r,
        "--out",
        tmp.path().join("b.json").to_str().unwrap(),
    ]);
    assert!(e.contains("loads.csv line 3") && e.contains("fz_n"), "{e}");
    std::fs::write(&loads, good.replacen("step,", "stop,", 1)).unwrap();
    let e = run_refused(&[
        "fit-response",
        r,
        "--out",
        tmp.path().join("b.json").to_str().unwrap(),
    ]);
    assert!(e.contains("header"), "{e}");
    std::fs::write(&loads, &good).unwrap();
    let e = run_refused(&[
        "fit-response",
        r,
        "--reference",
        "8000,0,16000",
        "--out",
        tmp.path().join("b.json").to_str().unwrap(),
    ]);
    assert!(e.contains("--reference"), "{e}");
    // A file that is not a taxel response, and the option where it does not apply.
    std::fs::write(tmp.path().join("not.json"), "{\"format\": 3}").unwrap();
    let e = run_refused(&[
        "dataset",
        c,
        "--taxel-response",
        tmp.path().join("not.json").to_str().unwrap(),
        "--out",
        tmp.path().join("n.safetensors").to_str().unwrap(),
    ]);
    assert!(e.contains("not a taxel response file"), "{e}");
    let e = run_refused(&[
        "eval",
        "--model",
        common::repo_root()
            .join("models/ms-cnn-iv-properties.safetensors")
            .to_str()
            .unwrap(),
        "--data",
        corrected.to_str().unwrap(),
        "--taxel-response",
        j,
    ]);
    assert!(e.contains("--corpus"), "{e}");
}
