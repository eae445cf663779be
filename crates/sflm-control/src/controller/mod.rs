//! The real-time loop: frames and speed in, nozzle commands out.
//!
//! Per frame `k` (see the architecture sketch):
//! 1. the frame is converted to luma (Rec. 601) into a ring of the last `max_gap + 1` frames
//!    (`2·max_gap + 1`, and the colours, with [`SflmProfile::both_sides`](sflm_core::SflmProfile::both_sides));
//! 2. the [`SearchPlanner`] chooses, at the current speed, the gap `n` and the shifts to search;
//! 3. the [`CanopyEstimator`] measures the shifts **from frame A to the older frame `A − n`**
//!    (the image motion is therefore the reverse of the scene's forward motion), A being frame
//!    `k`, or with `both_sides` frame `k − n`, whose pixels are then decided against both
//!    `k − 2n` and `k`;
//! 4. its [`CanopyMap`] keeps what lies in the canopy band, for the baseline measured by the
//!    odometer between the two frames, optionally with the green mask of frame A's colours;
//! 5. [`Zones::leaf_fractions`] gives each nozzle's leaf fraction, which the [`Decider`] turns
//!    into a plan at wall position `odometer(A)` (the centred band looks along the optical axis);
//! 6. the [`DelayLine`] commands each valve when its nozzle reaches that position.
//!
//! Below [`ControllerConfig::min_speed_mps`] nothing is matched and every nozzle is closed (a
//! standing or backing sprayer must not spray); the plan ahead of the nozzles is kept. A frame
//! that cannot be paired yet (the ring is still filling) or whose plan the band cannot hold
//! (too fast for the overlap) is counted and leaves the plan as it was.
//!
//! **Valve ticks.** Between two frames [`Controller::run`] advances the delay line every
//! [`ControllerConfig::tick_s`] (2 ms: 4 mm at 2 m/s, 6 mm at 3 m/s) with the speed source's odometer, so a
//! valve is commanded when its nozzle reaches the planned wall position rather than at the next
//! frame (13 cm later at 2 m/s and 15 fps). Each tick is a [`Step`] of kind [`StepKind::Tick`].
//! That is on stream time, for files played as fast as possible; [`Controller::run_live`]
//! runs the ticks on the wall clock instead, whatever the frames do (a camera, a pipe,
//! `--realtime`): see `run.rs`.
//!
//! **Bad frames and the fail-safe.** A source returns a [`BadFrame`] for a frame it could not
//! deliver (corrupt, missing, cut short); the loop skips it ([`StepKind::Skipped`], with its
//! reason), counts it, and after more than [`ControllerConfig::max_bad_frames`] in a row
//! engages the [`FailSafe`] (every nozzle closed, open, or held) until the next good frame.
//! Any other source error stops the loop.
//!
//! **The operator's commands.** [`Controller::apply`] takes a [`Command`] — master off / auto /
//! all-on, a nozzle forced on / off / back to auto, the threshold, the canopy band (fixed, or
//! tracked again), a mark — checks it with the configuration's own checks, and applies it from
//! the next actuation of the valves (the next tick or frame): the master switch and the forced
//! nozzles override the delay line's states after the plan and before the outputs. An override
//! may always close and never opens against a safety rule: below the minimum speed every nozzle
//! is closed, master all-on included (a standing sprayer must not spray), and while a fail-safe
//! is engaged only master off and forced-off nozzles act on its states. Each [`Step`] says
//! which overrides are in force ([`Step::overrides`]), and the statistics count the spray under
//! them apart ([`SprayStats::under_override`]). Other threads send through a bounded
//! [`command_queue`] that the run loop drains before each step ([`Controller::drain_commands`]);
//! a full queue refuses a command rather than block its sender. A work switch (a tractor's
//! spray switch, [`Controller::attach_work_switch`]) is a layer below them all: while it is
//! off, not heard from yet, or silent, every nozzle is closed, whatever the commands say.
//!
//! **Proportional mode.** With [`ControllerConfig::proportional`], the decider's open intervals
//! carry a duty from the zone's leaf fraction, in 5 % steps, revised as the fraction changes.
//!
//! Every buffer is allocated in [`Controller::new`]; a frame in steady state allocates nothing.
//!
//! # Files
//!
//! * `mod.rs` — the [`Controller`]: set-up, [`Controller::process`] as the pipeline's steps
//!   (admit, convert, check, push, pair, measure, decide, actuate), the fail-safe entry points
//!   ([`Controller::skip`], [`Controller::stall`], [`Controller::no_speed`]) and the valve
//!   ticks ([`Controller::tick`]).
//! * `run.rs` — the run loops over the sources: on stream time ([`Controller::run`],
//!   [`Controller::run_paced`]) and on the wall clock ([`Controller::run_live`], [`LivePace`]).
//! * `command.rs` — the operator's [`Command`]s, their outcome ([`Applied`], [`CommandError`])
//!   and the [`command_queue`]; `apply.rs` applies them ([`Controller::apply`],
//!   [`Controller::drain_commands`]).
//! * `switch.rs` — the work switch's queue ([`work_switch_queue`], [`SwitchReading`]) and its
//!   changes ([`SwitchChange`]); `apply.rs` applies them as the overrides' closing layer.
//! * `overrides.rs` — [`Master`], [`NozzleMode`], [`WorkState`] and the rule of how they meet the plan, the
//!   fail-safes and the minimum-speed rule.
//! * `config.rs` — [`ControllerConfig`], its defaults and the loop's own range checks.
//! * `error.rs` — [`LoopError`].
//! * `failsafe.rs` — [`FailSafe`], what the nozzles do while it is engaged.
//! * `step.rs` — [`Step`], [`StepKind`], [`LoopCounters`]: what each step gives out.
//! * `ring.rs` — the ring of luma frames (conversion, frozen/black/blown-out checks) and pairs.
//! * `decide.rs` — the slice of the band decided and the proportional duties.
//! * `valves.rs` — the delay line's commands, the overrides, the fail-safes and the
//!   minimum-speed rule over them, the statistics.
//!
//! The files below `mod.rs` know nothing of the [`Controller`], each holding one part it owns,
//! except `run.rs`, `apply.rs` and the tests, which extend it from below: nothing in `mod.rs`
//! uses them.

mod apply;
mod command;
mod config;
mod decide;
mod error;
mod failsafe;
mod overrides;
mod ring;
mod run;
mod step;
mod switch;
mod valves;

#[cfg(test)]
mod tests;

use sflm_core::{
    CanopyEstimator, CanopyMap, CanopyState, CanopyThreshold, LumaView, SearchPlanner, SearchRange, ShiftMap,
    check_range,
};

pub use self::command::{
    Applied, Command, CommandError, CommandQueue, CommandSender, MAX_LOGGED, MAX_MARK_CHARS, MAX_QUEUE, command_queue,
};
pub use self::config::ControllerConfig;
pub use self::error::LoopError;
pub use self::failsafe::FailSafe;
pub use self::overrides::{Master, NozzleMode, OverrideState, WorkState};
pub use self::run::LivePace;
pub use self::step::{LoopCounters, Step, StepKind};
pub use self::switch::{SWITCH_QUEUE, SwitchChange, SwitchQueue, SwitchReading, SwitchSender, work_switch_queue};

use self::decide::{column_positions, plan_at, slice_columns};
use self::ring::{Pair, Ring, luma_columns};
use self::valves::Valves;
use crate::auto_canopy::CanopyTracker;
use crate::decision::{Decider, Transition};
use crate::delay::DelayLine;
use crate::error::Error;
use crate::source::{BadFrame, FrameRef, SpeedSample};
use crate::stats::SprayStats;
use crate::zones::Zones;

/// The loop; see the [module documentation](self).
#[derive(Debug)]
pub struct Controller {
    config: ControllerConfig,
    estimator: CanopyEstimator,
    planner: SearchPlanner,
    ring: Ring,
    last_t_s: Option<f64>,
    last_index: Option<u64>,
    interval_s: Option<f64>,
    fractions: Vec<f64>,
    decider: Decider,
    plan: Vec<Transition>,
    valves: Valves,
    /// The duty last planned per nozzle (proportional mode).
    duty: Vec<f32>,
    counters: LoopCounters,
    bad_in_a_row: u32,
    /// The last frame processed or skipped (the index of the ticks after it).
    last_seen: Option<u64>,
    reason: String,
    /// The canopy band in force (tracked with `auto_canopy`).
    band: CanopyThreshold,
    /// The odometer of the last decision.
    decided_m: Option<f64>,
    /// The wall position of the last cell column decided ([`ControllerConfig::slice`]).
    column_m: Option<f64>,
    /// The band's tracker: it follows the band while [`ControllerConfig::auto_canopy`] is set,
    /// and is kept, paused, while an operator's fixed band is in force.
    tracker: Option<CanopyTracker>,
    room_px: usize,
    /// The operator's commands applied, the first [`MAX_LOGGED`].
    commands: Vec<command::Applied>,
    /// The queue the run loop's commands come from ([`Controller::attach_commands`]), drained
    /// at every step.
    attached: Option<CommandQueue>,
    /// What the commands drained at the current step did, as the events log writes it.
    command_notes: Vec<String>,
    /// Commands applied beyond those.
    commands_unlogged: u64,
    /// The work switch ([`Controller::attach_work_switch`]), taken from at every step.
    switch: Option<switch::SwitchQueue>,
    /// Its changes applied, the first [`MAX_LOGGED`].
    switch_changes: Vec<switch::SwitchChange>,
    /// Its changes applied beyond those.
    switch_unlogged: u64,
}

impl Controller {
    /// A controller with every buffer allocated, or the first parameter out of range.
    pub fn new(config: ControllerConfig) -> Result<Self, LoopError> {
        let core = |source| LoopError::Core { frame: None, source };
        let control = |source| LoopError::Control { frame: None, source };
        config.check_ranges().map_err(control)?;
        let (w, h) = (config.intrinsics.width_px, config.intrinsics.height_px);
        let (min_width_px, min_height_px) = (config.sflm.band_width_px, config.sflm.projection.strip_height);
        if w < min_width_px || h < min_height_px {
            return Err(LoopError::FrameTooSmall {
                width_px: w,
                height_px: h,
                min_width_px,
                min_height_px,
            });
        }
        let band = config.sflm.band();
        // Frame k is matched against the older frame k − n: content moves the other way.
        let direction = config.direction.reversed();
        let mut estimator = CanopyEstimator::new(config.sflm, direction).map_err(core)?;
        let room_px = estimator.room_px(w).map_err(core)?;
        // The per-pixel decision reads its boxes' half width beyond the band on both sides.
        let pad = config.sflm.pixel.map_or(0, |p| p.radius_x);
        let cols = band.resolve(w).map_err(core)?;
        let luma_cols = luma_columns(cols, room_px, pad, w, direction, config.sflm.both_sides);
        let grid = estimator.grid(w, h).map_err(core)?;
        // Every zone must hold cells of the map: check once, here, rather than at every frame.
        let nozzles = config.zones.len();
        let mut fractions = vec![0.0; nozzles];
        config
            .zones
            .leaf_fractions_of(&grid, &vec![CanopyState::Clear; grid.len()], &mut fractions)
            .map_err(control)?;
        if let Some(g) = &config.sflm.green {
            g.validate().map_err(core)?;
        }
        let planner = config.sflm.planner(config.intrinsics.focal_px, config.canopy, room_px);
        check_planner(&planner).map_err(core)?;
        let tracker = config
            .auto_canopy
            .map(CanopyTracker::new)
            .transpose()
            .map_err(control)?;
        let decider = Decider::new(config.decision, nozzles).map_err(control)?;
        let delay = DelayLine::new(config.delay, nozzles).map_err(control)?;
        // With `both_sides` frame k − n is decided at frame k, against k − 2n and k; the colours
        // are kept too: the green mask and the step's decided frame read them.
        let ring = match config.sflm.both_sides {
            true => Ring::new(2 * config.sflm.max_gap + 1, w, h, true, luma_cols),
            false => Ring::new(config.sflm.max_gap + 1, w, h, false, luma_cols),
        };
        warm_up(&mut estimator, &config, room_px).map_err(core)?;
        Ok(Self {
            estimator,
            planner,
            ring,
            last_t_s: None,
            last_index: None,
            interval_s: None,
            fractions,
            decider,
            plan: Vec::with_capacity(4 * nozzles),
            valves: Valves::new(delay, nozzles, config.min_speed_mps),
            duty: vec![0.0; nozzles],
            counters: LoopCounters::default(),
            bad_in_a_row: 0,
            last_seen: None,
            reason: String::with_capacity(256),
            band: config.canopy,
            decided_m: None,
            column_m: None,
            tracker,
            room_px,
            commands: Vec::new(),
            commands_unlogged: 0,
            attached: None,
            command_notes: Vec::new(),
            switch: None,
            switch_changes: Vec::new(),
            switch_unlogged: 0,
            config,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Open time and distance per nozzle so far.
    pub fn stats(&self) -> &SprayStats {
        self.valves.stats()
    }

    /// What became of the frames so far.
    pub fn counters(&self) -> LoopCounters {
        self.counters
    }

    /// Transitions the delay line commanded late (camera too close to the nozzles).
    pub fn late_transitions(&self) -> u64 {
        self.valves.late_transitions()
    }

    /// The canopy map of the last matched frame.
    pub fn canopy(&self) -> &CanopyMap {
        self.estimator.canopy()
    }

    /// The canopy band in force, metres: [`ControllerConfig::canopy`], or the tracked band
    /// with [`ControllerConfig::auto_canopy`] once the tracker is confident.
    pub fn canopy_band(&self) -> CanopyThreshold {
        self.band
    }

    /// True once `--canopy auto`'s tracker gives the band.
    pub fn canopy_tracked(&self) -> bool {
        self.config.auto_canopy.is_some() && self.tracker.as_ref().is_some_and(|t| t.current().is_some())
    }

    /// The shift map of the last matched frame (on that frame, shifts towards the older one).
    pub fn shifts(&self) -> &ShiftMap {
        self.estimator.shifts()
    }

    /// Each nozzle's image rows.
    pub fn zones(&self) -> &Zones {
        &self.config.zones
    }

    /// Processes one frame with the speed at its time.
    pub fn process<'s>(&'s mut self, frame: &FrameRef<'s>, speed: SpeedSample) -> Result<Step<'s>, LoopError> {
        self.drain_attached(frame.t_s);
        self.admit(frame, speed)?;
        let moving = self.valves.moving(speed.speed_mps);
        let head = self.ring.convert(frame.rgb);
        if let Some(reason) = self.ring.unusable(head, moving) {
            // Not pushed: the next frame pairs with the frames before this one.
            let bad = BadFrame {
                index: frame.index,
                t_s: Some(frame.t_s),
                reason: reason.to_string(),
            };
            return self.skip(&bad, Some(speed));
        }
        self.accept(head, frame, speed);
        let matched = if moving {
            self.match_and_decide(frame, head, speed)?
        } else {
            self.counters.below_min_speed += 1;
            None
        };
        // A good frame releases the frame fail-safe.
        self.valves.release();
        self.bad_in_a_row = 0;
        let control = |source| LoopError::Control {
            frame: Some(frame.index),
            source,
        };
        // On the wall clock the ticks may have passed this frame's time (it came late): the
        // valves stay on the clock's time and odometer, and take the commands due there now.
        let (t_s, at) = match self.valves.actuated_s() {
            Some(p) if frame.t_s <= p => (p, self.valves.actuated()),
            _ => (frame.t_s, speed),
        };
        self.valves.actuate(t_s, at).map_err(control)?;
        Ok(self.frame_step(frame, t_s, at, matched))
    }

    /// Refuses a frame of another size than the camera's, a speed out of range, a time that
    /// does not follow the previous frame's and an odometer that goes back; learns the frame
    /// interval.
    fn admit(&mut self, frame: &FrameRef<'_>, speed: SpeedSample) -> Result<(), LoopError> {
        let k = frame.index;
        let out_of_range = |e: sflm_core::OutOfRange| LoopError::Control {
            frame: Some(k),
            source: e.into(),
        };
        let (w, h) = (self.config.intrinsics.width_px, self.config.intrinsics.height_px);
        if (frame.width_px, frame.height_px) != (w, h) {
            return Err(LoopError::FrameSize {
                frame: k,
                width_px: frame.width_px,
                height_px: frame.height_px,
                expected_width_px: w,
                expected_height_px: h,
            });
        }
        if frame.rgb.len() < 3 * w * h {
            return Err(LoopError::FrameBuffer {
                frame: k,
                len: frame.rgb.len(),
                needed: 3 * w * h,
            });
        }
        check_range("speed_mps", speed.speed_mps, 0.0, 100.0).map_err(out_of_range)?;
        check_range("odometer_m", speed.odometer_m, f64::MIN, f64::MAX).map_err(out_of_range)?;
        if let Some(previous_s) = self.last_t_s {
            if !frame.t_s.is_finite() || frame.t_s <= previous_s {
                return Err(LoopError::Time {
                    frame: k,
                    t_s: frame.t_s,
                    previous_s,
                });
            }
            // Per frame number, so that a skipped frame does not double the interval.
            let steps = self.last_index.map_or(1, |i| k.saturating_sub(i).max(1));
            self.interval_s = Some((frame.t_s - previous_s) / steps as f64);
        }
        if let Some(last) = self.ring.newest().map(|s| s.odometer_m)
            && speed.odometer_m < last
        {
            return Err(LoopError::Control {
                frame: Some(k),
                source: Error::Reversing {
                    what: "odometer_m",
                    from_m: last,
                    to_m: speed.odometer_m,
                },
            });
        }
        Ok(())
    }

    /// Pushes the usable frame converted into ring slot `head`.
    fn accept(&mut self, head: usize, frame: &FrameRef<'_>, speed: SpeedSample) {
        self.last_t_s = Some(frame.t_s);
        self.last_index = Some(frame.index);
        self.last_seen = Some(frame.index);
        self.counters.frames += 1;
        self.ring.push(head, frame, speed.odometer_m);
    }

    /// At a speed the nozzles spray at: chooses the pair at this speed, matches it, maps the
    /// canopy and plans the decision; the pair, or `None` (counted) when there is none to match.
    fn match_and_decide(
        &mut self,
        frame: &FrameRef<'_>,
        head: usize,
        speed: SpeedSample,
    ) -> Result<Option<Pair>, LoopError> {
        let Some(interval_s) = self.interval_s else {
            self.counters.no_pair += 1;
            return Ok(None);
        };
        let plan = match self.planner.plan(speed.speed_mps, interval_s) {
            Ok(plan) => plan,
            Err(sflm_core::Error::InsufficientOverlap { .. }) => {
                self.counters.no_overlap += 1;
                return Ok(None);
            }
            Err(source) => {
                return Err(LoopError::Core {
                    frame: Some(frame.index),
                    source,
                });
            }
        };
        let Some(pair) = self.pair(head, speed, plan.gap_frames) else {
            self.counters.no_pair += 1;
            return Ok(None);
        };
        self.measure(frame, &pair, plan.search)?;
        self.decide(frame.index, &pair)?;
        self.counters.matched += 1;
        Ok(Some(pair))
    }

    /// The pair of gap `gap_frames` ending at the newest frame (ring slot `head`), if the ring
    /// holds it and it measures something new: a baseline, and with `both_sides` a newer frame
    /// and a wall position past the last one decided.
    fn pair(&self, head: usize, speed: SpeedSample, gap_frames: usize) -> Option<Pair> {
        let both = self.config.sflm.both_sides;
        let pair = self.ring.pair(head, speed.odometer_m, gap_frames, both)?;
        // With `both_sides` a longer gap puts frame A before the last one decided: nothing new
        // to decide (decisions go forwards along the row).
        let forwards = self.decided_m.is_none_or(|d| pair.position_m > d);
        (pair.baseline_m > 0.0 && (!both || pair.newer_m > 0.0) && forwards).then_some(pair)
    }

    /// Matches frame A of `pair` against B over `search`, follows the canopy's band with
    /// `--canopy auto`, and maps the canopy (with the green mask on A's colours, and with
    /// `both_sides` against the newest frame too).
    fn measure(&mut self, frame: &FrameRef<'_>, pair: &Pair, search: SearchRange) -> Result<(), LoopError> {
        let core = |source| LoopError::Core {
            frame: Some(frame.index),
            source,
        };
        let (h, focal_px) = (self.config.intrinsics.height_px, self.config.intrinsics.focal_px);
        let both = self.config.sflm.both_sides;
        let a = self.ring.view(pair.a, h).map_err(core)?;
        let b = self.ring.view(pair.b, h).map_err(core)?;
        let newest = self.ring.view(pair.newest, h).map_err(core)?;
        let shifts = self.estimator.match_pair(&a, &b, search).map_err(core)?;
        if self.config.auto_canopy.is_some()
            && let Some(t) = &mut self.tracker
            && let Some(band) = t.update(shifts, focal_px, pair.baseline_m)
        {
            self.band = band;
            self.planner = self.config.sflm.planner(focal_px, band, self.room_px);
        }
        let rgb = if both {
            &self.ring.slot(pair.a).rgb[..]
        } else {
            frame.rgb
        };
        let other = both.then_some((&newest, pair.newer_m));
        self.estimator
            .classify(&a, &b, focal_px, pair.baseline_m, self.band, Some(rgb), other)
            .map_err(core)?;
        Ok(())
    }

    /// Each zone's leaf fraction in the canopy map (over the slice with
    /// [`ControllerConfig::slice`]), the decider's plan at frame A's wall position, its duties
    /// in proportional mode, and the plan onto the delay line.
    fn decide(&mut self, k: u64, pair: &Pair) -> Result<(), LoopError> {
        let control = |source| LoopError::Control { frame: Some(k), source };
        let position_m = pair.position_m;
        let canopy = self.estimator.canopy();
        let cols = self.config.slice.then(|| {
            let k = &self.config.intrinsics;
            slice_columns(
                canopy.geometry(),
                self.band,
                k.cx_px,
                self.decided_m,
                position_m,
                k.focal_px,
            )
        });
        self.plan.clear();
        match cols {
            Some(cols) => {
                // Each cell column of the slice decides the wall it looks at, in the order the
                // nozzles reach it: a stretch of a few centimetres, as the oracle's columns.
                let k = &self.config.intrinsics;
                let columns = column_positions(
                    canopy.geometry(),
                    cols.clone(),
                    self.band,
                    k,
                    self.config.direction,
                    position_m,
                );
                for (col, x) in columns {
                    // Positions go forwards: a slice may overlap the last one by a column.
                    let x = self.column_m.map_or(x, |last| x.max(last));
                    self.column_m = Some(x);
                    self.config
                        .zones
                        .leaf_fractions_in(canopy, col..col + 1, &mut self.fractions)
                        .map_err(control)?;
                    plan_at(
                        &mut self.decider,
                        self.config.proportional,
                        &self.fractions,
                        &mut self.duty,
                        &mut self.plan,
                        x,
                    )
                    .map_err(control)?;
                }
                // What the step shows: the slice's fractions.
                self.config
                    .zones
                    .leaf_fractions_in(canopy, cols, &mut self.fractions)
                    .map_err(control)?;
            }
            None => {
                self.config
                    .zones
                    .leaf_fractions(canopy, &mut self.fractions)
                    .map_err(control)?;
                plan_at(
                    &mut self.decider,
                    self.config.proportional,
                    &self.fractions,
                    &mut self.duty,
                    &mut self.plan,
                    position_m,
                )
                .map_err(control)?;
            }
        }
        self.decided_m = Some(position_m);
        for t in &self.plan {
            self.valves.plan(*t).map_err(control)?;
        }
        Ok(())
    }

    /// The step of a processed frame, at the valves' time `t_s` and `speed` (the frame's own,
    /// unless it came after the ticks had passed its time), with its pair when it matched one.
    fn frame_step<'s>(
        &'s mut self,
        frame: &FrameRef<'s>,
        t_s: f64,
        speed: SpeedSample,
        matched: Option<Pair>,
    ) -> Step<'s> {
        let mut step = self.step(StepKind::Frame, frame.index, t_s, speed, false, matched.map(|p| p.a));
        step.gap_frames = matched.map(|p| p.gap_frames);
        step.baseline_m = matched.map(|p| p.baseline_m);
        step.frame = Some(*frame);
        if step.decided_m.is_some() && step.decided_frame.is_none() {
            // The newest frame was decided (its colours are not kept in the ring).
            step.decided_frame = Some(*frame);
        }
        step
    }

    /// The source has delivered no frame for `waited_s` ([`Stalled`](crate::Stalled)): engages the frame
    /// fail-safe at once (counted once per stall), without moving the valves' clock, until the
    /// next frame.
    pub fn stall(&mut self, waited_s: f64) -> Step<'_> {
        self.drain_attached(self.valves.actuated_s().unwrap_or(0.0));
        let engage = !self.valves.frame_fail_safe();
        if engage {
            self.valves.engage(self.config.fail_safe);
            self.counters.fail_safes += 1;
            self.counters.stalls += 1;
            self.valves.apply_now(self.config.fail_safe);
        }
        self.reason.clear();
        let _ = std::fmt::Write::write_fmt(
            &mut self.reason,
            format_args!("no frame for {waited_s:.2} s (the camera or the stream stalled)"),
        );
        let index = self.last_seen.unwrap_or(0);
        let t_s = self.valves.actuated_s().unwrap_or(0.0);
        let sample = self.valves.actuated();
        self.step(StepKind::Stalled, index, t_s, sample, engage, None)
    }

    /// A valve tick between frames at `t_s` (after the last step, before the next frame):
    /// advances the delay line to the odometer `speed` gives and returns the valves' states.
    pub fn tick(&mut self, t_s: f64, speed: SpeedSample) -> Result<Step<'_>, LoopError> {
        self.drain_attached(t_s);
        let index = self.last_seen.unwrap_or(0);
        let control = |source| LoopError::Control {
            frame: Some(index),
            source,
        };
        check_range("speed_mps", speed.speed_mps, 0.0, 100.0).map_err(|e| control(e.into()))?;
        if let Some(previous_s) = self.valves.actuated_s()
            && (t_s.is_nan() || t_s <= previous_s)
        {
            return Err(LoopError::Time {
                frame: index,
                t_s,
                previous_s,
            });
        }
        self.counters.ticks += 1;
        self.valves.actuate(t_s, speed).map_err(control)?;
        Ok(self.step(StepKind::Tick, index, t_s, speed, false, None))
    }

    /// A frame the source could not deliver: counts it, engages the fail-safe after more than
    /// [`ControllerConfig::max_bad_frames`] in a row, and advances the valves to `t_s` when the
    /// source gave the frame's time (else they stay as they are).
    pub fn skip(&mut self, bad: &BadFrame, speed: Option<SpeedSample>) -> Result<Step<'_>, LoopError> {
        self.drain_attached(bad.t_s.or(self.valves.actuated_s()).unwrap_or(0.0));
        self.counters.bad_frames += 1;
        self.last_seen = Some(bad.index);
        self.bad_in_a_row = self.bad_in_a_row.saturating_add(1);
        let engage = !self.valves.frame_fail_safe() && self.bad_in_a_row > self.config.max_bad_frames;
        if engage {
            self.valves.engage(self.config.fail_safe);
            self.counters.fail_safes += 1;
        }
        self.reason.clear();
        self.reason.push_str(&bad.reason);
        let t_s = match (bad.t_s, speed, self.valves.actuated_s()) {
            (Some(t), Some(sample), previous) if previous.is_none_or(|p| t > p) => {
                let control = |source| LoopError::Control {
                    frame: Some(bad.index),
                    source,
                };
                check_range("speed_mps", sample.speed_mps, 0.0, 100.0).map_err(|e| control(e.into()))?;
                self.valves.actuate(t, sample).map_err(control)?;
                t
            }
            (t, _, previous) => {
                if engage {
                    // Apply the fail-safe now, without moving the valves' clock.
                    self.valves.apply_now(self.config.fail_safe);
                }
                previous.or(t).unwrap_or(0.0)
            }
        };
        let sample = speed.unwrap_or(self.valves.actuated());
        Ok(self.step(StepKind::Skipped, bad.index, t_s, sample, engage, None))
    }

    /// No usable speed at `t_s` (the speed source returned [`NoSpeed`](crate::NoSpeed)): engages the no-speed
    /// fail-safe ([`ControllerConfig::no_speed`]) until a speed is usable again; the frame, if
    /// any, is not processed. The statistics count the time now, and the distance travelled
    /// meanwhile, with these states, when a speed is back.
    pub fn no_speed(&mut self, t_s: f64, index: u64, reason: &str) -> Step<'_> {
        self.drain_attached(t_s);
        self.counters.no_speed += 1;
        let (t_s, engaged) = self.valves.no_speed(t_s, self.config.no_speed);
        if engaged {
            self.counters.fail_safes += 1;
        }
        self.last_seen = Some(index);
        self.reason.clear();
        self.reason.push_str(reason);
        let sample = SpeedSample {
            speed_mps: 0.0,
            odometer_m: self.valves.actuated().odometer_m,
        };
        self.step(StepKind::NoSpeed, index, t_s, sample, engaged, None)
    }

    /// A step, with the frame decided at it in ring slot `decided`; `changed` also takes the
    /// fail-safe changes pending since the last step.
    fn step(
        &mut self,
        kind: StepKind,
        index: u64,
        t_s: f64,
        speed: SpeedSample,
        changed: bool,
        decided: Option<usize>,
    ) -> Step<'_> {
        let changed = changed | self.valves.take_changed();
        let overrides_changed = self.valves.take_overrides_changed();
        let (w, h) = (self.config.intrinsics.width_px, self.config.intrinsics.height_px);
        let decided = decided.map(|i| self.ring.slot(i));
        let reason =
            matches!(kind, StepKind::Skipped | StepKind::NoSpeed | StepKind::Stalled).then_some(self.reason.as_str());
        Step {
            kind,
            index,
            t_s,
            odometer_m: speed.odometer_m,
            speed_mps: speed.speed_mps,
            gap_frames: None,
            baseline_m: None,
            leaf_fractions: &self.fractions,
            states: self.valves.states(),
            reason,
            fail_safe: self.valves.in_force(),
            fail_safe_changed: changed,
            overrides: self.valves.override_state(overrides_changed),
            frame: None,
            decided_frame: decided.filter(|s| !s.rgb.is_empty()).map(|s| FrameRef {
                index: s.index,
                t_s: s.t_s,
                rgb: &s.rgb,
                width_px: w,
                height_px: h,
            }),
            decided_m: decided.map(|s| s.odometer_m),
            plan: if decided.is_some() { &self.plan } else { &[] },
            shifts: self.estimator.shifts(),
            canopy: self.estimator.canopy(),
            canopy_band: self.band,
            commands: &self.command_notes,
        }
    }
}

/// The search planner's own parameters in range (at a speed and frame interval it plans for:
/// a band the overlap cannot hold there is not a parameter out of range). [`Controller::new`]
/// and a canopy band command check the planner this way.
fn check_planner(planner: &SearchPlanner) -> Result<(), sflm_core::Error> {
    match planner.plan(1.0, 0.1) {
        Ok(_) | Err(sflm_core::Error::InsufficientOverlap { .. }) => Ok(()),
        Err(e) => Err(e),
    }
}

/// Warms every buffer of `estimator` up with the widest search, so that no frame allocates:
/// one match of two blank frames (whose map is all clear: every shift ties at the smallest, 0).
fn warm_up(estimator: &mut CanopyEstimator, config: &ControllerConfig, room_px: usize) -> Result<(), sflm_core::Error> {
    let (w, h) = (config.intrinsics.width_px, config.intrinsics.height_px);
    let blank = vec![0; w * h];
    let view = LumaView::new(&blank, w, h)?;
    estimator.match_pair(&view, &view, SearchRange::new(0, room_px.max(1))?)?;
    let rgb = config.sflm.green.map(|_| vec![0; 3 * w * h]);
    let other = config.sflm.both_sides.then_some((&view, 1.0));
    estimator.classify(&view, &view, 1.0, 1.0, config.canopy, rgb.as_deref(), other)?;
    Ok(())
}
