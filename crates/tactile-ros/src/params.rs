//! The node's ROS 2 parameters and their six services (`~/get_parameters`,
//! `~/get_parameter_types`, `~/set_parameters`, `~/set_parameters_atomically`,
//! `~/list_parameters`, `~/describe_parameters`), served by the node itself through
//! ros2-client's public `Node::create_server` rather than by its `Spinner` (which also
//! subscribes `/clock` with the wrong type, and describes every parameter as "description
//! missing").
//!
//! Every parameter has a description, its type, `read_only` where a run-time set is refused,
//! and a range where one exists. A set is checked as rclcpp checks it: declared, not read
//! only, the declared type, inside the range, then the node's own validator; accepted
//! changes are published on `/parameter_events`.

use std::collections::BTreeMap;
use std::sync::Arc;

use futures::StreamExt;
use ros2_client::parameters::{raw, NumericRange, ParameterDescriptor, ParameterValue};
use ros2_client::rcl_interfaces as rcl;
use ros2_client::{Name, Node, Publisher, Server, ServiceMapping, ServiceTypeName};

use crate::{Result, RosError};

/// A parameter's documentation and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor {
    pub description: &'static str,
    /// Refused at run time: tactile reads it at start.
    pub read_only: bool,
    pub range: Range,
    /// Limits in words that a range cannot say.
    pub constraints: &'static str,
}

/// A numeric parameter's allowed values, as rcl_interfaces' `IntegerRange` and
/// `FloatingPointRange` (`step` 0: any value between).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    None,
    Integer { from: i64, to: i64, step: i64 },
    Float { from: f64, to: f64, step: f64 },
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Range::None => write!(f, "(none)"),
            Range::Integer { from, to, .. } => write!(f, "{from}..={to}"),
            Range::Float { from, to, .. } => write!(f, "{from}..={to}"),
        }
    }
}

impl Range {
    /// Whether `v` is inside, by rclcpp's rules (ends included; on a step from `from`, or
    /// the end; floats compared to within 1e-9 of a step).
    pub fn admits(&self, v: &ParameterValue) -> bool {
        match (*self, v) {
            (Range::None, _) => true,
            (Range::Integer { from, to, step }, ParameterValue::Integer(x)) => {
                (from..=to).contains(x) && (step == 0 || *x == to || (x - from) % step == 0)
            }
            (Range::Float { from, to, step }, ParameterValue::Double(x)) => {
                if !(from..=to).contains(x) {
                    return false;
                }
                if step == 0.0 || *x == to {
                    return true;
                }
                let n = ((x - from) / step).round();
                (x - (from + n * step)).abs() <= 1e-9 * step.abs().max(1.0)
            }
            _ => true,
        }
    }

    fn numeric(self) -> NumericRange {
        match self {
            Range::None => NumericRange::NotSpecified,
            Range::Integer { from, to, step } => NumericRange::IntegerRange {
                from_value: from,
                to_value: to,
                step,
            },
            Range::Float { from, to, step } => NumericRange::FloatingPointRange {
                from_value: from,
                to_value: to,
                step,
            },
        }
    }
}

/// The node's check of a new value, after the generic rules; `Err` is the reason.
pub type Validator = Box<dyn Fn(&str, &ParameterValue) -> std::result::Result<(), String> + Send>;
/// What the node does with an accepted value.
pub type SetAction = Box<dyn Fn(&str, &ParameterValue) -> std::result::Result<(), String> + Send>;

struct Declared {
    value: ParameterValue,
    descriptor: Descriptor,
}

/// The parameters and the rules for changing them.
pub struct ParameterTable {
    params: BTreeMap<String, Declared>,
    validator: Validator,
    set_action: SetAction,
}

fn type_name(v: &ParameterValue) -> &'static str {
    match v {
        ParameterValue::NotSet => "not set",
        ParameterValue::Boolean(_) => "bool",
        ParameterValue::Integer(_) => "integer",
        ParameterValue::Double(_) => "double",
        ParameterValue::String(_) => "string",
        ParameterValue::ByteArray(_) => "byte_array",
        ParameterValue::BooleanArray(_) => "bool_array",
        ParameterValue::IntegerArray(_) => "integer_array",
        ParameterValue::DoubleArray(_) => "double_array",
        ParameterValue::StringArray(_) => "string_array",
    }
}

impl ParameterTable {
    pub fn new(
        declared: impl IntoIterator<Item = (String, ParameterValue, Descriptor)>,
        validator: Validator,
        set_action: SetAction,
    ) -> ParameterTable {
        ParameterTable {
            params: declared
                .into_iter()
                .map(|(name, value, descriptor)| (name, Declared { value, descriptor }))
                .collect(),
            validator,
            set_action,
        }
    }

    pub fn get(&self, name: &str) -> Option<&ParameterValue> {
        self.params.get(name).map(|d| &d.value)
    }

    fn values(&self, names: &[String]) -> Vec<raw::ParameterValue> {
        names
            .iter()
            .map(|n| {
                self.get(n)
                    .cloned()
                    .unwrap_or(ParameterValue::NotSet)
                    .into()
            })
            .collect()
    }

    fn types(&self, names: &[String]) -> Vec<u8> {
        names
            .iter()
            .map(|n| self.get(n).map_or(0, |v| v.to_parameter_type() as u8))
            .collect()
    }

    /// rcl_interfaces' descriptors of `names` (an unknown name: type NOT_SET, as rclcpp).
    pub fn describe(&self, names: &[String]) -> Vec<raw::ParameterDescriptor> {
        names
            .iter()
            .map(|n| match self.params.get(n) {
                Some(d) => ParameterDescriptor {
                    name: n.clone(),
                    param_type: d.value.to_parameter_type(),
                    description: d.descriptor.description.to_string(),
                    additional_constraints: d.descriptor.constraints.to_string(),
                    read_only: d.descriptor.read_only,
                    dynamic_typing: false,
                    range: d.descriptor.range.numeric(),
                }
                .into(),
                None => ParameterDescriptor::unknown(n).into(),
            })
            .collect()
    }

    /// `ListParameters` as rclcpp answers it: with no prefixes, the names with fewer than
    /// `depth` dots (0: all); else the names equal to a prefix or under `prefix.` within
    /// `depth` further levels; `prefixes` the distinct namespaces of the names listed.
    pub fn list(&self, prefixes: &[String], depth: u64) -> rcl::ListParametersResult {
        let within = |s: &str| depth == 0 || (s.matches('.').count() as u64) < depth;
        let mut result = rcl::ListParametersResult {
            names: vec![],
            prefixes: vec![],
        };
        for name in self.params.keys() {
            let listed = (prefixes.is_empty() && within(name))
                || prefixes.iter().any(|p| {
                    name == p
                        || name
                            .strip_prefix(p.as_str())
                            .and_then(|rest| rest.strip_prefix('.'))
                            .is_some_and(|rest| within(&format!(".{rest}")))
                });
            if listed {
                result.names.push(name.clone());
                if let Some((ns, _)) = name.rsplit_once('.') {
                    if !result.prefixes.iter().any(|p| p == ns) {
                        result.prefixes.push(ns.to_string());
                    }
                }
            }
        }
        result
    }

    /// Checks a set by rclcpp's rules, then the node's validator; `Err` is the reason.
    pub fn check(&self, name: &str, value: &ParameterValue) -> std::result::Result<(), String> {
        let Some(d) = self.params.get(name) else {
            return Err(format!(
                "parameter '{name}' cannot be set because it was not declared"
            ));
        };
        if d.value == *value {
            return Ok(());
        }
        if d.descriptor.read_only {
            return Err(format!(
                "parameter '{name}' cannot be set because it is read-only"
            ));
        }
        if std::mem::discriminant(&d.value) != std::mem::discriminant(value) {
            return Err(format!(
                "Wrong parameter type, parameter {{{name}}} is of type {{{}}}, setting it to {{{}}} is not allowed.",
                type_name(&d.value),
                type_name(value)
            ));
        }
        if !d.descriptor.range.admits(value) {
            let kind = match d.descriptor.range {
                Range::Integer { .. } => "integer",
                _ => "floating point",
            };
            return Err(format!(
                "Parameter {{{name}}} doesn't comply with {kind} range."
            ));
        }
        (self.validator)(name, value)
    }

    /// Checks and applies one set; `Ok(true)` when the value changed.
    pub fn set(&mut self, name: &str, value: ParameterValue) -> std::result::Result<bool, String> {
        self.check(name, &value)?;
        let changed = self.get(name) != Some(&value);
        if changed {
            (self.set_action)(name, &value)?;
            if let Some(d) = self.params.get_mut(name) {
                d.value = value;
            }
        }
        Ok(changed)
    }
}

type Srv<Q, A> = Server<Q, A>;

/// The six parameter services and `/parameter_events`, answered on one task.
pub struct ParameterServices {
    get: Srv<rcl::GetParametersRequest, rcl::GetParametersResponse>,
    get_types: Srv<rcl::GetParameterTypesRequest, rcl::GetParameterTypesResponse>,
    set: Srv<rcl::SetParametersRequest, rcl::SetParametersResponse>,
    set_atomically: Srv<rcl::SetParametersRequest, rcl::SetParametersAtomicallyResponse>,
    list: Srv<rcl::ListParametersRequest, rcl::ListParametersResponse>,
    describe: Srv<rcl::DescribeParametersRequest, rcl::DescribeParametersResponse>,
    events: Publisher<raw::ParameterEvent>,
    node_name: String,
    clock: Arc<crate::clock::RosClock>,
}

fn server<Q, A>(node: &mut Node, service: &str, ty: &str) -> Result<Srv<Q, A>>
where
    Q: ros2_client::Message + Clone + 'static,
    A: ros2_client::Message + Clone + 'static,
{
    let fqn = node.fully_qualified_name();
    let name = Name::new(&fqn, service).map_err(|e| RosError::Name {
        name: format!("{fqn}/{service}"),
        reason: format!("{e:?}"),
    })?;
    // rclcpp's `ParametersQoS`: reliable, volatile, keep last 1000.
    let qos = crate::dds::qos_profile(crate::dds::Reliability::Reliable, 1000);
    node.create_server::<Q, A>(
        ServiceMapping::Enhanced,
        &name,
        &ServiceTypeName::new("rcl_interfaces", ty),
        qos.clone(),
        qos,
    )
    .map_err(|e| RosError::dds(format!("service {fqn}/{service}"), format!("{e:?}")))
}

impl ParameterServices {
    pub fn create(
        node: &mut Node,
        clock: Arc<crate::clock::RosClock>,
    ) -> Result<ParameterServices> {
        let topic_name = Name::parse("/parameter_events").map_err(|e| RosError::Name {
            name: "/parameter_events".into(),
            reason: format!("{e:?}"),
        })?;
        // rclcpp's `ParameterEventsQoS`: reliable, volatile, keep last 1000.
        let qos = crate::dds::qos_profile(crate::dds::Reliability::Reliable, 1000);
        let topic = node
            .create_topic(
                &topic_name,
                ros2_client::MessageTypeName::new("rcl_interfaces", "ParameterEvent"),
                &qos,
            )
            .map_err(|e| RosError::dds("topic /parameter_events", e))?;
        let events = node
            .create_publisher(&topic, Some(qos))
            .map_err(|e| RosError::dds("publisher of /parameter_events", e))?;
        Ok(ParameterServices {
            get: server(node, "get_parameters", "GetParameters")?,
            get_types: server(node, "get_parameter_types", "GetParameterTypes")?,
            set: server(node, "set_parameters", "SetParameters")?,
            set_atomically: server(node, "set_parameters_atomically", "SetParametersAtomically")?,
            list: server(node, "list_parameters", "ListParameters")?,
            describe: server(node, "describe_parameters", "DescribeParameters")?,
            events,
            node_name: node.fully_qualified_name(),
            clock,
        })
    }

    fn publish_changes(&self, table: &ParameterTable, changed: &[String]) {
        if changed.is_empty() {
            return;
        }
        let event = raw::ParameterEvent {
            stamp: ros2_client::builtin_interfaces::Time::from_nanos(
                i64::try_from(self.clock.now_ns()).unwrap_or(i64::MAX),
            ),
            node: self.node_name.clone(),
            new_parameters: vec![],
            changed_parameters: changed
                .iter()
                .filter_map(|n| {
                    table.get(n).map(|v| raw::Parameter {
                        name: n.clone(),
                        value: v.clone().into(),
                    })
                })
                .collect(),
            deleted_parameters: vec![],
        };
        if let Err(e) = self.events.publish(event) {
            tracing::warn!("/parameter_events: not published: {e:?}");
        }
    }

    /// Answers requests until every service's stream ends (the node is gone).
    pub async fn serve(self, mut table: ParameterTable) {
        let mut get = self.get.receive_request_stream();
        let mut get_types = self.get_types.receive_request_stream();
        let mut set = self.set.receive_request_stream();
        let mut set_atomically = self.set_atomically.receive_request_stream();
        let mut list = self.list.receive_request_stream();
        let mut describe = self.describe.receive_request_stream();
        let name = &self.node_name;
        loop {
            let sent = futures::select! {
                r = get.select_next_some() => match r {
                    Ok((id, req)) => {
                        let values = table.values(&req.names);
                        self.get.send_response(id, rcl::GetParametersResponse { values })
                    }
                    Err(e) => { tracing::warn!("{name}/get_parameters: bad request: {e:?}"); Ok(()) }
                },
                r = get_types.select_next_some() => match r {
                    Ok((id, req)) => {
                        let values = table.types(&req.names);
                        self.get_types.send_response(id, rcl::GetParameterTypesResponse { values })
                    }
                    Err(e) => { tracing::warn!("{name}/get_parameter_types: bad request: {e:?}"); Ok(()) }
                },
                r = set.select_next_some() => match r {
                    Ok((id, req)) => {
                        let mut changed = Vec::new();
                        let results = req
                            .parameter
                            .into_iter()
                            .map(|p| {
                                let value = ParameterValue::from(p.value);
                                let result = table.set(&p.name, value);
                                if let Ok(true) = result {
                                    changed.push(p.name.clone());
                                }
                                set_result(&p.name, result)
                            })
                            .collect();
                        self.publish_changes(&table, &changed);
                        self.set.send_response(id, rcl::SetParametersResponse { results })
                    }
                    Err(e) => { tracing::warn!("{name}/set_parameters: bad request: {e:?}"); Ok(()) }
                },
                r = set_atomically.select_next_some() => match r {
                    Ok((id, req)) => {
                        let params: Vec<(String, ParameterValue)> = req
                            .parameter
                            .into_iter()
                            .map(|p| (p.name, ParameterValue::from(p.value)))
                            .collect();
                        let checked = params.iter().try_for_each(|(n, v)| table.check(n, v));
                        let result = match checked {
                            Err(reason) => raw::SetParametersResult { successful: false, reason },
                            Ok(()) => {
                                let mut changed = Vec::new();
                                let mut failed = None;
                                for (n, v) in params {
                                    match table.set(&n, v) {
                                        Ok(true) => changed.push(n),
                                        Ok(false) => {}
                                        Err(e) => {
                                            failed = Some(e);
                                            break;
                                        }
                                    }
                                }
                                self.publish_changes(&table, &changed);
                                match failed {
                                    None => raw::SetParametersResult { successful: true, reason: String::new() },
                                    Some(reason) => raw::SetParametersResult { successful: false, reason },
                                }
                            }
                        };
                        self.set_atomically.send_response(id, rcl::SetParametersAtomicallyResponse { result })
                    }
                    Err(e) => { tracing::warn!("{name}/set_parameters_atomically: bad request: {e:?}"); Ok(()) }
                },
                r = list.select_next_some() => match r {
                    Ok((id, req)) => {
                        let result = table.list(&req.prefixes, req.depth);
                        self.list.send_response(id, rcl::ListParametersResponse { result })
                    }
                    Err(e) => { tracing::warn!("{name}/list_parameters: bad request: {e:?}"); Ok(()) }
                },
                r = describe.select_next_some() => match r {
                    Ok((id, req)) => {
                        let values = table.describe(&req.names);
                        self.describe.send_response(id, rcl::DescribeParametersResponse { values })
                    }
                    Err(e) => { tracing::warn!("{name}/describe_parameters: bad request: {e:?}"); Ok(()) }
                },
                complete => break,
            };
            if let Err(e) = sent {
                tracing::warn!("{name}: parameter service response not sent: {e:?}");
            }
        }
    }
}

fn set_result(name: &str, r: std::result::Result<bool, String>) -> raw::SetParametersResult {
    match r {
        Ok(_) => raw::SetParametersResult {
            successful: true,
            reason: String::new(),
        },
        Err(reason) => {
            tracing::info!("parameter {name}: set refused: {reason}");
            raw::SetParametersResult {
                successful: false,
                reason,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> ParameterTable {
        let d = |read_only, range| Descriptor {
            description: "a parameter",
            read_only,
            range,
            constraints: "",
        };
        ParameterTable::new(
            [
                (
                    "fixed".to_string(),
                    ParameterValue::Integer(3),
                    d(true, Range::None),
                ),
                (
                    "depth".to_string(),
                    ParameterValue::Integer(4),
                    d(
                        false,
                        Range::Integer {
                            from: 1,
                            to: 10,
                            step: 3,
                        },
                    ),
                ),
                (
                    "tau".to_string(),
                    ParameterValue::Double(0.0),
                    d(
                        false,
                        Range::Float {
                            from: 0.0,
                            to: 100.0,
                            step: 0.0,
                        },
                    ),
                ),
                (
                    "ns.a".to_string(),
                    ParameterValue::Boolean(true),
                    d(false, Range::None),
                ),
                (
                    "ns.b.c".to_string(),
                    ParameterValue::Boolean(true),
                    d(false, Range::None),
                ),
            ],
            Box::new(|name, v| match (name, v) {
                ("tau", ParameterValue::Double(t)) if *t == 13.0 => Err("unlucky".into()),
                _ => Ok(()),
            }),
            Box::new(|_, _| Ok(())),
        )
    }

    #[test]
    fn sets_follow_rclcpps_rules() {
        let mut t = table();
        let err = |t: &mut ParameterTable, n: &str, v| t.set(n, v).unwrap_err();
        assert!(err(&mut t, "nope", ParameterValue::Integer(1)).contains("not declared"));
        assert!(err(&mut t, "fixed", ParameterValue::Integer(4)).contains("read-only"));
        assert_eq!(
            t.set("fixed", ParameterValue::Integer(3)),
            Ok(false),
            "same value"
        );
        assert!(err(&mut t, "depth", ParameterValue::Double(4.0)).contains("Wrong parameter type"));
        assert!(err(&mut t, "depth", ParameterValue::Integer(11)).contains("integer range"));
        assert!(
            err(&mut t, "depth", ParameterValue::Integer(3)).contains("integer range"),
            "off step"
        );
        assert_eq!(t.set("depth", ParameterValue::Integer(7)), Ok(true));
        assert_eq!(
            t.set("depth", ParameterValue::Integer(10)),
            Ok(true),
            "the end is in"
        );
        assert!(err(&mut t, "tau", ParameterValue::Double(-1.0)).contains("floating point range"));
        assert_eq!(err(&mut t, "tau", ParameterValue::Double(13.0)), "unlucky");
        assert_eq!(t.set("tau", ParameterValue::Double(30.0)), Ok(true));
        assert_eq!(t.get("tau"), Some(&ParameterValue::Double(30.0)));
    }

    #[test]
    fn describe_and_list() {
        let t = table();
        let d = t.describe(&["depth".into(), "fixed".into(), "nope".into()]);
        assert_eq!(d[0].description, "a parameter");
        assert!(!d[0].read_only && d[1].read_only);
        assert_eq!(d[0].integer_range.len(), 1);
        assert_eq!(
            (
                d[0].integer_range[0].from_value,
                d[0].integer_range[0].to_value
            ),
            (1, 10)
        );
        assert_eq!(d[2].r#type, 0);
        let all = t.list(&[], 0);
        assert_eq!(all.names.len(), 5);
        assert_eq!(t.list(&[], 1).names, ["depth", "fixed", "tau"]);
        let ns = t.list(&["ns".into()], 2);
        assert_eq!(ns.names, ["ns.a"]);
        assert_eq!(ns.prefixes, ["ns"]);
    }
}
