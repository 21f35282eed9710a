//! The node's ROS clock: the system clock, or with `use_sim_time` the latest `/clock`
//! (`rosgraph_msgs/msg/Clock`, subscribed best effort, keep last 1, as rclcpp does). Outputs
//! are stamped with it; latencies and the driver's pairing stay on the steady and system
//! clocks of arrival.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use futures::StreamExt;
use ros2_client::{MessageTypeName, Name, Node, Subscription};
use tactile_msgs::rosgraph_msgs::msg::Clock;

use crate::{Result, RosError};

/// The ROS clock; shared between the receive task, the parameter services and the clock
/// reader.
#[derive(Debug, Default)]
pub struct RosClock {
    sim: AtomicBool,
    /// Nanoseconds of the latest `/clock`; 0 until the first, as rclcpp's clock reads 0.
    sim_ns: AtomicU64,
    received: AtomicBool,
}

impl RosClock {
    pub fn new(use_sim_time: bool) -> RosClock {
        RosClock {
            sim: AtomicBool::new(use_sim_time),
            ..RosClock::default()
        }
    }

    pub fn is_sim(&self) -> bool {
        self.sim.load(Ordering::Relaxed)
    }

    /// Switches between the system clock and `/clock` (`use_sim_time` set at run time).
    pub fn set_sim(&self, sim: bool) {
        self.sim.store(sim, Ordering::Relaxed);
    }

    /// Now, in nanoseconds since the epoch of the clock in use.
    pub fn now_ns(&self) -> u64 {
        if self.is_sim() {
            self.sim_ns.load(Ordering::Relaxed)
        } else {
            crate::dds::wall_ns()
        }
    }

    pub fn set_sim_ns(&self, ns: u64) {
        self.sim_ns.store(ns, Ordering::Relaxed);
        self.received.store(true, Ordering::Relaxed);
    }

    /// For `/diagnostics`: which clock, and whether `/clock` has spoken.
    pub fn describe(&self) -> &'static str {
        match (self.is_sim(), self.received.load(Ordering::Relaxed)) {
            (false, _) => "system (use_sim_time false)",
            (true, true) => "ROS time from /clock (use_sim_time true)",
            (true, false) => {
                "ROS time from /clock (use_sim_time true), no /clock message yet: outputs stamped 0"
            }
        }
    }
}

/// The `/clock` subscription, registered with the node (so the graph lists it).
pub fn subscribe(node: &mut Node) -> Result<Subscription<Clock>> {
    let name = Name::parse("/clock").map_err(|e| RosError::Name {
        name: "/clock".into(),
        reason: format!("{e:?}"),
    })?;
    let qos = crate::dds::qos_profile(crate::dds::Reliability::BestEffort, 1);
    let topic = node
        .create_topic(&name, MessageTypeName::new("rosgraph_msgs", "Clock"), &qos)
        .map_err(|e| RosError::dds("topic /clock", e))?;
    node.create_subscription(&topic, Some(qos))
        .map_err(|e| RosError::dds("subscription of /clock", e))
}

/// Follows `/clock` until the subscription ends.
pub async fn follow(subscription: Subscription<Clock>, clock: std::sync::Arc<RosClock>) {
    let mut stream = Box::pin(subscription.async_stream());
    while let Some(r) = stream.next().await {
        match r {
            Ok((msg, _)) => {
                let ns = u64::try_from(msg.clock.sec).unwrap_or(0) * 1_000_000_000
                    + u64::from(msg.clock.nanosec);
                clock.set_sim_ns(ns);
            }
            Err(e) => tracing::debug!("/clock: bad message: {e:?}"),
        }
    }
}
