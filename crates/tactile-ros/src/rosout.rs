//! Logs on `/rosout`: a `tracing` layer that hands each event at or above the configured
//! level to the node, which publishes it as `rcl_interfaces/msg/Log` (with the node's logger
//! name, the event's file, module and line).
//!
//! The layer never blocks the thread that logs (the inference thread among them): it formats
//! the event and `try_send`s it into a bounded channel; when the channel is full the record
//! is dropped and counted ([`dropped`]). Events of ros2-client and RustDDS are left out, so
//! that publishing a log cannot log again. Records logged before the node exists wait in the
//! channel and go out once it does.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::Context;
use tracing_subscriber::Layer;

/// Records that may wait for the node; more are dropped (counted).
pub const CAPACITY: usize = 1024;

/// One event, ready to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRecord {
    /// rcl's severity: 10 debug, 20 info, 30 warn, 40 error.
    pub level: u8,
    pub msg: String,
    pub file: &'static str,
    pub function: &'static str,
    pub line: u32,
}

type Receiver = tokio::sync::mpsc::Receiver<LogRecord>;

static RECEIVER: OnceLock<Mutex<Option<Receiver>>> = OnceLock::new();
static DROPPED: AtomicU64 = AtomicU64::new(0);

/// Records dropped because the channel was full.
pub fn dropped() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

/// The receiving end for the node, once; `None` when no [`RosoutLayer`] was installed (logs
/// on `/rosout` disabled) or the node took it already.
pub fn take_receiver() -> Option<Receiver> {
    RECEIVER
        .get()
        .and_then(|m| m.lock().unwrap_or_else(|e| e.into_inner()).take())
}

/// The `tracing` layer. Install one per process (a second's records go nowhere).
pub struct RosoutLayer {
    tx: tokio::sync::mpsc::Sender<LogRecord>,
}

impl RosoutLayer {
    pub fn new() -> RosoutLayer {
        let (tx, rx) = tokio::sync::mpsc::channel(CAPACITY);
        let _ = RECEIVER.set(Mutex::new(Some(rx)));
        RosoutLayer { tx }
    }
}

impl Default for RosoutLayer {
    fn default() -> Self {
        RosoutLayer::new()
    }
}

/// rcl's severity of a `tracing` level.
pub fn rcl_level(level: &Level) -> u8 {
    match *level {
        Level::TRACE | Level::DEBUG => 10,
        Level::INFO => 20,
        Level::WARN => 30,
        Level::ERROR => 40,
    }
}

/// The message, then ` key=value` for every other field.
#[derive(Default)]
struct Message(String, String);

impl Visit for Message {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        } else {
            let _ = write!(self.1, " {}={value}", field.name());
        }
    }
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let _ = write!(self.1, " {}={value:?}", field.name());
        }
    }
}

impl<S: Subscriber> Layer<S> for RosoutLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        let target = meta.target();
        if target.starts_with("rustdds") || target.starts_with("ros2_client") {
            return;
        }
        let mut m = Message::default();
        event.record(&mut m);
        m.0.push_str(&m.1);
        let record = LogRecord {
            level: rcl_level(meta.level()),
            msg: m.0,
            file: meta.file().unwrap_or(""),
            function: meta.module_path().unwrap_or(target),
            line: meta.line().unwrap_or(0),
        };
        if self.tx.try_send(record).is_err() {
            DROPPED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// rcl's `/rosout` QoS: reliable, transient local, keep last 1000, lifespan 10 s, so that a
/// subscriber that joins late still gets the start-up lines.
pub fn qos() -> ros2_client::QosProfile {
    crate::dds::qos_profile(crate::dds::Reliability::Reliable, 1000)
        .durability(ros2_client::qos::Durability::TransientLocal)
        .lifespan(Some(std::time::Duration::from_secs(10)))
}

/// Publishes the records on `/rosout` as `rcl_interfaces/msg/Log`, named `logger`, stamped
/// with the node's clock, until the channel closes.
pub async fn publish(
    mut records: Receiver,
    publisher: ros2_client::Publisher<ros2_client::log::Log>,
    logger: String,
    clock: std::sync::Arc<crate::clock::RosClock>,
) {
    while let Some(r) = records.recv().await {
        let stamp = ros2_client::builtin_interfaces::Time::from_nanos(
            i64::try_from(clock.now_ns()).unwrap_or(i64::MAX),
        );
        let log = ros2_client::log::Log {
            stamp,
            level: r.level,
            name: logger.clone(),
            msg: r.msg,
            file: r.file.to_string(),
            function: r.function.to_string(),
            line: r.line,
        };
        if publisher.publish(log).is_err() {
            // Not logged: a log of a failed log would come straight back here.
            DROPPED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// rcl's logger name of a node: its fully qualified name without the leading slash, with
/// dots for slashes (`/left/hand` logs as `left.hand`).
pub fn logger_name(namespace: &str, node_name: &str) -> String {
    crate::dds::resolve(namespace, node_name)
        .trim_start_matches('/')
        .replace('/', ".")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tracing_subscriber::layer::SubscriberExt;

    #[test]
    fn events_become_records_without_ros2_clients_own() {
        let subscriber = tracing_subscriber::registry().with(RosoutLayer::new());
        tracing::subscriber::with_default(subscriber, || {
            tracing::info!(node = "/left/hand", "tactile node running");
            tracing::warn!(target: "ros2_client::rosout", "not this one");
            tracing::error!("bad {}", 3);
        });
        let mut rx = take_receiver().expect("the layer's receiver");
        let first = rx.try_recv().unwrap();
        assert_eq!(first.level, 20);
        assert_eq!(first.msg, "tactile node running node=/left/hand");
        assert!(first.file.ends_with("rosout.rs"), "{}", first.file);
        assert!(first.line > 0);
        assert_eq!(first.function, module_path!());
        let second = rx.try_recv().unwrap();
        assert_eq!((second.level, second.msg.as_str()), (40, "bad 3"));
        assert!(rx.try_recv().is_err());
        assert!(take_receiver().is_none(), "taken once");
        assert_eq!(logger_name("/left", "hand"), "left.hand");
        assert_eq!(logger_name("/", "tactile"), "tactile");
    }
}
