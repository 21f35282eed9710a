//! Replays every seed (`fuzz/seeds/<target>/`) and every input a fuzzer ever failed on
//! (`fuzz/regressions/<target>/`) through its target's body: CI checks them on every run
//! without a fuzzer. A regression file is named after what it broke.

use std::path::{Path, PathBuf};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

fn inputs(kind: &str, target: &str) -> Vec<PathBuf> {
    let dir = fuzz_dir().join(kind).join(target);
    let mut files: Vec<PathBuf> = match std::fs::read_dir(&dir) {
        Ok(rd) => rd
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_file())
            .collect(),
        Err(_) => Vec::new(),
    };
    files.sort();
    files
}

#[test]
fn every_target_has_a_fuzz_target_file_and_seeds() {
    for t in tactile_fuzz::TARGETS {
        let file = fuzz_dir()
            .join("fuzz_targets")
            .join(format!("{}.rs", t.name));
        let text =
            std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert!(
            text.contains(&format!("tactile_fuzz::{}(", t.name)),
            "{} calls its body",
            file.display()
        );
        assert!(
            !inputs("seeds", t.name).is_empty(),
            "fuzz/seeds/{} is empty",
            t.name
        );
    }
}

#[test]
fn seeds_run_clean() {
    for t in tactile_fuzz::TARGETS {
        for f in inputs("seeds", t.name) {
            (t.run)(&std::fs::read(&f).unwrap());
        }
    }
}

#[test]
fn regressions_run_clean() {
    let mut n = 0;
    for t in tactile_fuzz::TARGETS {
        for f in inputs("regressions", t.name) {
            eprintln!("{}: {}", t.name, f.display());
            (t.run)(&std::fs::read(&f).unwrap());
            n += 1;
        }
    }
    eprintln!("{n} regression inputs replayed");
    // Every committed regression file, each under a target that exists: a folder renamed
    // or a target dropped would otherwise replay nothing and pass.
    let dir = fuzz_dir().join("regressions");
    let mut committed = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let target = entry.unwrap().path();
        let name = target.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            tactile_fuzz::TARGETS.iter().any(|t| t.name == name),
            "fuzz/regressions/{name} is no fuzz target"
        );
        committed += std::fs::read_dir(&target).unwrap().count();
    }
    assert!(committed > 0, "no regression file in {}", dir.display());
    assert_eq!(n, committed, "regression files replayed");
}

/// Truncations and single-byte corruptions of every seed: a cheap, deterministic sweep of
/// the same bodies (the fuzzers go much further).
#[test]
fn truncated_and_corrupted_seeds_run_clean() {
    for t in tactile_fuzz::TARGETS {
        for f in inputs("seeds", t.name) {
            let data = std::fs::read(&f).unwrap();
            // Every byte of the small seeds; 256 places spread over the large ones.
            let step = if data.len() > 4096 {
                data.len() / 256
            } else {
                1
            };
            for cut in (0..data.len()).step_by(step) {
                (t.run)(&data[..cut]);
                let mut bad = data.clone();
                bad[cut] ^= 0xa5;
                (t.run)(&bad);
            }
        }
    }
}
