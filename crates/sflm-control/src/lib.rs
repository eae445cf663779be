//! The sprayer controller's logic, without I/O: which rows each nozzle sprays, when it should
//! spray, and when to tell its valve so that the spray lands where the camera saw the leaves.
//!
//! A camera looks sideways at the vine row ahead of a vertical boom of nozzles (paper §4.1).
//! For each frame, [`sflm_core`] gives a [`sflm_core::CanopyMap`]; this crate turns it into the
//! leaf fraction of each nozzle's zone, decides open or closed along the wall, and delays the
//! decision by the distance travelled from the camera to the nozzles. Every length is in metres
//! of travel, never in seconds, so starts, stops and accelerations do not misalign the spray
//! (§4.3). Nothing here reads a device or a file, or allocates per frame once warmed up.
//!
//! # Brief overview
//!
//! * [`Zones`] — the image rows of each nozzle, from the camera [`Mount`] and a [`ZoneLayout`]
//!   (pinhole model) or given as [`RowSpan`]s; [`Zones::leaf_fractions`] reads a canopy map.
//!   Nozzle 1 is the lowest.
//! * [`Decider`] — threshold with hysteresis, margins and minimum lengths ([`DecisionConfig`]),
//!   producing [`Transition`]s of a plan along the wall; [`Proportional`] maps a leaf fraction
//!   to a duty for PWM valves.
//! * [`DelayLine`] — the plan indexed by odometer, commanding each valve when its nozzle reaches
//!   the planned wall position, early by its latency at the current speed ([`DelayConfig`]).
//! * [`Error`] — every refusal names the parameter, the value and the valid range.
//! * [`Controller`] — the loop ([`ControllerConfig`]): pairs frames from a [`FrameSource`] at the
//!   speed of a [`SpeedSource`] ([`ConstantSpeed`], [`TrajectorySpeed`]), matches, maps the
//!   canopy, decides and delays; closes every nozzle below a minimum speed; [`LoopError`] says
//!   why it stopped.
//! * [`Command`] — the operator's commands to the running loop (master off / auto / all-on,
//!   forced nozzles, threshold, canopy band, a mark), checked and applied by
//!   [`Controller::apply`] at the next valve tick, from any thread through a bounded
//!   [`command_queue`] ([`CommandSender`], [`CommandQueue`]). Below them, a tractor's spray
//!   switch ([`work_switch_queue`], [`Controller::attach_work_switch`]): while it is off, not
//!   heard from yet or lost ([`WorkState::Off`]), every nozzle is closed, whatever they say.
//! * [`SprayStats`] — open time and distance per nozzle, savings against continuous spraying.
//! * [`SpeedFusion`] — one speed and odometer from encoders, GPS, the optical estimate and a
//!   constant ([`SensorConfig`], [`FusionConfig`]): gating against a reference filter, slip,
//!   staleness, an encoder scale learnt from GPS, and a log of [`FusionEvent`]s.
//! * [`optical_speed`] — the speed from a shift map, its canopy map and the band's distance.
//! * [`device`] — what the tractor's devices exchange with the loop: [`SensorMessage`]s of
//!   [`SpeedReading`]s on a shared [`Clock`], [`NozzleSink`]s for valves, [`NoSpeed`].
//! * [`CanopyTracker`] — `--canopy auto`: the canopy's distance band from the distribution of
//!   one frame's shifts (the nearest strong mode), followed slowly along the row
//!   ([`AutoCanopyConfig`]).
//!
//! # Example
//!
//! ```
//! use sflm_control::{DecisionConfig, Decider, DelayConfig, DelayLine};
//!
//! // One nozzle, nozzles 1.5 m behind the camera, 50 ms valves.
//! let mut decider = Decider::new(DecisionConfig::default(), 1)?;
//! let delay = DelayConfig { offset_m: 1.5, open_latency_s: 0.05, close_latency_s: 0.05 };
//! let mut line = DelayLine::new(delay, 1)?;
//! let mut plan = Vec::new();
//! // At 2 m/s and 20 fps the camera sees a leafy stretch of wall from 1.0 m to 2.0 m.
//! let mut opened_at_m = None;
//! for frame in 0..100 {
//!     let odometer_m = frame as f64 * 0.1;
//!     let leaves = if (1.0..2.0).contains(&odometer_m) { 0.6 } else { 0.0 };
//!     plan.clear();
//!     decider.update(odometer_m, &[leaves], &mut plan)?;
//!     for t in &plan {
//!         line.plan(*t)?;
//!     }
//!     let commands = line.advance(odometer_m, 2.0)?;
//!     if commands[0] > 0.0 && opened_at_m.is_none() {
//!         opened_at_m = Some(odometer_m - 1.5);
//!     }
//! }
//! // Commanded at the first frame past 0.95 m of wall minus the 10 cm of latency.
//! assert_eq!(opened_at_m.map(|x| (x * 10.0).round() / 10.0), Some(0.9));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod auto_canopy;
pub mod controller;
pub mod decision;
pub mod delay;
pub mod device;
mod error;
pub mod fusion;
pub mod optical;
pub mod outputs;
pub mod prefetch;
pub mod source;
pub mod stats;
#[doc(hidden)]
pub mod test_support;
pub mod zones;

pub use auto_canopy::{AutoCanopyConfig, CanopyMeasurement, CanopyTracker};
pub use controller::{
    Applied, Command, CommandError, CommandQueue, CommandSender, Controller, ControllerConfig, FailSafe, LivePace,
    LoopCounters, LoopError, Master, NozzleMode, OverrideState, SWITCH_QUEUE, Step, StepKind, SwitchChange,
    SwitchQueue, SwitchReading, SwitchSender, WorkState, command_queue, work_switch_queue,
};
pub use decision::{Decider, DecisionConfig, Proportional, Transition};
pub use delay::{DelayConfig, DelayLine};
pub use device::{Clock, GeoFix, NoSpeed, NozzleSink, OutputRole, SensorEvent, SensorMessage, SpeedReading};
pub use error::Error;
pub use fusion::{
    ActiveSource, FusionConfig, FusionEvent, FusionEventKind, SCALE_PRIOR, SensorConfig, SensorCounters, SensorKind,
    SensorStatus, SpeedFusion,
};
pub use optical::{OpticalSpeed, optical_speed};
pub use outputs::{OutputBank, OutputEvent, OutputReport};
pub use prefetch::{Prefetch, Waited};
pub use source::{
    BadFrame, ConstantSpeed, FrameRef, FrameSource, SourceError, SpeedSample, SpeedSource, Stalled, TrajectoryPoint,
    TrajectorySpeed,
};
pub use stats::{NozzleStats, SprayStats};
pub use zones::{DEFAULT_NOZZLES, MAX_NOZZLES, Mount, RowSpan, ZoneLayout, Zones};
