//! The command line never destroys what the user had, refuses nonsense before working, and
//! says each thing once (docs/cli.md). Each test runs the binary as a user would.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::tactile;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn run(args: &[&str]) -> Output {
    tactile().args(args).output().unwrap()
}

fn run_ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "tactile {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The one-line error of a refused run (exit 1, nothing on stdout past what it had printed).
fn refused(args: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "tactile {args:?}: {err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("tactile: error: "))
        .unwrap_or_else(|| panic!("tactile {args:?}: no error line in {err:?}"))
        .to_string();
    line
}

/// A small recognition corpus, its dataset and a one-epoch model, made once per test.
struct Corpus {
    _tmp: tempfile::TempDir,
    dir: PathBuf,
    corpus: PathBuf,
    data: PathBuf,
    model: PathBuf,
}

fn corpus() -> Corpus {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_path_buf();
    let corpus = dir.join("corpus");
    run_ok(&[
        "sim",
        "--task",
        "object",
        "--objects",
        "baseball,bowl",
        "--trials",
        "3",
        "--max-steps",
        "60",
        "--out",
        s(&corpus),
    ]);
    let data = dir.join("obj.safetensors");
    run_ok(&[
        "dataset",
        s(&corpus),
        "--out",
        s(&data),
        "--samples-per-trial",
        "20",
    ]);
    let model = dir.join("m.safetensors");
    train_ok(&data, &model, &[]);
    Corpus {
        _tmp: tmp,
        dir,
        corpus,
        data,
        model,
    }
}

fn train_args<'a>(data: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "train",
        "--arch",
        "I",
        "--task",
        "object",
        "--data",
        s(data),
        "--out",
        s(out),
        "--epochs",
        "1",
        "--lr",
        "0.001",
    ];
    args.extend_from_slice(extra);
    args
}

fn train_ok(data: &Path, out: &Path, extra: &[&str]) {
    run_ok(&train_args(data, out, extra));
}

#[test]
fn a_named_pipe_and_a_symlink_are_written_through_not_replaced() {
    let c = corpus();
    // A named pipe: the dataset goes to its reader, and the pipe stays a pipe.
    let fifo = c.dir.join("pipe");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    // The reader writes to a file: a pipe back to this test would fill while it waits.
    let received = c.dir.join("received");
    let reader = Command::new("cat")
        .arg(&fifo)
        .stdout(std::fs::File::create(&received).unwrap())
        .spawn()
        .unwrap();
    run_ok(&["dataset", s(&c.corpus), "--out", s(&fifo)]);
    let status = reader.wait_with_output().unwrap().status;
    assert!(status.success());
    let reference = c.dir.join("reference.safetensors");
    run_ok(&["dataset", s(&c.corpus), "--out", s(&reference)]);
    let reference = std::fs::read(&reference).unwrap();
    assert!(
        std::fs::read(&received).unwrap() == reference,
        "the pipe's reader did not get the dataset"
    );
    let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
    use std::os::unix::fs::FileTypeExt;
    assert!(kind.is_fifo(), "the named pipe was replaced: {kind:?}");

    // A symbolic link: its target file is replaced, the link stays a link.
    let target = c.dir.join("target.safetensors");
    std::fs::write(&target, b"old").unwrap();
    let link = c.dir.join("link.safetensors");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    run_ok(&["dataset", s(&c.corpus), "--out", s(&link)]);
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(
        std::fs::read(&target).unwrap() == reference,
        "the link's target was not written"
    );

    // A device: written in place, and a full one is an error, not a success.
    run_ok(&["dataset", s(&c.corpus), "--out", "/dev/null"]);
    // /dev/stdout, a link to this test's pipe: the dataset comes down the pipe.
    let piped = run_ok(&["dataset", s(&c.corpus), "--out", "/dev/stdout"]).stdout;
    assert!(piped == reference, "/dev/stdout got {} bytes", piped.len());
    if Path::new("/dev/full").exists() {
        let e = refused(&["dataset", s(&c.corpus), "--out", "/dev/full"]);
        assert!(e.contains("/dev/full"), "{e}");
    }
}

#[test]
fn an_input_is_never_the_output() {
    let c = corpus();
    let data_before = std::fs::read(&c.data).unwrap();
    let model_before = std::fs::read(&c.model).unwrap();
    let cases: Vec<Vec<String>> = vec![
        train_args(&c.data, &c.data, &[])
            .iter()
            .map(|a| a.to_string())
            .collect(),
        train_args(&c.data, &c.model, &["--transfer-from", s(&c.model)])
            .iter()
            .map(|a| a.to_string())
            .collect(),
        [
            "report",
            "--model",
            s(&c.model),
            "--data",
            s(&c.data),
            "--out",
            s(&c.model),
        ]
        .map(String::from)
        .to_vec(),
        [
            "dataset",
            s(&c.corpus),
            "--out",
            &format!("{}/trials.csv", s(&c.corpus)),
        ]
        .map(String::from)
        .to_vec(),
        // The same file by another spelling.
        [
            "report",
            "--model",
            s(&c.model),
            "--data",
            s(&c.data),
            "--out",
            &format!("{}/./m.safetensors", s(&c.dir)),
        ]
        .map(String::from)
        .to_vec(),
    ];
    for args in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let t = Instant::now();
        let e = refused(&args);
        assert!(
            e.contains("is the input") || e.contains("inside the input folder"),
            "{args:?}: {e}"
        );
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "{args:?}: refused only after work"
        );
    }
    assert_eq!(std::fs::read(&c.data).unwrap(), data_before);
    assert_eq!(std::fs::read(&c.model).unwrap(), model_before);
    assert!(c.corpus.join("trials.csv").exists());
}

#[test]
fn a_failed_retrain_keeps_the_previous_model_and_log() {
    let c = corpus();
    let log = c.dir.join("m.train.jsonl");
    let (model_before, log_before) = (
        std::fs::read(&c.model).unwrap(),
        std::fs::read(&log).unwrap(),
    );
    assert!(!log_before.is_empty());
    // Refused at parse time: nothing touched.
    for bad in [
        ["--epochs", "0"],
        ["--lr", "nan"],
        ["--lr", "0"],
        ["--lr", "-0.001"],
        ["--lr", "1e30"],
    ] {
        let mut args = train_args(&c.data, &c.model, &[]);
        let at = args.iter().position(|a| *a == bad[0]).unwrap();
        args[at + 1] = bad[1];
        let out = run(&args);
        assert_eq!(out.status.code(), Some(2), "{bad:?} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(bad[0]), "{bad:?}: {err}");
        assert_eq!(std::fs::read(&c.model).unwrap(), model_before, "{bad:?}");
        assert_eq!(std::fs::read(&log).unwrap(), log_before, "{bad:?}");
    }
    // Refused after loading: a model of another architecture to transfer from.
    let mut args = train_args(&c.data, &c.model, &["--transfer-from", s(&c.data)]);
    let task = args.iter().position(|a| *a == "object").unwrap();
    args[task] = "properties";
    let e = refused(&args);
    assert!(e.contains("obj.safetensors"), "{e}");
    assert_eq!(std::fs::read(&log).unwrap(), log_before);
    // No temporary file left beside them.
    let strays: Vec<String> = std::fs::read_dir(&c.dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(strays.is_empty(), "{strays:?}");
}

#[test]
fn a_folder_as_the_output_is_refused_before_any_work() {
    let c = corpus();
    let folder = c.dir.join("a-folder");
    std::fs::create_dir(&folder).unwrap();
    let t = Instant::now();
    let mut args = train_args(&c.data, &folder, &[]);
    let epochs = args.iter().position(|a| *a == "--epochs").unwrap();
    args[epochs + 1] = "50";
    let e = refused(&args);
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "took {:?}",
        t.elapsed()
    );
    assert!(e.contains("is a folder"), "{e}");
    let e = refused(&train_args(
        &c.data,
        &c.dir.join("no/such/m.safetensors"),
        &[],
    ));
    assert!(e.contains("does not exist"), "{e}");
    assert!(!c.dir.join("a-folder.safetensors.partial").exists());
    assert!(!c.dir.join("a-folder.train.jsonl").exists());
}

/// A refusal within a second (so before any allocation grows), and its stderr.
fn refused_quickly_and_small(args: &[&str]) -> String {
    let t = Instant::now();
    let out = tactile().args(args).output().unwrap();
    let elapsed = t.elapsed();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert!(
        elapsed < Duration::from_secs(1),
        "{args:?}: took {elapsed:?}"
    );
    err
}

#[test]
fn sizes_past_the_bound_are_refused_with_the_estimate() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    for args in [
        vec![
            "sim",
            "--task",
            "object",
            "--trials",
            "1000000000",
            "--out",
            s(&out),
        ],
        vec![
            "sim",
            "--task",
            "object",
            "--steps",
            "1000000000",
            "--out",
            s(&out),
        ],
    ] {
        let err = refused_quickly_and_small(&args);
        assert!(
            err.contains("GiB") && err.contains("--allow-large"),
            "{err}"
        );
        assert!(!out.exists(), "{args:?} made its output folder");
    }
    let err = refused_quickly_and_small(&["bench", "train", "--samples", "4000000000"]);
    assert!(
        err.contains("GiB") && err.contains("--allow-large"),
        "{err}"
    );
}

#[test]
fn nonsense_counts_and_repeated_flags_are_refused_at_parse_time() {
    for args in [
        vec![
            "sim",
            "--task",
            "object",
            "--steps",
            "0",
            "--out",
            "/nonexistent/x",
        ],
        vec!["baselines", "x.safetensors", "--epochs", "0"],
        vec!["compare", "--data", "x", "--svm-max-train", "0"],
        vec!["compare", "--data", "x", "--resnet-epochs", "0"],
        vec!["bench", "latency", "--model", "x", "--iters", "0"],
        vec!["layout", "allegro-uskin", "--layout", "allegro-uskin"],
    ] {
        let out = run(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?} accepted");
    }
    // --list needs no --out.
    let out = run_ok(&["sim", "--task", "object", "--list"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("baseball"));
}

#[test]
fn models_of_one_task_twice_and_tasks_that_do_not_match_are_refused() {
    let c = corpus();
    let bag = c.corpus.join("baseball_00");
    let e = refused(&[
        "infer",
        s(&bag),
        "--model",
        s(&c.model),
        "--model",
        s(&c.model),
    ]);
    assert!(e.contains("both object models"), "{e}");
    // A properties dataset with an object model, in every command that takes both.
    let props = c.dir.join("props");
    run_ok(&[
        "sim",
        "--task",
        "properties",
        "--objects",
        "sponge,metal_box",
        "--trials",
        "1",
        "--max-steps",
        "200",
        "--out",
        s(&props),
    ]);
    let pdata = c.dir.join("props.safetensors");
    run_ok(&[
        "dataset",
        s(&props),
        "--out",
        s(&pdata),
        "--samples-per-trial",
        "10",
    ]);
    for args in [
        vec!["eval", "--model", s(&c.model), "--data", s(&pdata)],
        vec![
            "compare",
            "--data",
            s(&pdata),
            "--model",
            s(&c.model),
            "--baselines",
            "linear",
        ],
        vec![
            "bench",
            "accuracy",
            "--model",
            s(&c.model),
            "--data",
            s(&pdata),
        ],
        vec![
            "report",
            "--model",
            s(&c.model),
            "--data",
            s(&pdata),
            "--out",
            s(&c.dir.join("r.html")),
        ],
    ] {
        let e = refused(&args);
        assert!(
            e.contains("is an object model") && e.contains("a properties dataset"),
            "{args:?}: {e}"
        );
    }
}

#[test]
fn a_topic_of_another_type_is_refused() {
    // rosbag2's own talker bag carries std_msgs/msg/String on /topic.
    let bag = common::upstream("mcap/talker");
    let e = refused(&[
        "frames",
        s(&bag),
        "--tactile-topic",
        "/topic",
        "--count-only",
    ]);
    assert!(
        e.contains("carries std_msgs/msg/String, not xela_server_ros2/msg/SensStream"),
        "{e}"
    );
}

#[test]
fn output_cut_short_by_its_reader_ends_quietly() {
    // More than a pipe holds (64 KiB), so the writer meets the closed pipe.
    let whole = run_ok(&["layout", "--json"]).stdout.len();
    assert!(whole > 1 << 16, "layout --json is only {whole} bytes");
    let demo = common::repo_root().join("models/demo/bowl_00");
    for args in [vec!["layout", "--json"], vec!["frames", s(&demo)]] {
        let mut child = tactile()
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Read a few bytes, then close the pipe, as `head -c 10` does.
        let mut stdout = child.stdout.take().unwrap();
        let mut first = [0u8; 10];
        std::io::Read::read_exact(&mut stdout, &mut first).unwrap();
        drop(stdout);
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(
            !err.contains("Broken pipe") && !err.contains("panicked"),
            "{err}"
        );
    }
}

#[test]
fn no_colour_codes_on_a_pipe() {
    // A warning (no such joint topic in the bag) goes to stderr, here a pipe.
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("c");
    run_ok(&[
        "sim",
        "--task",
        "object",
        "--objects",
        "bowl",
        "--trials",
        "1",
        "--max-steps",
        "20",
        "--out",
        s(&corpus),
    ]);
    let bag = corpus.join("bowl_00");
    let out = run(&[
        "frames",
        s(&bag),
        "--joint-topic",
        "/no_such_topic",
        "--count-only",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/no_such_topic"), "no warning: {err}");
    assert!(!err.contains('\u{1b}'), "ANSI codes on a pipe: {err:?}");
}

#[test]
fn a_flipped_weight_is_refused_at_load() {
    let c = corpus();
    let mut bytes = std::fs::read(&c.model).unwrap();
    // The last byte belongs to the last tensor's data.
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01;
    let damaged = c.dir.join("damaged.safetensors");
    std::fs::write(&damaged, &bytes).unwrap();
    let e = refused(&["eval", "--model", s(&damaged), "--data", s(&c.data)]);
    assert!(
        e.contains("damaged.safetensors") && e.contains("SHA-256"),
        "{e}"
    );
    // The bundled models carry the digest too.
    let bundled = common::repo_root().join("models/ms-cnn-iv-object.safetensors");
    let mut bytes = std::fs::read(&bundled).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01;
    let damaged = c.dir.join("bundled-damaged.safetensors");
    std::fs::write(&damaged, &bytes).unwrap();
    let bag = c.corpus.join("baseball_00");
    let e = refused(&["infer", s(&bag), "--model", s(&damaged)]);
    assert!(e.contains("SHA-256"), "{e}");
}

#[test]
fn an_error_chain_says_each_cause_once() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    // A file where a folder is expected: "Not a directory" once, not twice.
    let e = refused(&[
        "dataset",
        s(&file.join("sub")),
        "--out",
        s(&tmp.path().join("d.safetensors")),
    ]);
    let cause_count = |needle: &str| e.matches(needle).count();
    assert!(cause_count("Not a directory") <= 1, "{e}");
    assert!(!e.contains("a object"), "{e}");
}

#[test]
fn messages_name_the_cause() {
    let c = corpus();
    // Scoring models on the split they learnt from.
    let e = refused(&[
        "compare",
        "--data",
        s(&c.data),
        "--model",
        s(&c.model),
        "--split",
        "trial_train",
    ]);
    assert!(e.contains("is a training split"), "{e}");
    let e = refused(&[
        "baselines",
        s(&c.data),
        "--train",
        "trial_train",
        "--test",
        "trial_train",
    ]);
    assert!(e.contains("both trial_train"), "{e}");
    // Transfer is for the properties task.
    let e = refused(&train_args(
        &c.data,
        &c.dir.join("t.safetensors"),
        &["--transfer-from", s(&c.model)],
    ));
    assert!(e.contains("needs --task properties"), "{e}");
    // A file that is no bag.
    let text = c.dir.join("notes.txt");
    std::fs::write(&text, "not a bag\n").unwrap();
    let e = refused(&["bag", "info", s(&text)]);
    assert!(e.contains("not a rosbag2 bag"), "{e}");
    // A truncated layout file: the line it broke off at.
    let layout =
        std::fs::read_to_string(common::repo_root().join("models/allegro-uskin.toml")).unwrap();
    let cut: String =
        layout.lines().take(12).collect::<Vec<_>>().join("\n") + "\n[[patch]\nname = ";
    let broken = c.dir.join("broken.toml");
    std::fs::write(&broken, &cut).unwrap();
    let e = refused(&["layout", "--layout", s(&broken)]);
    assert!(e.contains("line "), "{e}");
}

#[test]
fn a_long_trial_shows_progress_inside_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = run_ok(&[
        "sim",
        "--task",
        "object",
        "--objects",
        "bowl",
        "--trials",
        "1",
        "--steps",
        "10500",
        "--out",
        s(&tmp.path().join("long")),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sim: 0/1 trials (0%), 10000 tactile messages"),
        "no progress inside the trial: {err}"
    );
    assert!(
        err.contains("sim: 1/1 trials (100%), 10500 tactile messages"),
        "{err}"
    );
}

#[test]
fn a_properties_comparison_is_titled_as_such() {
    let tmp = tempfile::tempdir().unwrap();
    let models = common::repo_root().join("models");
    let props = models.join("ms-cnn-iv-properties.safetensors");
    let out = run_ok(&[
        "plot",
        "compare",
        s(&props),
        "--out",
        s(&tmp.path().join("p.png")),
    ]);
    let line = String::from_utf8_lossy(&out.stdout);
    assert!(
        line.contains("Property accuracy per architecture"),
        "{line}"
    );
    let object = models.join("ms-cnn-iv-object.safetensors");
    let out = run_ok(&[
        "plot",
        "compare",
        s(&object),
        "--out",
        s(&tmp.path().join("o.png")),
    ]);
    let line = String::from_utf8_lossy(&out.stdout);
    assert!(line.contains("Recognition rate per architecture"), "{line}");
}

#[test]
fn the_baselines_show_their_progress() {
    let c = corpus();
    let out = run_ok(&["baselines", s(&c.data), "--epochs", "2"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("baselines: linear classifier: 2/2 epochs"),
        "{err}"
    );
    let out = run_ok(&[
        "compare",
        "--data",
        s(&c.data),
        "--model",
        s(&c.model),
        "--baselines",
        "linear,svm",
        "--epochs",
        "2",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("linear: epoch 2/2"), "{err}");
    assert!(err.contains("svm: output 1/2"), "{err}");
}
