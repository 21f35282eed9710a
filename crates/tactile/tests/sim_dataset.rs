//! The dataset pipeline end to end through the CLI: `tactile sim` writes trial bags that
//! PyPI rosbags reads and the driver decodes without a rejection, and `tactile dataset`
//! samples and splits them as the paper did.

mod common;

use std::path::Path;

use serde_json::Value;
use tactile_dataset::{Dataset, Task};

fn run_ok(args: &[&str]) -> String {
    let out = common::tactile().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "tactile {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stderr).unwrap()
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
    assert_eq!(csv.lines().next(), Some("bag,object"));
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
    let test = ds.split("test");
    let train = ds.split("train");
    assert_eq!((train.len(), test.len()), (375, 75));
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
    // 25 distinct steps per trial, all from its last 250 frames.
    for t in 0..18u32 {
        let mut steps: Vec<u32> = (0..ds.len())
            .filter(|&i| ds.trial[i] == t)
            .map(|i| ds.step[i])
            .collect();
        steps.dedup();
        assert_eq!(steps.len(), 25);
        assert!(steps.iter().all(|s| (10..260).contains(s)), "{steps:?}");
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
        Some("bag,heaviness,softness,slipperiness")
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
        ds.split("test").len(),
        (4.0f64 * 291.0 * 0.1).round() as usize
    );
    assert_eq!(ds.split("train").len() + ds.split("test").len(), ds.len());
    assert_eq!(ds.split("transfer_train").len(), ds.len() - ds.len() / 2);
    assert_eq!(ds.split("transfer_test").len(), ds.len() / 2);
    let sponge = (0..ds.len())
        .find(|&i| ds.trials[ds.trial[i] as usize].starts_with("sponge"))
        .unwrap();
    assert_eq!(
        ds.property_targets(sponge),
        [1., 0., 0., 0., 0., 1., 1., 0., 0.]
    );
    // Every sample is a frame where the hand touches the object, by the documented rule.
    let layout = std::sync::Arc::new(tactile_layout::Layout::default_layout().unwrap());
    let preset = layout.preset("allegro-ros2").unwrap().clone();
    for (t, name) in ds.trials.iter().enumerate() {
        let bag = tactile_bag::Bag::open(corpus.join(name)).unwrap();
        let tactile = bag.topic_index("/xServTopic").unwrap();
        let mut d =
            tactile_driver::Driver::new(layout.clone(), &preset, Default::default()).unwrap();
        let mut frames = Vec::new();
        for m in bag.messages().unwrap() {
            let m = m.unwrap();
            if m.topic == tactile {
                frames.push(d.on_tactile(m.log_time_ns, &m.data).unwrap());
            } else {
                d.on_joint_state(m.log_time_ns, &m.data).unwrap();
            }
        }
        let (touching, statics) = tactile_dataset::build::contact_frames(&frames, &layout, 0.01);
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
            corpus.join("x.safetensors").to_str().unwrap(),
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
