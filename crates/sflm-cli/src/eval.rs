//! `sflm eval`: the paper's Table 1 rerun in simulation at any list of speeds.
//!
//! For each speed it renders a recording of the preset at that constant speed (into
//! `--out/recordings/` or a temporary directory), runs the four systems of `sflm-eval` on it and
//! compares each with the simulator's exact wall ground truth, the IR barrier and the LIDAR
//! under `--protocol` (`paper`, the default: each sample stands for its cell of the sensor's
//! grid; `footprint`: for its physical spot only). It prints Table 1 with the
//! paper's figures beside ours and, with `--out`, writes `table.csv`, `table.md`, one
//! error-coloured wall map per system and speed (`maps/{system}_{speed}mps.png`, the paper's
//! Fig. 10 colours, titled with the preset, speed and profile, with axes in metres and a legend
//! of the colours) and `accuracy_vs_speed.png`.

use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::builder::PossibleValuesParser;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use sflm_core::{Confidence, GreenMask};
use sflm_eval::bench::{self, BenchOptions};
use sflm_eval::report::{self, TableRow};
use sflm_eval::{Protocol, Recording, SflmOptions};
use sflm_sim::{MotionProfile, PRESETS, SimConfig, write_recording};

// Declared here rather than in `main.rs`: `spray` is a subcommand of `eval`.
#[path = "spray.rs"]
pub(crate) mod spray;

/// What `sflm eval` runs besides Table 1.
#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Spray accuracy in simulation (paper §4.4): each nozzle's spray against the true leaf
    /// fraction of its zone, beside an oracle; missed canopy, wasted spray, savings, alignment.
    Spray(spray::SprayArgs),
}

/// Arguments of `sflm eval`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct EvalArgs {
    /// `sflm eval spray …`; without it, Table 1.
    #[command(subcommand)]
    pub command: Option<EvalCommand>,
    /// Scene preset.
    #[arg(long, default_value = "lab", value_parser = PossibleValuesParser::new(PRESETS))]
    pub preset: String,
    /// Cart speeds, m/s, comma-separated (each a constant-speed pass).
    #[arg(long, default_value = "0.1,0.6", allow_negative_numbers = true, value_delimiter = ',', value_parser = parse_speed, value_name = "M/S,...")]
    pub speeds: Vec<f64>,
    /// Seed of the scene layout and the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory: recordings/, maps/, table.csv, table.md, accuracy_vs_speed.png.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// SfLM with every refinement of the core (sub-pixel, confidence tests) instead of the
    /// paper's profile.
    #[arg(long)]
    pub full: bool,
    /// SfLM with the default profile of `sflm run`: a search that always holds the background's
    /// shifts and the canopy decided pixel by pixel.
    #[arg(long, conflicts_with = "full")]
    pub standard: bool,
    /// SfLM with the sub-pixel parabola only (on top of the paper's profile).
    #[arg(long, conflicts_with = "full")]
    pub subpixel: bool,
    /// SfLM with the texture and uniqueness tests only (on top of the paper's profile).
    #[arg(long, conflicts_with = "full")]
    pub confidence: bool,
    /// AND SfLM's canopy map with a green mask (excess green `2G − R − B >= 20` on at least half
    /// of each cell's pitch, paper §4.1).
    #[arg(long)]
    pub green_mask: bool,
    /// With `--standard`: depth alone, no per-pixel vegetation index (as `sflm run
    /// --no-colour`).
    #[arg(long, visible_alias = "no-color", requires = "standard")]
    pub no_colour: bool,
    /// Read recordings already in `--out/recordings/` instead of rendering them again.
    #[arg(long, requires = "out")]
    pub reuse: bool,
    /// Skip the paper-style ground truth (panorama + segmentation).
    #[arg(long)]
    pub no_paper_truth: bool,
    /// What area of the wall an IR or LIDAR sample stands for: `paper` (its cell of the
    /// sensor's grid — an IR reading the 1 cm cell of its receiver's row at its train's middle,
    /// scored on the receivers' rows only, a LIDAR beam's cell of the scan × the travel between
    /// revolutions — as Table 1's resolutions read) or `footprint` (its physical spot: the IR
    /// beam's swept during its train, the LIDAR's 1° cone).
    #[arg(long, default_value = "paper", value_parser = parse_protocol, value_name = "paper|footprint")]
    pub protocol: Protocol,
}

/// Parses `paper` or `footprint`.
pub fn parse_protocol(s: &str) -> Result<Protocol, String> {
    Protocol::from_name(s.trim()).ok_or_else(|| format!("invalid protocol {s:?} (expected paper or footprint)"))
}

/// SfLM's profile from the flags: the paper's, plus what `--full`, `--subpixel`,
/// `--confidence` and `--green-mask` add.
fn sflm_options(args: &EvalArgs) -> SflmOptions {
    let mut options = if args.full {
        SflmOptions::full()
    } else if args.standard {
        SflmOptions::standard()
    } else {
        SflmOptions::paper()
    };
    options.refine.subpixel |= args.subpixel;
    if args.confidence {
        options.refine.confidence = Some(Confidence::PROJECTION);
    }
    options.green = args.green_mask.then(GreenMask::default);
    if args.no_colour {
        options = options.without_colour();
    }
    options
}

/// SfLM's profile in plot titles, as [`sflm_options`] makes it: `paper`, `full` or `standard`,
/// with what `--subpixel`, `--confidence` and `--green-mask` add.
fn profile_name(args: &EvalArgs) -> String {
    let mut name = String::from(if args.full {
        "full"
    } else if args.standard {
        "standard"
    } else {
        "paper"
    });
    for (on, what) in [
        (args.subpixel, " + sub-pixel"),
        (args.confidence, " + confidence tests"),
        (args.green_mask, " + green mask"),
        (args.no_colour, ", depth alone"),
    ] {
        if on {
            name.push_str(what);
        }
    }
    name
}

/// Parses one speed: a finite number of m/s, `> 0` and `<= 10`.
pub fn parse_speed(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("invalid speed {s:?} (expected a number of m/s, > 0 and <= 10, e.g. 0.1,0.6)"))?;
    if !(v.is_finite() && v > 0.0 && v <= 10.0) {
        return Err(format!("invalid speed {v} (expected > 0 and <= 10 m/s)"));
    }
    Ok(v)
}

/// The name of a speed in file names: `0.1` → `0.1`, `3` → `3`.
fn speed_name(v: f64) -> String {
    format!("{v}")
}

/// Runs `sflm eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    if let Some(EvalCommand::Spray(spray)) = &args.command {
        return spray::run(spray);
    }
    if args.speeds.is_empty() {
        return Err(crate::refused(anyhow::anyhow!(
            "--speeds is empty (expected at least one speed, e.g. 0.1,0.6)"
        )));
    }
    let t0 = Instant::now();
    let temp;
    let rec_root: PathBuf = match &args.out {
        Some(out) => out.join("recordings"),
        None => {
            temp = tempfile::tempdir().context("cannot create a temporary directory for the recordings")?;
            temp.path().to_path_buf()
        }
    };
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out.join("maps")).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg:<28} [{bar:40}] {pos}/{len}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let options = BenchOptions {
        sflm: sflm_options(args),
        paper_truth: !args.no_paper_truth,
        protocol: args.protocol,
    };
    let mut rows: Vec<TableRow> = Vec::new();
    let mut notes = String::new();
    for &speed in &args.speeds {
        let dir = rec_root.join(format!("{}-{}mps-seed{}", args.preset, speed_name(speed), args.seed));
        if !(args.reuse && dir.join("meta.json").is_file()) {
            let config = sim_config(&args.preset, speed, args.seed)?;
            bar.set_message(format!("render {} m/s", speed_name(speed)));
            bar.set_position(0);
            write_recording(&config, &dir, &mut |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })
            .with_context(|| format!("cannot write the recording to {}", dir.display()))?;
        }
        let rec = Recording::open(&dir).with_context(|| format!("cannot open the recording {}", dir.display()))?;
        bar.set_message(format!("evaluate {} m/s", speed_name(speed)));
        bar.set_length(bench::work_units(&rec, &options) as u64);
        bar.set_position(0);
        let pass = bench::evaluate(&rec, &options, &|n| bar.inc(n as u64))
            .with_context(|| format!("cannot evaluate {}", dir.display()))?;
        let _ = writeln!(
            notes,
            "{} m/s: SfLM matched {} pairs (largest frame gap {}), {} frames unmeasured",
            speed_name(speed),
            pass.sflm.pairs,
            pass.sflm.max_gap,
            pass.sflm.skipped
        );
        // What a confusion reads: TPR, FPR and accuracy.
        let rates = |c: &sflm_eval::Confusion| {
            let pct = |r: Option<f64>| r.map_or("—".to_string(), |v| format!("{:.1}%", 100.0 * v));
            format!(
                "TPR {}, FPR {}, accuracy {}",
                pct(c.tpr()),
                pct(c.fpr()),
                pct(c.accuracy())
            )
        };
        if let Some(c) = &pass.sflm.pixels {
            let _ = writeln!(
                notes,
                "{} m/s: SfLM's canopy pixels over the band against each frame's leaf truth (gt/): {}",
                speed_name(speed),
                rates(c)
            );
        }
        if let Some((_, c)) = &pass.paper_truth {
            let _ = writeln!(
                notes,
                "{} m/s: paper-style ground truth (panorama + segmentation) against the exact one: {}",
                speed_name(speed),
                rates(c)
            );
        }
        if let Some(out) = &args.out {
            let maps = out.join("maps");
            for (system, m) in &pass.maps {
                let path = maps.join(format!("{}_{}mps.png", system.as_str(), speed_name(speed)));
                report::write_error_map_figure(
                    &path,
                    &m.map,
                    &pass.truth,
                    m.scored.as_ref(),
                    &format!(
                        "{} error map against the exact truth: {} preset at {} m/s, seed {}{}",
                        system.label(),
                        args.preset,
                        speed_name(speed),
                        args.seed,
                        match system {
                            report::System::Sflm => format!(", {} profile", profile_name(args)),
                            report::System::Ir | report::System::Lidar => {
                                format!(", {} protocol", args.protocol.as_str())
                            }
                            report::System::Rgbd => String::new(),
                        }
                    ),
                )?;
            }
            if let Some((map, _)) = &pass.paper_truth {
                let path = maps.join(format!("paper_truth_{}mps.png", speed_name(speed)));
                report::write_error_map_figure(
                    &path,
                    map,
                    &pass.truth,
                    None,
                    &format!(
                        "Paper-style ground truth (panorama + segmentation) against the exact one: {} preset at {} m/s, seed {}",
                        args.preset,
                        speed_name(speed),
                        args.seed
                    ),
                )?;
            }
        }
        // The nominal speed (the recording's mean equals it to rounding).
        rows.extend(pass.rows.into_iter().map(|r| TableRow { speed_mps: speed, ..r }));
    }
    bar.finish_and_clear();
    print!("{}", report::markdown(&rows));
    print!("\n{notes}");
    if let Some(out) = &args.out {
        write_outputs(
            out,
            &rows,
            &format!(
                "{} preset, seed {}; SfLM {} profile",
                args.preset,
                args.seed,
                profile_name(args)
            ),
        )?;
        println!(
            "wrote table.csv, table.md, maps/ and accuracy_vs_speed.png to {}",
            out.display()
        );
    }
    println!("sflm eval: {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// `subject` says what the plot was measured on, under its title.
fn write_outputs(out: &Path, rows: &[TableRow], subject: &str) -> Result<()> {
    report::write_csv(&out.join("table.csv"), rows)?;
    report::write_markdown(&out.join("table.md"), rows)?;
    report::write_accuracy_plot(&out.join("accuracy_vs_speed.png"), rows, subject, 900, 600)?;
    Ok(())
}

/// The preset at a constant `speed`, seeded.
fn sim_config(preset: &str, speed: f64, seed: u64) -> Result<SimConfig> {
    let mut c = SimConfig::preset(preset).with_context(|| format!("unknown preset {preset:?}"))?;
    c.seed = seed;
    c.motion = MotionProfile::Constant { speed_mps: speed };
    c.validate()
        .with_context(|| format!("the {preset} preset at {speed} m/s is not a valid scene"))?;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use clap::{Args, Command, FromArgMatches};

    use super::*;

    fn parse(argv: &[&str]) -> Result<EvalArgs, clap::Error> {
        let m = EvalArgs::augment_args(Command::new("eval")).try_get_matches_from(argv)?;
        EvalArgs::from_arg_matches(&m)
    }

    #[test]
    fn the_protocol_is_the_papers_unless_asked() {
        assert_eq!(parse(&["eval"]).unwrap().protocol, Protocol::Paper);
        let footprint = parse(&["eval", "--protocol", "footprint"]).unwrap();
        assert_eq!(footprint.protocol, Protocol::Footprint);
        let e = parse(&["eval", "--protocol", "spot"]).unwrap_err().to_string();
        assert!(
            e.contains("invalid protocol \"spot\" (expected paper or footprint)"),
            "{e}"
        );
    }
}
