use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use tactile_bag::Bag;

#[derive(Debug, clap::Subcommand)]
pub enum BagCommand {
    /// Storage, duration, start and per-topic message counts of a bag.
    Info(InfoArgs),
}

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// A bag folder (with metadata.yaml) or a single .mcap / .db3 file.
    bag: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(serde::Serialize)]
struct TopicJson<'a> {
    name: &'a str,
    #[serde(rename = "type")]
    type_name: &'a str,
    serialization_format: &'a str,
    message_count: u64,
}

#[derive(serde::Serialize)]
struct InfoJson<'a> {
    path: String,
    storage: String,
    files: Vec<String>,
    metadata_version: Option<u32>,
    start_ns: Option<u64>,
    end_ns: Option<u64>,
    duration_ns: u64,
    message_count: u64,
    topics: Vec<TopicJson<'a>>,
}

pub fn run(cmd: BagCommand) -> Result<ExitCode> {
    match cmd {
        BagCommand::Info(args) => info(args),
    }
}

fn info(args: InfoArgs) -> Result<ExitCode> {
    let bag = Bag::open(&args.bag).with_context(|| format!("bag {}", args.bag.display()))?;
    let info = InfoJson {
        path: args.bag.display().to_string(),
        storage: bag.storage().to_string(),
        files: bag
            .files()
            .iter()
            .map(|f| f.display().to_string())
            .collect(),
        metadata_version: bag.metadata_version(),
        start_ns: bag.start_time_ns(),
        end_ns: bag.end_time_ns(),
        duration_ns: bag.duration_ns(),
        message_count: bag.message_count(),
        topics: bag
            .topics()
            .iter()
            .map(|t| TopicJson {
                name: &t.name,
                type_name: &t.type_name,
                serialization_format: &t.serialization_format,
                message_count: t.message_count,
            })
            .collect(),
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &info)?;
        writeln!(out)?;
        return Ok(ExitCode::SUCCESS);
    }
    writeln!(out, "Bag:        {}", info.path)?;
    writeln!(out, "Storage:    {}", info.storage)?;
    writeln!(out, "Files:      {}", info.files.join(", "))?;
    writeln!(out, "Duration:   {:.3} s", info.duration_ns as f64 / 1e9)?;
    match info.start_ns {
        Some(s) => writeln!(
            out,
            "Start:      {} ns ({:.3} s since epoch)",
            s,
            s as f64 / 1e9
        )?,
        None => writeln!(out, "Start:      (no messages)")?,
    }
    writeln!(out, "Messages:   {}", info.message_count)?;
    writeln!(out, "Topics:     {}", info.topics.len())?;
    let w = info
        .topics
        .iter()
        .map(|t| t.name.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let tw = info
        .topics
        .iter()
        .map(|t| t.type_name.len())
        .max()
        .unwrap_or(4)
        .max(4);
    writeln!(out, "  {:<w$}  {:<tw$}  {:>9}", "topic", "type", "messages")?;
    for t in &info.topics {
        writeln!(
            out,
            "  {:<w$}  {:<tw$}  {:>9}",
            t.name, t.type_name, t.message_count
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
