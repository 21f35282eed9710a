//! Bags are untrusted input: the size bounds of `ReadOptions` hold when a bag is opened
//! (escaping file paths are in roundtrip.rs, `file_paths_escaping_the_folder_are_refused`).

use std::path::Path;

use tactile_bag::{Bag, BagError, ReadOptions};

fn copy_folder(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

fn split_bag(tmp: &Path) -> std::path::PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/fixtures/rosbag2-upstream/mcap/wbag");
    let dir = tmp.join("wbag");
    copy_folder(&src, &dir);
    dir
}

#[test]
fn metadata_larger_than_the_limit_is_refused_before_parsing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = split_bag(tmp.path());
    let len = std::fs::metadata(dir.join("metadata.yaml")).unwrap().len();
    let opts = ReadOptions {
        max_metadata_len: len - 1,
        ..ReadOptions::default()
    };
    let Err(err) = Bag::open_with(&dir, &opts) else {
        panic!("refused")
    };
    assert!(matches!(err, BagError::RecordTooLarge { .. }), "{err}");
    assert!(err.to_string().contains("metadata.yaml"), "{err}");
    let opts = ReadOptions {
        max_metadata_len: len,
        ..ReadOptions::default()
    };
    assert!(Bag::open_with(&dir, &opts).is_ok());
}

#[test]
fn more_files_than_the_limit_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = split_bag(tmp.path());
    // The split bag lists five files.
    let opts = ReadOptions {
        max_bag_files: 4,
        ..ReadOptions::default()
    };
    let Err(err) = Bag::open_with(&dir, &opts) else {
        panic!("refused")
    };
    assert!(
        matches!(
            err,
            BagError::TooManyFiles {
                count: 5,
                limit: 4,
                ..
            }
        ),
        "{err}"
    );
    // A folder without metadata.yaml, holding more files than the limit.
    std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
    let Err(err) = Bag::open_with(&dir, &opts) else {
        panic!("refused")
    };
    assert!(matches!(err, BagError::TooManyFiles { .. }), "{err}");
}

#[test]
fn records_larger_than_the_limit_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = split_bag(tmp.path());
    let opts = ReadOptions {
        max_record_len: 64,
        ..ReadOptions::default()
    };
    let result = Bag::open_with(&dir, &opts).and_then(|bag| {
        for m in bag.messages()? {
            m?;
        }
        Ok(())
    });
    let Err(err) = result else {
        panic!("a 64-byte record limit refuses this bag")
    };
    assert!(
        matches!(err, BagError::RecordTooLarge { .. } | BagError::Mcap { .. }),
        "{err}"
    );
}
