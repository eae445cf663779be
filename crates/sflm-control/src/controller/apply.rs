//! [`Controller::apply`] and [`Controller::drain_commands`]: the operator's commands
//! ([`Command`]) checked with the configuration's own checks and applied to the running loop;
//! see `command.rs` for what each command does and when it takes effect.
//!
//! Kept apart from the pipeline of one frame, which it extends from below (as `run.rs` does):
//! nothing in `mod.rs` uses it.

use sflm_core::CanopyThreshold;

use super::command::{Applied, Command, CommandError, CommandQueue, MAX_LOGGED, check_mark};
use super::overrides::{OverrideState, WorkState};
use super::switch::{SWITCH_QUEUE, SwitchChange, SwitchQueue};
use super::{Controller, check_planner};
use crate::auto_canopy::{AutoCanopyConfig, CanopyTracker};
use crate::decision::DecisionConfig;
use crate::error::Error;

impl Controller {
    /// Checks `command` and applies it at stream time `t_s` (the valve tick about to run):
    /// what it changed, for the events log, or why it was refused, with nothing changed.
    /// Overrides take effect at the next actuation of the valves; see the
    /// [controller's documentation](crate::controller).
    pub fn apply(&mut self, command: Command, t_s: f64) -> Result<Applied, CommandError> {
        match self.apply_checked(command, t_s) {
            Ok(applied) => {
                self.counters.commands += 1;
                match self.commands.len() < MAX_LOGGED {
                    true => self.commands.push(applied.clone()),
                    false => self.commands_unlogged += 1,
                }
                Ok(applied)
            }
            Err(e) => {
                self.counters.refused_commands += 1;
                Err(e)
            }
        }
    }

    /// Applies the commands waiting in `queue` at `t_s`, at most its capacity (those sent
    /// meanwhile wait for the next call), calling `outcome` with each one's result in the
    /// order sent; returns how many were taken. Call it before each valve tick and frame.
    pub fn drain_commands(
        &mut self,
        queue: &CommandQueue,
        t_s: f64,
        outcome: &mut dyn FnMut(Result<Applied, CommandError>),
    ) -> usize {
        let mut taken = 0;
        while taken < queue.capacity()
            && let Some(command) = queue.try_next()
        {
            taken += 1;
            outcome(self.apply(command, t_s));
        }
        taken
    }

    /// Takes the commands of `queue` at every step from now on (tick, frame, skipped frame,
    /// no speed, stall), before the step's valve states are decided: a command sent between two
    /// steps reaches the valves at the next one, on the valve clock. What each did is in
    /// [`Step::commands`](crate::Step::commands) of that step.
    pub fn attach_commands(&mut self, queue: CommandQueue) {
        self.attached = Some(queue);
    }

    /// Takes the work switch's readings (`switch` of [`work_switch_queue`](crate::work_switch_queue))
    /// at every step from now on, before the step's valve states are decided, as the closing
    /// layer of the overrides: while it is off every nozzle is closed, whatever the master
    /// switch and the nozzles' forcing say. Every nozzle is closed from now until the switch
    /// first says on (fail closed: see `switch.rs`). Each change is in
    /// [`Step::commands`](crate::Step::commands) of the step that applied it and in
    /// [`Controller::work_switch_changes`].
    pub fn attach_work_switch(&mut self, switch: SwitchQueue) {
        self.valves.set_work(WorkState::Off);
        self.switch = Some(switch);
    }

    /// The work switch's changes applied so far, in order (the first [`MAX_LOGGED`]).
    pub fn work_switch_changes(&self) -> &[SwitchChange] {
        &self.switch_changes
    }

    /// The work switch's changes applied beyond the [`MAX_LOGGED`] kept.
    pub fn work_switch_unlogged(&self) -> u64 {
        self.switch_unlogged
    }

    /// The commands of the attached queue and the work switch's readings at time `t_s`, their
    /// outcomes as text for the step.
    pub(super) fn drain_attached(&mut self, t_s: f64) {
        self.command_notes.clear();
        self.drain_switch(t_s);
        let Some(queue) = self.attached.take() else {
            return;
        };
        let mut notes = std::mem::take(&mut self.command_notes);
        self.drain_commands(&queue, t_s, &mut |outcome| {
            notes.push(match outcome {
                Ok(applied) => format!("command {applied}"),
                Err(e) => format!("command refused: {e}"),
            })
        });
        self.command_notes = notes;
        self.attached = Some(queue);
    }

    /// Applies the work switch's readings waiting (at most [`SWITCH_QUEUE`]) at `t_s`.
    fn drain_switch(&mut self, t_s: f64) {
        let Some(mut switch) = self.switch.take() else {
            return;
        };
        for _ in 0..SWITCH_QUEUE {
            let Some(reading) = switch.try_next() else {
                break;
            };
            if let Some(state) = reading.state() {
                self.valves.set_work(state);
            }
            let change = SwitchChange {
                t_s,
                odometer_m: self.valves.actuated().odometer_m,
                name: switch.name().to_string(),
                reading,
            };
            self.command_notes.push(change.to_string());
            match self.switch_changes.len() < MAX_LOGGED {
                true => self.switch_changes.push(change),
                false => self.switch_unlogged += 1,
            }
        }
        self.switch = Some(switch);
    }

    /// The commands applied so far, in order (the first [`MAX_LOGGED`]), for the report.
    pub fn commands(&self) -> &[Applied] {
        &self.commands
    }

    /// Commands applied beyond the [`MAX_LOGGED`] kept.
    pub fn commands_unlogged(&self) -> u64 {
        self.commands_unlogged
    }

    /// The operator's overrides in force ([`OverrideState::changed`] false).
    pub fn overrides(&self) -> OverrideState<'_> {
        self.valves.override_state(false)
    }

    fn apply_checked(&mut self, command: Command, t_s: f64) -> Result<Applied, CommandError> {
        let name = command.name();
        let (command, was) = match command {
            Command::Master(m) => {
                let was = self.valves.set_master(m);
                (command, Some(Command::Master(was)))
            }
            Command::Nozzle { nozzle, mode } => {
                let count = self.valves.nozzle_modes().len();
                let refused = CommandError::refused(name)(Error::Nozzle { nozzle, count });
                let index = nozzle.checked_sub(1).ok_or(refused.clone())?;
                let was = self.valves.set_nozzle(index, mode).ok_or(refused)?;
                (command, Some(Command::Nozzle { nozzle, mode: was }))
            }
            Command::Threshold { on_pct, off_pct } => {
                let d = *self.decider.config();
                let off_pct = off_pct.unwrap_or((on_pct - (d.on_pct - d.off_pct)).max(0.0));
                let new = DecisionConfig { on_pct, off_pct, ..d };
                self.decider.set_config(new).map_err(CommandError::refused(name))?;
                self.config.decision = new;
                let command = Command::Threshold {
                    on_pct,
                    off_pct: Some(off_pct),
                };
                let was = Command::Threshold {
                    on_pct: d.on_pct,
                    off_pct: Some(d.off_pct),
                };
                (command, Some(was))
            }
            Command::CanopyBand { near_m, far_m } => {
                let band = CanopyThreshold::new(near_m, far_m).map_err(CommandError::core(name))?;
                let planner = self
                    .config
                    .sflm
                    .planner(self.config.intrinsics.focal_px, band, self.room_px);
                check_planner(&planner).map_err(CommandError::core(name))?;
                let was = self.band_setting();
                self.band = band;
                self.planner = planner;
                self.config.canopy = band;
                // The tracker is kept, paused, for a later `canopy auto`.
                self.config.auto_canopy = None;
                (command, Some(was))
            }
            Command::CanopyAuto => {
                let was = self.band_setting();
                match &mut self.tracker {
                    Some(t) if self.config.auto_canopy.is_none() => {
                        // What it tracked before the fixed band is stale.
                        t.reset();
                        self.config.auto_canopy = Some(*t.config());
                    }
                    Some(_) => {}
                    None => {
                        let config = AutoCanopyConfig::default();
                        self.tracker = Some(CanopyTracker::new(config).map_err(CommandError::refused(name))?);
                        self.config.auto_canopy = Some(config);
                    }
                }
                (command, Some(was))
            }
            Command::Mark(text) => {
                check_mark(&text)?;
                (Command::Mark(text), None)
            }
        };
        Ok(Applied {
            t_s,
            odometer_m: self.valves.actuated().odometer_m,
            command,
            was,
        })
    }

    /// The canopy band setting in force, as a command would set it.
    fn band_setting(&self) -> Command {
        match self.config.auto_canopy {
            Some(_) => Command::CanopyAuto,
            None => Command::CanopyBand {
                near_m: self.band.near_m,
                far_m: self.band.far_m,
            },
        }
    }
}
