//! `tactile run` refuses to start with a bad model file: truncated, corrupt, foreign
//! safetensors, another layout, another architecture than its tensors, or the wrong task.
//! Each gives exactly one line on stderr naming the file and the mismatch, and exit
//! status 1, before any DDS participant exists.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::tactile;
use tactile_model::{Arch, Model, NetConfig, Task};

fn small(task: Task, arch: Arch, seed: u64) -> Model {
    let layout = tactile_layout::Layout::default_layout().unwrap();
    let labels: Vec<String> = match task {
        Task::Object => vec!["a".into(), "b".into()],
        Task::Properties => tactile_dataset::PROPERTY_LABELS
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    let config = NetConfig {
        channels: [2, 2, 2],
        fc1: 4,
        ..NetConfig::new(arch, labels.len())
    };
    Model::new_random(
        &layout,
        config,
        task,
        labels,
        seed,
        &candle_core::Device::Cpu,
    )
    .unwrap()
}

/// Runs `tactile run --object-model FILE` and returns its stderr (it must fail).
fn refused(file: &Path) -> String {
    let out = tactile()
        .args(["run", "--interface", "loopback", "--object-model"])
        .arg(file)
        .env("TACTILE_LOG", "error")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}: refused with status 1; stderr:\n{err}",
        file.display()
    );
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains(&file.display().to_string()),
        "names the file: {err}"
    );
    eprint!("{err}");
    err
}

#[test]
fn run_refuses_bad_model_files_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| -> PathBuf { dir.path().join(n) };
    let good = small(Task::Object, Arch::IV, 1).to_bytes().unwrap();

    std::fs::write(p("truncated.safetensors"), &good[..good.len() / 2]).unwrap();
    let e = refused(&p("truncated.safetensors"));
    assert!(
        e.contains("not a usable model file: invalid safetensors"),
        "{e}"
    );

    // Corrupt: the header's JSON damaged.
    let mut corrupt = good.clone();
    corrupt[20] = b'}';
    std::fs::write(p("corrupt.safetensors"), &corrupt).unwrap();
    let e = refused(&p("corrupt.safetensors"));
    assert!(e.contains("invalid safetensors"), "{e}");

    // Foreign: a valid safetensors file that is no model (no metadata, then other metadata).
    let tensor = [tactile_dataset::safetensors_io::TensorOut::f32(
        "w",
        vec![2],
        &[1.0, 2.0],
    )];
    std::fs::write(
        p("foreign.safetensors"),
        tactile_dataset::safetensors_io::serialize(&tensor, &BTreeMap::new()),
    )
    .unwrap();
    let e = refused(&p("foreign.safetensors"));
    assert!(e.contains("no __metadata__"), "{e}");
    let meta = BTreeMap::from([("format".to_string(), "pt".to_string())]);
    std::fs::write(
        p("foreign-meta.safetensors"),
        tactile_dataset::safetensors_io::serialize(&tensor, &meta),
    )
    .unwrap();
    let e = refused(&p("foreign-meta.safetensors"));
    assert!(e.contains("format mismatch: the model has pt"), "{e}");

    // Another layout.
    let mut other = small(Task::Object, Arch::IV, 1);
    other.info.layout_hash = "0123456789abcdef".into();
    other.save(&p("other-layout.safetensors")).unwrap();
    let e = refused(&p("other-layout.safetensors"));
    assert!(
        e.contains("layout hash mismatch") && e.contains("0123456789abcdef"),
        "{e}"
    );

    // Architecture I's tensors under a file that says architecture IV.
    let mut arch = small(Task::Object, Arch::I, 1);
    arch.info.arch = Arch::IV;
    arch.info.config.arch = Arch::IV;
    arch.save(&p("wrong-arch.safetensors")).unwrap();
    let e = refused(&p("wrong-arch.safetensors"));
    assert!(e.contains("architecture IV") && e.contains("tensor"), "{e}");

    // The wrong task.
    small(Task::Properties, Arch::IV, 1)
        .save(&p("properties.safetensors"))
        .unwrap();
    let e = refused(&p("properties.safetensors"));
    assert!(
        e.contains("a properties model, expected a object model")
            || e.contains("expected an object model"),
        "{e}"
    );
}
