//! The command channel: what an operator (a cab switch, a phone page) tells the running
//! controller — the master switch, a nozzle's forcing, the threshold, the canopy band, a mark —
//! range-checked, applied at the next valve tick, and described for the events log and the
//! report. This file holds the commands, their outcomes and the queue; `apply.rs` applies them
//! to the [`Controller`].
//!
//! **Applying.** [`Controller::apply`] checks a [`Command`] with the checks the configuration
//! itself goes through ([`DecisionConfig::validate`], [`CanopyThreshold::new`] and the search
//! planner's ranges as [`Controller::new`] checks them, the nozzle count), changes nothing when
//! it refuses ([`CommandError`], naming the parameter and the valid range), and otherwise
//! returns an [`Applied`] whose [`Display`](fmt::Display) is the line to log: the time, the
//! odometer, the command and the setting it replaced. The master switch and the nozzles'
//! forcing take effect at the next actuation of the valves (a valve tick or a frame), over the
//! delay line's states and under the fail-safes and the minimum-speed rule (the rule is in
//! `overrides.rs`: an override may always close, and never opens against a safety rule; in
//! particular master all-on does not spray below the minimum speed). A new threshold applies
//! from the next matched frame; the plan already made stands. A fixed canopy band replaces the
//! tracked one at once and stops the tracking; `auto` starts it again, from a fresh warm-up.
//!
//! **From another thread.** [`command_queue`] gives a [`CommandSender`] (cloneable, for any
//! thread) and the [`CommandQueue`] the loop owns. Sending never blocks: a full queue refuses
//! the command ([`CommandError::QueueFull`]). The loop calls [`Controller::drain_commands`]
//! before each valve tick (and each frame): it applies at most the queue's capacity of
//! commands, so a flood of commands cannot hold up a tick, and hands each outcome to the caller
//! for the events log.
//!
//! [`Controller`]: crate::Controller
//! [`Controller::apply`]: crate::Controller::apply
//! [`Controller::new`]: crate::Controller::new
//! [`Controller::drain_commands`]: crate::Controller::drain_commands
//! [`DecisionConfig::validate`]: crate::DecisionConfig::validate
//! [`CanopyThreshold::new`]: sflm_core::CanopyThreshold::new

use std::fmt;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};

use thiserror::Error;

use super::overrides::{Master, NozzleMode};
use crate::error::Error;

/// Longest mark, characters.
pub const MAX_MARK_CHARS: usize = 200;
/// Largest capacity of a [`command_queue`].
pub const MAX_QUEUE: usize = 4096;
/// Commands the controller keeps for the report
/// ([`Controller::commands`](crate::Controller::commands)); later ones are counted
/// ([`Controller::commands_unlogged`](crate::Controller::commands_unlogged)) and still applied.
pub const MAX_LOGGED: usize = 10_000;

/// What an operator tells the running controller.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Command {
    /// The master switch: off, auto, all-on.
    Master(Master),
    /// One nozzle's forcing.
    Nozzle {
        /// The nozzle, 1 the lowest.
        nozzle: usize,
        /// Force on, force off, or back to auto.
        mode: NozzleMode,
    },
    /// The decision threshold, percent of the zone's leaf area
    /// ([`DecisionConfig::on_pct`](crate::DecisionConfig::on_pct)).
    Threshold {
        /// A closed nozzle opens above this, `0 ..= 100`.
        on_pct: f64,
        /// An open nozzle closes below this, `0 ..= on_pct`; `None` keeps the hysteresis in
        /// force (`on_pct − off_pct` now), down to 0.
        off_pct: Option<f64>,
    },
    /// A fixed canopy band, metres from the camera (`0 < near_m < far_m`, and within the
    /// search planner's `0.001 ..= 1e6`); stops the band's tracking.
    CanopyBand {
        /// Nearest distance that is still canopy.
        near_m: f64,
        /// Farthest distance that is still canopy.
        far_m: f64,
    },
    /// The canopy band tracked from the shifts ([`CanopyTracker`](crate::CanopyTracker)), starting from the band in
    /// force until the tracker is confident; with the configuration's tracker settings, or
    /// the defaults when the run started with a fixed band.
    CanopyAuto,
    /// A note in the events log at this time and odometer (one line, at most
    /// [`MAX_MARK_CHARS`] characters).
    Mark(String),
}

impl Command {
    /// What the command sets: `master`, `nozzle`, `threshold`, `canopy band`, `mark`.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Master(_) => "master",
            Command::Nozzle { .. } => "nozzle",
            Command::Threshold { .. } => "threshold",
            Command::CanopyBand { .. } | Command::CanopyAuto => "canopy band",
            Command::Mark(_) => "mark",
        }
    }

    /// The value it sets, as the log writes it.
    pub(super) fn value(&self) -> Value<'_> {
        Value(self)
    }
}

/// The value part of a command: `off`, `force-on`, `20 % (closes below 15 %)`, `0.8–1.6 m`.
pub(super) struct Value<'a>(&'a Command);

impl fmt::Display for Value<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Command::Master(m) => f.write_str(m.as_str()),
            Command::Nozzle { mode, .. } => f.write_str(mode.as_str()),
            Command::Threshold { on_pct, off_pct } => {
                write!(f, "{} %", Short(*on_pct))?;
                match off_pct {
                    Some(off) => write!(f, " (closes below {} %)", Short(*off)),
                    None => f.write_str(" (hysteresis kept)"),
                }
            }
            Command::CanopyBand { near_m, far_m } => write!(f, "{}–{} m", Short(*near_m), Short(*far_m)),
            Command::CanopyAuto => f.write_str("auto"),
            Command::Mark(text) => write!(f, "{text:?}"),
        }
    }
}

/// A setting's number as the log writes it: to 3 decimals (a millimetre, a thousandth of a
/// percent), without trailing zeros (`1`, `1.9`, `1.156`); a band found from the shifts does
/// not print its seventeen digits.
struct Short(f64);

impl fmt::Display for Short {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.0.is_finite() {
            return write!(f, "{}", self.0);
        }
        let text = format!("{:.3}", self.0);
        let text = text.trim_end_matches('0').trim_end_matches('.');
        f.write_str(if text == "-0" { "0" } else { text })
    }
}

impl fmt::Display for Command {
    /// `master all-on`, `nozzle 3 force-off`, `threshold 20 % (closes below 15 %)`,
    /// `canopy band 0.8–1.6 m`, `canopy band auto`, `mark "row 12"`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Command::Nozzle { nozzle, .. } => write!(f, "nozzle {nozzle} {}", self.value()),
            _ => write!(f, "{} {}", self.name(), self.value()),
        }
    }
}

impl std::str::FromStr for Command {
    type Err = CommandError;

    /// The command's text form, words separated by blanks: `master off|auto|all-on`,
    /// `nozzle N on|off|auto`, `threshold ON [OFF]`, `canopy NEAR FAR`, `canopy auto`,
    /// `mark TEXT…`. Only the form is checked here; the ranges when it is applied.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |expected: &'static str| CommandError::Parse {
            input: s.chars().take(MAX_MARK_CHARS).collect(),
            expected,
        };
        let number = |w: &str, expected| w.parse::<f64>().map_err(|_| bad(expected));
        let text = s.trim();
        let (word, rest) = text.split_once(char::is_whitespace).unwrap_or((text, ""));
        let rest = rest.trim_start();
        let args: Vec<&str> = rest.split_whitespace().collect();
        match (word, args.as_slice()) {
            ("master", [m]) => Ok(Command::Master(match *m {
                "off" => Master::Off,
                "auto" => Master::Auto,
                "all-on" => Master::AllOn,
                _ => return Err(bad("master off, auto or all-on")),
            })),
            ("nozzle", [n, m]) => Ok(Command::Nozzle {
                nozzle: n.parse().map_err(|_| bad("nozzle N on, off or auto (N from 1)"))?,
                mode: match *m {
                    "on" => NozzleMode::ForceOn,
                    "off" => NozzleMode::ForceOff,
                    "auto" => NozzleMode::Auto,
                    _ => return Err(bad("nozzle N on, off or auto (N from 1)")),
                },
            }),
            ("threshold", [on]) => Ok(Command::Threshold {
                on_pct: number(on, "threshold ON_PCT [OFF_PCT]")?,
                off_pct: None,
            }),
            ("threshold", [on, off]) => Ok(Command::Threshold {
                on_pct: number(on, "threshold ON_PCT [OFF_PCT]")?,
                off_pct: Some(number(off, "threshold ON_PCT [OFF_PCT]")?),
            }),
            ("canopy", ["auto"]) => Ok(Command::CanopyAuto),
            ("canopy", [near, far]) => Ok(Command::CanopyBand {
                near_m: number(near, "canopy NEAR_M FAR_M, or canopy auto")?,
                far_m: number(far, "canopy NEAR_M FAR_M, or canopy auto")?,
            }),
            ("mark", _) if !rest.is_empty() => Ok(Command::Mark(rest.to_string())),
            ("master", _) => Err(bad("master off, auto or all-on")),
            ("nozzle", _) => Err(bad("nozzle N on, off or auto (N from 1)")),
            ("threshold", _) => Err(bad("threshold ON_PCT [OFF_PCT]")),
            ("canopy", _) => Err(bad("canopy NEAR_M FAR_M, or canopy auto")),
            ("mark", _) => Err(bad("mark TEXT")),
            _ => Err(bad("master, nozzle, threshold, canopy or mark")),
        }
    }
}

/// A command applied, for the events log and the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// The stream time it was applied at, seconds (the valve tick's).
    pub t_s: f64,
    /// The odometer then, metres (the last the valves were advanced to).
    pub odometer_m: f64,
    /// The command as applied (a threshold with its closing level resolved).
    pub command: Command,
    /// The setting it replaced (`None` for a mark).
    pub was: Option<Command>,
}

impl fmt::Display for Applied {
    /// `12.345 s, 24.69 m: master all-on (was auto)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.3} s, {:.2} m: {}", self.t_s, self.odometer_m, self.command)?;
        match &self.was {
            Some(was) => write!(f, " (was {})", was.value()),
            None => Ok(()),
        }
    }
}

/// Why a command was refused; the controller is then as it was.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CommandError {
    /// A value outside its range, or a nozzle that does not exist.
    #[error("{command} refused: {reason}")]
    Refused {
        /// What the command sets ([`Command::name`]).
        command: &'static str,
        /// The check that refused it, naming the parameter and the valid range.
        reason: Error,
    },
    /// The matcher's search refused the canopy band.
    #[error("{command} refused: {reason}")]
    Core {
        /// What the command sets.
        command: &'static str,
        /// The core's refusal.
        reason: sflm_core::Error,
    },
    /// A mark longer than [`MAX_MARK_CHARS`].
    #[error("mark refused: {chars} characters, expected at most {max}")]
    MarkTooLong {
        /// Its length, characters.
        chars: usize,
        /// The longest accepted.
        max: usize,
    },
    /// A mark with a control character (a line break, a tab…): a mark is one line of a log.
    #[error("mark refused: control character {found:?} at character {at} (a mark is one line of text)")]
    MarkControl {
        /// The character.
        found: char,
        /// Its position, from 0.
        at: usize,
    },
    /// An empty (or blank) mark.
    #[error("mark refused: it is empty")]
    MarkEmpty,
    /// The text form of a command could not be read.
    #[error("invalid command {input:?} (expected {expected})")]
    Parse {
        /// The text (its first [`MAX_MARK_CHARS`] characters).
        input: String,
        /// What was expected.
        expected: &'static str,
    },
    /// The queue holds as many commands as it can: this one is refused, not waited for.
    #[error("command refused: the queue already holds {capacity} commands not yet applied")]
    QueueFull {
        /// The queue's capacity.
        capacity: usize,
    },
    /// The controller's side of the queue is gone (the run ended).
    #[error("command refused: the controller has stopped")]
    QueueClosed,
    /// A queue capacity out of range.
    #[error("invalid command queue capacity {capacity} (expected 1 ..= {max})")]
    Capacity {
        /// The capacity asked for.
        capacity: usize,
        /// The largest.
        max: usize,
    },
}

impl CommandError {
    /// A refusal of `command` by the controller's check `reason`.
    pub(super) fn refused(command: &'static str) -> impl Fn(Error) -> Self {
        move |reason| CommandError::Refused { command, reason }
    }

    /// A refusal of `command` by the core's check `reason` (a range, when it is one).
    pub(super) fn core(command: &'static str) -> impl Fn(sflm_core::Error) -> Self {
        move |reason| match reason {
            sflm_core::Error::Parameter(range) => CommandError::Refused {
                command,
                reason: range.into(),
            },
            reason => CommandError::Core { command, reason },
        }
    }
}

/// A bounded queue of commands for the loop: the sender for other threads, the queue the
/// loop drains ([`Controller::drain_commands`](crate::Controller::drain_commands)); `capacity` in `1 ..= MAX_QUEUE`.
pub fn command_queue(capacity: usize) -> Result<(CommandSender, CommandQueue), CommandError> {
    if !(1..=MAX_QUEUE).contains(&capacity) {
        return Err(CommandError::Capacity {
            capacity,
            max: MAX_QUEUE,
        });
    }
    let (tx, rx) = mpsc::sync_channel(capacity);
    Ok((CommandSender { tx, capacity }, CommandQueue { rx, capacity }))
}

/// The sending side of a [`command_queue`]: cloneable, usable from any thread, never blocks.
#[derive(Debug, Clone)]
pub struct CommandSender {
    tx: SyncSender<Command>,
    capacity: usize,
}

impl CommandSender {
    /// Queues `command` for the next tick, or refuses it at once when the queue is full or the
    /// controller has stopped. Its ranges are checked when it is applied.
    pub fn send(&self, command: Command) -> Result<(), CommandError> {
        self.tx.try_send(command).map_err(|e| match e {
            TrySendError::Full(_) => CommandError::QueueFull {
                capacity: self.capacity,
            },
            TrySendError::Disconnected(_) => CommandError::QueueClosed,
        })
    }
}

/// The loop's side of a [`command_queue`].
#[derive(Debug)]
pub struct CommandQueue {
    rx: Receiver<Command>,
    capacity: usize,
}

impl CommandQueue {
    /// The most commands it holds, and the most one
    /// [`Controller::drain_commands`](crate::Controller::drain_commands) applies.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The oldest command waiting, if any (never waits).
    pub fn try_next(&self) -> Option<Command> {
        self.rx.try_recv().ok()
    }
}

/// A mark is one line of at most [`MAX_MARK_CHARS`] characters, not blank.
pub(super) fn check_mark(text: &str) -> Result<(), CommandError> {
    let chars = text.chars().count();
    if chars > MAX_MARK_CHARS {
        return Err(CommandError::MarkTooLong {
            chars,
            max: MAX_MARK_CHARS,
        });
    }
    if let Some((at, found)) = text.chars().enumerate().find(|(_, c)| c.is_control()) {
        return Err(CommandError::MarkControl { found, at });
    }
    if text.trim().is_empty() {
        return Err(CommandError::MarkEmpty);
    }
    Ok(())
}
