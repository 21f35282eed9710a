//! `tactile`: the command-line entry point. It parses arguments and wires the pure crates
//! (layout, driver, bag, ...) together; the work happens in those crates.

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
    /// Linear and SVM baselines beside MS-CNN models on one dataset, same evaluation.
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
        Command::Dataset(args) => cmd::dataset::run(args),
        Command::Baselines(args) => cmd::dataset::baselines(args),
        Command::Arch(args) => cmd::model::arch(args),
        Command::Train(args) => cmd::model::train_cmd(args),
        Command::Eval(args) => cmd::model::eval(args),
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

/// One line: the chain of causes, outermost first.
fn report_error(e: anyhow::Error) -> ExitCode {
    let chain: Vec<String> = e.chain().map(ToString::to_string).collect();
    eprintln!("tactile: error: {}", chain.join(": "));
    ExitCode::FAILURE
}
