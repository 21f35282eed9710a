//! Exercises every feature of the .msg generator on test-only messages
//! (`tests/msg/tactile_test_msgs/msg`): all primitives, bounded strings and sequences, fixed
//! arrays, constants, default values, keywords, empty messages.

#![allow(clippy::approx_constant)]

use tactile_msgs::cdr::{CdrError, Endian};
// The generated code names these at the crate root.
use tactile_msgs::{builtin_interfaces, cdr, std_msgs, RosMessage};

include!(concat!(env!("OUT_DIR"), "/test_msgs.rs"));

use tactile_test_msgs::msg::{AllTypes, Arrays, Empty};

fn all_types() -> AllTypes {
    AllTypes {
        b: true,
        by: 0xfe,
        ch: b'x',
        i8v: -5,
        u8v: 200,
        i16v: -30000,
        u16v: 60000,
        i32v: -2_000_000_000,
        u32v: 4_000_000_000,
        i64v: i64::MIN,
        u64v: u64::MAX,
        f32v: 3.25,
        f64v: -1e200,
        s: "text".into(),
        bounded_s: "abcde".into(),
        header: std_msgs::msg::Header {
            stamp: builtin_interfaces::msg::Time { sec: 9, nanosec: 8 },
            frame_id: "f".into(),
        },
        t: builtin_interfaces::msg::Time {
            sec: -1,
            nanosec: 1,
        },
        e: Empty {},
        r#type: 42,
    }
}

fn arrays() -> Arrays {
    Arrays {
        bools: vec![true, false, true],
        bools_fixed: [false, true, true],
        bytes: vec![1, 2, 3, 4, 5],
        bytes_fixed: [9, 8],
        shorts_bounded: vec![-1, 2],
        doubles: vec![0.1, 0.2],
        doubles_fixed: [1.0, 2.0, 3.0],
        strings: vec!["a".into(), "".into()],
        bounded_strings: vec!["abcd".into()],
        strings_fixed: ["x".into(), "yz".into()],
        headers: vec![std_msgs::msg::Header::default(); 2],
        empties: [Empty {}, Empty {}],
        nested: vec![all_types(), AllTypes::default()],
        alignment_check: -1,
    }
}

fn check<M: RosMessage + PartialEq + std::fmt::Debug>(m: &M) {
    for endian in [Endian::Little, Endian::Big] {
        let bytes = m.encode_cdr(endian);
        assert_eq!(&M::decode_cdr(&bytes).unwrap(), m);
        for len in 0..bytes.len() {
            assert!(M::decode_cdr(&bytes[..len]).is_err(), "prefix {len}");
        }
    }
}

#[test]
fn round_trips() {
    check(&all_types());
    check(&AllTypes::default());
    check(&arrays());
    check(&Arrays::default());
    check(&Empty {});
}

#[test]
fn empty_message_is_one_byte() {
    assert_eq!(Empty {}.encode_cdr(Endian::Little), [0, 1, 0, 0, 0]);
    assert_eq!(Empty::CDR_MIN_SIZE, 1);
}

#[test]
fn constants() {
    assert_eq!(AllTypes::FLAG.to_string(), "true");
    assert_eq!(AllTypes::B, 50u8);
    assert_eq!(AllTypes::C, 100u8);
    assert_eq!(AllTypes::I8_MIN, i8::MIN);
    assert_eq!(AllTypes::U64_MAX, u64::MAX);
    assert_eq!(AllTypes::HALF, 0.5f32);
    assert_eq!(AllTypes::ONE, 1.0f64);
    assert_eq!(AllTypes::GREETING, "hello # not a comment");
    // Constants are not fields; the default value is not a field either.
    assert_eq!(AllTypes::FIELDS.len(), 19);
    assert_eq!(AllTypes::FIELDS[12], ("f64v", "float64"));
    assert_eq!(AllTypes::FIELDS[14], ("bounded_s", "string<=5"));
    assert_eq!(AllTypes::FIELDS[18], ("type", "int32"));
    assert_eq!(Arrays::FIELDS[8], ("bounded_strings", "string<=4[<=2]"));
}

#[test]
fn bounds_are_enforced_on_read() {
    let mut m = all_types();
    m.bounded_s = "abcdef".into();
    assert_eq!(
        AllTypes::decode_cdr(&m.encode_cdr(Endian::Little)),
        Err(CdrError::BoundExceeded { len: 6, bound: 5 })
    );
    let mut a = arrays();
    a.shorts_bounded = vec![1, 2, 3, 4];
    assert_eq!(
        Arrays::decode_cdr(&a.encode_cdr(Endian::Big)),
        Err(CdrError::BoundExceeded { len: 4, bound: 3 })
    );
    let mut a = arrays();
    a.bounded_strings = vec!["abcde".into()];
    assert_eq!(
        Arrays::decode_cdr(&a.encode_cdr(Endian::Big)),
        Err(CdrError::BoundExceeded { len: 5, bound: 4 })
    );
}

#[test]
fn invalid_bool_is_rejected() {
    let mut bytes = all_types().encode_cdr(Endian::Little);
    bytes[4] = 2;
    assert_eq!(
        AllTypes::decode_cdr(&bytes),
        Err(CdrError::InvalidBool { value: 2, at: 4 })
    );
}

#[test]
fn definition_includes_dependencies_once() {
    let d = Arrays::DEFINITION;
    // Sorted as rosbag2's std::set: same-package names are prefixed with the package.
    let names: Vec<&str> = d.lines().filter_map(|l| l.strip_prefix("MSG: ")).collect();
    assert_eq!(
        names,
        [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "tactile_test_msgs/AllTypes",
            "tactile_test_msgs/Empty",
        ]
    );
}
