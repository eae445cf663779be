//! The end of a run: the table each nozzle's savings are printed in, the headline with the
//! truth and the oracle beside it, and `summary.json` with the same figures, the counters and
//! every safety episode.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use sflm_control::{Controller, OutputReport, SprayStats};
use sflm_core::SflmProfile;
use sflm_sim::pass::{self as spray, TruthScores};

use crate::input::Input;
use crate::records::RecordFailure;
use crate::truth::Truth;
use crate::{Context, Result};

/// A fraction as a percentage with one decimal, `—` when undefined.
fn pct_or_dash(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.1} %", 100.0 * v))
}

/// A missed-canopy fraction as a percentage with two decimals (the target is 2 %, and what a
/// good run misses is a few hundredths of it), `—` when undefined.
fn missed_pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.2} %", 100.0 * v))
}

/// The end of a run: the table and `summary.json`.
pub(crate) struct Report<'a> {
    pub(crate) realtime: bool,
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
    pub(crate) record_failure: RecordFailure,
    pub(crate) stopped_by: String,
    pub(crate) nozzles: usize,
    pub(crate) threshold_pct: f64,
    pub(crate) canopy_m: (f64, f64),
    pub(crate) auto_canopy: bool,
    pub(crate) speed: String,
    pub(crate) speed_events: u64,
    pub(crate) optical_readings: u64,
    pub(crate) green_mask: bool,
    pub(crate) elapsed_s: f64,
    pub(crate) latency_us: Option<(f32, f32, f32)>,
    pub(crate) interrupted: bool,
    pub(crate) error: Option<String>,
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
            self.nozzles,
            self.threshold_pct,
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
        let scores = match self.truth {
            Truth::Scored { scores, .. } => Some(scores),
            Truth::Unavailable(_) => None,
        };
        let _ = write!(out, "nozzle   open_m   open_s   saving_by_distance   saving_by_time");
        let _ = writeln!(
            out,
            "{}",
            if scores.is_some() {
                "   missed_canopy   oracle_saving"
            } else {
                ""
            }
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
                let _ = write!(out, " {:>15} {:>15}", pct_or_dash(missed), pct_or_dash(oracle));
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
            Truth::Scored { source, scores } => {
                let (a, o) = (scores.applied.overall(), scores.oracle.overall());
                let (x0, x1) = scores.stretch_m;
                let _ = writeln!(
                    out,
                    "against the truth ({source}, wall {x0:.2}..{x1:.2} m at the nozzles): saving {}, missed canopy {} of the leaf area",
                    pct_or_dash(a.saving()),
                    missed_pct(a.missed())
                );
                let _ = writeln!(
                    out,
                    "oracle (the same rule on the true leaf fraction of each zone, perfect timing): saving {}, missed canopy {} of the leaf area",
                    pct_or_dash(o.saving()),
                    missed_pct(o.missed())
                );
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
        let stats = self.stats;
        let counters = self.controller.counters();
        let per_nozzle: Vec<serde_json::Value> = stats
            .nozzles()
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let scored = |f: &dyn Fn(&TruthScores) -> Option<f64>| match self.truth {
                    Truth::Scored { scores, .. } => f(scores),
                    Truth::Unavailable(_) => None,
                };
                serde_json::json!({
                    "nozzle": i + 1,
                    "open_m": n.open_m,
                    "open_s": n.open_s,
                    "saving_by_distance": stats.saving_by_distance(i),
                    "saving_by_time": stats.saving_by_time(i),
                    "missed_canopy": scored(&|s| s.applied.nozzles.get(i).and_then(|n| n.missed())),
                    "oracle_saving": scored(&|s| s.oracle.nozzles.get(i).and_then(|n| n.saving())),
                })
            })
            .collect();
        let (truth, missed, oracle_saving) = match self.truth {
            Truth::Scored { source, scores } => {
                let (a, o) = (scores.applied.overall(), scores.oracle.overall());
                let side = |s: &spray::NozzleScore| {
                    serde_json::json!({
                        "saving": s.saving(),
                        "missed_canopy": s.missed(),
                        "wasted": s.wasted(),
                        "open_m": s.open_m,
                        "leaf_m2": s.leaf_m2,
                        "missed_m2": s.missed_m2,
                    })
                };
                (
                    serde_json::json!({
                        "available": true,
                        "source": source,
                        "stretch_m": [scores.stretch_m.0, scores.stretch_m.1],
                        "run": side(&a),
                        "oracle": side(&o),
                        "leafless_nozzles": scores.leafless().iter().map(|i| i + 1).collect::<Vec<_>>(),
                    }),
                    a.missed(),
                    o.saving(),
                )
            }
            Truth::Unavailable(why) => (serde_json::json!({ "available": false, "note": why }), None, None),
        };
        let config = self.controller.config();
        let outputs: Vec<serde_json::Value> = self
            .outputs
            .iter()
            .map(|o| {
                serde_json::json!({
                    "name": o.name,
                    "role": o.role.as_str(),
                    "episodes": o.episodes,
                    "errors": o.errors,
                    "retries": o.retries,
                    "failing_s": o.failing_s,
                    "failing_at_end": o.failing,
                })
            })
            .collect();
        let mut summary = serde_json::json!({
            "input": self.setup.what,
            "speed_source": self.speed,
            "speed_events": self.speed_events,
            "optical_readings": self.optical_readings,
            "frames_no_speed": counters.no_speed,
            "frames": counters.frames,
            "frames_matched": counters.matched,
            "frames_below_min_speed": counters.below_min_speed,
            "frames_unpaired": counters.no_pair,
            "frames_no_overlap": counters.no_overlap,
            "frames_skipped": counters.bad_frames,
            "fail_safes": counters.fail_safes + self.output_fail_safes,
            "ticks": counters.ticks,
            "late_transitions": self.controller.late_transitions(),
            "nozzles": self.nozzles,
            "threshold_pct": self.threshold_pct,
            "canopy_min_m": self.controller.canopy_band().near_m,
            "canopy_max_m": self.controller.canopy_band().far_m,
            "canopy_auto": self.auto_canopy,
            "canopy_tracked": self.controller.canopy_tracked(),
            "green_mask": self.green_mask,
            "paper_profile": config.sflm == SflmProfile { band_width_px: config.sflm.band_width_px, green: None, ..SflmProfile::paper() },
            "slice": config.slice,
            "proportional": config.proportional.is_some(),
            "fail_safe": config.fail_safe.as_str(),
            "nozzle_offset_m": config.delay.offset_m,
            "realtime": self.realtime,
            "interrupted": self.interrupted,
            "error": self.error,
            "latency_us": self.latency_us.map(|(median, p99, max)| serde_json::json!({
                "median": median, "p99": p99, "max": max,
            })),
            "wall_time_s": self.elapsed_s,
            "total_m": stats.total_m(),
            "total_s": stats.total_s(),
            "overall": {
                "saving_by_distance": stats.overall_by_distance(),
                "saving_by_time": stats.overall_by_time(),
                "missed_canopy": missed,
                "oracle_saving": oracle_saving,
            },
            "per_nozzle": per_nozzle,
            "truth": truth,
        });
        // Safety: what stopped the run, every fail-safe episode, and what the records lost.
        let safety = serde_json::json!({
            "stopped_by": self.stopped_by,
            "stalls": counters.stalls,
            "fail_safes_frames_and_speed": counters.fail_safes,
            "fail_safes_outputs": self.output_fail_safes,
            "outputs": outputs,
            "records_lines_lost": self.records_lost,
            "pictures_lost": self.pictures_lost,
            "record_failure": self.record_failure.as_str(),
        });
        if let (Some(map), serde_json::Value::Object(extra)) = (summary.as_object_mut(), safety) {
            map.extend(extra);
        }
        let path = dir.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).context("summary.json")?;
        fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}
