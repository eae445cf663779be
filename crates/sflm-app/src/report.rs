//! The end of a run: the table each nozzle's savings are printed in, the headline with the
//! truth, the oracle and the depth oracle beside it, and `summary.json` with the same figures,
//! the counters and every safety episode.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};
use sflm_control::{Controller, OutputReport, SprayStats};
use sflm_core::SflmProfile;
use sflm_sim::pass::{self as spray, TruthScores};

use crate::config::RunConfig;
use crate::input::Input;
use crate::truth::Truth;
use crate::{Context, Result};

/// A fraction as a percentage with `decimals` decimals, `—` when undefined. Savings take one;
/// missed canopy two (the target is 2 %, and what a good run misses is a few hundredths of it).
fn pct(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.*} %", decimals, 100.0 * v))
}

/// The end of a run: the table and `summary.json`.
pub(crate) struct Report<'a> {
    pub(crate) config: &'a RunConfig,
    pub(crate) setup: &'a Input,
    pub(crate) controller: &'a Controller,
    /// What the valves were sent.
    pub(crate) stats: &'a SprayStats,
    /// What the valves were sent against the truth, beside the oracle.
    pub(crate) truth: &'a Truth,
    pub(crate) outputs: &'a [OutputReport],
    pub(crate) output_fail_safes: u64,
    pub(crate) records_lost: u64,
    pub(crate) pictures_lost: u64,
    pub(crate) stopped_by: String,
    pub(crate) canopy_m: (f64, f64),
    pub(crate) auto_canopy: bool,
    pub(crate) speed: String,
    pub(crate) speed_events: u64,
    pub(crate) optical_readings: u64,
    pub(crate) elapsed_s: f64,
    pub(crate) latency_us: Option<(f32, f32, f32)>,
    pub(crate) interrupted: bool,
    pub(crate) error: Option<String>,
    /// Why no saving is claimed: too few frames were usable ([`crate::run::MIN_USABLE_SHARE`]).
    pub(crate) unusable: Option<String>,
    /// Lines the log outputs' and the records' queues dropped.
    pub(crate) queue_drops: u64,
}

impl Report<'_> {
    /// The band used: fixed, or what `auto` found at the end.
    fn canopy_text(&self) -> String {
        let b = self.controller.canopy_band();
        match (self.auto_canopy, self.controller.canopy_tracked()) {
            (false, _) => format!("{:.2}..{:.2} m", self.canopy_m.0, self.canopy_m.1),
            (true, true) => format!("auto, tracked at {:.2}..{:.2} m at the end", b.near_m, b.far_m),
            (true, false) => format!(
                "auto, never found (stayed at the start band {:.2}..{:.2} m)",
                self.canopy_m.0, self.canopy_m.1
            ),
        }
    }

    /// What the nozzle timelines show, under their title: the input, the profile, the speed
    /// source, and beside the headline's saving the truth's and the oracles', when there is a
    /// truth (what the run saved is read against what it could).
    pub(crate) fn plot_subject(&self) -> String {
        let against = match self.truth {
            Truth::Scored { scores, .. } => format!(
                "; against the truth: saving {}, oracle {}{}",
                pct(scores.applied.overall().saving(), 0),
                pct(scores.oracle.overall().saving(), 0),
                (scores.depth_oracle.as_ref())
                    .map(|d| format!(", depth oracle {}", pct(d.overall().saving(), 0)))
                    .unwrap_or_default()
            ),
            Truth::Unavailable(_) => "; no truth for this input".to_string(),
        };
        format!(
            "{}; {} profile; speed from {}{against}",
            self.setup.what,
            self.config.profile.name(),
            self.speed
        )
    }

    /// The end table and headline, as printed.
    pub(crate) fn text(&self) -> String {
        let stats = self.stats;
        let counters = self.controller.counters();
        let mut out = String::new();
        let _ = writeln!(out, "sflm run: {}; speed from {}", self.setup.what, self.speed);
        let _ = writeln!(
            out,
            "{} frames ({} matched, {} below the minimum speed, {} unpaired, {} too fast for the overlap, {} skipped), \
             {:.2} m in {:.2} s, {} nozzles, threshold {} %, canopy {}; {:.2} s wall time",
            counters.frames,
            counters.matched,
            counters.below_min_speed,
            counters.no_pair,
            counters.no_overlap,
            counters.bad_frames,
            stats.total_m(),
            stats.total_s(),
            self.config.nozzles,
            self.config.threshold_pct,
            self.canopy_text(),
            self.elapsed_s
        );
        if counters.fail_safes > 0 {
            let _ = writeln!(out, "the fail-safe engaged {} times", counters.fail_safes);
        }
        for o in self.outputs.iter().filter(|o| o.episodes > 0) {
            let _ = writeln!(
                out,
                "output {} ({}) failed {} times, {:.2} s in all{}",
                o.name,
                o.role.as_str(),
                o.episodes,
                o.failing_s,
                if o.failing { ", still failing at the end" } else { "" }
            );
        }
        if let Some((median, p99, _)) = self.latency_us {
            let _ = writeln!(
                out,
                "latency from frame arrival to nozzle commands: median {median:.0} µs, p99 {p99:.0} µs"
            );
        }
        let counters = self.controller.counters();
        if counters.commands + counters.refused_commands > 0 {
            let _ = writeln!(
                out,
                "operator's commands: {} applied, {} refused (each in the events log and summary.json)",
                counters.commands, counters.refused_commands
            );
        }
        if let Some(w) = &self.config.work_switch {
            let changes = self.controller.work_switch_changes();
            let offs = changes
                .iter()
                .filter(|c| c.reading.state() == Some(sflm_control::WorkState::Off))
                .count();
            let _ = writeln!(
                out,
                "work switch {w}: {} changes, {offs} of them off or lost (each in the events log and summary.json)",
                changes.len()
            );
        }
        if self.queue_drops > 0 {
            let _ = writeln!(
                out,
                "{} lines dropped by the writers' queues (a stopped terminal, an unread pipe, a stalled disk)",
                self.queue_drops
            );
        }
        if let Some(why) = &self.unusable {
            let _ = writeln!(out, "no saving: {why}");
            return out;
        }
        let scores = match self.truth {
            Truth::Scored { scores, .. } => Some(scores),
            Truth::Unavailable(_) => None,
        };
        let _ = write!(out, "nozzle   open_m   open_s   saving_by_distance   saving_by_time");
        // The depth oracle's column when there is one (a recording without a depth map has not).
        let depth = scores.and_then(|s| s.depth_oracle.as_ref());
        let _ = writeln!(
            out,
            "{}{}",
            if scores.is_some() {
                "   missed_canopy   oracle_saving"
            } else {
                ""
            },
            if depth.is_some() { "   depth_oracle_saving" } else { "" }
        );
        for (i, n) in stats.nozzles().iter().enumerate().rev() {
            let _ = write!(
                out,
                "{:>6} {:8.2} {:8.2} {:>18.1} % {:>14.1} %",
                i + 1,
                n.open_m,
                n.open_s,
                100.0 * stats.saving_by_distance(i),
                100.0 * stats.saving_by_time(i)
            );
            if let Some(s) = scores {
                let missed = s.applied.nozzles.get(i).and_then(|n| n.missed());
                let oracle = s.oracle.nozzles.get(i).and_then(|n| n.saving());
                let _ = write!(out, " {:>15} {:>15}", pct(missed, 1), pct(oracle, 1));
            }
            if let Some(d) = depth {
                let _ = write!(out, " {:>21}", pct(d.nozzles.get(i).and_then(|n| n.saving()), 1));
            }
            out.push('\n');
        }
        let _ = writeln!(
            out,
            "overall saving against continuous spraying: {:.1} % by distance, {:.1} % by time",
            100.0 * stats.overall_by_distance(),
            100.0 * stats.overall_by_time()
        );
        match self.truth {
            Truth::Scored {
                source,
                scores,
                no_depth,
            } => {
                let (a, o) = (scores.applied.overall(), scores.oracle.overall());
                let (x0, x1) = scores.stretch_m;
                let _ = writeln!(
                    out,
                    "against the truth ({source}, wall {x0:.2}..{x1:.2} m at the nozzles): saving {}, missed canopy {} of the leaf area",
                    pct(a.saving(), 1),
                    pct(a.missed(), 2)
                );
                let _ = writeln!(
                    out,
                    "oracle (the same rule on the true leaf fraction of each zone, perfect timing): saving {}, missed canopy {} of the leaf area",
                    pct(o.saving(), 1),
                    pct(o.missed(), 2)
                );
                match (&scores.depth_oracle, no_depth) {
                    (Some(d), _) => {
                        let d = d.overall();
                        let _ = writeln!(
                            out,
                            "depth oracle (the same rule on everything at canopy depth, perfect timing): saving {}, missed canopy {} of the leaf area",
                            pct(d.saving(), 1),
                            pct(d.missed(), 2)
                        );
                    }
                    (None, why) => {
                        let why = why.as_deref().unwrap_or("no depth map");
                        let _ = writeln!(out, "depth oracle: unavailable ({why})");
                    }
                }
                let leafless = scores.leafless();
                if !leafless.is_empty() {
                    let points = |s: &spray::SprayScore| {
                        let total: f64 = s.nozzles.iter().map(|n| n.length_m).sum();
                        let closed: f64 = leafless
                            .iter()
                            .filter_map(|&i| s.nozzles.get(i))
                            .map(|n| n.length_m - n.open_m)
                            .sum();
                        if total > 0.0 { 100.0 * closed / total } else { 0.0 }
                    };
                    let names: Vec<String> = leafless.iter().map(|i| (i + 1).to_string()).collect();
                    let _ = writeln!(
                        out,
                        "{} {}: {:.1} points of this run's saving and {:.1} of the oracle's come from {}",
                        if leafless.len() == 1 {
                            "no leaf in the zone of nozzle"
                        } else {
                            "no leaf in the zones of nozzles"
                        },
                        names.join(", "),
                        points(&scores.applied),
                        points(&scores.oracle),
                        if leafless.len() == 1 { "it" } else { "them" }
                    );
                }
            }
            Truth::Unavailable(why) => {
                let _ = writeln!(out, "against the truth: {why}");
            }
        }
        out
    }

    /// `summary.json` into `dir`.
    pub(crate) fn write(&self, dir: &Path) -> Result<()> {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join("summary.json");
        let text = serde_json::to_string_pretty(&self.summary()).context("summary.json")?;
        fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }

    /// The figures of `summary.json`.
    pub(crate) fn summary(&self) -> Summary {
        let stats = self.stats;
        let counters = self.controller.counters();
        let scored = |f: &dyn Fn(&TruthScores) -> Option<f64>| match self.truth {
            Truth::Scored { scores, .. } => f(scores),
            Truth::Unavailable(_) => None,
        };
        let per_nozzle = stats
            .nozzles()
            .iter()
            .enumerate()
            .map(|(i, n)| NozzleSummary {
                depth_oracle_saving: scored(&|s| {
                    (s.depth_oracle.as_ref())
                        .and_then(|d| d.nozzles.get(i))
                        .and_then(|n| n.saving())
                }),
                missed_canopy: scored(&|s| s.applied.nozzles.get(i).and_then(|n| n.missed())),
                nozzle: i + 1,
                open_m: n.open_m,
                open_s: n.open_s,
                oracle_saving: scored(&|s| s.oracle.nozzles.get(i).and_then(|n| n.saving())),
                saving_by_distance: stats.saving_by_distance(i),
                saving_by_time: stats.saving_by_time(i),
            })
            .collect();
        let truth = match self.truth {
            Truth::Scored {
                source,
                scores,
                no_depth,
            } => {
                let side = |s: &spray::NozzleScore| SideSummary {
                    leaf_m2: s.leaf_m2,
                    missed_canopy: s.missed(),
                    missed_m2: s.missed_m2,
                    open_m: s.open_m,
                    saving: s.saving(),
                    wasted: s.wasted(),
                };
                TruthSummary {
                    available: true,
                    depth_oracle: scores.depth_oracle.as_ref().map(|d| side(&d.overall())),
                    depth_oracle_note: no_depth.clone(),
                    leafless_nozzles: Some(scores.leafless().iter().map(|i| i + 1).collect()),
                    note: None,
                    oracle: Some(side(&scores.oracle.overall())),
                    run: Some(side(&scores.applied.overall())),
                    source: Some(source.to_string()),
                    stretch_m: Some([scores.stretch_m.0, scores.stretch_m.1]),
                }
            }
            Truth::Unavailable(why) => TruthSummary {
                available: false,
                depth_oracle: None,
                depth_oracle_note: None,
                leafless_nozzles: None,
                note: Some(why.clone()),
                oracle: None,
                run: None,
                source: None,
                stretch_m: None,
            },
        };
        let config = self.controller.config();
        let paper = SflmProfile {
            band_width_px: config.sflm.band_width_px,
            green: None,
            ..SflmProfile::paper()
        };
        Summary {
            canopy_auto: self.auto_canopy,
            canopy_max_m: self.controller.canopy_band().far_m,
            canopy_min_m: self.controller.canopy_band().near_m,
            canopy_tracked: self.controller.canopy_tracked(),
            colour: config.sflm.pixel.is_some_and(|p| p.vegetation.is_some()),
            commands: self.controller.commands().iter().map(|a| a.to_string()).collect(),
            commands_refused: self.controller.counters().refused_commands,
            error: self.error.clone(),
            fail_safe: config.fail_safe.as_str().to_string(),
            fail_safes: counters.fail_safes + self.output_fail_safes,
            fail_safes_frames_and_speed: counters.fail_safes,
            fail_safes_outputs: self.output_fail_safes,
            frames: counters.frames,
            frames_below_min_speed: counters.below_min_speed,
            frames_matched: counters.matched,
            frames_no_overlap: counters.no_overlap,
            frames_no_speed: counters.no_speed,
            frames_skipped: counters.bad_frames,
            frames_unpaired: counters.no_pair,
            green_mask: self.config.green_mask,
            input: self.setup.what.clone(),
            interrupted: self.interrupted,
            late_transitions: self.controller.late_transitions(),
            latency_us: self.latency_us.map(|(median, p99, max)| LatencySummary {
                max: f64::from(max),
                median: f64::from(median),
                p99: f64::from(p99),
            }),
            nozzle_offset_m: config.delay.offset_m,
            nozzles: self.config.nozzles,
            optical_readings: self.optical_readings,
            outputs: self
                .outputs
                .iter()
                .map(|o| OutputSummary {
                    episodes: o.episodes,
                    errors: o.errors,
                    failing_at_end: o.failing,
                    failing_s: o.failing_s,
                    name: o.name.clone(),
                    retries: o.retries,
                    role: o.role.as_str().to_string(),
                })
                .collect(),
            overall: OverallSummary {
                depth_oracle_saving: scored(&|s| s.depth_oracle.as_ref().and_then(|d| d.overall().saving())),
                missed_canopy: scored(&|s| s.applied.overall().missed()),
                oracle_saving: scored(&|s| s.oracle.overall().saving()),
                saving_by_distance: stats.overall_by_distance(),
                saving_by_time: stats.overall_by_time(),
            },
            paper_profile: config.sflm == paper,
            per_nozzle,
            pictures_lost: self.pictures_lost,
            proportional: config.proportional.is_some(),
            realtime: self.config.realtime,
            record_failure: self.config.record_failure.as_str().to_string(),
            records_lines_lost: self.records_lost,
            queue_drops: self.queue_drops,
            slice: config.slice,
            speed_events: self.speed_events,
            speed_source: self.speed.clone(),
            stalls: counters.stalls,
            stopped_by: self.stopped_by.clone(),
            threshold_pct: self.config.threshold_pct,
            ticks: counters.ticks,
            total_m: stats.total_m(),
            total_s: stats.total_s(),
            truth,
            unusable: self.unusable.clone(),
            wall_time_s: self.elapsed_s,
            work_switch: self.config.work_switch.as_ref().map(|w| w.to_string()),
            work_switch_changes: self
                .controller
                .work_switch_changes()
                .iter()
                .map(|c| c.to_string())
                .collect(),
        }
    }
}

/// `summary.json`: what a run did, written by `--report DIR` (`docs/ARCHITECTURE.md`,
/// "Contracts"). One type for the writer and for any client that reads the file back; the
/// fields are in the file's order (alphabetical).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct Summary {
    /// The canopy band was `auto`.
    pub canopy_auto: bool,
    /// The band's far edge at the end, metres.
    pub canopy_max_m: f64,
    /// The band's near edge at the end, metres.
    pub canopy_min_m: f64,
    /// `auto` found the canopy.
    pub canopy_tracked: bool,
    /// The per-pixel vegetation index told leaves from wood (off: depth alone, `--no-colour`,
    /// or a profile without per-pixel decisions).
    pub colour: bool,
    /// The operator's commands applied, in order, as the events log writes them (time,
    /// odometer, the command and what it replaced; the first 10 000).
    #[serde(default)]
    pub commands: Vec<String>,
    /// The operator's commands refused (out of range; each named in the events log).
    #[serde(default)]
    pub commands_refused: u64,
    /// The error that ended the run, if one did.
    pub error: Option<String>,
    /// What the nozzles did under the frame fail-safe.
    pub fail_safe: String,
    /// Fail-safe episodes: frames, speed and outputs.
    pub fail_safes: u64,
    /// Fail-safe episodes of frames and speed.
    pub fail_safes_frames_and_speed: u64,
    /// Output fail-safe episodes.
    pub fail_safes_outputs: u64,
    /// Frames read.
    pub frames: u64,
    /// Frames below the minimum speed.
    pub frames_below_min_speed: u64,
    /// Frames matched.
    pub frames_matched: u64,
    /// Frames too fast for the overlap.
    pub frames_no_overlap: u64,
    /// Frames without a usable speed.
    pub frames_no_speed: u64,
    /// Frames skipped as unusable.
    pub frames_skipped: u64,
    /// Frames with no frame to pair with.
    pub frames_unpaired: u64,
    /// The green mask was on.
    pub green_mask: bool,
    /// What the input was.
    pub input: String,
    /// A stop signal ended the run.
    pub interrupted: bool,
    /// Valve transitions applied later than planned.
    pub late_transitions: u64,
    /// Frame-to-command latency, µs.
    pub latency_us: Option<LatencySummary>,
    /// Camera-to-nozzle distance, metres.
    pub nozzle_offset_m: f64,
    /// Number of nozzles.
    pub nozzles: usize,
    /// Optical speed readings sent to the fusion.
    pub optical_readings: u64,
    /// Every output and its failures.
    pub outputs: Vec<OutputSummary>,
    /// The boom's savings.
    pub overall: OverallSummary,
    /// The paper's matcher profile was used.
    pub paper_profile: bool,
    /// Each nozzle, nozzle 1 first.
    pub per_nozzle: Vec<NozzleSummary>,
    /// Masks and overlay frames not written.
    pub pictures_lost: u64,
    /// Proportional (PWM) mode.
    pub proportional: bool,
    /// Files were played at their frame rate.
    pub realtime: bool,
    /// What a record that fails does: `continue` or `stop`.
    pub record_failure: String,
    /// Lines of the nozzle and events logs lost.
    pub records_lines_lost: u64,
    /// Lines the writers' queues dropped (records and log outputs behind a stopped terminal,
    /// an unread pipe, a stalled disk); the records' share is in `records_lines_lost` too.
    #[serde(default)]
    pub queue_drops: u64,
    /// Decisions on the slice of the band.
    pub slice: bool,
    /// Speed events logged.
    pub speed_events: u64,
    /// Where the speed came from.
    pub speed_source: String,
    /// Live inputs that stalled.
    pub stalls: u64,
    /// What ended the run.
    pub stopped_by: String,
    /// The opening threshold, percent.
    pub threshold_pct: f64,
    /// Valve ticks between frames.
    pub ticks: u64,
    /// Distance travelled, metres.
    pub total_m: f64,
    /// Duration, seconds.
    pub total_s: f64,
    /// The run against the input's truth.
    pub truth: TruthSummary,
    /// Why no saving is claimed (too few frames usable), if so: the run is an error.
    #[serde(default)]
    pub unusable: Option<String>,
    /// Wall-clock time of the run, seconds.
    pub wall_time_s: f64,
    /// The work switch's URI, if the run had one.
    #[serde(default)]
    pub work_switch: Option<String>,
    /// Its changes in order, as the events log writes them (the first 10 000): every nozzle
    /// was closed from the start until the first `on`, and while off or lost.
    #[serde(default)]
    pub work_switch_changes: Vec<String>,
}

/// Latency percentiles, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Largest.
    pub max: f64,
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// One valve or log output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputSummary {
    /// Failure episodes.
    pub episodes: u64,
    /// Failed writes and reopens.
    pub errors: u64,
    /// Still failing at the end.
    pub failing_at_end: bool,
    /// Time spent failing, seconds.
    pub failing_s: f64,
    /// The output (`serial:/dev/ttyUSB0`).
    pub name: String,
    /// Retries.
    pub retries: u64,
    /// `valves` or `log`.
    pub role: String,
}

/// The whole boom.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OverallSummary {
    /// The depth oracle's saving, when the input has a truth with a depth map (absent in a
    /// file written before it was).
    #[serde(default)]
    pub depth_oracle_saving: Option<f64>,
    /// Leaf area passed with the valve closed, of the leaf area, when the input has a truth.
    pub missed_canopy: Option<f64>,
    /// The oracle's saving, when the input has a truth.
    pub oracle_saving: Option<f64>,
    /// Saving against continuous spraying, by distance.
    pub saving_by_distance: f64,
    /// Saving against continuous spraying, by time.
    pub saving_by_time: f64,
}

/// One nozzle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NozzleSummary {
    /// The depth oracle's saving on it, when the input has a truth with a depth map.
    #[serde(default)]
    pub depth_oracle_saving: Option<f64>,
    /// Its missed canopy, when the input has a truth.
    pub missed_canopy: Option<f64>,
    /// Its number, 1 the lowest.
    pub nozzle: usize,
    /// Metres open.
    pub open_m: f64,
    /// Seconds open.
    pub open_s: f64,
    /// The oracle's saving on it, when the input has a truth.
    pub oracle_saving: Option<f64>,
    /// Saving by distance.
    pub saving_by_distance: f64,
    /// Saving by time.
    pub saving_by_time: f64,
}

/// The run against its input's truth: `available` with the scores, or not with the reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthSummary {
    /// Whether there was a truth.
    pub available: bool,
    /// The depth oracle's figures (against the leaf truth), when there was a depth map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_oracle: Option<SideSummary>,
    /// Why there is no depth oracle, when there is a truth without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_oracle_note: Option<String>,
    /// Nozzles whose zone holds no leaf.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leafless_nozzles: Option<Vec<usize>>,
    /// Why there is none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// The oracle's figures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<SideSummary>,
    /// The run's figures, from what the valves were sent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run: Option<SideSummary>,
    /// Where the truth came from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The scored stretch of wall, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stretch_m: Option<[f64; 2]>,
}

/// The run's, the oracle's or the depth oracle's figures against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SideSummary {
    /// Leaf area in the scored stretch, m².
    pub leaf_m2: f64,
    /// Missed canopy, of the leaf area.
    pub missed_canopy: Option<f64>,
    /// Leaf area missed, m².
    pub missed_m2: f64,
    /// Metres open.
    pub open_m: f64,
    /// Saving against continuous spraying.
    pub saving: Option<f64>,
    /// Spray on no leaf, of the spray.
    pub wasted: Option<f64>,
}
