//! Bags written by rosbag2 itself (`shared/fixtures/rosbag2-upstream`, see its README).

use std::collections::BTreeMap;
use std::path::PathBuf;

use tactile_bag::{Bag, Storage};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/rosbag2-upstream")
}

/// Iterates every message: checks log-time order and the CDR encapsulation header, and
/// returns the count per topic name.
fn read_all(bag: &Bag) -> BTreeMap<String, u64> {
    let mut counts: BTreeMap<String, u64> =
        bag.topics().iter().map(|t| (t.name.clone(), 0)).collect();
    let mut last = 0u64;
    for m in bag.messages().unwrap() {
        let m = m.unwrap();
        assert!(
            m.log_time_ns >= last,
            "out of order: {} < {last}",
            m.log_time_ns
        );
        last = m.log_time_ns;
        assert!(m.data.len() >= 4, "message shorter than a CDR header");
        // Encapsulation kind: 00 00 .. 00 0b (CDR, PL_CDR, CDR2 ...), little or big endian.
        assert_eq!(m.data[0], 0, "bad CDR encapsulation {:02x?}", &m.data[..4]);
        assert!(
            m.data[1] <= 0x0b,
            "bad CDR encapsulation {:02x?}",
            &m.data[..4]
        );
        *counts
            .entry(bag.topics()[m.topic].name.clone())
            .or_default() += 1;
    }
    counts
}

fn counts_of(pairs: &[(&str, u64)]) -> BTreeMap<String, u64> {
    pairs.iter().map(|(n, c)| (n.to_string(), *c)).collect()
}

fn check_topic_counts_match(bag: &Bag, counted: &BTreeMap<String, u64>) {
    for t in bag.topics() {
        assert_eq!(counted[&t.name], t.message_count, "topic {}", t.name);
    }
    assert_eq!(counted.values().sum::<u64>(), bag.message_count());
}

fn type_of<'a>(bag: &'a Bag, name: &str) -> &'a str {
    let i = bag.topic_index(name).unwrap();
    &bag.topics()[i].type_name
}

const TALKER: &[(&str, u64)] = &[("/topic", 10), ("/rosout", 10), ("/parameter_events", 0)];
const CDR_TEST: &[(&str, u64)] = &[("/array_topic", 4), ("/test_topic", 3)];

fn check_talker(bag: &Bag) {
    let counted = read_all(bag);
    assert_eq!(counted, counts_of(TALKER));
    check_topic_counts_match(bag, &counted);
    assert_eq!(type_of(bag, "/topic"), "std_msgs/msg/String");
    assert_eq!(type_of(bag, "/rosout"), "rcl_interfaces/msg/Log");
    assert_eq!(
        type_of(bag, "/parameter_events"),
        "rcl_interfaces/msg/ParameterEvent"
    );
}

fn check_cdr_test(bag: &Bag) {
    let counted = read_all(bag);
    assert_eq!(counted, counts_of(CDR_TEST));
    check_topic_counts_match(bag, &counted);
    assert_eq!(type_of(bag, "/array_topic"), "test_msgs/msg/Arrays");
    assert_eq!(type_of(bag, "/test_topic"), "test_msgs/msg/BasicTypes");
}

#[test]
fn mcap_talker_folder() {
    let bag = Bag::open(fixtures().join("mcap/talker")).unwrap();
    assert_eq!(bag.storage(), Storage::Mcap);
    assert_eq!(bag.storage().to_string(), "mcap");
    assert_eq!(bag.metadata_version(), Some(4));
    assert_eq!(bag.files().len(), 1);
    assert_eq!(bag.start_time_ns(), Some(1_585_866_235_112_411_371));
    assert_eq!(bag.duration_ns(), 4_531_096_768);
    check_talker(&bag);
    let topic = &bag.topics()[bag.topic_index("/topic").unwrap()];
    assert!(topic.offered_qos_profiles.starts_with("- history: 3"));
}

#[test]
fn sqlite_talker_folder() {
    let bag = Bag::open(fixtures().join("sqlite3/talker")).unwrap();
    assert_eq!(bag.storage(), Storage::Sqlite3);
    assert_eq!(bag.storage().to_string(), "sqlite3");
    assert_eq!(bag.metadata_version(), Some(4));
    check_talker(&bag);
}

#[test]
fn mcap_cdr_test_folder() {
    let bag = Bag::open(fixtures().join("mcap/cdr_test")).unwrap();
    assert_eq!(bag.storage(), Storage::Mcap);
    assert_eq!(bag.metadata_version(), Some(7));
    check_cdr_test(&bag);
    let t = &bag.topics()[bag.topic_index("/test_topic").unwrap()];
    let def = t.message_definition.as_deref().unwrap();
    assert!(def.contains("bool bool_value"), "{def}");
}

#[test]
fn sqlite_cdr_test_folder() {
    let bag = Bag::open(fixtures().join("sqlite3/cdr_test")).unwrap();
    assert_eq!(bag.storage(), Storage::Sqlite3);
    assert_eq!(bag.metadata_version(), Some(7));
    check_cdr_test(&bag);
}

#[test]
fn mcap_wbag_split_over_five_files() {
    let bag = Bag::open(fixtures().join("mcap/wbag")).unwrap();
    assert_eq!(bag.files().len(), 5);
    assert_eq!(bag.topics().len(), 8);
    assert_eq!(bag.message_count(), 6074);
    let counted = read_all(&bag);
    check_topic_counts_match(&bag, &counted);
    assert_eq!(counted["AAA"], 804);
    assert_eq!(counted["HHH"], 726);
    for t in bag.topics() {
        assert_eq!(t.type_name, "std_msgs/msg/String");
    }
}

#[test]
fn filtered_messages() {
    let bag = Bag::open(fixtures().join("mcap/wbag")).unwrap();
    let a = bag.topic_index("AAA").unwrap();
    let c = bag.topic_index("CCC").unwrap();
    let mut n = 0;
    for m in bag.messages_filtered(&[a, c]).unwrap() {
        let m = m.unwrap();
        assert!(m.topic == a || m.topic == c);
        n += 1;
    }
    assert_eq!(n, 804 + 742);
    assert!(bag.messages_filtered(&[99]).is_err());
}

#[test]
fn single_files_opened_directly() {
    let talker_mcap = Bag::open(fixtures().join("mcap/talker/talker.mcap")).unwrap();
    assert_eq!(talker_mcap.storage(), Storage::Mcap);
    assert_eq!(talker_mcap.metadata_version(), None);
    let counted = read_all(&talker_mcap);
    check_topic_counts_match(&talker_mcap, &counted);
    assert_eq!(counted["/topic"], 10);
    assert_eq!(counted["/rosout"], 10);
    assert_eq!(counted.values().sum::<u64>(), 20);

    let talker_db3 = Bag::open(fixtures().join("sqlite3/talker/talker.db3")).unwrap();
    assert_eq!(talker_db3.storage(), Storage::Sqlite3);
    check_talker(&talker_db3);
    assert_eq!(talker_db3.ros_distro(), Some("rolling"));
    assert!(talker_db3.start_time_ns().is_some());

    let cdr_mcap = Bag::open(fixtures().join("mcap/cdr_test/cdr_test_0.mcap")).unwrap();
    check_cdr_test(&cdr_mcap);
    let cdr_db3 = Bag::open(fixtures().join("sqlite3/cdr_test/cdr_test_0.db3")).unwrap();
    check_cdr_test(&cdr_db3);

    let w0 = Bag::open(fixtures().join("mcap/wbag/wbag_0.mcap")).unwrap();
    let counted = read_all(&w0);
    check_topic_counts_match(&w0, &counted);
    assert!(w0.message_count() > 0);
}

#[test]
fn folder_without_metadata_yaml() {
    let tmp = tempfile::tempdir().unwrap();
    for i in 0..5 {
        let name = format!("wbag_{i}.mcap");
        std::fs::copy(
            fixtures().join("mcap/wbag").join(&name),
            tmp.path().join(&name),
        )
        .unwrap();
    }
    let bag = Bag::open(tmp.path()).unwrap();
    assert_eq!(bag.metadata_version(), None);
    assert_eq!(bag.message_count(), 6074);
    let counted = read_all(&bag);
    check_topic_counts_match(&bag, &counted);
}

#[test]
fn mcap_and_sqlite_talker_agree_on_times() {
    let a = Bag::open(fixtures().join("mcap/talker")).unwrap();
    let b = Bag::open(fixtures().join("sqlite3/talker")).unwrap();
    assert_eq!(a.start_time_ns(), b.start_time_ns());
    assert_eq!(a.end_time_ns(), b.end_time_ns());
}
