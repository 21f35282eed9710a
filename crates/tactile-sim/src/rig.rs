//! `tactile sim-rig`: a known-load calibration recording of a simulated hand.
//!
//! A rig loads every taxel of the hand at once with the same known force (a pressure chamber
//! with a shear plate, say): the hand at rest, then each load of [`RIG_LOADS`] held for
//! [`LOAD_S`] with [`REST_S`] of rest after it. The recording is one rosbag2 bag (`rig/`) of
//! the same messages a trial has, through the hand's own taxels (baseline, sensitivity,
//! crosstalk, saturation, drift and noise), and `loads.csv` beside it:
//! `step,start_ns,end_ns,fx_n,fy_n,fz_n`, every step with its time range (in the messages'
//! clock; the bag logs each message 0.3-1.5 ms later) and the force on each taxel in newtons, in the
//! taxel's frame (x, y shear, z normal); rest steps have zero force. `tactile fit-response`
//! turns it into the hand's taxel response.
//!
//! The loads are small (at most 0.1 N on an axis, where the simulator's response is within
//! 3 % of linear), so the fit measures each taxel's sensitivity and crosstalk at the origin;
//! the saturation is the same on every hand and stays in what a model learns.

use std::io::Write;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile_msgs::cdr::Endian;
use tactile_msgs::sensor_msgs::msg::JointState;
use tactile_msgs::std_msgs::msg::Header;
use tactile_msgs::RosMessage;

use super::{prepare_output, stamp, stream_seed, Ctx, Drift, Result, SimError, SimOptions};

/// The rig's loads, N per taxel (x, y shear, z normal), in order.
pub const RIG_LOADS: [[f32; 3]; 6] = [
    [0.0, 0.0, 0.1],
    [0.0, 0.0, 0.05],
    [0.06, 0.0, 0.08],
    [-0.06, 0.0, 0.08],
    [0.0, 0.06, 0.08],
    [0.0, -0.06, 0.08],
];
/// Seconds each load is held.
pub const LOAD_S: f32 = 1.0;
/// Seconds of rest before the first load and after each.
pub const REST_S: f32 = 0.6;
/// Tactile and joint messages a second.
const RATE_HZ: f32 = 100.0;

/// One step of a rig recording, as `loads.csv` lists it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigStep {
    pub start_ns: u64,
    pub end_ns: u64,
    /// N per taxel; zero at rest.
    pub force: [f32; 3],
}

/// `loads.csv`'s header.
pub const LOADS_HEADER: &str = "step,start_ns,end_ns,fx_n,fy_n,fz_n";

/// Writes the rig recording of `opts`'s hand (`opts.hand_seed`; `opts.seed` seeds the noise
/// and drift) into `out`: `out/rig/` and `out/loads.csv`. Returns the steps.
pub fn write_rig(out: &Path, opts: &SimOptions) -> Result<Vec<RigStep>> {
    prepare_output(out)?;
    let ctx = Ctx::new(opts);
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(opts.seed, 3, 0));
    let drift = Drift {
        offsets: ctx.per_taxel_axis(&mut rng, [60.0, 60.0, 90.0]),
        rates: ctx.per_taxel_axis(&mut rng, [8.0, 8.0, 15.0]),
    };
    // The steps: rest, then each load followed by rest.
    let mut plan: Vec<(f32, f32, [f32; 3])> = Vec::new();
    let mut t = 0.0f32;
    plan.push((t, t + REST_S, [0.0; 3]));
    t += REST_S;
    for load in RIG_LOADS {
        plan.push((t, t + LOAD_S, load));
        t += LOAD_S;
        plan.push((t, t + REST_S, [0.0; 3]));
        t += REST_S;
    }
    let duration = t;
    let rig = out.join("rig");
    let (mut writer, tactile, joints) = ctx.open_bag(&rig, "calibration rig")?;
    let t0_ns: u64 = 1_700_000_000_000_000_000;
    let ns = |t: f32| t0_ns + (f64::from(t) * 1e9) as u64;
    // The hand open, still: every joint at the middle of its range.
    let q: Vec<f64> = ctx
        .limits
        .iter()
        .map(|(lo, hi)| f64::from(0.5 * (lo + hi)))
        .collect();
    let steps = (duration * RATE_HZ).round() as usize;
    for step in 0..steps {
        let t = 0.005 + step as f32 / RATE_HZ;
        let stamp_ns = ns(t);
        let msg = JointState {
            header: Header {
                stamp: stamp(stamp_ns.saturating_sub(2_000_000)),
                frame_id: String::new(),
            },
            name: opts.preset.joint_names.clone(),
            position: q.clone(),
            velocity: vec![0.0; q.len()],
            effort: Vec::new(),
        };
        writer.write(
            joints,
            stamp_ns.saturating_sub(1_000_000),
            &msg.encode_cdr(Endian::Little),
        )?;
        let load = plan
            .iter()
            .find(|(a, b, _)| t >= *a && t < *b)
            .map_or([0.0; 3], |p| p.2);
        let forces: Vec<Vec<[f32; 3]>> = ctx.sensors.iter().map(|p| vec![load; p.len()]).collect();
        let msg = ctx.tactile_message(step, t, stamp_ns, &forces, &drift, &mut rng);
        let latency = rng.random_range(300_000u64..1_500_000);
        writer.write(tactile, stamp_ns + latency, &msg.encode_cdr(Endian::Little))?;
    }
    writer.finish()?;
    let steps: Vec<RigStep> = plan
        .iter()
        .map(|&(a, b, force)| RigStep {
            start_ns: ns(a),
            end_ns: ns(b),
            force,
        })
        .collect();
    let path = out.join("loads.csv");
    let io = |source| SimError::Io {
        path: path.clone(),
        source,
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).map_err(io)?);
    writeln!(f, "{LOADS_HEADER}").map_err(io)?;
    for (i, s) in steps.iter().enumerate() {
        writeln!(
            f,
            "{i},{},{},{},{},{}",
            s.start_ns, s.end_ns, s.force[0], s.force[1], s.force[2]
        )
        .map_err(io)?;
    }
    f.flush().map_err(io)?;
    Ok(steps)
}

/// The taxel characteristics of hand `hand_seed` (patch by patch), as every trial of that
/// hand has them: for tests of a calibration against the truth.
pub fn hand_sensors(opts: &SimOptions) -> Vec<Vec<crate::sensor::TaxelSensor>> {
    Ctx::new(opts).sensors
}
