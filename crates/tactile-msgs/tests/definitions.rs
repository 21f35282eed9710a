//! Checks the generated types against the `.msg` files, read independently of build.rs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use tactile_msgs::RosMessage;

type Entry = (
    &'static str,
    &'static [(&'static str, &'static str)],
    &'static str,
);

macro_rules! entries {
    ($($p:ident::$n:ident),* $(,)?) => {
        vec![$((
            <tactile_msgs::$p::msg::$n as RosMessage>::TYPE_NAME,
            <tactile_msgs::$p::msg::$n as RosMessage>::FIELDS,
            <tactile_msgs::$p::msg::$n as RosMessage>::DEFINITION,
        )),*]
    };
}

fn generated() -> Vec<Entry> {
    entries![
        builtin_interfaces::Time,
        diagnostic_msgs::DiagnosticArray,
        diagnostic_msgs::DiagnosticStatus,
        diagnostic_msgs::KeyValue,
        rosgraph_msgs::Clock,
        sensor_msgs::Image,
        sensor_msgs::JointState,
        std_msgs::Header,
        std_msgs::String,
        tactile_msgs::HandFrame,
        tactile_msgs::TactileInference,
        vision_msgs::Classification,
        vision_msgs::ObjectHypothesis,
        xela_server_ros2::Forces,
        xela_server_ros2::SensStream,
        xela_server_ros2::SensorFull,
        xela_server_ros2::Taxel,
    ]
}

/// `pkg/msg/Name` -> file text, for every .msg file of the project.
fn msg_files() -> BTreeMap<String, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../msgs");
    let mut dirs: Vec<PathBuf> = vec![root.join("tactile_msgs")];
    for e in std::fs::read_dir(root.join("reference")).unwrap() {
        let p = e.unwrap().path();
        if p.join("msg").is_dir() {
            dirs.push(p);
        }
    }
    let mut out = BTreeMap::new();
    for d in dirs {
        let pkg = d.file_name().unwrap().to_str().unwrap().to_string();
        for e in std::fs::read_dir(d.join("msg")).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_stem().unwrap().to_str().unwrap().to_string();
            out.insert(
                format!("{pkg}/msg/{name}"),
                std::fs::read_to_string(&p).unwrap(),
            );
        }
    }
    out
}

/// Fields `(name, type)` of a .msg text: non-comment lines that are not constants.
fn fields(text: &str) -> Vec<(String, String)> {
    text.lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .filter(|l| !l.is_empty() && !l.contains('='))
        .map(|l| {
            let mut t = l.split_whitespace();
            let ty = t.next().unwrap().to_string();
            (t.next().unwrap().to_string(), ty)
        })
        .collect()
}

#[test]
fn fields_match_the_msg_files() {
    let files = msg_files();
    let gen = generated();
    let names: BTreeSet<&str> = gen.iter().map(|e| e.0).collect();
    let known: BTreeSet<&str> = tactile_msgs::known_types().collect();
    assert_eq!(names, known, "this test must list every generated type");
    assert_eq!(
        names,
        files.keys().map(String::as_str).collect(),
        "every .msg file is generated"
    );
    for (type_name, fs, _) in &gen {
        let expected = fields(&files[*type_name]);
        let got: Vec<(String, String)> = fs
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect();
        assert_eq!(got, expected, "{type_name}");
    }
}

#[test]
fn definitions_follow_rosbag2() {
    let files = msg_files();
    let sep = format!("\n{}\nMSG: ", "=".repeat(80));
    for (type_name, _, def) in generated() {
        assert_eq!(tactile_msgs::definition_for(type_name), Some(def));
        let mut parts = def.split(sep.as_str());
        assert_eq!(parts.next(), Some(files[type_name].as_str()), "{type_name}");
        let mut seen = BTreeSet::new();
        for part in parts {
            let (dep, text) = part.split_once('\n').unwrap();
            // rosbag2 names a dependency as written in the field type: `pkg/Name`.
            let (pkg, name) = dep.split_once('/').unwrap();
            assert!(!name.contains('/'), "{type_name}: {dep}");
            assert_eq!(
                text,
                files[&format!("{pkg}/msg/{name}")],
                "{type_name}: {dep}"
            );
            assert!(seen.insert(dep.to_string()), "{type_name}: {dep} twice");
        }
    }
}

#[test]
fn pinned_definitions() {
    use tactile_msgs::xela_server_ros2::msg::SensStream;
    let sep = "=".repeat(80);
    let expected = format!(
        "SensorFull[] sensors\n\
         \n{sep}\nMSG: xela_server_ros2/SensorFull\n\
         uint32 message\nfloat64 time\nstring model\nuint8 sensor_pos\nTaxel[] taxels\nForces[] forces\n\
         \n{sep}\nMSG: xela_server_ros2/Forces\n\
         float32 x\nfloat32 y\nfloat32 z\n\
         \n{sep}\nMSG: xela_server_ros2/Taxel\n\
         uint16 x\nuint16 y\nuint16 z\n"
    );
    assert_eq!(SensStream::DEFINITION, expected);

    // JointState: its text, then Header, then Header's Time (depth first).
    use tactile_msgs::sensor_msgs::msg::JointState;
    let d = JointState::DEFINITION;
    let h = d.find("MSG: std_msgs/Header\n").unwrap();
    let t = d.find("MSG: builtin_interfaces/Time\n").unwrap();
    assert!(h < t);
    assert_eq!(d.matches("MSG: ").count(), 2);
}
