use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use tactile_dataset::Task;
use tactile_sim::{simulate, SimOptions};

use super::progress::Progress;
use super::LayoutArgs;

/// Writes synthetic trials (one MCAP bag each) and their trials.csv. The data is SYNTHETIC.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// object: the 20 recognition objects (30 trials each, 30 Hz);
    /// properties: the 45 property objects (2 trials each, 100 Hz, 17 s).
    #[arg(long, value_parser = parse_task)]
    task: Task,
    /// Output folder (created; must be absent or empty).
    #[arg(long)]
    out: PathBuf,
    /// Seeds the trials: poses, grips, noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seeds the hand: every taxel's baseline, sensitivity and crosstalk. Keep it to make new
    /// trials for a model trained on this hand (the bundled models: 1).
    #[arg(long, default_value_t = 1)]
    hand_seed: u64,
    /// Trials per object (default: the paper's, 30 or 2).
    #[arg(long)]
    trials: Option<usize>,
    /// Comma-separated object names (default: all of the task's).
    #[arg(long, value_delimiter = ',')]
    objects: Option<Vec<String>>,
    /// Cut every trial to at most this many tactile messages (quick tests).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Make every trial exactly this many tactile messages long (long recordings).
    #[arg(long, conflicts_with = "max_steps")]
    steps: Option<usize>,
    /// Worker threads (output does not depend on it).
    #[arg(long)]
    threads: Option<usize>,
    /// List the task's objects and exit.
    #[arg(long)]
    list: bool,
    #[command(flatten)]
    layout: LayoutArgs,
}

pub fn parse_task(s: &str) -> std::result::Result<Task, String> {
    Task::parse(s).ok_or_else(|| format!("{s:?} is not a task: object or properties"))
}

pub fn run(args: Args) -> Result<ExitCode> {
    if args.list {
        for name in tactile_sim::object_names(args.task) {
            println!("{name}");
        }
        return Ok(ExitCode::SUCCESS);
    }
    let (layout, preset) = args.layout.load()?;
    let mut opts = SimOptions::new(args.task, layout, preset);
    opts.seed = args.seed;
    opts.hand_seed = args.hand_seed;
    opts.trials_per_object = args.trials;
    opts.objects = args.objects;
    opts.max_steps = args.max_steps;
    opts.steps = args.steps;
    if let Some(t) = args.threads {
        opts.threads = t.max(1);
    }
    let progress = Progress::new("sim", "trials");
    let report = simulate(&args.out, &opts, &|d, t| progress.update(d, t))?;
    eprintln!(
        "sim: wrote {} synthetic {} trials to {} ({} tactile and {} joint messages) in {:.1} s",
        report.trials,
        args.task,
        args.out.display(),
        report.tactile_messages,
        report.joint_messages,
        progress.elapsed_s()
    );
    Ok(ExitCode::SUCCESS)
}
