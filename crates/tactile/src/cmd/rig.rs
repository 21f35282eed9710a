//! `tactile sim-rig` and `tactile fit-response`: a hand's taxel response measured with known
//! loads, and the `--taxel-response FILE` option of the commands that stream bags.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use tactile_core::output::Output;
use tactile_core::TaxelResponse;
use tactile_dataset::Task;
use tactile_driver::response::KnownLoad;
use tactile_sim::SimOptions;

use super::LayoutArgs;

/// The simulated uSkin's nominal sensitivity (counts per newton, x, y, z): the centre of the
/// simulator's drawn sensitivities, which the bundled models were trained around.
pub const SIM_REFERENCE: [f32; 3] = [8_000.0, 8_000.0, 16_000.0];

/// `--taxel-response FILE`: a hand's taxel response, applied after the tare.
#[derive(Debug, Clone, clap::Args)]
pub struct TaxelResponseArgs {
    /// The hand's taxel response (`tactile fit-response`): each taxel's tared counts turned
    /// into a reference taxel's (its sensitivity and crosstalk corrected); tare models only
    #[arg(long = "taxel-response", value_name = "FILE")]
    pub taxel_response: Option<PathBuf>,
}

impl TaxelResponseArgs {
    pub fn load(&self) -> Result<Option<Arc<TaxelResponse>>> {
        load_taxel_response(self.taxel_response.as_deref())
    }
}

/// The taxel response file at `path`, if one is given.
pub fn load_taxel_response(path: Option<&Path>) -> Result<Option<Arc<TaxelResponse>>> {
    path.map(|p| Ok(Arc::new(TaxelResponse::load(p)?)))
        .transpose()
}

/// Writes a known-load calibration recording of a simulated hand. The data is SYNTHETIC.
#[derive(Debug, clap::Args)]
pub struct SimRigArgs {
    /// Output folder (created; must be absent or empty): `rig/` (the bag) and `loads.csv`.
    #[arg(long)]
    out: PathBuf,
    /// The hand: as `tactile sim --hand-seed`.
    #[arg(long, default_value_t = 1)]
    hand_seed: u64,
    /// Seeds the recording's noise and drift.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn sim_rig(args: SimRigArgs) -> Result<ExitCode> {
    let (layout, preset) = args.layout.load()?;
    let mut opts = SimOptions::new(Task::Properties, layout, preset);
    opts.seed = args.seed;
    opts.hand_seed = args.hand_seed;
    let steps = tactile_sim::rig::write_rig(&args.out, &opts)?;
    let loads = steps.iter().filter(|s| s.force != [0.0; 3]).count();
    eprintln!(
        "sim-rig: wrote the known-load recording of hand {} to {} ({loads} loads, {} steps, {:.1} s; synthetic)",
        tactile_sim::hand_name(args.hand_seed),
        args.out.display(),
        steps.len(),
        match (steps.first(), steps.last()) {
            (Some(a), Some(b)) => b.end_ns.saturating_sub(a.start_ns) as f64 / 1e9,
            _ => 0.0,
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// Fits a hand's taxel response from a known-load recording (a folder with the bag `rig/`
/// and `loads.csv`, as `tactile sim-rig` writes).
#[derive(Debug, clap::Args)]
pub struct FitResponseArgs {
    /// The recording's folder.
    dir: PathBuf,
    /// The taxel response file to write (JSON).
    #[arg(long)]
    out: PathBuf,
    /// The reference taxel's counts per newton, x,y,z (default: the simulated uSkin's
    /// nominal 8000,8000,16000).
    #[arg(long, value_delimiter = ',')]
    reference: Option<Vec<f32>>,
    /// The hand's name in the file (default: the bag's hand seed, seed-H).
    #[arg(long)]
    hand: Option<String>,
    #[command(flatten)]
    layout: LayoutArgs,
}

/// Reads `loads.csv` (`step,start_ns,end_ns,fx_n,fy_n,fz_n`).
pub fn read_loads(path: &Path) -> Result<Vec<KnownLoad>> {
    let f = std::fs::File::open(path).with_context(|| format!("{}", path.display()))?;
    let mut loads = Vec::new();
    for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.with_context(|| format!("{}", path.display()))?;
        if i == 0 {
            if line.trim() != tactile_sim::rig::LOADS_HEADER {
                bail!(
                    "{}: header is {:?}; expected {:?}",
                    path.display(),
                    line.trim(),
                    tactile_sim::rig::LOADS_HEADER
                );
            }
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |why: String| anyhow::anyhow!("{} line {}: {why}", path.display(), i + 1);
        if cols.len() != 6 {
            return Err(bad(format!("{} columns; expected 6", cols.len())));
        }
        let ns = |s: &str, name: &str| {
            s.parse::<u64>()
                .map_err(|_| bad(format!("{name} {s:?} is not a whole number of nanoseconds")))
        };
        let n = |s: &str, name: &str| match s.parse::<f32>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(bad(format!("{name} {s:?} is not a number of newtons"))),
        };
        let load = KnownLoad {
            start_ns: ns(cols[1], "start_ns")?,
            end_ns: ns(cols[2], "end_ns")?,
            force: [
                n(cols[3], "fx_n")?,
                n(cols[4], "fy_n")?,
                n(cols[5], "fz_n")?,
            ],
        };
        if load.end_ns <= load.start_ns {
            return Err(bad("end_ns is not after start_ns".into()));
        }
        loads.push(load);
    }
    if loads.is_empty() {
        bail!("{}: no load steps", path.display());
    }
    Ok(loads)
}

pub fn fit_response(args: FitResponseArgs) -> Result<ExitCode> {
    let (layout, preset) = args.layout.load()?;
    let reference = match args.reference.as_deref() {
        None => SIM_REFERENCE,
        Some([x, y, z]) if [x, y, z].iter().all(|v| v.is_finite() && **v > 0.0) => [*x, *y, *z],
        Some(v) => bail!("--reference {v:?}: three positive counts per newton, x,y,z"),
    };
    let out = Output::check(&args.out, &[args.dir.as_path()])?;
    let loads = read_loads(&args.dir.join("loads.csv"))?;
    let (bag, topics) = super::open_hand_bag(&args.dir.join("rig"), &preset)?;
    let hand = match &args.hand {
        Some(h) => h.clone(),
        None => bag
            .custom_data()
            .get("hand_seed")
            .map_or_else(|| "unnamed".to_string(), |s| format!("seed-{s}")),
    };
    let (fit, _) =
        tactile_dataset::frames::fit_response(&Arc::new(bag), topics, &layout, &preset, loads)?;
    let (response, summary) = fit.finish(&hand, reference)?;
    out.write(response.to_json()?.as_bytes())?;
    let s = summary.relative_sensitivity;
    eprintln!(
        "fit-response: {} taxels of hand {hand} from {} loads ({} frames); sensitivity / reference, median (5-95 %): x {:.3} ({:.3}-{:.3}), y {:.3} ({:.3}-{:.3}), z {:.3} ({:.3}-{:.3}); largest crosstalk {:.3}; residual {:.2} % of the response; wrote {}",
        summary.taxels,
        summary.load_steps,
        summary.frames_averaged,
        s[0][0], s[0][1], s[0][2], s[1][0], s[1][1], s[1][2], s[2][0], s[2][1], s[2][2],
        summary.largest_crosstalk,
        100.0 * summary.residual_relative,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
