//! `tactile`: the command-line entry point. It parses arguments and wires the pure crates
//! (layout, driver, bag, ...) together; the work happens in those crates.

/// `println!` for command output: a failed write (a closed pipe above all) is an error the
/// command returns, rather than a panic; `main` ends a broken pipe quietly.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// `print!` for command output, as [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut stdout = std::io::stdout().lock();
        write!(stdout, $($arg)*)?;
        stdout.flush()?
    }};
}

mod cmd;

/// candle allocates per operation; mimalloc about doubles training and inference speed. The
/// counting wrapper lets `tactile bench` report allocations per frame.
#[global_allocator]
static GLOBAL: tactile_bench::Counting<mimalloc::MiMalloc> =
    tactile_bench::Counting::new(mimalloc::MiMalloc);

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "tactile",
    version,
    about = "Real-time tactile inference for multi-fingered robot hands over ROS 2",
    long_about = None
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the hand frame layout: what each of the frame's values holds.
    Layout(cmd::layout::Args),
    /// Inspect rosbag2 bags.
    #[command(subcommand)]
    Bag(cmd::bag::BagCommand),
    /// Decode a bag's tactile and joint messages into hand frames (JSON lines on stdout).
    Frames(cmd::frames::Args),
    /// Simulate labelled trials of a synthetic uSkin/Allegro hand into rosbag2 bags.
    Sim(cmd::sim::Args),
    /// Simulate a known-load calibration recording of a synthetic hand (for fit-response).
    SimRig(cmd::rig::SimRigArgs),
    /// Fit a hand's taxel response (sensitivity and crosstalk per taxel) from known loads.
    FitResponse(cmd::rig::FitResponseArgs),
    /// Build a dataset file from a folder of trial bags and trials.csv.
    Dataset(cmd::dataset::Args),
    /// Score simple baselines (nearest centroid, linear) on a dataset.
    Baselines(cmd::dataset::BaselineArgs),
    /// Print the MS-CNN architectures I..IX: layers, shapes, parameter counts.
    Arch(cmd::model::ArchArgs),
    /// Train an MS-CNN (or fine-tune one by transfer) on a dataset file.
    Train(cmd::model::TrainArgs),
    /// Evaluate a model on a dataset as the paper measured it.
    Eval(cmd::model::EvalArgs),
    /// Calibrate a properties model's confidence on held-out samples (a temperature per property)
    Calibrate(cmd::model::CalibrateArgs),
    /// Predictions for every frame of a bag, through the daemon's code path.
    Infer(cmd::model::InferArgs),
    /// Grad-CAM++ and guided Grad-CAM++ saliency of a model, drawn on the hand (PNG).
    Saliency(cmd::viz::SaliencyArgs),
    /// Plots (PNG) from training logs and saved evaluations.
    #[command(subcommand)]
    Plot(cmd::viz::PlotCommand),
    /// A self-contained HTML report of a model on a dataset.
    Report(cmd::viz::ReportArgs),
    /// The daemon's live hand map, top classes, properties and latency in a terminal.
    View(cmd::view::Args),
    /// Linear, SVM and ResNet-18 baselines beside MS-CNN models on one dataset, same evaluation.
    Compare(cmd::compare::Args),
    /// Run the ROS 2 inference node (live tactile + joint topics in, object/properties out).
    Run(cmd::run::Args),
    /// Play a rosbag2 bag onto its topics (raw CDR, recorded timing).
    Replay(cmd::replay::Args),
    /// Print the messages of a topic (YAML like `ros2 topic echo`, or --json).
    Echo(cmd::echo::Args),
    /// Record topics into an MCAP rosbag2 bag, optionally labelled in trials.csv.
    Record(cmd::record::Args),
    /// One-command demo: the node, a bundled recording and the predictions, over loopback.
    Demo(cmd::demo::Args),
    /// Speed figures: forward latency, throughput, decode, training, the daemon (docs/performance.md).
    Bench(cmd::bench::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The daemon's ROS arguments set its logging: `tactile run` installs its own.
    if !matches!(cli.command, Command::Run(_)) {
        cmd::logging::init(cmd::logging::DEFAULT, None);
    }
    let result = match cli.command {
        Command::Layout(args) => cmd::layout::run(args),
        Command::Bag(c) => cmd::bag::run(c),
        Command::Frames(args) => cmd::frames::run(args),
        Command::Sim(args) => cmd::sim::run(args),
        Command::SimRig(args) => cmd::rig::sim_rig(args),
        Command::FitResponse(args) => cmd::rig::fit_response(args),
        Command::Dataset(args) => cmd::dataset::run(args),
        Command::Baselines(args) => cmd::dataset::baselines(args),
        Command::Arch(args) => cmd::model::arch(args),
        Command::Train(args) => cmd::model::train_cmd(args),
        Command::Eval(args) => cmd::model::eval(args),
        Command::Calibrate(args) => cmd::model::calibrate(args),
        Command::Infer(args) => cmd::model::infer(args),
        Command::Saliency(args) => cmd::viz::saliency(args),
        Command::Plot(c) => cmd::viz::plot(c),
        Command::Report(args) => cmd::viz::report(args),
        Command::View(args) => cmd::view::run(args),
        Command::Compare(args) => cmd::compare::run(args),
        Command::Run(args) => cmd::run::run(args),
        Command::Replay(args) => cmd::replay::run(args),
        Command::Echo(args) => cmd::echo::run(args),
        Command::Record(args) => cmd::record::run(args),
        Command::Demo(args) => cmd::demo::run(args),
        Command::Bench(args) => cmd::bench::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => report_error(e),
    }
}

/// One line: the chain of causes, outermost first. Output cut short by its reader (`tactile
/// layout --json | head`) is not an error: the command ends quietly, with status 0.
fn report_error(e: anyhow::Error) -> ExitCode {
    let broken_pipe = e.chain().any(|c| {
        let pipe = std::io::ErrorKind::BrokenPipe;
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == pipe)
            || c.downcast_ref::<serde_json::Error>()
                .is_some_and(|j| j.io_error_kind() == Some(pipe))
    });
    if broken_pipe {
        return ExitCode::SUCCESS;
    }
    eprintln!("tactile: error: {}", error_line(&e));
    ExitCode::FAILURE
}

/// The chain of causes joined with ": ", each said once: a cause whose text the layer above
/// already holds (an error that prints its source, and also returns it as `source()`) is
/// left out.
fn error_line(e: &anyhow::Error) -> String {
    let mut said: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if said.last().is_some_and(|above| above.contains(&text)) {
            continue;
        }
        said.push(text);
    }
    said.join(": ")
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every argument of every command says what it is in `--help`.
    #[test]
    fn every_argument_has_help_text() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            let path = format!("{path} {}", cmd.get_name());
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if id == "help" || id == "version" {
                    continue;
                }
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{path} {id}"));
                }
            }
            for sub in cmd.get_subcommands() {
                if sub.get_about().is_none() && sub.get_long_about().is_none() {
                    missing.push(format!("{path} {} (the command)", sub.get_name()));
                }
                walk(sub, &path, missing);
            }
        }
        let mut missing = Vec::new();
        walk(&super::Cli::command(), "", &mut missing);
        assert!(
            missing.is_empty(),
            "{} arguments without help text:\n{}",
            missing.len(),
            missing.join("\n")
        );
    }

    #[test]
    fn an_error_chain_says_each_cause_once() {
        let inner = std::io::Error::other("Not a directory (os error 20)");
        let e = anyhow::Error::new(inner)
            .context("x.safetensors: Not a directory (os error 20)")
            .context("writing the model");
        assert_eq!(
            super::error_line(&e),
            "writing the model: x.safetensors: Not a directory (os error 20)"
        );
    }
}
