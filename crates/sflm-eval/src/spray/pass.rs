//! One simulated pass evaluated for spray accuracy: [`run_pass`] renders it in memory
//! ([`sflm_sim::pass::SimPass`]), drives [`sflm_control::Controller`] over it and scores the
//! applied, planned, oracle and depth-oracle schedules against the truth; [`footprint_oracle`]
//! and [`align`] tell where the controller's errors come from.

use sflm_control::{
    Controller, ControllerConfig, Decider, DecisionConfig, LoopCounters, SourceError, Step, Transition, ZoneLayout,
    Zones,
};
use sflm_core::{CanopyThreshold, GreenMask};
use sflm_sim::pass::SimPass;
use sflm_sim::{MotionProfile, SimConfig};

use super::{
    CommandLog, LEAD_IN_M, SprayError, SprayScore, TruthError, WallSchedule, ZoneTruth, against_truth, check, score,
    scored_oracle, scored_stretch,
};

/// How far the applied edges fell from the planned ones.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Alignment {
    /// Planned edges in the stretch that found an applied edge of the same kind.
    pub edges: usize,
    /// Planned edges with no applied edge of the same kind within [`MATCH_WINDOW_M`].
    pub unmatched: usize,
    /// Median of |applied − planned|, metres.
    pub median_m: Option<f64>,
    /// Largest |applied − planned|, metres.
    pub max_m: Option<f64>,
    /// Mean of applied − planned (positive: late along the travel), metres.
    pub mean_signed_m: Option<f64>,
}

/// An applied edge farther than this from a planned one is not its realisation, metres.
pub const MATCH_WINDOW_M: f64 = 0.5;

/// For each edge of `planned` in `from_m ..< to_m`, the nearest edge of `applied` of the same
/// kind (opening: to a value above 0; closing: to 0) on the same nozzle.
pub fn align(planned: &WallSchedule, applied: &WallSchedule, from_m: f64, to_m: f64) -> Result<Alignment, SprayError> {
    if planned.len() != applied.len() {
        return Err(SprayError::Truth(TruthError::Nozzles {
            what: "applied schedule",
            got: applied.len(),
            expected: planned.len(),
        }));
    }
    let mut errors = Vec::new();
    let mut unmatched = 0;
    for n in 0..planned.len() {
        let (opens, closes): (Vec<f64>, Vec<f64>) = {
            let edges = applied.edges(n);
            (
                edges.iter().filter(|e| e.value > 0.0).map(|e| e.x_m).collect(),
                edges.iter().filter(|e| e.value == 0.0).map(|e| e.x_m).collect(),
            )
        };
        let mut before = 0.0f32;
        for e in planned.edges(n) {
            let opening = e.value > 0.0 && before == 0.0;
            let closing = e.value == 0.0;
            before = e.value;
            if !(opening || closing) || e.x_m < from_m || e.x_m >= to_m {
                continue;
            }
            let xs = if opening { &opens } else { &closes };
            let i = xs.partition_point(|&x| x < e.x_m);
            let nearest = [i.checked_sub(1), Some(i)]
                .into_iter()
                .flatten()
                .filter_map(|j| xs.get(j))
                .map(|&x| x - e.x_m)
                .min_by(|a, b| a.abs().total_cmp(&b.abs()));
            match nearest {
                Some(d) if d.abs() <= MATCH_WINDOW_M => errors.push(d),
                _ => unmatched += 1,
            }
        }
    }
    let mut abs: Vec<f64> = errors.iter().map(|d| d.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let median_m = (!abs.is_empty()).then(|| {
        let m = abs.len() / 2;
        if abs.len() % 2 == 1 {
            abs[m]
        } else {
            0.5 * (abs[m - 1] + abs[m])
        }
    });
    Ok(Alignment {
        edges: errors.len(),
        unmatched,
        median_m,
        max_m: abs.last().copied(),
        mean_signed_m: (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64),
    })
}

/// An oracle that sees what the camera's band sees: at each of `positions_m` (the
/// controller's matched frames) `decision` is applied to the true fraction averaged over
/// `position ± half_width_m`, with perfect timing. Against [`oracle`](super::oracle) it tells how much of the
/// controller's spray comes from the band's footprint and sampling rather than from its
/// canopy detection.
pub fn footprint_oracle(
    truth: &ZoneTruth,
    decision: DecisionConfig,
    positions_m: &[f64],
    half_width_m: f64,
) -> Result<WallSchedule, SprayError> {
    check("half_width_m", half_width_m, 0.0, 100.0)?;
    let n = truth.nozzles();
    let mut decider = Decider::new(decision, n)?;
    let (mut out, mut fractions) = (Vec::new(), vec![0.0; n]);
    for &p in positions_m {
        for (i, f) in fractions.iter_mut().enumerate() {
            *f = truth
                .mean_fraction(i, p - half_width_m, p + half_width_m)
                .clamp(0.0, 1.0);
        }
        decider.update(p, &fractions, &mut out)?;
    }
    Ok(WallSchedule::from_plan(n, &out)?)
}

/// What [`run_pass`] simulates and how the controller runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SprayOptions {
    /// Scene preset (`april`, `may`, `june`, `lab`).
    pub preset: String,
    /// Pass length, metres (`2 ..= 1000`).
    pub length_m: f64,
    /// Frame rate, frames per second (`1 ..= 120`).
    pub fps: f64,
    /// Seed of the scene.
    pub seed: u64,
    /// Speed profile of the pass.
    pub motion: MotionProfile,
    /// Number of nozzles over the canopy height (`1 ..= 64`).
    pub nozzles: usize,
    /// Opening threshold, leaf percentage (`0 ..= 100`); closing 5 points below, at most half the
    /// threshold below ([`DecisionConfig::with_threshold`], the rule of `sflm run`).
    pub threshold_pct: f64,
    /// AND the canopy map with the green mask.
    pub green_mask: bool,
    /// Depth alone: no per-pixel vegetation index ([`sflm_core::SflmProfile::without_colour`]).
    pub no_colour: bool,
    /// Match with the paper's profile (integer shifts, no texture or uniqueness test) instead
    /// of the controller's default, [`sflm_core::SflmProfile::full`].
    pub paper: bool,
    /// Decide on the slice of the band that looks at the wall travelled since the last frame
    /// ([`sflm_control::ControllerConfig::slice`]).
    pub slice: bool,
    /// The scored stretch starts this far along the wall (the frame ring filling and the first
    /// decision; the camera has seen it from the first frame), metres (`0 ..= length_m / 2`).
    pub lead_in_m: f64,
}

impl Default for SprayOptions {
    /// `june`, 20 m at a constant 2 m/s (the paper's Figs. 17–18 speed), 15 fps, seed 1,
    /// 10 nozzles, 15 % threshold, no green mask, decisions per cell column, 0.5 m lead-in.
    fn default() -> Self {
        Self {
            preset: "june".into(),
            length_m: 20.0,
            fps: 15.0,
            seed: 1,
            motion: MotionProfile::Constant { speed_mps: 2.0 },
            nozzles: 10,
            threshold_pct: 15.0,
            green_mask: false,
            no_colour: false,
            paper: false,
            slice: true,
            lead_in_m: LEAD_IN_M,
        }
    }
}

/// Everything one pass gave.
#[derive(Debug, Clone, PartialEq)]
pub struct SprayReport {
    /// The scored wall stretch, metres.
    pub stretch_m: (f64, f64),
    /// Frames rendered.
    pub frames: usize,
    /// Steps the loop gave (frames, or frames and ticks).
    pub steps: usize,
    /// Duration of the pass, seconds.
    pub duration_s: f64,
    /// Distance travelled, metres.
    pub travelled_m: f64,
    /// Top speed of the pass, m/s.
    pub max_speed_mps: f64,
    /// The controller's frame counters.
    pub counters: LoopCounters,
    /// The controller's configuration (zones, decision, delay).
    pub config: ControllerConfig,
    /// The zones' height bands, metres, index 0 for nozzle 1.
    pub bands_m: Vec<(f64, f64)>,
    /// What the valves did.
    pub applied: WallSchedule,
    /// What the controller planned.
    pub planned: WallSchedule,
    /// What the oracle sprayed.
    pub oracle: WallSchedule,
    /// What the depth oracle sprayed (the rule on everything at canopy depth).
    pub depth_oracle: WallSchedule,
    /// The SfLM controller's score (applied).
    pub sflm: SprayScore,
    /// The score of the controller's plan with perfect timing.
    pub sflm_planned: SprayScore,
    /// The oracle's score.
    pub oracle_score: SprayScore,
    /// The depth oracle's score, against the leaf truth.
    pub depth_oracle_score: SprayScore,
    /// Width of the camera band on the wall, metres (`band_width_px · wall distance / focal`).
    pub band_width_m: f64,
    /// The score of [`footprint_oracle`] over the band at the controller's matched frames.
    pub footprint_score: SprayScore,
    /// Applied against planned edges: the delay line's error.
    pub alignment: Alignment,
    /// The oracle's own alignment (0 by construction).
    pub oracle_alignment: Alignment,
}

/// Renders the pass `options` describes, runs the controller over it and scores it;
/// `progress(done, total)` after every frame.
pub fn run_pass(
    options: &SprayOptions,
    progress: &mut (dyn FnMut(usize, usize) + Send),
) -> Result<SprayReport, SprayError> {
    check("length_m", options.length_m, 2.0, 1000.0)?;
    check("fps", options.fps, 1.0, 120.0)?;
    check("nozzles", options.nozzles as f64, 1.0, sflm_control::MAX_NOZZLES as f64)?;
    check("threshold_pct", options.threshold_pct, 0.0, 100.0)?;
    check("lead_in_m", options.lead_in_m, 0.0, options.length_m / 2.0)?;
    let mut config = SimConfig::preset(&options.preset)?;
    config.seed = options.seed;
    config.length_m = options.length_m;
    config.camera.fps = options.fps;
    config.camera.exposure_s = config.camera.exposure_s.min(1.0 / options.fps);
    config.motion = options.motion.clone();
    let pass = SimPass::new(config)?;
    let (config, intrinsics, trajectory) = (&pass.config, pass.intrinsics, &pass.trajectory);
    let mut speed = pass.speed()?;
    let canopy_m = pass.canopy_m;
    let canopy = CanopyThreshold::new(canopy_m.0, canopy_m.1).map_err(|_| {
        SprayError::Truth(TruthError::Parameter(sflm_core::OutOfRange {
            name: "canopy_min_m",
            value: canopy_m.0,
            min: 0.0,
            max: canopy_m.1,
        }))
    })?;
    let (bottom_m, top_m) = config.canopy_heights_m();
    let layout = ZoneLayout {
        nozzles: options.nozzles,
        bottom_m,
        top_m,
    };
    let zones = Zones::from_geometry(&intrinsics, &pass.mount(), &layout)?;
    let mut cc = ControllerConfig::new(intrinsics, pass.direction(), canopy, zones);
    // The thresholds of `sflm run` with its default hysteresis: the same rule, so the same pass
    // scores the same in both.
    let decision = DecisionConfig::with_threshold(options.threshold_pct, None)?;
    cc.decision.on_pct = decision.on_pct;
    cc.decision.off_pct = decision.off_pct;
    if options.paper {
        cc.sflm = sflm_core::SflmProfile::paper();
    }
    cc.sflm.green = options.green_mask.then(GreenMask::default);
    if options.no_colour {
        cc.sflm = cc.sflm.without_colour();
    }
    cc.slice = options.slice;
    let mut controller = Controller::new(cc.clone())?;

    let nozzles = options.nozzles;
    let mut log = CommandLog::new(nozzles);
    let mut plan: Vec<Transition> = Vec::new();
    let mut steps = 0usize;
    let mut matched_m: Vec<f64> = Vec::new();
    let mut frames = pass.frames().with_progress(progress);
    let mut on_step = |step: &Step<'_>| -> Result<(), SourceError> {
        steps += 1;
        log.record(step.t_s, step.states);
        // The controller's decider ran on this step's fractions iff it matched a pair.
        // Where the decision was made: the decided frame's odometer (with the default profile
        // a gap before this step's).
        let decided_m = step.decided_m.unwrap_or(step.odometer_m);
        if step.gap_frames.is_some() {
            matched_m.push(decided_m);
        }
        plan.extend_from_slice(step.plan);
        Ok(())
    };
    controller.run(&mut frames, &mut speed, &mut on_step)?;

    let motion = pass.motion();
    let last = trajectory.last().copied();
    let travelled_m = last.map_or(0.0, |s| s.x_m);
    let stretch_m = scored_stretch(0.0, travelled_m, cc.delay.offset_m, options.lead_in_m);
    let (truth, depth) = pass.truths(&layout)?;

    let applied = log.applied(&cc.delay, &motion)?;
    let planned = WallSchedule::from_plan(nozzles, &plan)?;
    // The depth oracle scored here rather than by against_truth, whose Option it would unwrap.
    let scores = against_truth(&truth, None, cc.decision, &applied, stretch_m)?;
    let (depth_oracle, depth_oracle_score) = scored_oracle(&truth, &depth, cc.decision, stretch_m)?;
    let band_width_m = cc.sflm.band_width_px as f64 * config.scene.wall_distance_m / intrinsics.focal_px;
    let footprint = footprint_oracle(&truth, cc.decision, &matched_m, 0.5 * band_width_m)?;
    let (a, b) = stretch_m;
    Ok(SprayReport {
        band_width_m,
        footprint_score: score(&truth, &footprint, a, b)?,
        stretch_m,
        frames: trajectory.len(),
        steps,
        duration_s: last.map_or(0.0, |s| s.t_s),
        travelled_m,
        max_speed_mps: trajectory.iter().map(|s| s.speed_mps).fold(0.0, f64::max),
        counters: controller.counters(),
        bands_m: (0..nozzles).map(|n| truth.band_m(n)).collect(),
        sflm: scores.applied,
        sflm_planned: score(&truth, &planned, a, b)?,
        oracle_score: scores.oracle,
        alignment: align(&planned, &applied, a, b)?,
        oracle_alignment: align(&scores.oracle_schedule, &scores.oracle_schedule, a, b)?,
        applied,
        planned,
        oracle: scores.oracle_schedule,
        depth_oracle,
        depth_oracle_score,
        config: cc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_sim::pass::oracle;
    use sflm_sim::testing::half_leaf_truth as truth;

    #[test]
    fn the_oracle_opens_at_the_canopy_with_its_margins_and_aligns_with_itself_exactly() {
        let decision = DecisionConfig::default();
        let o = oracle(&truth(), decision, 0.0, 3.0).unwrap();
        let e = o.edges(0);
        assert_eq!(e.len(), 2, "{e:?}");
        // The first column above 15 % is centred at 1.005 m, the first below 10 % at 2.005 m.
        assert!((e[0].x_m - (1.005 - 0.05)).abs() < 1e-9 && e[0].value == 1.0, "{e:?}");
        assert!((e[1].x_m - (2.005 + 0.05)).abs() < 1e-9 && e[1].value == 0.0, "{e:?}");
        let s = score(&truth(), &o, 0.0, 3.0).unwrap().overall();
        assert_eq!(s.missed(), Some(0.0));
        let a = align(&o, &o, 0.0, 3.0).unwrap();
        assert_eq!(
            (a.edges, a.unmatched, a.median_m, a.max_m),
            (2, 0, Some(0.0), Some(0.0))
        );
    }

    #[test]
    fn alignment_measures_how_far_each_planned_edge_was_applied() {
        let mut plan = WallSchedule::closed(1);
        let mut applied = WallSchedule::closed(1);
        for (x, v, late) in [(1.0, 1.0, 0.03), (2.0, 0.0, 0.01), (2.5, 1.0, -0.02), (2.8, 0.0, 0.0)] {
            plan.push(0, x, v).unwrap();
            applied.push(0, x + late, v).unwrap();
        }
        // An extra close-open pair (a stop) in the applied schedule is no planned edge.
        let mut with_stop = WallSchedule::closed(1);
        for e in applied.edges(0) {
            with_stop.push(0, e.x_m, e.value).unwrap();
            if e.x_m == 1.03 {
                with_stop.push(0, 1.5, 0.0).unwrap();
                with_stop.push(0, 1.51, 1.0).unwrap();
            }
        }
        for a in [&applied, &with_stop] {
            let r = align(&plan, a, 0.0, 3.0).unwrap();
            assert_eq!((r.edges, r.unmatched), (4, 0));
            assert!((r.median_m.unwrap() - 0.015).abs() < 1e-9, "{r:?}");
            assert!((r.max_m.unwrap() - 0.03).abs() < 1e-9, "{r:?}");
            assert!((r.mean_signed_m.unwrap() - 0.005).abs() < 1e-9, "{r:?}");
        }
        // Edges outside the stretch are not counted; one never applied is unmatched.
        let r = align(&plan, &WallSchedule::closed(1), 0.0, 2.2).unwrap();
        assert_eq!((r.edges, r.unmatched), (0, 2));
    }

    #[test]
    fn eval_spray_closes_by_the_rule_of_sflm_run() {
        // At a 4 % threshold `max(threshold − 5, 0)` closed at 0 %, i.e. never; `sflm run`
        // closes at 4 − min(5, 4 / 2) = 2 %.
        let options = SprayOptions {
            length_m: 2.0,
            threshold_pct: 4.0,
            ..SprayOptions::default()
        };
        let report = run_pass(&options, &mut |_, _| {}).unwrap();
        assert_eq!(
            (report.config.decision.on_pct, report.config.decision.off_pct),
            (4.0, 2.0)
        );
        let rule = DecisionConfig::with_threshold(4.0, None).unwrap();
        assert_eq!(report.config.decision.off_pct, rule.off_pct);
        // From 10 % up the two rules agree: the default pass is unchanged.
        assert_eq!(DecisionConfig::with_threshold(15.0, None).unwrap().off_pct, 10.0);
    }

    #[test]
    fn bad_options_are_refused_with_their_ranges() {
        let e = run_pass(
            &SprayOptions {
                length_m: 1.0,
                ..SprayOptions::default()
            },
            &mut |_, _| {},
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "invalid length_m 1 (expected 2 ..= 1000)");
    }
}
