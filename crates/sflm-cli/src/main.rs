//! `sflm`: camera-only canopy profiling for vineyard and orchard sprayers.
//!
//! Subcommands:
//!
//! * `sflm pair A B` — the shift grid between two frames, as CSV (and optionally a picture).
//! * `sflm simulate --out DIR` — a synthetic vineyard recording (`docs/RECORDING.md`).
//! * `sflm eval` — the paper's Table 1 rerun in simulation (`docs/RESULTS.md`).
//! * `sflm run` — the sprayer controller: frames and speed in, nozzle states out, savings.
//!
//! Errors are printed as `error: …` on standard error. Every command exits by one table,
//! [`sflm_app::Exit`] (`docs/TRACTOR.md`, "Exit codes"): 0 done; 1 an error stopped it; 2 a flag,
//! the configuration or `SFLM_CPU` was refused before anything ran (clap's usage errors too);
//! `sflm run` also 3 when it reached its end with a record not written or an output failing
//! (the warnings name them), and 128 + a stop signal (SIGINT 130, SIGTERM 143, SIGHUP 129,
//! SIGQUIT 131) after a clean stop.

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sflm_app::Exit;

mod cab;
mod eval;
mod frames;
mod monitor;
mod pair;
mod render;
mod signals;
mod simulate;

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
    #[command(after_help = sflm_app::flags::EXAMPLES)]
    Run(sflm_app::flags::RunArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // An SFLM_CPU this build does not know is refused before anything runs (a level above what
    // the CPU has is capped at it, as the kernels do).
    if let Err(e) = sflm_core::CpuLevel::from_env() {
        let _ = writeln!(std::io::stderr(), "error: {e}");
        return ExitCode::from(Exit::Refused.code());
    }
    let result = match &cli.command {
        Command::Pair(args) => pair::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Eval(args) => eval::run(args),
        // 0, 128 + a stop signal (everything written), or 3: ended, but something was not
        // written or an output failed (the warnings say what).
        Command::Run(args) => match run(args) {
            Ok(code) => return ExitCode::from(code),
            Err(e) => Err(e),
        },
    };
    match result {
        Ok(()) => ExitCode::from(Exit::Success.code()),
        Err(err) => {
            let _ = writeln!(std::io::stderr(), "error: {}", chain(&err));
            ExitCode::from(exit_of(&err).code())
        }
    }
}

/// A refusal of the binary's own commands (a flag, a scene file, a combination of settings):
/// exit 2 ([`Exit::Refused`]). It reads as the error it wraps.
#[derive(Debug)]
struct Refused(anyhow::Error);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for Refused {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.chain().nth(1)
    }
}

/// `err` as a refusal ([`Exit::Refused`]); `map_err(refused)` where a command checks what it
/// was given.
pub(crate) fn refused(err: anyhow::Error) -> anyhow::Error {
    anyhow::Error::new(Refused(err))
}

/// The exit of an error: [`Exit::Refused`] when it, or an error under it, is a refusal
/// ([`refused`], [`sflm_app::Error::is_refusal`]), else [`Exit::Failed`].
fn exit_of(err: &anyhow::Error) -> Exit {
    let refusal = err.chain().any(|e| {
        e.is::<Refused>()
            || e.downcast_ref::<sflm_app::Error>()
                .is_some_and(sflm_app::Error::is_refusal)
    });
    if refusal { Exit::Refused } else { Exit::Failed }
}

/// `sflm run`: the stop signals and the panic hook first (before the input is opened: a stop
/// while it waits for a header still ends cleanly), then the run with the cab's monitor (and
/// the live page, with `--monitor`: its address, token and QR code printed first). The exit
/// code of a run that ended, or the error that ended it.
fn run(args: &sflm_app::flags::RunArgs) -> anyhow::Result<u8> {
    let stop = sflm_app::signals::Stop::new();
    signals::install(&stop)?;
    signals::install_panic_hook();
    let config = sflm_app::config::RunConfig::resolve(args)?;
    let live = std::io::IsTerminal::is_terminal(&std::io::stderr()) && !config.quiet;
    let mut cab = cab::Cab::new(live, config.quiet)?;
    let mut served = config.monitor.map(monitor::serve).transpose().map_err(refused)?;
    let result = match served.as_mut() {
        Some(served) => {
            for line in monitor::banner(served, live) {
                cab.line(line);
            }
            let mut both = monitor::Tee {
                a: &mut served.web,
                b: &mut cab,
            };
            sflm_app::run::run_with(&config, &stop, &mut both)
        }
        None => sflm_app::run::run_with(&config, &stop, &mut cab),
    };
    cab.finish();
    let outcome = result?;
    // The table that could not be printed (the report was written): degraded.
    Ok(match outcome.exit_code() {
        0 if cab.stdout_failed => sflm_app::run::EXIT_DEGRADED,
        code => code,
    })
}

/// The error and its causes, `: `-separated, each cause once: an error whose message already
/// ends with its source's text (`cannot open: No such file or directory`) does not repeat it.
fn chain(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.ends_with(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}
