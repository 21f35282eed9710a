//! ROS 2 message types for tactile, and the plain-CDR codec they are read and written with.
//!
//! The types are generated at build time from the `.msg` files of `msgs/tactile_msgs/msg`
//! (this project's interface package) and `msgs/reference/<pkg>/msg` (upstream definitions
//! kept for code generation only), so they cannot drift from the definitions. Each package is
//! a module with a `msg` submodule, as in ROS: [`xela_server_ros2::msg::SensStream`],
//! [`sensor_msgs::msg::JointState`], [`tactile_msgs::msg::TactileInference`], ...
//!
//! Every message implements [`RosMessage`]: its ROS type name, its complete `ros2msg`
//! definition (as rosbag2 stores it), and CDR decoding and encoding. The structs also derive
//! serde, with fields in `.msg` order, so serde-based CDR (ros2-client) gives the same bytes.
//!
//! This crate does no I/O.
//!
//! ```
//! use tactile_msgs::{cdr::Endian, sensor_msgs::msg::JointState, RosMessage};
//! let js = JointState { name: vec!["ah_joint00".into()], position: vec![0.5], ..Default::default() };
//! let bytes = js.encode_cdr(Endian::Little);
//! assert_eq!(JointState::decode_cdr(&bytes).unwrap(), js);
//! ```

pub mod cdr;

use cdr::{CdrReader, CdrWriter, Endian, Limits};

/// A ROS 2 message type with a plain-CDR encoding.
pub trait RosMessage: Sized {
    /// The ROS type name, e.g. `"xela_server_ros2/msg/SensStream"`.
    const TYPE_NAME: &'static str;
    /// The complete definition in rosbag2's `ros2msg` encoding: this message's `.msg` text,
    /// then each dependency (recursively, each once, depth-first, sorted by name within a
    /// message) after `"\n"`, a line of 80 `=` and a line `MSG: <type as written>`.
    const DEFINITION: &'static str;
    /// `(field name, field type as written in the .msg)`, in order.
    const FIELDS: &'static [(&'static str, &'static str)];
    /// A lower bound of the encoded size in bytes (at least 1), used to refuse sequence
    /// counts the remaining input cannot hold before allocating.
    const CDR_MIN_SIZE: usize;

    /// Reads the message from the reader's position (no header).
    fn read_cdr(r: &mut CdrReader<'_>) -> cdr::Result<Self>;
    /// Appends the message at the writer's position (no header).
    fn write_cdr(&self, w: &mut CdrWriter);

    /// Decodes a CDR payload with its encapsulation header, with default [`Limits`].
    /// Trailing bytes (padding) are ignored.
    fn decode_cdr(bytes: &[u8]) -> cdr::Result<Self> {
        Self::decode_cdr_with(bytes, &Limits::default())
    }

    /// Decodes a CDR payload with its encapsulation header. Trailing bytes are ignored.
    fn decode_cdr_with(bytes: &[u8], limits: &Limits) -> cdr::Result<Self> {
        let mut r = CdrReader::new(bytes, limits)?;
        Self::read_cdr(&mut r)
    }

    /// Encodes the message with an encapsulation header (options zero, no trailing padding).
    fn encode_cdr(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian);
        self.write_cdr(&mut w);
        w.finish()
    }
}

include!(concat!(env!("OUT_DIR"), "/msgs.rs"));

/// The DDS type name of a ROS type: `pkg/msg/Name` -> `pkg::msg::dds_::Name_`.
/// `None` unless the name has exactly three non-empty parts.
pub fn dds_type_name(ros_type: &str) -> Option<String> {
    let mut parts = ros_type.split('/');
    let (Some(pkg), Some(kind), Some(name), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return None;
    };
    if pkg.is_empty() || kind.is_empty() || name.is_empty() {
        return None;
    }
    Some(format!("{pkg}::{kind}::dds_::{name}_"))
}

/// The complete `ros2msg` definition of a known type, by `pkg/msg/Name` (or `pkg/Name`).
pub fn definition_for(type_name: &str) -> Option<&'static str> {
    let full;
    let key = match type_name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, name] => {
            full = format!("{pkg}/msg/{name}");
            full.as_str()
        }
        _ => type_name,
    };
    REGISTRY.iter().find(|(t, _)| *t == key).map(|(_, d)| *d)
}

/// The `pkg/msg/Name` of every generated type, sorted.
pub fn known_types() -> impl Iterator<Item = &'static str> {
    REGISTRY.iter().map(|(t, _)| *t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dds_names() {
        assert_eq!(
            dds_type_name("xela_server_ros2/msg/SensStream").as_deref(),
            Some("xela_server_ros2::msg::dds_::SensStream_")
        );
        assert_eq!(dds_type_name("std_msgs/Header"), None);
        assert_eq!(dds_type_name("a/msg/b/c"), None);
        assert_eq!(dds_type_name("a//b"), None);
    }

    #[test]
    fn registry_lists_every_type() {
        let all: Vec<_> = known_types().collect();
        assert_eq!(all.len(), 17);
        for t in &all {
            assert!(definition_for(t).is_some(), "{t}");
        }
        assert_eq!(
            definition_for("std_msgs/String"),
            Some(std_msgs::msg::String::DEFINITION)
        );
        assert_eq!(definition_for("nope/msg/Nope"), None);
    }
}
