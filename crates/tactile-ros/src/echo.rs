//! `tactile echo TOPIC`: prints the messages of a topic, as YAML like `ros2 topic echo` for
//! the types the project knows, or one JSON object per line.

use std::io::Write;
use std::time::{Duration, Instant};

use futures::StreamExt;
use tactile_msgs::RosMessage;

use crate::dds::{self, DdsOptions, Reliability, Shutdown};
use crate::{Result, RosError};

/// Options of [`echo`].
#[derive(Debug, Clone)]
pub struct EchoOptions {
    pub topic: String,
    /// `pkg/msg/Name`; `None`: from discovery.
    pub type_name: Option<String>,
    pub json: bool,
    /// Stop after this many messages.
    pub count: Option<u64>,
    pub reliability: Reliability,
    /// How long to wait for discovery to tell the type.
    pub discovery_timeout: Duration,
    /// Stop after this long without the count reached (None: until shutdown).
    pub timeout: Option<Duration>,
    pub dds: DdsOptions,
}

impl Default for EchoOptions {
    fn default() -> Self {
        EchoOptions {
            topic: String::new(),
            type_name: None,
            json: false,
            count: None,
            reliability: Reliability::BestEffort,
            discovery_timeout: Duration::from_secs(10),
            timeout: None,
            dds: DdsOptions::default(),
        }
    }
}

/// Decodes a known type to a JSON value; `None` for types the project does not know.
pub fn decode_known(type_name: &str, cdr: &[u8]) -> Option<Result<serde_json::Value>> {
    use ::tactile_msgs::{
        builtin_interfaces, diagnostic_msgs, rosgraph_msgs, sensor_msgs, std_msgs, vision_msgs,
        xela_server_ros2,
    };
    macro_rules! known {
        ($($t:ty),* $(,)?) => {
            $(
                if type_name == <$t>::TYPE_NAME {
                    return Some(
                        <$t>::decode_cdr(cdr)
                            .map_err(|e| RosError::Failed(format!("{type_name}: {e}")))
                            .and_then(|m| serde_json::to_value(&m)
                                .map_err(|e| RosError::Failed(format!("{type_name}: {e}")))),
                    );
                }
            )*
        };
    }
    known!(
        builtin_interfaces::msg::Time,
        diagnostic_msgs::msg::DiagnosticArray,
        diagnostic_msgs::msg::DiagnosticStatus,
        diagnostic_msgs::msg::KeyValue,
        rosgraph_msgs::msg::Clock,
        sensor_msgs::msg::Image,
        sensor_msgs::msg::JointState,
        std_msgs::msg::Header,
        std_msgs::msg::String,
        ::tactile_msgs::tactile_msgs::msg::HandFrame,
        ::tactile_msgs::tactile_msgs::msg::TactileInference,
        vision_msgs::msg::Classification,
        vision_msgs::msg::ObjectHypothesis,
        xela_server_ros2::msg::Forces,
        xela_server_ros2::msg::SensStream,
        xela_server_ros2::msg::SensorFull,
        xela_server_ros2::msg::Taxel,
    );
    None
}

/// One message as text: YAML then `---` (as `ros2 topic echo`), or one JSON line. Unknown
/// types print their size and bytes in hex.
pub fn format_message(type_name: &str, cdr: &[u8], json: bool) -> Result<String> {
    let value = match decode_known(type_name, cdr) {
        Some(v) => v?,
        None => serde_json::json!({
            "type": type_name,
            "cdr_bytes": cdr.len(),
            "cdr_hex": cdr.iter().map(|b| format!("{b:02x}")).collect::<String>(),
        }),
    };
    if json {
        serde_json::to_string(&value).map_err(|e| RosError::Failed(e.to_string()))
    } else {
        let yaml = serde_yaml_ng::to_string(&value).map_err(|e| RosError::Failed(e.to_string()))?;
        Ok(format!("{}---", yaml))
    }
}

/// [`discover_type`] off the async threads.
pub async fn discover_type_blocking(
    dp: &ros2_client::dds::rustdds::DomainParticipant,
    topic: &str,
    timeout: Duration,
    shutdown: &Shutdown,
) -> Result<String> {
    let (dp, topic, shutdown) = (dp.clone(), topic.to_string(), shutdown.clone());
    tokio::task::spawn_blocking(move || discover_type(&dp, &topic, timeout, &shutdown))
        .await
        .map_err(|e| RosError::Failed(e.to_string()))?
}

/// The ROS type of `topic` from DDS discovery, waiting up to `timeout`.
pub fn discover_type(
    dp: &ros2_client::dds::rustdds::DomainParticipant,
    topic: &str,
    timeout: Duration,
    shutdown: &Shutdown,
) -> Result<String> {
    let want = dds::dds_topic_name(topic);
    let deadline = Instant::now() + timeout;
    loop {
        for t in dp.discovered_topics() {
            if *t.topic_name() == want {
                if let Some(ty) = dds::ros_type_name(t.type_name()) {
                    return Ok(ty);
                }
            }
        }
        if Instant::now() >= deadline || shutdown.is_set() {
            return Err(RosError::Timeout {
                what: format!("discovering the type of {topic} (pass --type)"),
                seconds: timeout.as_secs_f64(),
            });
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Prints messages of `opts.topic` to `out` until the count, the timeout or shutdown.
/// Returns the number printed.
pub async fn echo(opts: &EchoOptions, out: &mut dyn Write, shutdown: &Shutdown) -> Result<u64> {
    let dp = dds::participant(&opts.dds)?;
    let topic = dds::absolute(&opts.topic);
    let type_name = match &opts.type_name {
        Some(t) => t.clone(),
        None => discover_type_blocking(&dp, &topic, opts.discovery_timeout, shutdown).await?,
    };
    let reader = dds::raw_reader(
        &dp,
        &topic,
        &type_name,
        &dds::qos_policies(opts.reliability, 100),
    )?;
    let mut stream = Box::pin(reader.as_async_stream());
    let mut n = 0u64;
    let deadline = opts.timeout.map(|t| tokio::time::Instant::now() + t);
    loop {
        if opts.count.is_some_and(|c| n >= c) || shutdown.is_set() {
            break;
        }
        let next = tokio::time::timeout(Duration::from_millis(100), stream.next()).await;
        if let Some(d) = deadline {
            if tokio::time::Instant::now() >= d {
                break;
            }
        }
        let item = match next {
            Err(_) => continue,
            Ok(None) => break,
            Ok(Some(item)) => item,
        };
        match item {
            Ok(sample) => {
                let raw = sample.into_value();
                match format_message(&type_name, &raw.0, opts.json) {
                    Ok(text) => {
                        writeln!(out, "{text}").map_err(|e| RosError::io("stdout", e))?;
                        out.flush().map_err(|e| RosError::io("stdout", e))?;
                        n += 1;
                    }
                    Err(e) => tracing::warn!("{topic}: {e}"),
                }
            }
            Err(e) => tracing::warn!("{topic}: read error: {e:?}"),
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tactile_msgs::cdr::Endian;
    use tactile_msgs::std_msgs::msg::String as RosString;

    #[test]
    fn formats_known_and_unknown() {
        let b = RosString { data: "hi".into() }.encode_cdr(Endian::Little);
        assert_eq!(
            format_message("std_msgs/msg/String", &b, false).unwrap(),
            "data: hi\n---"
        );
        assert_eq!(
            format_message("std_msgs/msg/String", &b, true).unwrap(),
            "{\"data\":\"hi\"}"
        );
        let u = format_message("x/msg/Y", &[0, 1, 0, 0, 7], true).unwrap();
        assert!(u.contains("\"cdr_bytes\":5"), "{u}");
        assert!(format_message("std_msgs/msg/String", &[0, 1], true).is_err());
    }
}
