//! `sflm`: camera-only canopy profiling for vineyard and orchard sprayers.
//!
//! Subcommands:
//!
//! * `sflm pair A B` — the shift grid between two frames, as CSV (and optionally a picture).
//! * `sflm simulate --out DIR` — a synthetic vineyard recording (`docs/RECORDING.md`).
//! * `sflm eval` — the paper's Table 1 rerun in simulation (`docs/RESULTS.md`).
//! * `sflm run` — the sprayer controller: frames and speed in, nozzle states out, savings.
//!
//! Errors are printed as `error: …` on standard error with exit code 1; usage errors keep
//! clap's exit code 2.

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sflm_cli::{speed, sprayer};

mod applied;
mod eval;
mod frames;
mod nozzle_plot;
mod overlay;
mod pair;
mod render;
mod run;
mod simulate;
mod sources;

/// Command line of `sflm`.
#[derive(Debug, Parser)]
#[command(
    name = "sflm",
    version,
    about = "Structure from Linear Motion: canopy profiling from one sideways camera"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands.
// Parsed once per run: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Measure the shift grid between two frames.
    Pair(pair::PairArgs),
    /// Write a synthetic vineyard recording.
    Simulate(simulate::SimulateArgs),
    /// Rerun the paper's Table 1 (IR, LIDAR, RGB-D, SfLM) in simulation at any speeds.
    Eval(eval::EvalArgs),
    /// Run the sprayer controller: frames and speed in, nozzle commands and savings out.
    Run(run::RunArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Pair(args) => pair::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Run(args) => match run::run(args) {
            // Stopped by Ctrl-C, everything written: the shell's code for SIGINT.
            Ok(true) => return ExitCode::from(130),
            Ok(false) => Ok(()),
            Err(e) => Err(e),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let _ = writeln!(std::io::stderr(), "error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
