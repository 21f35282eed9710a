//! Writing bags and reading them back; damaged and hostile input.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use tactile_bag::{
    concat_message_definitions, default_qos_profile_yaml, Bag, BagError, BagWriter, Compression,
    Message, ReadOptions, Storage, TopicId, TopicSpec, WriteOptions,
};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/rosbag2-upstream")
}

const STRING_DEF: &str = "string data\n";

fn stream_def() -> String {
    concat_message_definitions(
        "SensorFull[] sensors\n",
        &[
            (
                "xela_server_ros2/SensorFull",
                "uint32 message\nfloat64 time\nstring model\nuint8 sensor_pos\nTaxel[] taxels\nForces[] forces\n",
            ),
            ("xela_server_ros2/Taxel", "uint16 x\nuint16 y\nuint16 z\n"),
            ("xela_server_ros2/Forces", "float32 x\nfloat32 y\nfloat32 z\n"),
        ],
    )
}

/// CDR for std_msgs/String: header, u32 length with NUL, bytes, NUL.
fn cdr_string(s: &str) -> Vec<u8> {
    let mut v = vec![0, 1, 0, 0];
    v.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
    v.extend_from_slice(s.as_bytes());
    v.push(0);
    v
}

/// A writer of a new bag with the two topics of these tests: `/xServTopic` (`SensStream`,
/// sensor-data QoS) and `/chatter` (`String`, reliable).
fn two_topic_writer(dir: &Path, opts: WriteOptions) -> (BagWriter, TopicId, TopicId) {
    let mut w = BagWriter::create(dir, opts).unwrap();
    let a = w
        .add_topic(TopicSpec::new(
            "/xServTopic",
            "xela_server_ros2/msg/SensStream",
            stream_def(),
            default_qos_profile_yaml(false),
        ))
        .unwrap();
    let b = w
        .add_topic(TopicSpec::new(
            "/chatter",
            "std_msgs/msg/String",
            STRING_DEF,
            default_qos_profile_yaml(true),
        ))
        .unwrap();
    (w, a, b)
}

/// Writes a two-topic bag; returns the messages written, (topic index, time, data), in
/// write order. Times are distinct and deliberately not monotonic.
fn write_bag(dir: &Path, opts: WriteOptions, n: u64) -> Vec<(usize, u64, Vec<u8>)> {
    let (mut w, a, b) = two_topic_writer(dir, opts);
    let mut written = Vec::new();
    for i in 0..n {
        // Local disorder: every block of 10 is written backwards.
        let t = 1_000_000_000 + (i / 10 * 10 + (9 - i % 10)) * 1_000_000;
        let (topic, data) = if i % 3 == 0 {
            (b, cdr_string(&format!("hello {i}")))
        } else {
            (a, {
                let mut d = vec![0, 1, 0, 0];
                d.extend((0..200).map(|k| (k as u8) ^ (i as u8)));
                d
            })
        };
        w.write(topic, t, &data).unwrap();
        written.push((topic.index(), t, data));
    }
    assert_eq!(w.finish().unwrap(), dir);
    written
}

fn read_back(path: &Path) -> (Bag, Vec<Message>) {
    let bag = Bag::open(path).unwrap();
    let msgs: Vec<Message> = bag.messages().unwrap().map(|m| m.unwrap()).collect();
    (bag, msgs)
}

fn check_round_trip(opts: WriteOptions) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rt");
    let mut written = write_bag(&dir, opts, 500);
    written.sort_by_key(|(_, t, _)| *t);
    let (bag, msgs) = read_back(&dir);
    assert_eq!(bag.storage(), Storage::Mcap);
    assert_eq!(bag.metadata_version(), Some(9));
    assert_eq!(bag.files(), &[dir.join("rt_0.mcap")]);
    assert_eq!(bag.message_count(), 500);
    assert_eq!(bag.topics().len(), 2);
    let xs = &bag.topics()[0];
    assert_eq!(xs.name, "/xServTopic");
    assert_eq!(xs.type_name, "xela_server_ros2/msg/SensStream");
    assert_eq!(xs.serialization_format, "cdr");
    assert_eq!(
        xs.message_definition.as_deref(),
        Some(stream_def().as_str())
    );
    assert_eq!(xs.offered_qos_profiles, default_qos_profile_yaml(false));
    assert_eq!(xs.message_count, 333);
    assert_eq!(bag.topics()[1].message_count, 167);
    assert_eq!(
        bag.topics()[1].message_definition.as_deref(),
        Some(STRING_DEF)
    );
    assert_eq!(bag.start_time_ns(), Some(written[0].1));
    assert_eq!(bag.end_time_ns(), Some(written[499].1));
    assert_eq!(msgs.len(), written.len());
    for (m, (topic, t, data)) in msgs.iter().zip(&written) {
        assert_eq!((m.topic, m.log_time_ns, &m.data), (*topic, *t, data));
        assert_eq!(m.publish_time_ns, m.log_time_ns);
    }

    // The MCAP file alone gives the same (counts from its statistics).
    let (single, single_msgs) = read_back(&dir.join("rt_0.mcap"));
    assert_eq!(single.message_count(), 500);
    assert_eq!(single.topics()[0].message_count, 333);
    assert_eq!(
        single.topics()[0].offered_qos_profiles,
        default_qos_profile_yaml(false)
    );
    assert_eq!(single_msgs, msgs);
}

#[test]
fn round_trip_zstd_small_chunks() {
    check_round_trip(WriteOptions {
        chunk_size: 4096,
        ..WriteOptions::default()
    });
}

#[test]
fn round_trip_lz4() {
    check_round_trip(WriteOptions {
        compression: Compression::Lz4,
        chunk_size: 8192,
        ..WriteOptions::default()
    });
}

#[test]
fn round_trip_uncompressed() {
    check_round_trip(WriteOptions {
        compression: Compression::None,
        ..WriteOptions::default()
    });
}

#[test]
fn custom_data_and_layout_of_metadata_yaml() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("synth");
    let mut custom = BTreeMap::new();
    custom.insert("synthetic".to_string(), "true".to_string());
    write_bag(
        &dir,
        WriteOptions {
            custom_data: custom.clone(),
            ros_distro: "jazzy".into(),
            ..WriteOptions::default()
        },
        20,
    );
    let bag = Bag::open(&dir).unwrap();
    assert_eq!(bag.custom_data(), &custom);
    assert_eq!(bag.ros_distro(), Some("jazzy"));
    let text = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    assert!(
        text.starts_with("rosbag2_bagfile_information:\n  version: 9\n"),
        "{text}"
    );
    for needle in [
        "storage_identifier: mcap",
        "relative_file_paths:\n  - synth_0.mcap",
        "path: synth_0.mcap",
        "reliability: best_effort",
        "compression_mode: ''",
    ] {
        assert!(text.contains(needle), "{needle:?} not in\n{text}");
    }
    // The MCAP file is in the ros2 profile.
    let head = std::fs::read(dir.join("synth_0.mcap")).unwrap();
    assert!(head.windows(4).any(|w| w == b"ros2"));
    assert!(head.windows(7).any(|w| w == b"ros2msg"));
    assert!(head.windows(19).any(|w| w == b"serialized_metadata"));
}

#[test]
fn writing_is_deterministic() {
    let t1 = tempfile::tempdir().unwrap();
    let t2 = tempfile::tempdir().unwrap();
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let opts = WriteOptions {
            compression,
            chunk_size: 2048,
            ..WriteOptions::default()
        };
        let (d1, d2) = (
            t1.path().join(format!("b{compression:?}")),
            t2.path().join(format!("b{compression:?}")),
        );
        write_bag(&d1, opts.clone(), 300);
        write_bag(&d2, opts, 300);
        for f in [
            format!("b{compression:?}_0.mcap"),
            "metadata.yaml".to_string(),
        ] {
            let a = std::fs::read(d1.join(&f)).unwrap();
            let b = std::fs::read(d2.join(&f)).unwrap();
            assert!(a == b, "{f} differs between two identical writes");
        }
    }
}

#[test]
fn writer_refuses_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("w");
    let mut w = BagWriter::create(&dir, WriteOptions::default()).unwrap();
    let spec = TopicSpec::new("/a", "std_msgs/msg/String", STRING_DEF, "");
    let id = w.add_topic(spec.clone()).unwrap();
    assert!(matches!(
        w.add_topic(spec),
        Err(BagError::DuplicateTopic { .. })
    ));
    let bad_qos = TopicSpec::new("/b", "std_msgs/msg/String", STRING_DEF, "history: 3");
    assert!(matches!(
        w.add_topic(bad_qos),
        Err(BagError::InvalidTopic { .. })
    ));
    w.write(id, 5, &cdr_string("x")).unwrap();
    w.finish().unwrap();
    // A folder that is not empty is refused.
    assert!(matches!(
        BagWriter::create(&dir, WriteOptions::default()),
        Err(BagError::OutputExists { .. })
    ));
    let (bag, msgs) = read_back(&dir);
    assert_eq!(bag.topics()[0].offered_qos_profiles, "");
    assert_eq!(msgs.len(), 1);
}

#[test]
fn empty_bag() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("empty");
    let mut w = BagWriter::create(&dir, WriteOptions::default()).unwrap();
    w.add_topic(TopicSpec::new("/a", "std_msgs/msg/String", STRING_DEF, ""))
        .unwrap();
    w.finish().unwrap();
    let (bag, msgs) = read_back(&dir);
    assert!(msgs.is_empty());
    assert_eq!(bag.message_count(), 0);
    assert_eq!(bag.start_time_ns(), None);
    assert_eq!(bag.duration_ns(), 0);
    let (single, _) = read_back(&dir.join("empty_0.mcap"));
    assert_eq!(single.topics().len(), 1);
}

fn copy_fixture(rel: &str, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(fixtures().join(rel)).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        std::fs::copy(e.path(), &dst).unwrap();
        let mut perm = std::fs::metadata(&dst).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        perm.set_readonly(false);
        std::fs::set_permissions(&dst, perm).unwrap();
    }
}

#[test]
fn file_paths_escaping_the_folder_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("talker");
    copy_fixture("mcap/talker", &dir);
    std::fs::copy(dir.join("talker.mcap"), tmp.path().join("outside.mcap")).unwrap();
    let original = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    for entry in ["../outside.mcap", "/etc/passwd", "sub/../../outside.mcap"] {
        let text = original.replace("  - talker.mcap", &format!("  - {entry}"));
        assert_ne!(text, original);
        std::fs::write(dir.join("metadata.yaml"), text).unwrap();
        let err = Bag::open(&dir).unwrap_err();
        assert!(
            matches!(err, BagError::PathEscapes { .. }),
            "{entry}: {err}"
        );
        assert!(err.to_string().contains("metadata.yaml"), "{err}");
    }
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(tmp.path().join("outside.mcap"), dir.join("link.mcap")).unwrap();
        let text = original.replace("  - talker.mcap", "  - link.mcap");
        std::fs::write(dir.join("metadata.yaml"), text).unwrap();
        let err = Bag::open(&dir).unwrap_err();
        assert!(matches!(err, BagError::PathEscapes { .. }), "{err}");
    }
}

#[test]
fn bad_metadata_gives_typed_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("talker");
    copy_fixture("mcap/talker", &dir);
    let original = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    type Check = fn(&BagError) -> bool;
    let cases: &[(&str, &str, Check)] = &[
        ("version: 4", "version: 12", |e| {
            matches!(e, BagError::UnsupportedVersion { version: 12, .. })
        }),
        (
            "storage_identifier: mcap",
            "storage_identifier: rosbag_v1",
            |e| matches!(e, BagError::UnsupportedStorage { .. }),
        ),
        ("compression_mode: ''", "compression_mode: 'file'", |e| {
            matches!(e, BagError::UnsupportedCompression { .. })
        }),
        ("  - talker.mcap", "  - missing.mcap", |e| {
            matches!(e, BagError::NotFound { .. })
        }),
        ("message_count: 20", "message_count: lots", |e| {
            matches!(e, BagError::Metadata { .. })
        }),
    ];
    for (from, to, pred) in cases {
        let text = original.replacen(from, to, 1);
        assert_ne!(text, original, "{from}");
        std::fs::write(dir.join("metadata.yaml"), text).unwrap();
        let err = Bag::open(&dir).unwrap_err();
        assert!(pred(&err), "{from} -> {to}: {err}");
        assert!(!err.to_string().contains('\n'), "multi-line message: {err}");
    }
    assert!(matches!(
        Bag::open(tmp.path().join("nope")),
        Err(BagError::NotFound { .. })
    ));
}

/// Opens and drains; returns whether any error came up. Never panics.
fn open_and_drain(path: &Path, opts: &ReadOptions) -> bool {
    match Bag::open_with(path, opts) {
        Err(e) => {
            assert!(!e.to_string().is_empty());
            true
        }
        Ok(bag) => match bag.messages() {
            Err(_) => true,
            Ok(it) => it.into_iter().any(|m| m.is_err()),
        },
    }
}

#[test]
fn truncated_mcap_gives_errors_not_panics() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("t");
    write_bag(
        &dir,
        WriteOptions {
            chunk_size: 4096,
            ..WriteOptions::default()
        },
        300,
    );
    let full = std::fs::read(dir.join("t_0.mcap")).unwrap();
    let opts = ReadOptions::default();
    let cut_dir = tmp.path().join("cut");
    std::fs::create_dir(&cut_dir).unwrap();
    let mut offsets: Vec<usize> = (0..full.len()).step_by(full.len() / 97 + 1).collect();
    offsets.extend([
        1,
        7,
        8,
        9,
        20,
        full.len() - 1,
        full.len() - 8,
        full.len() - 30,
    ]);
    for cut in offsets {
        let f = cut_dir.join("t.mcap");
        std::fs::write(&f, &full[..cut]).unwrap();
        assert!(open_and_drain(&f, &opts), "truncated at {cut}: no error");
        // Inside its bag folder too (metadata.yaml says all is well).
        std::fs::write(dir.join("t_0.mcap"), &full[..cut]).unwrap();
        assert!(
            open_and_drain(&dir, &opts),
            "folder, truncated at {cut}: no error"
        );
    }
}

#[test]
fn corrupted_mcap_never_panics() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    write_bag(
        &dir,
        WriteOptions {
            chunk_size: 4096,
            compression: Compression::None,
            ..WriteOptions::default()
        },
        100,
    );
    let full = std::fs::read(dir.join("c_0.mcap")).unwrap();
    let f = tmp.path().join("x.mcap");
    let opts = ReadOptions {
        max_record_len: 1 << 20,
        ..ReadOptions::default()
    };
    for (i, pos) in (0..full.len()).step_by(full.len() / 200 + 1).enumerate() {
        let mut bad = full.clone();
        bad[pos] ^= 0xff;
        if i % 2 == 0 && pos + 8 <= bad.len() {
            bad[pos..pos + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        }
        std::fs::write(&f, &bad).unwrap();
        let _ = open_and_drain(&f, &opts);
    }
}

#[test]
fn damaged_sqlite_never_panics() {
    let full = std::fs::read(fixtures().join("sqlite3/talker/talker.db3")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("t.db3");
    for cut in (0..full.len()).step_by(997) {
        std::fs::write(&f, &full[..cut]).unwrap();
        let _ = open_and_drain(&f, &ReadOptions::default());
    }
    std::fs::write(&f, b"SQLite format 3\0 but not really").unwrap();
    assert!(open_and_drain(&f, &ReadOptions::default()));
}

#[test]
fn record_limit_is_enforced() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("big");
    write_bag(&dir, WriteOptions::default(), 50);
    let opts = ReadOptions {
        max_record_len: 64,
        ..ReadOptions::default()
    };
    assert!(open_and_drain(&dir, &opts));
    let db3 = fixtures().join("sqlite3/talker/talker.db3");
    let opts = ReadOptions {
        max_record_len: 8,
        ..ReadOptions::default()
    };
    let bag = Bag::open_with(&db3, &opts).unwrap();
    let err = bag.messages().unwrap().find_map(|m| m.err()).unwrap();
    assert!(matches!(err, BagError::RecordTooLarge { .. }), "{err}");
}

#[test]
fn unindexed_mcap_is_read_linearly_and_sorted() {
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("raw.mcap");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&f).unwrap());
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .use_chunks(false)
            .emit_summary_records(false)
            .emit_statistics(false)
            .emit_chunk_indexes(false)
            .emit_message_indexes(false)
            .create(file)
            .unwrap();
        let s = w
            .add_schema("std_msgs/msg/String", "ros2msg", STRING_DEF.as_bytes())
            .unwrap();
        let c = w
            .add_channel(s, "/chatter", "cdr", &BTreeMap::new())
            .unwrap();
        for t in [5u64, 3, 9, 1, 7, 2] {
            let header = mcap::records::MessageHeader {
                channel_id: c,
                sequence: 0,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, &cdr_string(&t.to_string()))
                .unwrap();
        }
        w.finish().unwrap();
    }
    let (bag, msgs) = read_back(&f);
    assert_eq!(bag.message_count(), 6);
    assert_eq!(
        bag.topics()[0].message_definition.as_deref(),
        Some(STRING_DEF)
    );
    let times: Vec<u64> = msgs.iter().map(|m| m.log_time_ns).collect();
    assert_eq!(times, [1, 2, 3, 5, 7, 9]);
    assert_eq!(bag.start_time_ns(), Some(1));
    assert_eq!(bag.end_time_ns(), Some(9));
}

#[test]
fn zstd_file_compression_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("fz");
    let mut written = write_bag(&dir, WriteOptions::default(), 120);
    written.sort_by_key(|(_, t, _)| *t);
    let plain = std::fs::read(dir.join("fz_0.mcap")).unwrap();
    let compressed = zstd::encode_all(&plain[..], 3).unwrap();
    std::fs::remove_file(dir.join("fz_0.mcap")).unwrap();
    std::fs::File::create(dir.join("fz_0.mcap.zstd"))
        .unwrap()
        .write_all(&compressed)
        .unwrap();
    let meta = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    let meta = meta
        .replace("fz_0.mcap", "fz_0.mcap.zstd")
        .replace("compression_format: ''", "compression_format: zstd")
        .replace("compression_mode: ''", "compression_mode: FILE");
    std::fs::write(dir.join("metadata.yaml"), meta).unwrap();
    let (bag, msgs) = read_back(&dir);
    assert_eq!(msgs.len(), 120);
    assert_eq!(bag.topics()[0].message_count, 80);
    for (m, (topic, t, data)) in msgs.iter().zip(&written) {
        assert_eq!((m.topic, m.log_time_ns, &m.data), (*topic, *t, data));
    }
    // The compressed file on its own.
    let (single, single_msgs) = read_back(&dir.join("fz_0.mcap.zstd"));
    assert_eq!(single.message_count(), 120);
    assert_eq!(single_msgs, msgs);
}

#[test]
fn zstd_message_compression_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("talker");
    copy_fixture("sqlite3/talker", &dir);
    let plain: Vec<Message> = Bag::open(&dir)
        .unwrap()
        .messages()
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    {
        let conn = rusqlite::Connection::open(dir.join("talker.db3")).unwrap();
        let rows: Vec<(i64, Vec<u8>)> = conn
            .prepare("SELECT id, data FROM messages")
            .unwrap()
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        for (id, data) in rows {
            let z = zstd::encode_all(&data[..], 3).unwrap();
            conn.execute(
                "UPDATE messages SET data = ?1 WHERE id = ?2",
                rusqlite::params![z, id],
            )
            .unwrap();
        }
    }
    let meta = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    let meta = meta
        .replace("compression_format: \"\"", "compression_format: zstd")
        .replace("compression_mode: \"\"", "compression_mode: MESSAGE");
    assert!(meta.contains("MESSAGE"));
    std::fs::write(dir.join("metadata.yaml"), meta).unwrap();
    let (_, msgs) = read_back(&dir);
    assert_eq!(msgs, plain);
}

/// The items of `Bag::messages_filtered` (or `messages`), as `Debug` text: messages and the
/// error that ends the stream, if any.
fn items_plain(bag: &Bag, topics: Option<&[usize]>) -> Vec<String> {
    let it = match topics {
        Some(t) => bag.messages_filtered(t).unwrap(),
        None => bag.messages().unwrap(),
    };
    it.map(|m| format!("{m:?}")).collect()
}

fn items_read_ahead(bag: &std::sync::Arc<Bag>, topics: Option<&[usize]>) -> Vec<String> {
    bag.read_ahead(topics)
        .unwrap()
        .map(|m| format!("{m:?}"))
        .collect()
}

/// Read ahead on its own thread, a bag gives exactly what the plain iterator gives: the same
/// messages in the same order over many batches, the same filter, and the same error where a
/// damaged file ends the stream.
#[test]
fn read_ahead_yields_what_messages_yields() {
    use std::sync::Arc;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ra");
    // 6 000 messages: more than twenty batches of 256.
    write_bag(
        &dir,
        WriteOptions {
            chunk_size: 64 << 10,
            compression: Compression::None,
            ..WriteOptions::default()
        },
        6000,
    );
    let bag = Arc::new(Bag::open(&dir).unwrap());
    let all = items_plain(&bag, None);
    assert_eq!(all.len(), 6000);
    assert_eq!(items_read_ahead(&bag, None), all);
    assert_eq!(
        items_read_ahead(&bag, Some(&[1])),
        items_plain(&bag, Some(&[1]))
    );
    assert!(matches!(
        bag.read_ahead(Some(&[7])).err(),
        Some(BagError::UnknownTopic { index: 7, .. })
    ));
    // Stopping early: dropping the iterator ends the thread (this returns).
    let first: Vec<_> = bag.read_ahead(None).unwrap().take(300).collect();
    assert_eq!(first.len(), 300);

    // The upstream bags (sqlite3 and MCAP, written by rosbag2).
    for rel in ["sqlite3/talker", "mcap/cdr_test", "mcap/wbag"] {
        let b = Arc::new(Bag::open(fixtures().join(rel)).unwrap());
        assert!(!items_plain(&b, None).is_empty(), "{rel}");
        assert_eq!(items_read_ahead(&b, None), items_plain(&b, None), "{rel}");
    }

    // Damaged past the middle (the first damage that lets the bag open and then fails the
    // stream after 1 000 messages): the same messages, then the same error, then nothing.
    let full = std::fs::read(dir.join("ra_0.mcap")).unwrap();
    let mut compared = false;
    for pos in (full.len() / 2..full.len() - 8).step_by(997) {
        let mut bad = full.clone();
        bad[pos..pos + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        std::fs::write(dir.join("ra_0.mcap"), &bad).unwrap();
        let Ok(b) = Bag::open(&dir) else { continue };
        let b = Arc::new(b);
        let plain = items_plain(&b, None);
        if plain.len() > 1000 && plain.last().is_some_and(|m| m.starts_with("Err")) {
            assert_eq!(items_read_ahead(&b, None), plain, "damage at {pos}");
            compared = true;
            break;
        }
    }
    assert!(compared, "no damage position ended the stream in an error");
}

/// Writes a two-topic bag whose messages are logged at `times` (in write order).
fn write_bag_at(dir: &Path, opts: WriteOptions, times: &[u64]) {
    let (mut w, a, b) = two_topic_writer(dir, opts);
    for (i, &t) in times.iter().enumerate() {
        let topic = if i % 3 == 0 { b } else { a };
        w.write(topic, t, &cdr_string(&format!("message {i} at {t}")))
            .unwrap();
    }
    w.finish().unwrap();
}

/// Chunks whose log times overlap, and equal log times across chunks: read ahead (chunk by
/// chunk, the merge done by the consumer) gives the plain reader's order, which is log-time
/// order with ties in file order. Zstd and stored chunks are read chunk by chunk; lz4 ones
/// take the plain path.
#[test]
fn read_ahead_merges_overlapping_chunks_as_the_plain_reader_does() {
    use std::sync::Arc;
    let n = 3000u64;
    // Shuffled (a multiplicative permutation): every chunk spans most of the bag's time.
    let shuffled: Vec<u64> = (0..n).map(|i| 1_000 + (i * 1_777) % n * 1_000).collect();
    // Many equal times, each repeated in several chunks.
    let ties: Vec<u64> = (0..n).map(|i| 1_000 + i % 50 * 1_000).collect();
    // Blocks of 100 in reverse time order: chunks come latest first, and a block split
    // between two chunks makes them overlap.
    let blocks: Vec<u64> = (0..n)
        .map(|i| 1_000 + (n - 1 - i) / 100 * 1_000 + i % 100)
        .collect();
    let tmp = tempfile::tempdir().unwrap();
    for (name, times) in [
        ("shuffled", &shuffled),
        ("ties", &ties),
        ("blocks", &blocks),
    ] {
        for compression in [Compression::None, Compression::Zstd, Compression::Lz4] {
            let dir = tmp.path().join(format!("{name}-{compression:?}"));
            let opts = WriteOptions {
                chunk_size: 8 << 10,
                compression,
                ..WriteOptions::default()
            };
            write_bag_at(&dir, opts, times);
            let bag = Arc::new(Bag::open(&dir).unwrap());
            let plain = items_plain(&bag, None);
            assert_eq!(plain.len(), n as usize, "{name} {compression:?}");
            assert_eq!(
                items_read_ahead(&bag, None),
                plain,
                "{name} {compression:?}"
            );
            assert_eq!(
                items_read_ahead(&bag, Some(&[0])),
                items_plain(&bag, Some(&[0])),
                "{name} {compression:?} filtered"
            );
            let read: Vec<u64> = bag
                .read_ahead(None)
                .unwrap()
                .map(|m| m.unwrap().log_time_ns)
                .collect();
            assert!(
                read.windows(2).all(|w| w[0] <= w[1]),
                "{name} {compression:?}"
            );
        }
    }
}

/// Damage anywhere in a file that still opens: read ahead gives the plain reader's messages
/// and then its error, wherever the damage lands (chunk data, record lengths, message
/// headers, channel ids, chunk indexes), for stored and for zstd chunks.
#[test]
fn read_ahead_fails_where_the_plain_reader_fails() {
    use std::sync::Arc;
    let tmp = tempfile::tempdir().unwrap();
    for compression in [Compression::None, Compression::Zstd] {
        let dir = tmp.path().join(format!("damaged-{compression:?}"));
        write_bag(
            &dir,
            WriteOptions {
                chunk_size: 16 << 10,
                compression,
                ..WriteOptions::default()
            },
            1500,
        );
        let file = dir.join(format!("damaged-{compression:?}_0.mcap"));
        let full = std::fs::read(&file).unwrap();
        let (mut compared, mut failed) = (0, 0);
        for pos in (0..full.len() - 8).step_by(409) {
            for value in [u64::MAX, 3] {
                let mut bad = full.clone();
                bad[pos..pos + 8].copy_from_slice(&value.to_le_bytes());
                std::fs::write(&file, &bad).unwrap();
                let Ok(b) = Bag::open(&dir) else { continue };
                let b = Arc::new(b);
                // Messages compared as they are, errors by their text (cheaper than `Debug`).
                let text = |m: tactile_bag::Result<Message>| m.map_err(|e| e.to_string());
                let plain: Vec<_> = b.messages().unwrap().map(text).collect();
                failed += usize::from(plain.last().is_some_and(Result::is_err));
                let ahead: Vec<_> = b.read_ahead(None).unwrap().map(text).collect();
                let first_difference = ahead.iter().zip(&plain).position(|(a, p)| a != p);
                assert!(
                    ahead == plain,
                    "{compression:?}, {value} at {pos}: {} against {} items, first differing \
                     item {first_difference:?}, last {:?} against {:?}",
                    ahead.len(),
                    plain.len(),
                    ahead.last().map(|m| m.as_ref().map(|m| m.log_time_ns)),
                    plain.last().map(|m| m.as_ref().map(|m| m.log_time_ns)),
                );
                compared += 1;
            }
        }
        std::fs::write(&file, &full).unwrap();
        eprintln!("{compression:?}: {compared} damaged files compared, {failed} of them failing");
        assert!(
            compared > 100 && failed > 20,
            "{compression:?}: {compared} compared, {failed} failed"
        );
    }
}
