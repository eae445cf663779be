//! The run against its input's truth: what the valves were sent, each command taking effect a
//! valve latency later at its nozzle's wall position on the true motion, scored on the true
//! leaf fraction of each zone beside an oracle that applies the same rule to the truth (as
//! `sflm eval spray` does), and a depth oracle that applies it to everything at canopy depth
//! (the depth map of the same cells, thresholded on the controller's band). Footage has no
//! truth; the report says so. A recording written before it carried a depth map
//! (`gt_depth_wall.png`) is scored without the depth oracle, and the report says why.

use sflm_control::ControllerConfig;
use sflm_sim::DepthWall;
use sflm_sim::pass::{self as spray, CommandLog, TrueMotion, TruthScores, ZoneTruth};

use crate::config::RunConfig;
use crate::input::{Input, TruthSource};
use crate::sprayer::CanopyBand;
use crate::{Context, Result};

/// The run against its input's truth, or why there is none.
pub enum Truth {
    /// What the valves were sent and the oracles, scored on the truth.
    Scored {
        /// Where the truth came from.
        source: &'static str,
        /// The scores.
        scores: TruthScores,
        /// Why there is no depth oracle, when there is none.
        no_depth: Option<String>,
    },
    /// No truth, or one that could not be read: the sentence to print.
    Unavailable(String),
}

/// The band the depth oracle thresholds, metres: the controller's fixed band, or under
/// `--canopy auto` (whose start band is a search range, not a canopy) the input's own band.
fn depth_band(run: &RunConfig, setup: &Input) -> Option<(f64, f64)> {
    match run.canopy_band(setup).ok()? {
        CanopyBand::Fixed(a, b) => Some((a, b)),
        CanopyBand::Auto => setup.canopy,
    }
}

/// Scores what the valves were sent (`commands`, each taking effect a valve latency later at
/// its nozzle's wall position on the true motion) against the input's truth, beside the oracle
/// and the depth oracle (`sflm_sim::pass::against_truth`, as `sflm eval spray` does), over the
/// wall from the lead-in to where the nozzles were at the last step (`last_t_s`).
pub(crate) fn against_truth(
    run: &RunConfig,
    setup: &Input,
    config: &ControllerConfig,
    commands: &CommandLog,
    last_t_s: f64,
) -> Truth {
    let no_truth = |why: String| Truth::Unavailable(format!("no truth for this input ({why})"));
    let layout = match (run.zone_layout(setup), run.rows.is_none()) {
        (Some(layout), _) => layout,
        (None, false) => {
            return no_truth("the nozzle zones are image rows (nozzles.rows), not heights on the wall".into());
        }
        (None, true) => match &setup.truth {
            TruthSource::None(kind) => return no_truth(format!("{kind}: nothing knows where its leaves are")),
            _ => return no_truth("the recording gives no canopy heights (meta.json → truth is null)".into()),
        },
    };
    let band = depth_band(run, setup);
    // The depth oracle's truth from the depth map `file` holds, or why there is none (never an
    // error of the run: the leaf truth is scored without it).
    type Depth = std::result::Result<ZoneTruth, String>;
    let depth_truth = |depth: &DepthWall, file: &str| -> Depth {
        let band = band.ok_or_else(|| format!("no canopy band to threshold {file} on"))?;
        ZoneTruth::from_depth(depth, band, &layout).map_err(|e| format!("{file}: {e}"))
    };
    let read = || -> Result<Option<(&'static str, ZoneTruth, Depth, TrueMotion)>> {
        Ok(match &setup.truth {
            TruthSource::None(_) => None,
            TruthSource::Sim(config) => {
                // Both maps drawn together, on one scene.
                let (wall, depth) = sflm_sim::truth_walls(config).context("the simulator's wall map")?;
                Some((
                    "the simulator's wall map of the pass",
                    ZoneTruth::from_wall(&wall, &layout).context("the simulator's wall map")?,
                    depth_truth(&depth, "the simulator's depth map"),
                    TrueMotion::new(&config.motion, config.length_m, config.seed),
                ))
            }
            TruthSource::Recording(rec) => {
                if rec.meta().truth.is_none() {
                    return Ok(None);
                }
                let wall = rec.gt_wall().context("the recording's wall map")?;
                let depth = match rec.gt_depth_wall() {
                    Ok(Some(d)) => depth_truth(&d, "the recording's depth map (gt_depth_wall.png)"),
                    Ok(None) => {
                        Err("the recording has no depth map: meta.json → truth.depth_wall_png is absent".into())
                    }
                    Err(e) => Err(format!("the recording's depth map: {e}")),
                };
                let points: Vec<(f64, f64)> = rec.trajectory().iter().map(|p| (p.t_s, p.x_m)).collect();
                Some((
                    "the recording's wall map (gt_wall.png)",
                    ZoneTruth::from_wall(&wall, &layout).context("the recording's wall map")?,
                    depth,
                    TrueMotion::from_points(&points).context("the recording's trajectory.csv")?,
                ))
            }
        })
    };
    let scored = read().and_then(|found| {
        let Some((source, truth, depth, motion)) = found else {
            return Ok(None);
        };
        let applied = commands.applied(&config.delay, &motion)?;
        let first_m = motion.extent_m().0;
        let stretch = spray::scored_stretch(
            first_m,
            motion.odometer_at(last_t_s),
            config.delay.offset_m,
            spray::LEAD_IN_M,
        );
        let scores = spray::against_truth(&truth, depth.as_ref().ok(), config.decision, &applied, stretch)?;
        Ok(Some((source, scores, depth.err())))
    });
    match scored {
        Ok(Some((source, scores, no_depth))) => Truth::Scored {
            source,
            scores,
            no_depth,
        },
        Ok(None) => match &setup.truth {
            TruthSource::None(kind) => no_truth(format!("{kind}: nothing knows where its leaves are")),
            _ => no_truth("the recording has no wall map: meta.json → truth is null".into()),
        },
        Err(e) => Truth::Unavailable(format!("the truth could not be read: {e:#}")),
    }
}
