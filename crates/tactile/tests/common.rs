//! Shared helpers of the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// `../shared/fixtures/rosbag2-upstream/<rel>` beside the repository.
pub fn upstream(rel: &str) -> PathBuf {
    let p = repo_root()
        .join("../shared/fixtures/rosbag2-upstream")
        .join(rel);
    assert!(
        p.exists(),
        "fixture {} is missing (shared/ must sit beside the clone)",
        p.display()
    );
    p
}

/// The Python of the test venv (PyPI packages of tests/python/requirements.txt): from
/// TACTILE_PYTHON when tests/run.sh set it, otherwise made here by the same script.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("TACTILE_PYTHON") {
        return PathBuf::from(p);
    }
    let script = repo_root().join("tests/python/ensure-venv.sh");
    let out = Command::new(&script).output().expect("run ensure-venv.sh");
    assert!(
        out.status.success(),
        "ensure-venv.sh failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

/// Runs a script of tests/python with the venv's Python; panics with its stderr on failure.
pub fn run_python(script: &str, args: &[&str]) -> String {
    let out = Command::new(python())
        .arg(repo_root().join("tests/python").join(script))
        .args(args)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The `tactile` binary built for these tests.
pub fn tactile() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tactile"))
}
