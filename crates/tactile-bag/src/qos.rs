//! Text helpers for what rosbag2 stores beside the messages.

/// `RMW_DURATION_INFINITE` as rosbag2 writes it (`sec`, `nsec`).
const INFINITE: &str = "    sec: 9223372036\n    nsec: 854775807";

/// rosbag2's `offered_qos_profiles` text for one publisher, in the version-9 form
/// (`serialize_rclcpp_qos_vector`, policy names rather than numbers): keep-last 10, volatile,
/// automatic liveliness, infinite durations; `reliable` or `best_effort` (ROS `SensorDataQoS`).
pub fn default_qos_profile_yaml(reliable: bool) -> String {
    let reliability = if reliable { "reliable" } else { "best_effort" };
    format!(
        "- history: keep_last\n  depth: 10\n  reliability: {reliability}\n  durability: volatile\n  \
         deadline:\n{INFINITE}\n  lifespan:\n{INFINITE}\n  liveliness: automatic\n  \
         liveliness_lease_duration:\n{INFINITE}\n  avoid_ros_namespace_conventions: false"
    )
}

/// Joins a `.msg` text and its dependencies the way rosbag2 stores a full `ros2msg`
/// definition (`LocalMessageDefinitionSource::get_full_text`): the main text, then for each
/// dependency a newline, a line of 80 `=`, a line `MSG: pkg/Name`, and its text.
/// `deps` are `(name, text)` pairs, e.g. `("xela_server_ros2/SensorFull", "...")`, each
/// listed once, in the order rosbag2 would visit them (depth-first).
pub fn concat_message_definitions(main: &str, deps: &[(&str, &str)]) -> String {
    let mut out = String::from(main);
    for (name, text) in deps {
        out.push('\n');
        out.push_str(&"=".repeat(80));
        out.push_str("\nMSG: ");
        out.push_str(name);
        out.push('\n');
        out.push_str(text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_is_a_yaml_list_of_one_profile() {
        for reliable in [true, false] {
            let text = default_qos_profile_yaml(reliable);
            let v: serde_yaml_ng::Value = serde_yaml_ng::from_str(&text).unwrap();
            let list = v.as_sequence().unwrap();
            assert_eq!(list.len(), 1);
            let want = if reliable { "reliable" } else { "best_effort" };
            assert_eq!(list[0]["reliability"].as_str(), Some(want));
            assert_eq!(list[0]["deadline"]["sec"].as_u64(), Some(9_223_372_036));
        }
    }

    #[test]
    fn definitions_are_joined_like_rosbag2() {
        let text = concat_message_definitions("Taxel[] taxels", &[("pkg/Taxel", "uint16 x")]);
        let bar = "=".repeat(80);
        assert_eq!(
            text,
            format!("Taxel[] taxels\n{bar}\nMSG: pkg/Taxel\nuint16 x")
        );
        assert_eq!(concat_message_definitions("int32 a\n", &[]), "int32 a\n");
    }
}
