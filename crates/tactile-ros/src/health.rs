//! The sensor-health part of `/diagnostics`: dead patches (frozen or all-zero taxels, named),
//! a joint stream that stopped, and stamps that went backwards (see
//! [`tactile_driver::Health`]). Added to the message the node makes each period.

use tactile_driver::{Driver, Stamp};
use tactile_msgs::diagnostic_msgs::msg::{DiagnosticArray, KeyValue};

/// Raises the first status of `msg` to WARN (level 1) with `text`, or appends `text` to a
/// message that already warns.
pub fn warn(msg: &mut DiagnosticArray, text: &str) {
    let Some(status) = msg.status.first_mut() else {
        return;
    };
    if status.level == 0 {
        status.level = 1;
        status.message = text.to_string();
    } else if !status.message.contains(text) {
        status.message = format!("{}; {text}", status.message);
    }
}

/// What the previous period showed, to report changes.
pub struct HealthDiagnostics {
    patch_names: Vec<String>,
    joint_topic: String,
    max_joint_age_ns: u64,
    last_backwards: [u64; 4],
}

impl HealthDiagnostics {
    pub fn new(patch_names: Vec<String>, joint_topic: String, max_joint_age_ns: u64) -> Self {
        HealthDiagnostics {
            patch_names,
            joint_topic,
            max_joint_age_ns,
            last_backwards: [0; 4],
        }
    }

    /// Adds `patches_dead` (`name:frozen` / `name:zero`, comma-separated), `joint_age_ms`
    /// (receive age of the newest accepted joint state at `now_ns`; empty before the
    /// first), and `stamps_backwards.<stamp>` (totals); warns about each problem present in
    /// this period.
    pub fn annotate(&mut self, msg: &mut DiagnosticArray, driver: &Driver, now_ns: u64) {
        let health = driver.health();
        let dead: Vec<String> = health
            .dead_patches()
            .into_iter()
            .map(|(p, why)| {
                let name = self.patch_names.get(p).map_or("?", String::as_str);
                format!("{name}:{}", why.as_str())
            })
            .collect();
        let joint_age = driver.joint_stamp_ns().map(|j| now_ns.saturating_sub(j));
        let mut values = vec![
            ("patches_dead".to_string(), dead.join(",")),
            (
                "joint_age_ms".to_string(),
                joint_age.map_or(String::new(), |ns| format!("{:.1}", ns as f64 / 1e6)),
            ),
        ];
        let mut backwards_now = Vec::new();
        for s in Stamp::ALL {
            let n = health.stamps_backwards(s);
            values.push((format!("stamps_backwards.{}", s.as_str()), n.to_string()));
            let before = &mut self.last_backwards[s as usize];
            if n > *before {
                backwards_now.push(format!("{} {}", s.as_str(), n - *before));
            }
            *before = n;
        }
        if let Some(status) = msg.status.first_mut() {
            status.values.extend(
                values
                    .into_iter()
                    .map(|(key, value)| KeyValue { key, value }),
            );
        }
        if !dead.is_empty() {
            warn(msg, &format!("dead patches: {}", dead.join(",")));
        }
        match joint_age {
            Some(age) if age > self.max_joint_age_ns => warn(
                msg,
                &format!(
                    "joint stream stale: newest joint state on {} is {:.0} ms old (limit {:.0} ms), frames dropped",
                    self.joint_topic,
                    age as f64 / 1e6,
                    self.max_joint_age_ns as f64 / 1e6
                ),
            ),
            None if driver.stats().tactile_messages > 0 => warn(
                msg,
                &format!("no joint state received on {}", self.joint_topic),
            ),
            _ => {}
        }
        if !backwards_now.is_empty() {
            warn(
                msg,
                &format!("stamps went backwards: {}", backwards_now.join(", ")),
            );
        }
    }
}
