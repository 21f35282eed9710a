//! What the node, replay, echo and record share: DDS participants, QoS, raw CDR adapters,
//! ROS <-> DDS names and the shutdown signal.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::{
    self,
    no_key::{self, DataWriter, SimpleDataReader},
    policy, DomainParticipant, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder,
    RepresentationIdentifier, StatusEvented, Topic, TopicKind,
};
use serde::{Deserialize, Serialize};

use crate::security::{EnclaveProblem, Security};
use crate::{Result, RosError};

/// Highest domain id whose ports fit the RTPS port mapping (as in ROS 2 on Linux).
pub const MAX_DOMAIN_ID: u16 = 232;

/// Which DDS domain and network interfaces a participant uses.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdsOptions {
    /// Domain id; `None`: `ROS_DOMAIN_ID`, else 0.
    pub domain_id: Option<u16>,
    /// Interfaces to use, as IP addresses (or `loopback`); empty: all of them.
    pub interfaces: Vec<String>,
    /// The SROS2 enclave name (`--ros-args -e`, `--enclave`); used only when
    /// `ROS_SECURITY_ENABLE=true` ([`crate::security`]). Not a config-file key: security
    /// is set by the environment, as for every ROS 2 node.
    #[serde(skip)]
    pub enclave: Option<String>,
}

impl DdsOptions {
    /// Options for loopback only, in `domain_id`.
    pub fn loopback(domain_id: Option<u16>) -> DdsOptions {
        DdsOptions {
            domain_id,
            interfaces: vec!["loopback".into()],
            enclave: None,
        }
    }

    /// The domain id: the configured one, else `ROS_DOMAIN_ID`, else 0.
    pub fn resolved_domain_id(&self) -> Result<u16> {
        if let Some(id) = self.domain_id {
            if id > MAX_DOMAIN_ID {
                return Err(RosError::DomainId {
                    value: id.to_string(),
                });
            }
            return Ok(id);
        }
        domain_id_from_env()
    }

    /// The interface addresses (empty: all).
    pub fn addresses(&self) -> Result<Vec<IpAddr>> {
        self.interfaces.iter().map(|s| parse_interface(s)).collect()
    }
}

/// `ROS_DOMAIN_ID` (ros2-client's `Context::new` ignores it), 0 when unset or empty.
pub fn domain_id_from_env() -> Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => match v.trim().parse::<u16>() {
            Ok(id) if id <= MAX_DOMAIN_ID => Ok(id),
            _ => Err(RosError::DomainId { value: v }),
        },
        _ => Ok(0),
    }
}

fn parse_interface(s: &str) -> Result<IpAddr> {
    let t = s.trim();
    if matches!(t, "loopback" | "lo" | "localhost") {
        return Ok(IpAddr::V4(Ipv4Addr::LOCALHOST));
    }
    t.parse::<IpAddr>().map_err(|_| RosError::Interface {
        value: s.to_string(),
    })
}

/// A RustDDS participant in the configured domain, on the configured interfaces only.
pub fn participant(opts: &DdsOptions) -> Result<DomainParticipant> {
    secured_participant(opts).map(|(dp, _)| dp)
}

/// [`participant`], secured as the environment asks ([`Security::resolve`]), and the
/// security it runs with. Under `ROS_SECURITY_STRATEGY=Enforce` a missing enclave, or one
/// whose files DDS Security refuses, is an error; otherwise the participant runs
/// unsecured and the returned [`Security::Unsecured`] says why (logged as a warning).
pub fn secured_participant(opts: &DdsOptions) -> Result<(DomainParticipant, Security)> {
    let id = opts.resolved_domain_id()?;
    let addrs = opts.addresses()?;
    let builder = || {
        let mut b = DomainParticipantBuilder::new(id);
        if !addrs.is_empty() {
            b = b.with_only_networks(addrs.clone());
        }
        b
    };
    let mut security = Security::resolve(opts.enclave.as_deref())?;
    if let Security::Enclave(enclave) = &security {
        let files = rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
            &enclave.dir,
            String::new(),
        );
        match builder().builtin_security(files).build() {
            Ok(dp) => {
                tracing::info!("{security}");
                return Ok((dp, security));
            }
            Err(e) => {
                let problem = EnclaveProblem::Refused {
                    dir: enclave.dir.clone(),
                    reason: one_line(&e.to_string()),
                };
                security = Security::downgrade(enclave.strategy, enclave.name.clone(), problem)?;
            }
        }
    }
    if let Security::Unsecured { .. } = &security {
        tracing::warn!("{security}");
    }
    let dp = builder()
        .build()
        .map_err(|e| RosError::dds(format!("participant in domain {id}"), e))?;
    Ok((dp, security))
}

/// `s` on one line: RustDDS's messages can hold line breaks, and its debug-printed causes
/// go on with escaped ones (`\n`) into byte dumps; the first line is the reason.
fn one_line(s: &str) -> String {
    let mut parts = s.split("\\n");
    let first = parts.next().unwrap_or(s);
    let line = first.split_whitespace().collect::<Vec<_>>().join(" ");
    if parts.next().is_some() {
        format!("{line} ...")
    } else {
        line
    }
}

/// A ros2-client context over [`secured_participant`], and the security it runs with.
pub fn context(opts: &DdsOptions) -> Result<(ros2_client::Context, Security)> {
    let (dp, security) = secured_participant(opts)?;
    let ctx = ros2_client::Context::from_domain_participant(dp)
        .map_err(|e| RosError::dds("ROS 2 context", e))?;
    Ok((ctx, security))
}

// ---------------------------------------------------------------------------------------
// QoS

/// The reliability a subscription asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reliability {
    /// ROS `SensorDataQoS`: matches best-effort and reliable publishers.
    #[default]
    BestEffort,
    /// Matches reliable publishers only.
    Reliable,
}

impl Reliability {
    pub fn parse(s: &str) -> Option<Reliability> {
        match s {
            "best-effort" | "best_effort" | "sensor-data" | "sensor_data" => {
                Some(Reliability::BestEffort)
            }
            "reliable" => Some(Reliability::Reliable),
            _ => None,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Reliability::BestEffort => "best-effort",
            Reliability::Reliable => "reliable",
        }
    }
}

/// A ROS QoS profile: volatile, keep-last `depth`, with the given reliability.
pub fn qos_profile(reliability: Reliability, depth: usize) -> ros2_client::QosProfile {
    let r = match reliability {
        Reliability::BestEffort => ros2_client::qos::Reliability::BestEffort,
        Reliability::Reliable => ros2_client::qos::Reliability::Reliable {
            when_full: ros2_client::qos::WhenFull::DEFAULT,
        },
    };
    ros2_client::QosProfile::subscription_default()
        .reliability(r)
        .history(ros2_client::qos::History::KeepLast {
            // DDS depths are i32 (ros2-client casts with `as`): clamp rather than wrap.
            depth: depth.clamp(1, i32::MAX as usize),
        })
}

/// The same as [`qos_profile`], as RustDDS policies.
pub fn qos_policies(reliability: Reliability, depth: usize) -> QosPolicies {
    QosPolicies::from(&qos_profile(reliability, depth))
}

/// Reliable, volatile, keep-last `depth`: what replay offers (matches any reader).
pub fn writer_qos(depth: usize) -> QosPolicies {
    QosPolicyBuilder::new()
        .durability(policy::Durability::Volatile)
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: rustdds::Duration::from_millis(100),
        })
        .history(policy::History::KeepLast {
            depth: i32::try_from(depth.max(1)).unwrap_or(i32::MAX),
        })
        .build()
}

// ---------------------------------------------------------------------------------------
// Names

/// The DDS topic of a ROS topic: `/a/b` -> `rt/a/b`.
pub fn dds_topic_name(ros_topic: &str) -> String {
    format!("rt{}", absolute(ros_topic))
}

/// The ROS topic of a DDS topic (`rt/a/b` -> `/a/b`); `None` for non-ROS topics.
pub fn ros_topic_name(dds_topic: &str) -> Option<String> {
    dds_topic.strip_prefix("rt/").map(|rest| format!("/{rest}"))
}

/// The ROS type of a DDS type name: `pkg::msg::dds_::Name_` -> `pkg/msg/Name`.
pub fn ros_type_name(dds_type: &str) -> Option<String> {
    let mut parts = dds_type.split("::");
    let (Some(pkg), Some(kind), Some("dds_"), Some(name), None) = (
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
    ) else {
        return None;
    };
    let name = name.strip_suffix('_')?;
    (!pkg.is_empty() && !name.is_empty()).then(|| format!("{pkg}/{kind}/{name}"))
}

/// `name` with exactly one leading `/`.
pub fn absolute(name: &str) -> String {
    format!("/{}", name.trim_start_matches('/'))
}

/// Resolves a topic name against a namespace as ROS does: absolute names stay, relative
/// names go under the namespace (`tactile/object` in `/left` is `/left/tactile/object`).
pub fn resolve(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        return name.to_string();
    }
    let ns = namespace.trim_end_matches('/');
    if ns.is_empty() {
        format!("/{name}")
    } else {
        format!("{}/{name}", absolute(ns))
    }
}

/// A RustDDS no-key topic for a ROS topic and type.
pub fn raw_topic(
    dp: &DomainParticipant,
    ros_topic: &str,
    ros_type: &str,
    qos: &QosPolicies,
) -> Result<Topic> {
    let dds_type = tactile_msgs::dds_type_name(ros_type).ok_or_else(|| RosError::TypeName {
        type_name: ros_type.to_string(),
    })?;
    dp.create_topic(dds_topic_name(ros_topic), dds_type, qos, TopicKind::NoKey)
        .map_err(|e| RosError::dds(format!("topic {ros_topic}"), e))
}

// ---------------------------------------------------------------------------------------
// Raw CDR

/// One serialized message as rosbag2 stores it: the 4-byte encapsulation header
/// (representation id, options), then the CDR body.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RawCdr(pub Vec<u8>);

impl RawCdr {
    /// The representation id of the header: `[0, 1]` is CDR little endian.
    pub fn representation(&self) -> [u8; 2] {
        match self.0.as_slice() {
            [a, b, ..] => [*a, *b],
            _ => [0, 0],
        }
    }
    pub fn is_big_endian(&self) -> bool {
        self.representation()[1] & 1 == 0
    }
    fn body(&self) -> &[u8] {
        self.0.get(4..).unwrap_or(&[])
    }
}

/// Errors of the raw adapters (they cannot really fail).
#[derive(Debug, thiserror::Error)]
#[error("raw CDR: {0}")]
pub struct RawError(String);

/// Serializes [`RawCdr`] as it is (little endian header).
pub struct RawLe;
/// Serializes [`RawCdr`] as it is (big endian header).
pub struct RawBe;

impl no_key::SerializerAdapter<RawCdr> for RawLe {
    type Error = RawError;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(value: &RawCdr) -> std::result::Result<rustdds::bytes::Bytes, RawError> {
        Ok(rustdds::bytes::Bytes::copy_from_slice(value.body()))
    }
}

impl no_key::SerializerAdapter<RawCdr> for RawBe {
    type Error = RawError;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_BE
    }
    fn to_bytes(value: &RawCdr) -> std::result::Result<rustdds::bytes::Bytes, RawError> {
        Ok(rustdds::bytes::Bytes::copy_from_slice(value.body()))
    }
}

/// Deserializes any payload into [`RawCdr`], rebuilding the encapsulation header.
pub struct RawReader;

#[derive(Clone, Copy)]
pub struct RawDecoder;

const RAW_ENCODINGS: [RepresentationIdentifier; 8] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
    RepresentationIdentifier::PL_CDR_LE,
    RepresentationIdentifier::PL_CDR_BE,
    RepresentationIdentifier::CDR2_LE,
    RepresentationIdentifier::CDR2_BE,
    RepresentationIdentifier::D_CDR_LE,
    RepresentationIdentifier::D_CDR_BE,
];

impl no_key::DeserializerAdapter<RawCdr> for RawReader {
    type Error = RawError;
    type Decoded = RawCdr;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &RAW_ENCODINGS
    }
    fn transform_decoded(decoded: RawCdr) -> RawCdr {
        decoded
    }
}

impl no_key::DefaultDecoder<RawCdr> for RawReader {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

impl<'de> no_key::Decode<'de, RawCdr> for RawDecoder {
    type Error = RawError;
    fn decode_bytes(
        self,
        input: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> std::result::Result<RawCdr, RawError> {
        let mut v = Vec::with_capacity(input.len() + 4);
        v.extend_from_slice(&encoding.to_bytes());
        v.extend_from_slice(&[0, 0]);
        v.extend_from_slice(input);
        Ok(RawCdr(v))
    }
}

/// A raw reader of one topic.
pub type RawDataReader = SimpleDataReader<RawCdr, RawReader>;

/// Creates a raw reader on `topic` of type `ros_type`.
pub fn raw_reader(
    dp: &DomainParticipant,
    ros_topic: &str,
    ros_type: &str,
    qos: &QosPolicies,
) -> Result<RawDataReader> {
    let topic = raw_topic(dp, ros_topic, ros_type, qos)?;
    let sub = dp
        .create_subscriber(qos)
        .map_err(|e| RosError::dds("subscriber", e))?;
    sub.create_simple_datareader_no_key::<RawCdr, RawReader>(&topic, Some(qos.clone()))
        .map_err(|e| RosError::dds(format!("reader of {ros_topic}"), e))
}

/// A raw writer of one topic: publishes [`RawCdr`] untouched, little or big endian as each
/// message says (a second DDS writer is made the first time a big-endian message comes).
pub struct RawWriter {
    pub ros_topic: String,
    pub ros_type: String,
    publisher: rustdds::Publisher,
    topic: Topic,
    qos: QosPolicies,
    le: DataWriter<RawCdr, RawLe>,
    be: Option<DataWriter<RawCdr, RawBe>>,
    matched_le: i32,
    matched_be: i32,
}

impl RawWriter {
    pub fn new(
        dp: &DomainParticipant,
        ros_topic: &str,
        ros_type: &str,
        qos: &QosPolicies,
    ) -> Result<RawWriter> {
        let topic = raw_topic(dp, ros_topic, ros_type, qos)?;
        let publisher = dp
            .create_publisher(qos)
            .map_err(|e| RosError::dds("publisher", e))?;
        let le = publisher
            .create_datawriter_no_key::<RawCdr, RawLe>(&topic, Some(qos.clone()))
            .map_err(|e| RosError::dds(format!("writer of {ros_topic}"), e))?;
        Ok(RawWriter {
            ros_topic: ros_topic.to_string(),
            ros_type: ros_type.to_string(),
            publisher,
            topic,
            qos: qos.clone(),
            le,
            be: None,
            matched_le: 0,
            matched_be: 0,
        })
    }

    /// Publishes one message (with its encapsulation header).
    pub fn write(&mut self, msg: RawCdr) -> Result<()> {
        if msg.0.len() < 4 {
            return Err(RosError::dds(
                format!("write on {}", self.ros_topic),
                "message shorter than its 4-byte CDR header",
            ));
        }
        if msg.is_big_endian() {
            if self.be.is_none() {
                let w = self
                    .publisher
                    .create_datawriter_no_key::<RawCdr, RawBe>(&self.topic, Some(self.qos.clone()))
                    .map_err(|e| RosError::dds(format!("writer of {}", self.ros_topic), e))?;
                self.be = Some(w);
            }
            if let Some(w) = &self.be {
                return w
                    .write(msg, None)
                    .map_err(|e| RosError::dds(format!("write on {}", self.ros_topic), e));
            }
        }
        self.le
            .write(msg, None)
            .map_err(|e| RosError::dds(format!("write on {}", self.ros_topic), e))
    }

    /// Readers matched now (from the writer's status events).
    pub fn matched(&mut self) -> usize {
        while let Some(s) = self.le.try_recv_status() {
            if let rustdds::dds::statusevents::DataWriterStatus::PublicationMatched {
                current,
                ..
            } = s
            {
                self.matched_le = current.count();
            }
        }
        if let Some(be) = &self.be {
            while let Some(s) = be.try_recv_status() {
                if let rustdds::dds::statusevents::DataWriterStatus::PublicationMatched {
                    current,
                    ..
                } = s
                {
                    self.matched_be = current.count();
                }
            }
        }
        self.matched_le.max(self.matched_be).max(0) as usize
    }
}

// ---------------------------------------------------------------------------------------
// Shutdown

/// A flag set by SIGINT / SIGTERM (or by hand), watched by every loop of this crate.
#[derive(Debug, Clone, Default)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    pub fn new() -> Shutdown {
        Shutdown::default()
    }
    pub fn trigger(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
    /// Resolves once the flag is set (polls every 20 ms).
    pub async fn wait(&self) {
        while !self.is_set() {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    /// Sleeps until `deadline` or shutdown; true when it woke for shutdown.
    pub fn sleep_until(&self, deadline: Instant) -> bool {
        loop {
            if self.is_set() {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            std::thread::sleep((deadline - now).min(Duration::from_millis(20)));
        }
    }
}

/// A [`Shutdown`] set on SIGINT or SIGTERM. Must be called inside a tokio runtime.
pub fn shutdown_on_signals() -> Result<Shutdown> {
    use tokio::signal::unix::{signal, SignalKind};
    let s = Shutdown::new();
    let mut int = signal(SignalKind::interrupt()).map_err(|e| RosError::io("SIGINT handler", e))?;
    let mut term =
        signal(SignalKind::terminate()).map_err(|e| RosError::io("SIGTERM handler", e))?;
    let flag = s.clone();
    tokio::spawn(async move {
        tokio::select! {
            _ = int.recv() => {},
            _ = term.recv() => {},
        }
        tracing::info!("signal received, shutting down");
        flag.trigger();
    });
    Ok(s)
}

/// Nanoseconds since the Unix epoch, from the wall clock (receive stamps of live messages).
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A ROS `builtin_interfaces/Time` from nanoseconds since the epoch.
pub fn ros_time(ns: u64) -> tactile_msgs::builtin_interfaces::msg::Time {
    tactile_msgs::builtin_interfaces::msg::Time {
        sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_depths_clamp_instead_of_wrapping() {
        // `-p qos_depth:=3000000000` is a valid usize; as i32 it wrapped negative.
        for q in [
            qos_policies(Reliability::BestEffort, 3_000_000_000),
            writer_qos(usize::MAX),
        ] {
            assert_eq!(
                q.history(),
                Some(policy::History::KeepLast { depth: i32::MAX })
            );
        }
        assert_eq!(
            writer_qos(0).history(),
            Some(policy::History::KeepLast { depth: 1 })
        );
    }

    #[test]
    fn names() {
        assert_eq!(dds_topic_name("/tactile/object"), "rt/tactile/object");
        assert_eq!(dds_topic_name("chatter"), "rt/chatter");
        assert_eq!(ros_topic_name("rt/a/b").as_deref(), Some("/a/b"));
        assert_eq!(ros_topic_name("DCPSTopic"), None);
        assert_eq!(
            ros_type_name("std_msgs::msg::dds_::String_").as_deref(),
            Some("std_msgs/msg/String")
        );
        assert_eq!(ros_type_name("Foo"), None);
        assert_eq!(resolve("/", "tactile/object"), "/tactile/object");
        assert_eq!(resolve("/left", "tactile/object"), "/left/tactile/object");
        assert_eq!(resolve("/left/", "/diagnostics"), "/diagnostics");
    }

    #[test]
    fn interfaces_and_domain() {
        let o = DdsOptions {
            domain_id: Some(7),
            interfaces: vec!["loopback".into(), "10.0.0.2".into()],
            enclave: None,
        };
        assert_eq!(o.resolved_domain_id().unwrap(), 7);
        assert_eq!(o.addresses().unwrap().len(), 2);
        let bad = DdsOptions {
            domain_id: Some(300),
            interfaces: vec!["eth0x".into()],
            enclave: None,
        };
        assert!(bad.resolved_domain_id().is_err());
        assert!(bad.addresses().is_err());
    }

    #[test]
    fn raw_header_roundtrip() {
        use no_key::{Decode, SerializerAdapter};
        let m = RawCdr(vec![0, 1, 0, 0, 5, 0, 0, 0]);
        assert!(!m.is_big_endian());
        let body = RawLe::to_bytes(&m).unwrap();
        let back = RawDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(back, m);
        assert!(RawCdr(vec![0, 0, 0, 0]).is_big_endian());
    }
}
