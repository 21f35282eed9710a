//! CDR decode throughput of a full hand's `SensStream` (15 patches of 16 taxels, with
//! forces): the median, lowest and highest frames/s of several rounds.
//!
//! `cargo bench -p tactile-msgs --bench cdr_decode` (optimised, as the daemon runs);
//! `-- --rounds N --frames M` to change the rounds and the frames decoded per round.

use std::hint::black_box;
use std::time::Instant;

use tactile_msgs::cdr::Endian;
use tactile_msgs::xela_server_ros2::msg::{Forces, SensStream, SensorFull, Taxel};
use tactile_msgs::RosMessage;

/// A uSkin patch at `pos` with 16 taxels and one force.
fn sensor(pos: u8) -> SensorFull {
    SensorFull {
        message: 5548,
        time: 1_695_696_620.896_769_8,
        model: "uSPa44".into(),
        sensor_pos: pos,
        taxels: (0..16)
            .map(|i| Taxel {
                x: 49331u16.wrapping_add(i),
                y: 17509,
                z: u16::MAX - i,
            })
            .collect(),
        forces: vec![Forces {
            x: -0.133,
            y: 0.5,
            z: 5.4,
        }],
    }
}

/// The value after `flag` in the arguments, or `default`.
fn arg(flag: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Frames/s of decoding `bytes` `frames` times; fails if a decode does.
fn round(bytes: &[u8], frames: usize) -> Result<f64, tactile_msgs::cdr::CdrError> {
    let start = Instant::now();
    let mut taxels = 0usize;
    for _ in 0..frames {
        let m = SensStream::decode_cdr(black_box(bytes))?;
        taxels += m.sensors.iter().map(|s| s.taxels.len()).sum::<usize>();
    }
    let secs = start.elapsed().as_secs_f64();
    assert_eq!(taxels, frames * 240, "every frame decodes to 240 taxels");
    Ok(frames as f64 / secs)
}

fn main() -> Result<(), tactile_msgs::cdr::CdrError> {
    let rounds = arg("--rounds", 7).max(1);
    let frames = arg("--frames", 100_000).max(1);
    let hand = SensStream {
        sensors: (1..=15).map(sensor).collect(),
    };
    let bytes = hand.encode_cdr(Endian::Little);
    round(&bytes, frames / 10 + 1)?; // warm-up
    let mut rates = (0..rounds)
        .map(|_| round(&bytes, frames))
        .collect::<Result<Vec<f64>, _>>()?;
    rates.sort_by(f64::total_cmp);
    println!(
        "SensStream decode, {} bytes/frame, {frames} frames x {rounds} rounds: \
         median {:.0} frames/s (lowest {:.0}, highest {:.0})",
        bytes.len(),
        rates[rates.len() / 2],
        rates[0],
        rates[rates.len() - 1]
    );
    Ok(())
}
