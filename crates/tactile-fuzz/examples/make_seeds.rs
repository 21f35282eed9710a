//! Writes the seed corpora of the fuzz targets into `fuzz/seeds/<target>/` from the
//! project's fixtures (the demo recording, the bundled layout) and the upstream rosbag2 bags
//! in `../shared/fixtures`: `cargo run -p tactile-fuzz --example make_seeds`.
//! The seeds are committed; rerun this after a format change.

use std::path::{Path, PathBuf};

use tactile_bag::Bag;
use tactile_msgs::cdr::Endian;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn put(target: &str, name: &str, data: &[u8]) -> anyhow::Result<()> {
    let dir = root().join("fuzz/seeds").join(target);
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join(name), data)?;
    Ok(())
}

fn copy(target: &str, name: &str, from: &Path) -> anyhow::Result<()> {
    put(target, name, &std::fs::read(from)?)
}

fn main() -> anyhow::Result<()> {
    use ::tactile_msgs::*;
    // Messages of a demo trial: SensStream and JointState as recorded.
    let bag = Bag::open(root().join("models/demo/bowl_00"))?;
    let tactile = bag
        .topic_index("/xServTopic")
        .ok_or_else(|| anyhow::anyhow!("no /xServTopic"))?;
    let joints = bag
        .topic_index("/joint_states")
        .ok_or_else(|| anyhow::anyhow!("no /joint_states"))?;
    let mut records = vec![0u8]; // driver: policy byte 0 (drop, reject, allegro-ros2)
    let (mut t_seen, mut j_seen) = (0, 0);
    let mut last_ns = 0u64;
    for m in bag.messages()?.take(40) {
        let m = m?;
        let kind = if m.topic == tactile {
            0u8
        } else if m.topic == joints {
            1
        } else {
            continue;
        };
        if kind == 0 && t_seen < 2 {
            put("cdr_sens_stream", &format!("demo_{t_seen}"), &m.data)?;
            let mut d = vec![11u8];
            d.extend_from_slice(&m.data);
            put("cdr_messages", &format!("sens_stream_{t_seen}"), &d)?;
            t_seen += 1;
        }
        if kind == 1 && j_seen < 2 {
            put("cdr_joint_state", &format!("demo_{j_seen}"), &m.data)?;
            let mut d = vec![5u8];
            d.extend_from_slice(&m.data);
            put("cdr_messages", &format!("joint_state_{j_seen}"), &d)?;
            j_seen += 1;
        }
        let step = if last_ns == 0 {
            0
        } else {
            ((m.log_time_ns - last_ns) / 1_000_000).min(199) as u8
        };
        last_ns = m.log_time_ns;
        records.extend_from_slice(&[kind, step]);
        records.extend_from_slice(&(m.data.len() as u16).to_le_bytes());
        records.extend_from_slice(&m.data);
    }
    put("driver", "demo_40_messages", &records)?;
    records[0] = 1; // zero-fill missing patches
    put("driver", "demo_40_messages_zero_fill", &records)?;

    // Every other type: its default value, in both byte orders.
    macro_rules! defaults {
        ($($pick:literal $t:ty),*) => {$(
            for (e, tag) in [(Endian::Little, "le"), (Endian::Big, "be")] {
                let mut d = vec![$pick];
                d.extend_from_slice(&<$t>::default().encode_cdr(e));
                put("cdr_messages", &format!("{}_default_{tag}", $pick), &d)?;
            }
        )*};
    }
    defaults!(0 builtin_interfaces::msg::Time, 1 diagnostic_msgs::msg::DiagnosticArray,
        2 diagnostic_msgs::msg::DiagnosticStatus, 3 diagnostic_msgs::msg::KeyValue,
        4 rosgraph_msgs::msg::Clock, 6 std_msgs::msg::Header, 7 std_msgs::msg::String,
        8 vision_msgs::msg::Classification, 9 vision_msgs::msg::ObjectHypothesis,
        10 xela_server_ros2::msg::Forces, 12 xela_server_ros2::msg::SensorFull,
        13 xela_server_ros2::msg::Taxel, 14 ::tactile_msgs::tactile_msgs::msg::HandFrame,
        15 ::tactile_msgs::tactile_msgs::msg::TactileInference);

    // Bags written by rosbag2 itself.
    let up = root().join("../shared/fixtures/rosbag2-upstream");
    copy(
        "bag_mcap",
        "talker.mcap",
        &up.join("mcap/talker/talker.mcap"),
    )?;
    copy(
        "bag_mcap",
        "cdr_test_0.mcap",
        &up.join("mcap/cdr_test/cdr_test_0.mcap"),
    )?;
    copy("bag_mcap", "wbag_0.mcap", &up.join("mcap/wbag/wbag_0.mcap"))?;
    copy(
        "bag_sqlite",
        "talker.db3",
        &up.join("sqlite3/talker/talker.db3"),
    )?;
    copy(
        "bag_sqlite",
        "cdr_test_0.db3",
        &up.join("sqlite3/cdr_test/cdr_test_0.db3"),
    )?;
    for (name, rel) in [
        ("mcap_talker", "mcap/talker"),
        ("mcap_cdr_test", "mcap/cdr_test"),
        ("mcap_wbag", "mcap/wbag"),
        ("sqlite3_talker", "sqlite3/talker"),
    ] {
        let text = std::fs::read_to_string(up.join(rel).join("metadata.yaml"))?;
        put("bag_metadata", &format!("{name}.yaml"), text.as_bytes())?;
        // The same, naming the file the fuzz harness puts beside it.
        let named = text
            .lines()
            .map(|l| {
                if l.trim_start().starts_with("- ") && (l.contains(".mcap") || l.contains(".db3")) {
                    let indent = &l[..l.len() - l.trim_start().len()];
                    format!("{indent}- fuzz_0.mcap")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        put(
            "bag_metadata",
            &format!("{name}_fuzz_0.yaml"),
            named.as_bytes(),
        )?;
    }
    let demo_meta = std::fs::read(root().join("models/demo/bowl_00/metadata.yaml"))?;
    put("bag_metadata", "demo_bowl_00.yaml", &demo_meta)?;

    // Label manifests.
    copy(
        "manifest",
        "demo_trials.csv",
        &root().join("models/demo/trials.csv"),
    )?;
    put(
        "manifest",
        "properties.csv",
        b"bag,heaviness,softness,slipperiness\nt0,low,high,medium\n# comment\nt1,medium,low,high\n",
    )?;

    // Model files: a small untrained model of each task (narrow layers), whole and as its
    // header only (the interesting part for a mutator).
    let layout = tactile_layout::Layout::default_layout()?;
    for (task, labels, arch) in [
        (
            tactile_model::Task::Object,
            vec!["a".to_string(), "b".to_string()],
            tactile_model::Arch::IV,
        ),
        (
            tactile_model::Task::Properties,
            tactile_dataset::PROPERTY_LABELS
                .iter()
                .map(|s| s.to_string())
                .collect(),
            tactile_model::Arch::I,
        ),
    ] {
        let config = tactile_model::NetConfig {
            channels: [2, 2, 2],
            fc1: 4,
            ..tactile_model::NetConfig::new(arch, labels.len())
        };
        let m = tactile_model::Model::new_random(
            &layout,
            config,
            task,
            labels,
            7,
            &candle_core::Device::Cpu,
        )?;
        let bytes = m.to_bytes()?;
        let name = format!("{}_{}", task.as_str(), arch.name());
        put("model_file", &format!("{name}.safetensors"), &bytes)?;
        let header_len = u64::from_le_bytes(bytes[..8].try_into()?) as usize;
        put(
            "model_file",
            &format!("{name}_header_only.safetensors"),
            &bytes[..8 + header_len],
        )?;
    }
    println!("seeds written to {}", root().join("fuzz/seeds").display());
    Ok(())
}
