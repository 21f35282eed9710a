//! rcl's command-line arguments, as `ros2 run` and launch_ros pass them: everything between
//! `--ros-args` and `--` (or the end). What each flag does follows rcl (`rcl/arguments.c`):
//!
//! - `-p` / `--param [NODE:]NAME:=VALUE`: a parameter, VALUE read as YAML;
//! - `--params-file FILE`: rcl's parameter YAML: node-name keys (`/**`, `/*`, the node's fully
//!   qualified name, wildcards inside names), each with a `ros__parameters` dictionary whose
//!   nested dictionaries are flattened with dots;
//! - `-r` / `--remap [NODE:]FROM:=TO`: a topic or service remap, or `__node`, `__name`, `__ns`;
//! - `--log-level [LOGGER:=]LEVEL`: the level of all loggers or of one (debug, info, warn,
//!   error, fatal, unset);
//! - `--enable-`/`--disable-` `rosout-logs`, `stdout-logs`, `external-lib-logs`;
//! - `-e` / `--enclave NAME`: the security enclave, used when `ROS_SECURITY_ENABLE=true`
//!   ([`crate::security`]);
//! - `--log-config-file`, `--log-file-name`: refused, with the reason (tactile logs through
//!   `tracing`, to stderr and `/rosout`, not through a logging library's files).
//!
//! Rules apply in the order they appear, so that a later `-p` wins over an earlier params file
//! and the other way round, as in rcl. Anything else inside `--ros-args` is refused, naming it.

use std::path::{Path, PathBuf};

use crate::{NodeConfig, Result, RosError};

/// A ROS logging severity (`--log-level`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    Debug,
    Info,
    Warn,
    Error,
    Fatal,
    /// Inherit the parent's level.
    Unset,
}

impl LogLevel {
    pub fn parse(s: &str) -> Option<LogLevel> {
        match s.to_ascii_lowercase().as_str() {
            "debug" => Some(LogLevel::Debug),
            "info" => Some(LogLevel::Info),
            "warn" | "warning" => Some(LogLevel::Warn),
            "error" => Some(LogLevel::Error),
            "fatal" => Some(LogLevel::Fatal),
            "unset" => Some(LogLevel::Unset),
            _ => None,
        }
    }

    /// The `tracing` level it shows (`fatal` is `error`: tracing has none above); `None` for
    /// `unset`.
    pub fn tracing_directive(self) -> Option<&'static str> {
        match self {
            LogLevel::Debug => Some("debug"),
            LogLevel::Info => Some("info"),
            LogLevel::Warn => Some("warn"),
            LogLevel::Error | LogLevel::Fatal => Some("error"),
            LogLevel::Unset => None,
        }
    }
}

/// Where the logs go and at which levels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogSettings {
    /// `--log-level LEVEL`: every logger's level.
    pub level: Option<LogLevel>,
    /// `--log-level NAME:=LEVEL`, in order.
    pub loggers: Vec<(String, LogLevel)>,
    /// Logs on stderr (rcl's console, "stdout" logs).
    pub stdout: bool,
    /// Logs on `/rosout`.
    pub rosout: bool,
}

impl Default for LogSettings {
    fn default() -> Self {
        LogSettings {
            level: None,
            loggers: Vec::new(),
            stdout: true,
            rosout: true,
        }
    }
}

/// The targets of the project's own crates, which the node's logger stands for.
const OWN_TARGETS: [&str; 5] = [
    "tactile",
    "tactile_ros",
    "tactile_driver",
    "tactile_model",
    "tactile_layout",
];

impl LogSettings {
    /// The `tracing` filter directives: `default` (e.g. `warn,rustdds=off`) with its first,
    /// global directive replaced by `--log-level LEVEL`, then one directive per named logger.
    /// The node's own logger (`node_logger`, rcl's `ns.node`) names the project's crates; any
    /// other name is a `tracing` target, dots read as `::` (`rustdds`, `ros2_client`).
    pub fn filter_directives(&self, default: &str, node_logger: &str) -> String {
        let mut parts: Vec<String> = default.split(',').map(str::to_string).collect();
        if let Some(global) = self.level.and_then(LogLevel::tracing_directive) {
            match parts.iter().position(|p| !p.contains('=')) {
                Some(i) => parts[i] = global.to_string(),
                None => parts.insert(0, global.to_string()),
            }
        }
        for (name, level) in &self.loggers {
            let Some(level) = level.tracing_directive() else {
                continue;
            };
            if name == node_logger {
                parts.extend(OWN_TARGETS.iter().map(|t| format!("{t}={level}")));
            } else {
                parts.push(format!("{}={level}", name.replace('.', "::")));
            }
        }
        parts.join(",")
    }
}

/// One rule, in the order given.
#[derive(Debug, Clone, PartialEq)]
enum Rule {
    Param {
        node: Option<String>,
        name: String,
        value: String,
    },
    ParamsFile(PathBuf),
    Remap {
        node: Option<String>,
        from: String,
        to: String,
    },
}

/// The parsed ROS arguments of one command line.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RosArgs {
    rules: Vec<Rule>,
    pub log: LogSettings,
    /// `--enclave`.
    pub enclave: Option<String>,
}

fn config_error(reason: impl Into<String>) -> RosError {
    RosError::RosArgs {
        reason: reason.into(),
    }
}

fn value_of<'a>(flag: &str, it: &mut impl Iterator<Item = &'a String>) -> Result<&'a str> {
    it.next()
        .map(String::as_str)
        .ok_or_else(|| config_error(format!("ROS argument {flag} needs a value")))
}

/// `[NODE:]LEFT:=RIGHT`.
fn split_rule<'a>(flag: &str, text: &'a str) -> Result<(Option<&'a str>, &'a str, &'a str)> {
    let (left, right) = text.split_once(":=").ok_or_else(|| {
        config_error(format!(
            "ROS argument {flag} {text:?}: expected [node:]name:=value"
        ))
    })?;
    Ok(match left.split_once(':') {
        Some((node, name)) => (Some(node), name, right),
        None => (None, left, right),
    })
}

impl RosArgs {
    /// Parses a command line's arguments: ROS arguments between `--ros-args` and `--` (or
    /// the end, or the next `--ros-args`); anything outside them is refused (`tactile run`
    /// takes its own flags before them).
    pub fn parse(args: &[String]) -> Result<RosArgs> {
        let mut out = RosArgs::default();
        let mut it = args.iter();
        let mut in_ros = false;
        while let Some(a) = it.next() {
            let flag = a.as_str();
            if !in_ros {
                if flag == "--ros-args" {
                    in_ros = true;
                    continue;
                }
                return Err(config_error(format!(
                    "unexpected argument {flag:?} (tactile run takes its own flags, then --ros-args ...)"
                )));
            }
            match flag {
                "--ros-args" => {}
                "--" => in_ros = false,
                "-p" | "--param" => {
                    let text = value_of(flag, &mut it)?;
                    let (node, name, value) = split_rule(flag, text)?;
                    out.rules.push(Rule::Param {
                        node: node.map(str::to_string),
                        name: name.to_string(),
                        value: value.to_string(),
                    });
                }
                "--params-file" => {
                    out.rules
                        .push(Rule::ParamsFile(PathBuf::from(value_of(flag, &mut it)?)));
                }
                "-r" | "--remap" => {
                    let text = value_of(flag, &mut it)?;
                    let (node, from, to) = split_rule(flag, text)?;
                    out.rules.push(Rule::Remap {
                        node: node.map(str::to_string),
                        from: from.to_string(),
                        to: to.to_string(),
                    });
                }
                "--log-level" => {
                    let text = value_of(flag, &mut it)?;
                    let (logger, level) = match text.split_once(":=") {
                        Some((l, v)) => (Some(l), v),
                        None => (None, text),
                    };
                    let level = LogLevel::parse(level).ok_or_else(|| {
                        config_error(format!(
                            "--log-level {text:?}: the level is one of debug, info, warn, error, fatal, unset"
                        ))
                    })?;
                    match logger {
                        Some(l) => out.log.loggers.push((l.to_string(), level)),
                        None => out.log.level = Some(level),
                    }
                }
                "-e" | "--enclave" => out.enclave = Some(value_of(flag, &mut it)?.to_string()),
                "--enable-rosout-logs" => out.log.rosout = true,
                "--disable-rosout-logs" => out.log.rosout = false,
                "--enable-stdout-logs" => out.log.stdout = true,
                "--disable-stdout-logs" => out.log.stdout = false,
                // rcl's external library is the file logger (spdlog); tactile has none.
                "--enable-external-lib-logs" | "--disable-external-lib-logs" => {}
                "--log-config-file" | "--log-file-name" => {
                    return Err(config_error(format!(
                        "ROS argument {flag}: tactile writes no log files (it logs to stderr and /rosout; set levels with --log-level, or TACTILE_LOG)"
                    )))
                }
                other => {
                    return Err(config_error(format!(
                        "unknown ROS argument {other:?} (rcl's are -p/--param, --params-file, -r/--remap, --log-level, -e/--enclave, --enable-/--disable-rosout-logs, -stdout-logs, -external-lib-logs, and --)"
                    )))
                }
            }
        }
        Ok(out)
    }

    /// Applies the rules to `config`: first the node's name and namespace (`__node`,
    /// `__ns`), then the parameters and params files in order, then the topic remaps that
    /// are global or name this node. Returns warnings to log (parameters a wildcard params
    /// file holds for other nodes, which tactile does not declare).
    pub fn apply(&self, config: &mut NodeConfig) -> Result<Vec<String>> {
        if let Some(enclave) = &self.enclave {
            config.dds.enclave = Some(enclave.clone());
        }
        let original_name = config.node_name.clone();
        for rule in &self.rules {
            if let Rule::Remap { node, from, to } = rule {
                if node.as_deref().is_some_and(|n| n != original_name) {
                    continue;
                }
                match from.as_str() {
                    "__ns" => config.namespace = to.clone(),
                    "__node" | "__name" => config.node_name = to.clone(),
                    _ => {}
                }
            }
        }
        let fqn = crate::dds::resolve(&config.namespace, &config.node_name);
        let mut warnings = Vec::new();
        for rule in &self.rules {
            match rule {
                Rule::Param { node, name, value } => {
                    if node.as_deref().is_some_and(|n| n != config.node_name) {
                        continue;
                    }
                    config.set_param(name, &yaml_scalar_text(value))?;
                }
                Rule::ParamsFile(path) => {
                    for (key, name, value) in params_file(path)? {
                        if !node_key_matches(&key, &fqn) {
                            continue;
                        }
                        if key.contains('*') && !NodeConfig::is_parameter(&name) {
                            warnings.push(format!(
                                "{}: {key}: parameter {name:?} is not one of tactile's; ignored",
                                path.display()
                            ));
                            continue;
                        }
                        config
                            .set_param(&name, &value)
                            .map_err(|e| RosError::ConfigFile {
                                path: path.to_path_buf(),
                                reason: format!("{key}: {e}"),
                            })?;
                    }
                }
                Rule::Remap { node, from, to } => {
                    if from.starts_with("__")
                        || node.as_deref().is_some_and(|n| n != config.node_name)
                    {
                        continue;
                    }
                    config.remap.insert(from.clone(), to.clone());
                }
            }
        }
        Ok(warnings)
    }
}

/// The text form [`NodeConfig::set_param`] reads, from a `-p` value read as YAML: quotes
/// around a string go, lists stay `[a, b]`.
fn yaml_scalar_text(value: &str) -> String {
    match serde_yaml_ng::from_str::<serde_yaml_ng::Value>(value) {
        Ok(v @ serde_yaml_ng::Value::String(_)) | Ok(v @ serde_yaml_ng::Value::Sequence(_)) => {
            yaml_text(&v).unwrap_or_else(|| value.to_string())
        }
        _ => value.to_string(),
    }
}

/// A YAML value as parameter text; `None` for a mapping or a tagged value.
fn yaml_text(v: &serde_yaml_ng::Value) -> Option<String> {
    use serde_yaml_ng::Value;
    match v {
        Value::Null => Some(String::new()),
        Value::Bool(b) => Some(b.to_string()),
        Value::Number(n) => Some(n.to_string()),
        Value::String(s) => Some(s.clone()),
        Value::Sequence(items) => {
            let items: Option<Vec<String>> = items.iter().map(yaml_text).collect();
            Some(format!("[{}]", items?.join(",")))
        }
        Value::Mapping(_) | Value::Tagged(_) => None,
    }
}

/// The (node key, parameter name, value text) triples of an rcl parameter file, in file
/// order: `NODE: {ros__parameters: {a: {b: 1}}}` gives `(NODE, "a.b", "1")`.
pub fn params_file(path: &Path) -> Result<Vec<(String, String, String)>> {
    let text = std::fs::read_to_string(path).map_err(|e| RosError::io(path, e))?;
    params_yaml(&text).map_err(|reason| RosError::ConfigFile {
        path: path.to_path_buf(),
        reason,
    })
}

fn params_yaml(text: &str) -> std::result::Result<Vec<(String, String, String)>, String> {
    use serde_yaml_ng::Value;
    let doc: Value = serde_yaml_ng::from_str(text).map_err(|e| e.to_string())?;
    let Value::Mapping(nodes) = doc else {
        return Err("a params file is a mapping of node names".into());
    };
    let mut out = Vec::new();
    for (key, body) in &nodes {
        let key = key
            .as_str()
            .ok_or_else(|| format!("node key {key:?} is not a name"))?;
        let params = body
            .as_mapping()
            .and_then(|m| m.get("ros__parameters"))
            .ok_or_else(|| format!("{key}: expected a ros__parameters dictionary"))?;
        flatten(key, "", params, &mut out)?;
    }
    Ok(out)
}

fn flatten(
    key: &str,
    prefix: &str,
    v: &serde_yaml_ng::Value,
    out: &mut Vec<(String, String, String)>,
) -> std::result::Result<(), String> {
    match v {
        serde_yaml_ng::Value::Mapping(m) => {
            for (k, child) in m {
                let k = match k {
                    serde_yaml_ng::Value::String(s) => s.clone(),
                    other => {
                        yaml_text(other).ok_or_else(|| format!("{key}: bad name {other:?}"))?
                    }
                };
                let name = if prefix.is_empty() {
                    k
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(key, &name, child, out)?;
            }
            Ok(())
        }
        other => {
            let text = yaml_text(other)
                .ok_or_else(|| format!("{key}: {prefix}: not a parameter value"))?;
            out.push((key.to_string(), prefix.to_string(), text));
            Ok(())
        }
    }
}

/// Whether an rcl params-file node key names the node `fqn` (`/ns/name`): the key is made
/// absolute, `*` stands for one name token and `**` for any number of them (rcl's wildcards).
pub fn node_key_matches(key: &str, fqn: &str) -> bool {
    let key = crate::dds::absolute(key);
    let pattern: Vec<&str> = key.split('/').filter(|s| !s.is_empty()).collect();
    let name: Vec<&str> = fqn.split('/').filter(|s| !s.is_empty()).collect();
    fn matches(p: &[&str], n: &[&str]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some(&"**"), _) => matches(&p[1..], n) || (!n.is_empty() && matches(p, &n[1..])),
            (Some(t), Some(s)) => token_matches(t, s) && matches(&p[1..], &n[1..]),
            _ => false,
        }
    }
    matches(&pattern, &name)
}

/// One name token against one pattern token, `*` matching any run of characters.
fn token_matches(pattern: &str, s: &str) -> bool {
    match pattern.split_once('*') {
        None => pattern == s,
        Some((head, tail)) => {
            let Some(rest) = s.strip_prefix(head) else {
                return false;
            };
            (0..=rest.len())
                .filter(|&i| rest.is_char_boundary(i))
                .any(|i| token_matches(tail, &rest[i..]))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_string).collect()
    }

    #[test]
    fn what_launch_ros_passes_is_applied() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("params.yaml");
        std::fs::write(
            &file,
            "/**:\n  ros__parameters:\n    max_joint_age_ms: 20\n    use_sim_time: true\n    other_nodes_param: 3\n\
             /left/hand:\n  ros__parameters:\n    qos_depth: 7\n    interfaces: [127.0.0.1, loopback]\n    frame_id: \"palm\"\n",
        )
        .unwrap();
        let line = format!(
            "--ros-args -r __node:=hand -r __ns:=/left --params-file {} -p publish_hand_frame:=true -r hand:/xServTopic:=/left/xServTopic -r other:/joint_states:=/x -- ",
            file.display()
        );
        let ros = RosArgs::parse(&args(&line)).unwrap();
        let mut c = NodeConfig::default();
        let warnings = ros.apply(&mut c).unwrap();
        assert_eq!(
            (c.node_name.as_str(), c.namespace.as_str()),
            ("hand", "/left")
        );
        assert_eq!(c.max_joint_age_ms, 20.0);
        assert!(c.use_sim_time);
        assert_eq!(c.qos.depth, 7);
        assert_eq!(c.dds.interfaces, ["127.0.0.1", "loopback"]);
        assert_eq!(c.frame_id, "palm");
        assert!(c.publish_hand_frame);
        assert_eq!(c.topic("/xServTopic"), "/left/xServTopic");
        // A remap prefixed with another node's name is not this node's.
        assert_eq!(c.topic("/joint_states"), "/joint_states");
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains("other_nodes_param"), "{warnings:?}");
    }

    #[test]
    fn nested_dictionaries_flatten_with_dots() {
        let got = params_yaml(
            "/**:\n  ros__parameters:\n    a:\n      b: 1\n      c: [x, y]\n    d: 0.5\n",
        )
        .unwrap();
        let want = [
            ("/**", "a.b", "1"),
            ("/**", "a.c", "[x,y]"),
            ("/**", "d", "0.5"),
        ];
        assert_eq!(got.len(), want.len());
        for ((k, n, v), (wk, wn, wv)) in got.iter().zip(want) {
            assert_eq!((k.as_str(), n.as_str(), v.as_str()), (wk, wn, wv));
        }
        assert!(params_yaml("- 1\n").is_err());
        assert!(params_yaml("/**:\n  params: {}\n")
            .unwrap_err()
            .contains("ros__parameters"));
    }

    #[test]
    fn a_params_file_for_this_node_refuses_unknown_names() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.yaml");
        std::fs::write(
            &file,
            "tactile:\n  ros__parameters:\n    max_joint_age: 20\n",
        )
        .unwrap();
        let ros = RosArgs::parse(&args(&format!(
            "--ros-args --params-file {}",
            file.display()
        )))
        .unwrap();
        let e = ros
            .apply(&mut NodeConfig::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.yaml") && e.contains("max_joint_age"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn later_rules_win_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.yaml");
        std::fs::write(&file, "/**:\n  ros__parameters:\n    queue_depth: 8\n").unwrap();
        let f = file.display();
        let mut c = NodeConfig::default();
        RosArgs::parse(&args(&format!(
            "--ros-args -p queue_depth:=4 --params-file {f}"
        )))
        .unwrap()
        .apply(&mut c)
        .unwrap();
        assert_eq!(c.queue_depth, 8);
        RosArgs::parse(&args(&format!(
            "--ros-args --params-file {f} -p queue_depth:=4"
        )))
        .unwrap()
        .apply(&mut c)
        .unwrap();
        assert_eq!(c.queue_depth, 4);
    }

    #[test]
    fn refusals_name_the_argument() {
        for (line, needle) in [
            ("--ros-args --frobnicate", "--frobnicate"),
            ("--ros-args -p", "-p needs a value"),
            ("--ros-args -p x", "name:=value"),
            ("--ros-args --log-level loud", "loud"),
            ("--ros-args --log-config-file x.conf", "--log-config-file"),
            ("stray", "stray"),
            ("--ros-args -p nope:=1", "nope"),
            ("--ros-args -e", "-e needs a value"),
        ] {
            let e = RosArgs::parse(&args(line))
                .and_then(|r| r.apply(&mut NodeConfig::default()))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{line}: {e}");
            assert!(!e.contains('\n'), "{line}: {e}");
        }
    }

    #[test]
    fn the_enclave_goes_to_the_participant() {
        let mut c = NodeConfig::default();
        RosArgs::parse(&args("--ros-args -e /robot/tactile --"))
            .and_then(|r| r.apply(&mut c))
            .unwrap();
        assert_eq!(c.dds.enclave.as_deref(), Some("/robot/tactile"));
    }

    #[test]
    fn log_levels_become_tracing_directives() {
        let r = RosArgs::parse(&args(
            "--ros-args --log-level debug --log-level left.hand:=info --log-level rustdds:=warn --disable-stdout-logs --disable-rosout-logs --enable-external-lib-logs",
        ))
        .unwrap();
        assert!(!r.log.stdout && !r.log.rosout);
        let d = r.log.filter_directives("warn,rustdds=off", "left.hand");
        assert!(d.starts_with("debug,rustdds=off,"), "{d}");
        assert!(
            d.contains("tactile_ros=info") && d.ends_with("rustdds=warn"),
            "{d}"
        );
        assert_eq!(
            LogSettings::default().filter_directives("warn,rustdds=off", "tactile"),
            "warn,rustdds=off"
        );
    }

    #[test]
    fn node_keys_match_as_rcl_wildcards() {
        for (key, fqn, want) in [
            ("/**", "/tactile", true),
            ("/**", "/a/b/tactile", true),
            ("/*", "/tactile", true),
            ("/*", "/left/tactile", false),
            ("tactile", "/tactile", true),
            ("/left/hand", "/left/hand", true),
            ("/left/hand", "/right/hand", false),
            ("/**/hand", "/a/b/hand", true),
            ("/left/*and", "/left/hand", true),
            ("/left/h*", "/left/tactile", false),
        ] {
            assert_eq!(node_key_matches(key, fqn), want, "{key} {fqn}");
        }
    }
}
