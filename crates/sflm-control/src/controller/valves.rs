//! What the valves are told: the delay line's commands, overridden by the operator's overrides
//! (master switch, forced nozzles: [`Overrides`]), the fail-safes and the minimum-speed rule,
//! and the statistics of what they applied.
//!
//! Two fail-safes may be engaged: the frame fail-safe (bad frames in a row, a stalled source),
//! released by the next good frame, and the no-speed fail-safe, released by the next usable
//! speed. Each engagement or release is reported once, at the next step given out.

use super::failsafe::FailSafe;
use super::overrides::{Master, NozzleMode, OverrideState, Overrides, WorkState};
use crate::decision::Transition;
use crate::delay::DelayLine;
use crate::error::Error;
use crate::source::SpeedSample;
use crate::stats::SprayStats;

/// The valves' states, clock and fail-safes.
#[derive(Debug)]
pub(super) struct Valves {
    delay: DelayLine,
    /// What each nozzle applies.
    states: Vec<f32>,
    stats: SprayStats,
    /// Below this speed every nozzle is closed, m/s.
    min_speed_mps: f64,
    /// Time of the last step (frame, tick or skip) the valves were advanced to.
    actuated_s: Option<f64>,
    /// Speed and odometer then.
    actuated: SpeedSample,
    /// The frame fail-safe, while engaged.
    fail_safe: Option<FailSafe>,
    /// The no-speed fail-safe, while engaged.
    speed_fail: Option<FailSafe>,
    /// A fail-safe engaged or was released since the last step given out.
    changed: bool,
    /// The operator's master switch and forced nozzles.
    overrides: Overrides,
    /// Per nozzle, an override decided its state at the last actuation.
    overridden: Vec<bool>,
    /// An opening override was held back (minimum speed, fail-safe) at the last actuation.
    held_back: bool,
    /// The overrides changed since the last step given out.
    overrides_changed: bool,
}

impl Valves {
    /// Every nozzle closed, nothing actuated yet.
    pub(super) fn new(delay: DelayLine, nozzles: usize, min_speed_mps: f64) -> Self {
        Self {
            delay,
            states: vec![0.0; nozzles],
            stats: SprayStats::new(nozzles),
            min_speed_mps,
            actuated_s: None,
            actuated: SpeedSample {
                speed_mps: 0.0,
                odometer_m: 0.0,
            },
            fail_safe: None,
            speed_fail: None,
            changed: false,
            overrides: Overrides::new(nozzles),
            overridden: vec![false; nozzles],
            held_back: false,
            overrides_changed: false,
        }
    }

    /// What each nozzle applies.
    pub(super) fn states(&self) -> &[f32] {
        &self.states
    }

    /// Open time and distance per nozzle so far.
    pub(super) fn stats(&self) -> &SprayStats {
        &self.stats
    }

    /// Transitions the delay line commanded late.
    pub(super) fn late_transitions(&self) -> u64 {
        self.delay.late_transitions()
    }

    /// The time the valves were last advanced to.
    pub(super) fn actuated_s(&self) -> Option<f64> {
        self.actuated_s
    }

    /// Speed and odometer then.
    pub(super) fn actuated(&self) -> SpeedSample {
        self.actuated
    }

    /// The fail-safe in force, the no-speed one first.
    pub(super) fn in_force(&self) -> Option<FailSafe> {
        self.speed_fail.or(self.fail_safe)
    }

    /// True (once) when a fail-safe engaged or was released since the last call.
    pub(super) fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    /// Sets the master switch from the next actuation on; returns the previous one.
    pub(super) fn set_master(&mut self, master: Master) -> Master {
        self.overrides_changed = true;
        std::mem::replace(&mut self.overrides.master, master)
    }

    /// Sets nozzle index `nozzle`'s forcing from the next actuation on; returns the previous
    /// one, or `None` when there is no such nozzle.
    pub(super) fn set_nozzle(&mut self, nozzle: usize, mode: NozzleMode) -> Option<NozzleMode> {
        let slot = self.overrides.nozzles.get_mut(nozzle)?;
        self.overrides_changed = true;
        Some(std::mem::replace(slot, mode))
    }

    /// Sets the work switch's state from the next actuation on; returns the previous one.
    pub(super) fn set_work(&mut self, work: WorkState) -> WorkState {
        self.overrides_changed |= self.overrides.work != work;
        std::mem::replace(&mut self.overrides.work, work)
    }

    /// True (once) when a command changed the overrides since the last call.
    pub(super) fn take_overrides_changed(&mut self) -> bool {
        std::mem::take(&mut self.overrides_changed)
    }

    /// The overrides in force, `changed` as [`Valves::take_overrides_changed`] said.
    pub(super) fn override_state(&self, changed: bool) -> OverrideState<'_> {
        OverrideState {
            master: self.overrides.master,
            nozzles: &self.overrides.nozzles,
            work: self.overrides.work,
            held_back: self.held_back,
            changed,
        }
    }

    /// Each nozzle's forcing.
    pub(super) fn nozzle_modes(&self) -> &[NozzleMode] {
        &self.overrides.nozzles
    }

    /// Plans a transition on the delay line.
    pub(super) fn plan(&mut self, t: Transition) -> Result<(), Error> {
        self.delay.plan(t)
    }

    /// True when the frame fail-safe is engaged.
    pub(super) fn frame_fail_safe(&self) -> bool {
        self.fail_safe.is_some()
    }

    /// Engages the frame fail-safe `action`; the states follow at the next actuation, or at once
    /// with [`Valves::apply_now`].
    pub(super) fn engage(&mut self, action: FailSafe) {
        self.fail_safe = Some(action);
    }

    /// A good frame: releases the frame fail-safe, if engaged.
    pub(super) fn release(&mut self) {
        if self.fail_safe.take().is_some() {
            self.changed = true;
        }
    }

    /// Applies `action` now, without moving the valves' clock (counted from the last time the
    /// valves were advanced to).
    pub(super) fn apply_now(&mut self, action: FailSafe) {
        self.fail_safe_states(action);
        if let Some(p) = self.actuated_s {
            self.stats
                .record_overridden(p, self.actuated.odometer_m, &self.states, &self.overridden);
        }
    }

    /// Sets the states to the fail-safe `action`, closed further by the closing overrides.
    fn fail_safe_states(&mut self, action: FailSafe) {
        action.apply(&mut self.states);
        self.overrides.apply(&mut self.states, false, &mut self.overridden);
        self.held_back = self.overrides.held_back(&self.states);
    }

    /// True at a speed the nozzles may spray at: at least the minimum speed, and forwards.
    pub(super) fn moving(&self, speed_mps: f64) -> bool {
        speed_mps >= self.min_speed_mps && speed_mps > 0.0
    }

    /// Advances the valves to `t_s` and `speed`: the delay line's commands, then the operator's
    /// overrides; the frame fail-safe instead when engaged (closed further by the closing
    /// overrides); every nozzle closed below the minimum speed. Releases the no-speed
    /// fail-safe; records the statistics.
    pub(super) fn actuate(&mut self, t_s: f64, speed: SpeedSample) -> Result<(), Error> {
        let moving = self.moving(speed.speed_mps);
        let commanded = self.delay.advance(speed.odometer_m, speed.speed_mps)?;
        // A usable speed again: the no-speed fail-safe is released.
        if self.speed_fail.take().is_some() {
            self.changed = true;
        }
        match (moving, self.fail_safe) {
            (false, _) => {
                // A standing sprayer does not spray, all-on and forced nozzles included.
                self.states.fill(0.0);
                self.overridden.fill(false);
                self.held_back = self.overrides.held_back(&self.states);
            }
            (true, None) => {
                self.states.copy_from_slice(commanded);
                self.overrides.apply(&mut self.states, true, &mut self.overridden);
                self.held_back = false;
            }
            (true, Some(action)) => self.fail_safe_states(action),
        }
        self.stats
            .record_overridden(t_s, speed.odometer_m, &self.states, &self.overridden);
        self.actuated_s = Some(t_s);
        self.actuated = speed;
        Ok(())
    }

    /// No usable speed at `t_s`: engages the no-speed fail-safe `action` (true when it engaged
    /// now), applies it, and moves the valves' clock to `t_s` (not backwards) without moving
    /// their odometer. Returns the time used.
    pub(super) fn no_speed(&mut self, t_s: f64, action: FailSafe) -> (f64, bool) {
        let engaged = self.speed_fail.is_none();
        if engaged {
            self.speed_fail = Some(action);
        }
        self.fail_safe_states(action);
        let t_s = match self.actuated_s {
            Some(p) if t_s.is_nan() || t_s <= p => p,
            _ => t_s,
        };
        self.stats
            .record_overridden(t_s, self.actuated.odometer_m, &self.states, &self.overridden);
        self.actuated_s = Some(t_s);
        (t_s, engaged)
    }
}
