//! `robocraft`: the command-line program. Thin: it parses arguments, calls the stage crates and
//! reports. The data flow, stage by stage, reads from here down (DESIGN.md).

mod benchmark;
mod chart;
mod collect;
mod dynamics;
mod episodes;
mod import;
mod metrics;
mod perceive;
mod plot;
mod shape;
mod simulate;
mod targets;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// See, simulate and shape elasto-plastic objects with a two-finger gripper (RoboCraft).
#[derive(Parser)]
#[command(name = "robocraft", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Chamfer, Earth Mover's and Hausdorff distances between two point clouds (.npy or .ply).
    Metrics(metrics::MetricsArgs),
    /// Run grips in the MPM simulator and write an episode (gt.npy, tools.npy, episode.json).
    Simulate(simulate::SimulateArgs),
    /// Data collection: episodes of random grips (the shaping policy, or the paper's centred one), optionally rendered.
    Collect(collect::CollectArgs),
    /// A rig's ROS 2 recording (MCAP) as an episode of frame sets and the grips it shows.
    Import(import::ImportArgs),
    /// RGBD frame sets to 300 particles: one frame set, or every frame of a data root.
    Perceive(perceive::PerceiveArgs),
    /// Perceived against true particles, both methods (the paper's Table I).
    EvalPerception(perceive::EvalPerceptionArgs),
    /// Write the benchmark's target clouds (26 letters, 5 shapes) and a contact sheet.
    Targets(targets::TargetsArgs),
    /// Train the graph-network dynamics on episodes (no particle correspondence needed).
    Train(dynamics::TrainArgs),
    /// Open-loop rollout accuracy of a trained model (CD, EMD, HD over the horizon).
    Eval(dynamics::EvalArgs),
    /// Fit the grip field (each particle's mean motion over a grip, by where it sits in the grip's frame) into a model folder: the planner's cheap screen of candidate grips.
    Field(dynamics::FieldArgs),
    /// Plan and execute grips in closed loop toward a target shape.
    Shape(shape::ShapeArgs),
    /// Shape every benchmark target (or compare planners) and tabulate the results.
    Benchmark(benchmark::BenchmarkArgs),
}

/// Keeps glibc from handing freed memory back to the system: the dynamics model's tensors are
/// allocated afresh every step, and pages touched for the first time cost more than the work.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: mallopt only sets allocator tunables; called before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}

fn main() -> ExitCode {
    keep_freed_memory();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Metrics(args) => metrics::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Targets(args) => targets::run(&args),
        Command::Collect(args) => collect::run(&args),
        Command::Import(args) => import::run(&args),
        Command::Perceive(args) => perceive::run(&args),
        Command::EvalPerception(args) => perceive::eval(&args),
        Command::Train(args) => dynamics::run_train(&args),
        Command::Eval(args) => dynamics::run_eval(&args),
        Command::Field(args) => dynamics::run_field(&args),
        Command::Shape(args) => shape::run_shape(&args),
        Command::Benchmark(args) => benchmark::run_benchmark(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// Prints `line` above `bar`, or on stderr where the bar draws nowhere (no terminal: a log, a
/// pipe), since a hidden bar drops the lines printed through it.
pub(crate) fn print_above(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}
