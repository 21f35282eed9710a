//! Keeps the last SECONDS of every trial bag of a folder (bags + trials.csv), as the demo
//! recording does: the dataset builder trains object models on the end of each trial (the
//! steady grasp), so that is the part worth replaying. With HEAD_SECONDS, the first
//! HEAD_SECONDS (the idle hand before the grasp, from which the driver's calibration takes its
//! tare) are kept too, moved in time to end one tactile period before the tail starts, so that
//! a replay at recorded timing does not wait through the cut.
//!
//! usage: cargo run -p tactile-ros --example tail_bags -- IN_DIR OUT_DIR SECONDS [HEAD_SECONDS]

use std::path::PathBuf;

use tactile_bag::{Bag, BagWriter, TopicSpec, WriteOptions};
use tactile_dataset::Manifest;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (input, output, seconds, head) = match args.as_slice() {
        [i, o, s] => (i, o, s, None),
        [i, o, s, h] => (i, o, s, Some(h)),
        _ => return Err("usage: tail_bags IN_DIR OUT_DIR SECONDS [HEAD_SECONDS]".into()),
    };
    let (input, output) = (PathBuf::from(input), PathBuf::from(output));
    let keep_ns = (seconds.parse::<f64>()? * 1e9) as u64;
    let head_ns = match head {
        Some(h) => (h.parse::<f64>()? * 1e9) as u64,
        None => 0,
    };
    // The gap left between the moved head and the tail: one 30 Hz tactile period.
    let gap_ns = 33_000_000u64;
    let manifest = Manifest::load(&input)?;
    std::fs::create_dir_all(&output)?;
    for trial in &manifest.trials {
        let bag = Bag::open(input.join(&trial.bag))?;
        let from = bag.end_time_ns().unwrap_or(0).saturating_sub(keep_ns);
        let opts = WriteOptions {
            custom_data: bag.custom_data().clone(),
            ros_distro: bag.ros_distro().unwrap_or("").to_string(),
            ..WriteOptions::default()
        };
        let mut w = BagWriter::create(output.join(&trial.bag), opts)?;
        let mut ids = Vec::new();
        for t in bag.topics() {
            ids.push(w.add_topic(TopicSpec::new(
                t.name.clone(),
                t.type_name.clone(),
                t.message_definition.clone().unwrap_or_default(),
                t.offered_qos_profiles.clone(),
            ))?);
        }
        let start = bag.start_time_ns().unwrap_or(0);
        if head_ns > 0 {
            // Moved so that the head's last message lands `gap_ns` before the tail's first.
            let shift = (from.saturating_sub(gap_ns)).saturating_sub(start + head_ns);
            for m in bag.messages()? {
                let m = m?;
                if m.log_time_ns < start + head_ns && m.log_time_ns < from {
                    w.write(ids[m.topic], m.log_time_ns + shift, &m.data)?;
                }
            }
        }
        for m in bag.messages()? {
            let m = m?;
            if m.log_time_ns >= from {
                w.write(ids[m.topic], m.log_time_ns, &m.data)?;
            }
        }
        w.finish()?;
    }
    std::fs::copy(input.join("trials.csv"), output.join("trials.csv"))?;
    Ok(())
}
