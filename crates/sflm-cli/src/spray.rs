//! `sflm eval spray`: spray accuracy in simulation (paper §4.4) — the controller on a simulated
//! pass, each nozzle's spray at its own position against the true leaf fraction of its zone,
//! beside an oracle that knows the truth (`sflm_eval::spray`).
//!
//! Prints a table per nozzle (missed canopy, wasted spray, saving; SfLM, the oracle and the
//! depth oracle), the boom, the alignment of the valves' edges against the controller's plan,
//! the targets and how SfLM's gap to the oracle splits between its depth map and
//! timing (SfLM against the depth oracle) and leaf against wood at canopy depth (the depth
//! oracle against the oracle); with `--out DIR` writes `spray.json` and `spray.csv`.

use std::fmt::Write as _;
use std::io::{IsTerminal, Write as _};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use clap::builder::PossibleValuesParser;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use sflm_eval::spray::{self, SprayOptions, SprayReport};
use sflm_sim::{MotionProfile, PRESETS};

/// Missed canopy the issue accepts, fraction of the leaf area.
const TARGET_MISSED: f64 = 0.02;
/// Largest gap to the oracle's saving the issue accepts, fraction.
const TARGET_SAVING_GAP: f64 = 0.05;

/// Arguments of `sflm eval spray`.
#[derive(Debug, Args)]
pub struct SprayArgs {
    /// Scene preset.
    #[arg(long, default_value = "june", value_parser = PossibleValuesParser::new(PRESETS))]
    pub preset: String,
    /// Speed profile: `const:V`, `trapezoid:V,ACCEL` (from rest, accelerate, cruise, brake to
    /// rest at the end), `stopgo:V,ACCEL,GO_S,STOP_S` (repeated ramp up, go, ramp down, stand)
    /// or `hand:V` (a hand-pushed cart, ±35 % around V); m/s, m/s², seconds.
    #[arg(long, default_value = "const:2", value_parser = parse_profile, value_name = "PROFILE")]
    pub speed_profile: MotionProfile,
    /// Pass length, metres (2 ..= 1000).
    #[arg(long, default_value_t = 20.0, value_parser = parse_length, value_name = "M")]
    pub length: f64,
    /// Frame rate, frames per second (1 ..= 120).
    #[arg(long, default_value_t = 15.0, value_parser = parse_fps)]
    pub fps: f64,
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A closed nozzle opens when its zone's leaf percentage exceeds this (0 ..= 100); it closes
    /// 5 points below, at most half the threshold below (hysteresis, the rule of `sflm run`).
    /// The oracle uses the same rule.
    #[arg(long, default_value_t = 15.0, value_parser = parse_threshold, value_name = "PCT")]
    pub threshold: f64,
    /// Number of nozzles, equally spaced over the canopy's height (1 ..= 64).
    #[arg(long, default_value_t = 10, value_parser = parse_nozzles)]
    pub nozzles: usize,
    /// AND the canopy map with a green mask (excess green `2G − R − B >= 20` on at least half of
    /// each cell, paper §4.1).
    #[arg(long)]
    pub green_mask: bool,
    /// Depth alone: no per-pixel vegetation index (as `sflm run --no-colour`).
    #[arg(long, visible_alias = "no-color")]
    pub no_colour: bool,
    /// Match with the paper's profile (§3.5: integer shifts, no texture or uniqueness test)
    /// instead of `sflm run`'s default (the same sizes with sub-pixel shifts and both tests).
    #[arg(long)]
    pub paper: bool,
    /// Decide each nozzle on the whole band at once, not each few centimetres of wall on the
    /// cell column that looks at it (as `sflm run --whole-band`).
    #[arg(long)]
    pub whole_band: bool,
    /// Start the scored stretch this far along the wall, metres (0 ..= half the length): the
    /// first frames fill the controller's ring before it decides anything.
    #[arg(long, default_value_t = 0.5, value_parser = parse_lead_in, value_name = "M")]
    pub lead_in: f64,
    /// Write `spray.json` and `spray.csv` into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// A number in `min ..= max` (and `> min` when `open_min`), or a message naming the value, what
/// it is and the range.
fn number(s: &str, what: &str, min: f64, max: f64, open_min: bool) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("invalid {what} {s:?} (expected a number)"))?;
    let low = if open_min { v > min } else { v >= min };
    if !(v.is_finite() && low && v <= max) {
        let range = if open_min {
            format!("> {min} and <= {max}")
        } else {
            format!("{min} ..= {max}")
        };
        return Err(format!("invalid {what} {s:?} (expected {range})"));
    }
    Ok(v)
}

/// Parses `const:V | trapezoid:V,ACCEL | stopgo:V,ACCEL,GO_S,STOP_S | hand:V`.
pub fn parse_profile(s: &str) -> Result<MotionProfile, String> {
    const FORMS: &str = "const:V, trapezoid:V,ACCEL, stopgo:V,ACCEL,GO_S,STOP_S or hand:V";
    let (kind, rest) = s
        .split_once(':')
        .ok_or_else(|| format!("invalid speed profile {s:?} (expected {FORMS}, e.g. stopgo:2,1,3,2)"))?;
    let values: Vec<&str> = rest.split(',').collect();
    let arity = |n: usize, form: &str| {
        if values.len() == n {
            Ok(())
        } else {
            Err(format!(
                "invalid speed profile {s:?} (expected {form}: {n} value{})",
                if n == 1 { "" } else { "s" }
            ))
        }
    };
    // From the controller's 0.1 m/s minimum speed to 10 m/s (36 km/h).
    let speed = |v: &str| number(v, "speed (m/s)", 0.1, 10.0, false);
    let accel = |v: &str| number(v, "acceleration (m/s²)", 0.05, 10.0, false);
    match kind.trim() {
        "const" => {
            arity(1, "const:V")?;
            Ok(MotionProfile::Constant {
                speed_mps: speed(values[0])?,
            })
        }
        "trapezoid" => {
            arity(2, "trapezoid:V,ACCEL")?;
            let a = accel(values[1])?;
            Ok(MotionProfile::Trapezoid {
                cruise_mps: speed(values[0])?,
                accel_mps2: a,
                decel_mps2: a,
            })
        }
        "stopgo" => {
            arity(4, "stopgo:V,ACCEL,GO_S,STOP_S")?;
            Ok(MotionProfile::StopAndGo {
                speed_mps: speed(values[0])?,
                accel_mps2: accel(values[1])?,
                go_s: number(values[2], "time at speed GO_S (s)", 0.1, 600.0, false)?,
                stop_s: number(values[3], "standing time STOP_S (s)", 0.0, 600.0, false)?,
            })
        }
        "hand" => {
            arity(1, "hand:V")?;
            // The lab preset's cart: ±35 % in a 2.5 s swing.
            Ok(MotionProfile::HandPushed {
                mean_mps: speed(values[0])?,
                variation: 0.35,
                period_s: 2.5,
            })
        }
        other => Err(format!(
            "invalid speed profile kind {other:?} in {s:?} (expected {FORMS})"
        )),
    }
}

fn parse_length(s: &str) -> Result<f64, String> {
    number(s, "length (m)", 2.0, 1000.0, false)
}

fn parse_fps(s: &str) -> Result<f64, String> {
    number(s, "frame rate (fps)", 1.0, 120.0, false)
}

fn parse_threshold(s: &str) -> Result<f64, String> {
    number(s, "threshold (%)", 0.0, 100.0, false)
}

fn parse_lead_in(s: &str) -> Result<f64, String> {
    number(s, "lead-in (m)", 0.0, 500.0, false)
}

fn parse_nozzles(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=sflm_control::MAX_NOZZLES).contains(&n) => Ok(n),
        _ => Err(format!(
            "invalid nozzle count {s:?} (expected 1 ..= {})",
            sflm_control::MAX_NOZZLES
        )),
    }
}

/// The profile as the flag spells it.
fn profile_name(p: &MotionProfile) -> String {
    match *p {
        MotionProfile::Constant { speed_mps } => format!("const:{speed_mps}"),
        MotionProfile::Trapezoid {
            cruise_mps, accel_mps2, ..
        } => format!("trapezoid:{cruise_mps},{accel_mps2}"),
        MotionProfile::StopAndGo {
            speed_mps,
            accel_mps2,
            go_s,
            stop_s,
        } => format!("stopgo:{speed_mps},{accel_mps2},{go_s},{stop_s}"),
        MotionProfile::HandPushed { mean_mps, .. } => format!("hand:{mean_mps}"),
    }
}

fn verdict(ok: bool) -> &'static str {
    if ok { "met" } else { "NOT met" }
}

/// The lines under the table: the targets and the paper's expectation.
fn targets(report: &SprayReport, preset: &str) -> String {
    let mut out = String::new();
    let (s, o) = (report.sflm.overall(), report.oracle_score.overall());
    let missed = s.missed().unwrap_or(0.0);
    let _ = writeln!(
        out,
        "target missed canopy <= {:.0} %: SfLM {:.2} % — {}",
        100.0 * TARGET_MISSED,
        100.0 * missed,
        verdict(missed <= TARGET_MISSED)
    );
    if let (Some(a), Some(b)) = (s.saving(), o.saving()) {
        let gap = (a - b).abs();
        let _ = writeln!(
            out,
            "target saving within {:.0} points of the oracle: SfLM {:.1} %, oracle {:.1} % ({:+.1} points) — {}",
            100.0 * TARGET_SAVING_GAP,
            100.0 * a,
            100.0 * b,
            100.0 * (a - b),
            verdict(gap <= TARGET_SAVING_GAP)
        );
    }
    let d = report.depth_oracle_score.overall();
    if let (Some(a), Some(b), Some(c)) = (s.saving(), o.saving(), d.saving()) {
        let _ = writeln!(
            out,
            "SfLM's {:+.1} points against the oracle are {:+.1} of its depth map and timing (against the depth oracle's \
             {:.1} %) and {:+.1} of leaf against wood at canopy depth (the depth oracle against the oracle)",
            100.0 * (a - b),
            100.0 * (a - c),
            100.0 * c,
            100.0 * (c - b)
        );
    }
    let paper = match preset {
        "april" => Some("about 50 % (mid-April)"),
        "june" => Some("29 % (June)"),
        _ => None,
    };
    if let Some(p) = paper {
        let _ = writeln!(
            out,
            "the paper expected an overall saving of {p} at 2 m/s with ten nozzles (§4.2, Figs. 17–18)"
        );
    }
    out
}

/// Runs `sflm eval spray`.
pub fn run(args: &SprayArgs) -> Result<()> {
    let t0 = Instant::now();
    if args.lead_in > args.length / 2.0 {
        return Err(crate::refused(anyhow::anyhow!(
            "invalid --lead-in {} (expected 0 ..= {} m, half the --length)",
            args.lead_in,
            args.length / 2.0
        )));
    }
    let options = SprayOptions {
        preset: args.preset.clone(),
        length_m: args.length,
        fps: args.fps,
        seed: args.seed,
        motion: args.speed_profile.clone(),
        nozzles: args.nozzles,
        threshold_pct: args.threshold,
        green_mask: args.green_mask,
        no_colour: args.no_colour,
        paper: args.paper,
        slice: !args.whole_band,
        lead_in_m: args.lead_in,
    };
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} render + control [{bar:40}] {pos}/{len}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let report = spray::run_pass(&options, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| {
        format!(
            "cannot evaluate the spray on {} with --speed-profile {}",
            args.preset,
            profile_name(&args.speed_profile)
        )
    })?;
    bar.finish_and_clear();
    let c = &report.counters;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "sflm eval spray: {} seed {}, --speed-profile {}, {:.2} m in {:.2} s (top speed {:.2} m/s), {} fps, {} nozzles, threshold {} %{}",
        args.preset,
        args.seed,
        profile_name(&args.speed_profile),
        report.travelled_m,
        report.duration_s,
        report.max_speed_mps,
        args.fps,
        args.nozzles,
        args.threshold,
        [
            (args.paper, ", paper profile"),
            (args.green_mask, ", green mask"),
            (args.no_colour && !args.paper, ", depth alone (no colour)"),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .map(|(_, what)| *what)
        .collect::<String>()
    );
    let _ = writeln!(
        out,
        "{} frames ({} matched, {} below the minimum speed, {} unpaired, {} too fast for the overlap), {} steps; \
         scored wall {:.2}..{:.2} m; nozzles {} m behind the camera, valves {} / {} ms",
        c.frames,
        c.matched,
        c.below_min_speed,
        c.no_pair,
        c.no_overlap,
        report.steps,
        report.stretch_m.0,
        report.stretch_m.1,
        report.config.delay.offset_m,
        1000.0 * report.config.delay.open_latency_s,
        1000.0 * report.config.delay.close_latency_s
    );
    out.push_str(&spray::table(&report));
    out.push_str(&targets(&report, &args.preset));
    if let Some(dir) = &args.out {
        let mut json = spray::to_json(&report);
        json["preset"] = args.preset.clone().into();
        json["seed"] = args.seed.into();
        json["speed_profile"] = profile_name(&args.speed_profile).into();
        json["fps"] = args.fps.into();
        json["green_mask"] = args.green_mask.into();
        json["colour"] = (!args.no_colour && !args.paper).into();
        json["paper_profile"] = args.paper.into();
        json["slice"] = (!args.whole_band).into();
        let p = dir.join("spray.json");
        let text = serde_json::to_string_pretty(&json).context("serialising the report")?;
        std::fs::write(&p, text + "\n").with_context(|| format!("cannot write {}", p.display()))?;
        let p = dir.join("spray.csv");
        std::fs::write(&p, spray::csv_string(&report)).with_context(|| format!("cannot write {}", p.display()))?;
        let _ = writeln!(out, "wrote spray.json and spray.csv to {}", dir.display());
    }
    let _ = writeln!(out, "sflm eval spray: {:.1} s", t0.elapsed().as_secs_f64());
    // A closed pipe (`| head`) is an error to report, not a panic.
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_all(out.as_bytes())
        .and_then(|()| stdout.flush())
        .context("writing to standard output")?;
    Ok(())
}
