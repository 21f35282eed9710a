use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Result};
use tactile_dataset::Task;
use tactile_sim::{simulate, DrawnObjects, SimOptions};

use super::progress::Progress;
use super::LayoutArgs;

/// Writes synthetic trials (one MCAP bag each) and their trials.csv. The data is SYNTHETIC.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// object: the 20 recognition objects (30 trials each, 30 Hz);
    /// properties: the 45 property objects (2 trials each, 100 Hz, 17 s).
    #[arg(long, value_parser = parse_task)]
    task: Task,
    /// Output folder (created; must be absent or empty). Not needed with --list.
    #[arg(long, required_unless_present = "list")]
    out: Option<PathBuf>,
    /// Seeds the trials: poses, grips, noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seeds the hand: every taxel's baseline, sensitivity and crosstalk. Keep it to make new
    /// trials for a model trained on this hand (the bundled models: 1).
    #[arg(long, default_value_t = 1)]
    hand_seed: u64,
    /// Trials per object (default: the paper's, 30 or 2).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true)]
    trials: Option<usize>,
    /// Comma-separated object names (default: all of the task's).
    #[arg(long, value_delimiter = ',')]
    objects: Option<Vec<String>>,
    /// Properties task: this many objects drawn at random instead of the 45 of the catalogue,
    /// each with its own body and its mass, stiffness and friction drawn inside its classes
    /// (docs/data.md), named drawn_SEED_INDEX
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, conflicts_with = "objects")]
    drawn_objects: Option<usize>,
    /// Seeds the drawn objects (default: --seed)
    #[arg(long, requires = "drawn_objects")]
    object_seed: Option<u64>,
    /// Cut every trial to at most this many tactile messages (quick tests).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true)]
    max_steps: Option<usize>,
    /// Make every trial exactly this many tactile messages long (long recordings).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true, conflicts_with = "max_steps")]
    steps: Option<usize>,
    /// Worker threads (output does not depend on it).
    #[arg(long, value_parser = super::count, allow_negative_numbers = true)]
    threads: Option<usize>,
    /// Go on past the size bound (an estimated 20 GiB of bags or 100 000 trials).
    #[arg(long)]
    allow_large: bool,
    /// List the task's objects and exit.
    #[arg(long)]
    list: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

/// Bag bytes per tactile message, with the joint states beside it (a 20 000-step object trial
/// of `tactile sim`: 40 953 494 bytes).
const BYTES_PER_STEP: u64 = 2048;
/// The bound `--allow-large` lifts.
const MAX_BYTES: u64 = 20 << 30;
const MAX_TRIALS: u64 = 100_000;

/// Refuses, before any work, a corpus past [`MAX_BYTES`] or [`MAX_TRIALS`], with the estimate.
fn check_size(args: &Args) -> Result<()> {
    if args.allow_large {
        return Ok(());
    }
    let objects = match (&args.objects, args.drawn_objects) {
        (_, Some(n)) => n,
        (Some(names), None) => names.len(),
        (None, None) => tactile_sim::object_names(args.task).len(),
    } as u64;
    let per_object = args.trials.map_or(
        match args.task {
            Task::Object => 30,
            Task::Properties => 2,
        },
        |t| t as u64,
    );
    // The longest trial the task's timelines make: 330 steps at 30 Hz, 17 s at 100 Hz.
    let longest = match args.task {
        Task::Object => 330,
        Task::Properties => 1700,
    };
    let steps = args.steps.or(args.max_steps).map_or(longest, |s| s as u64);
    let trials = objects.saturating_mul(per_object);
    let bytes = trials.saturating_mul(steps).saturating_mul(BYTES_PER_STEP);
    if trials > MAX_TRIALS || bytes > MAX_BYTES {
        bail!(
            "{trials} trials of up to {steps} steps would write about {:.1} GiB of bags: past \
             the bound of {MAX_TRIALS} trials and {} GiB; give --allow-large to go on",
            bytes as f64 / (1u64 << 30) as f64,
            MAX_BYTES >> 30
        );
    }
    Ok(())
}

pub fn parse_task(s: &str) -> std::result::Result<Task, String> {
    Task::parse(s).ok_or_else(|| format!("{s:?} is not a task: object or properties"))
}

pub fn run(args: Args) -> Result<ExitCode> {
    if args.drawn_objects.is_some() && args.task != Task::Properties {
        bail!("--drawn-objects draws property objects: give --task properties");
    }
    let drawn = args.drawn_objects.map(|count| DrawnObjects {
        count,
        seed: args.object_seed.unwrap_or(args.seed),
    });
    if args.list {
        match drawn {
            Some(d) => {
                for o in tactile_sim::drawn::drawn_property_objects(d.count, d.seed) {
                    let [h, s, sl] = o.levels;
                    let m = &o.spec.material;
                    outln!(
                        "{} heaviness {h} softness {s} slipperiness {sl}: {:.0} g, conform {:.2}, mu {:.2}, {:?}",
                        o.spec.name,
                        o.spec.mass_g,
                        m.conform,
                        m.mu,
                        o.spec.body
                    );
                }
            }
            None => {
                for name in tactile_sim::object_names(args.task) {
                    outln!("{name}");
                }
            }
        }
        return Ok(ExitCode::SUCCESS);
    }
    check_size(&args)?;
    let (layout, preset) = args.layout.load()?;
    let mut opts = SimOptions::new(args.task, layout, preset);
    opts.seed = args.seed;
    opts.hand_seed = args.hand_seed;
    opts.trials_per_object = args.trials;
    opts.objects = args.objects;
    opts.drawn_objects = drawn;
    opts.max_steps = args.max_steps;
    opts.steps = args.steps;
    if let Some(t) = args.threads {
        opts.threads = t.max(1);
    }
    let Some(out) = args.out else {
        bail!("--out is needed to simulate (clap requires it unless --list)");
    };
    let progress = Progress::new("sim", "trials");
    let report = simulate(&out, &opts, &|p| {
        let detail = format!(", {} tactile messages", p.messages);
        progress.update_with(p.trials_done, p.trials, &detail);
    })?;
    eprintln!(
        "sim: wrote {} synthetic {} trials to {} ({} tactile and {} joint messages) in {:.1} s",
        report.trials,
        args.task,
        out.display(),
        report.tactile_messages,
        report.joint_messages,
        progress.elapsed_s()
    );
    Ok(ExitCode::SUCCESS)
}
