//! What one step of the loop gives out: [`Step`] (borrowed from the controller until the next
//! step), its [`StepKind`], and the [`LoopCounters`] of what became of the frames.

use sflm_core::{CanopyMap, CanopyThreshold, ShiftMap};

use super::failsafe::FailSafe;
use super::overrides::OverrideState;
use crate::decision::Transition;
use crate::source::FrameRef;

/// What a step of the loop was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepKind {
    /// A frame was processed.
    Frame,
    /// A valve tick between frames: the delay line advanced, no frame was read.
    Tick,
    /// The source could not deliver a frame ([`BadFrame`](crate::BadFrame)); it was skipped.
    Skipped,
    /// No usable speed ([`NoSpeed`](crate::NoSpeed)): the frame (or tick) was not processed, the no-speed
    /// fail-safe applies.
    NoSpeed,
    /// No frame came for longer than the source's timeout ([`Stalled`](crate::Stalled)): the frame fail-safe
    /// applies at once, until the next frame.
    Stalled,
}

/// What one step gave, borrowed from the controller until the next step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<'a> {
    /// Frame, tick or skipped frame.
    pub kind: StepKind,
    /// The frame (for a tick, the last frame processed or skipped; 0 before any).
    pub index: u64,
    /// Its time, seconds.
    pub t_s: f64,
    /// Odometer at the frame, metres.
    pub odometer_m: f64,
    /// Speed at the frame, m/s.
    pub speed_mps: f64,
    /// The gap `n` of the pair matched at this frame, `None` when it was not matched.
    pub gap_frames: Option<usize>,
    /// Distance travelled between the two frames of that pair, metres (the baseline of
    /// [`Controller::shifts`](crate::Controller::shifts)), `None` when the frame was not matched.
    pub baseline_m: Option<f64>,
    /// Leaf fraction of each zone at the last matched frame, index 0 for nozzle 1.
    pub leaf_fractions: &'a [f64],
    /// What each nozzle applies from now on (after the delay line, the operator's overrides,
    /// the fail-safe and the minimum-speed rule).
    pub states: &'a [f32],
    /// Why the frame was skipped ([`StepKind::Skipped`]) or no speed was usable
    /// ([`StepKind::NoSpeed`]).
    pub reason: Option<&'a str>,
    /// The fail-safe in force, if engaged.
    pub fail_safe: Option<FailSafe>,
    /// The fail-safe engaged or was released at this step.
    pub fail_safe_changed: bool,
    /// The operator's overrides in force (master switch, forced nozzles: see
    /// [`Controller::apply`](crate::Controller::apply)), whether one was held back at this step,
    /// and whether a command changed them since the last step.
    pub overrides: OverrideState<'a>,
    /// The frame ([`StepKind::Frame`]), for outputs that draw on it.
    pub frame: Option<FrameRef<'a>>,
    /// The frame the decision of this step was made on (the frame [`Step::canopy`] and
    /// [`Step::shifts`] belong to), when it matched a pair: this step's frame, or with
    /// [`SflmProfile::both_sides`](sflm_core::SflmProfile::both_sides) the frame a gap before it.
    pub decided_frame: Option<FrameRef<'a>>,
    /// The odometer of [`Step::decided_frame`], metres: where the camera was when it saw what
    /// was decided.
    pub decided_m: Option<f64>,
    /// What the decider planned at this step, onto the delay line ([`StepKind::Frame`] with a
    /// matched pair; empty at other steps): each transition's nozzle, wall position and value,
    /// in the order planned (a transition replaces what was planned at or after it).
    pub plan: &'a [Transition],
    /// The shift map of the last matched frame (this frame's when `gap_frames` is set).
    pub shifts: &'a ShiftMap,
    /// Its canopy map.
    pub canopy: &'a CanopyMap,
    /// The canopy band in force ([`Controller::canopy_band`](crate::Controller::canopy_band)).
    pub canopy_band: CanopyThreshold,
    /// What the operator's commands taken at this step did (applied, or refused and why), as
    /// the events log writes them ([`Controller::attach_commands`](crate::Controller::attach_commands)).
    pub commands: &'a [String],
}

/// Frames the loop saw and what became of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoopCounters {
    /// Frames processed.
    pub frames: u64,
    /// Frames matched with an older one.
    pub matched: u64,
    /// Frames below the minimum speed.
    pub below_min_speed: u64,
    /// Frames with no older frame to pair with yet.
    pub no_pair: u64,
    /// Frames whose plan the band could not hold (too fast for the overlap).
    pub no_overlap: u64,
    /// Frames the source could not deliver ([`BadFrame`](crate::BadFrame)), skipped.
    pub bad_frames: u64,
    /// Times a fail-safe engaged (frames or speed).
    pub fail_safes: u64,
    /// Steps with no usable speed ([`NoSpeed`](crate::NoSpeed)).
    pub no_speed: u64,
    /// Times the source stalled ([`Stalled`](crate::Stalled): no frame within its timeout), once per stall.
    pub stalls: u64,
    /// Valve ticks between frames.
    pub ticks: u64,
    /// Operator's commands applied ([`Controller::apply`](crate::Controller::apply)).
    pub commands: u64,
    /// Operator's commands refused (out of range, too long).
    pub refused_commands: u64,
}
