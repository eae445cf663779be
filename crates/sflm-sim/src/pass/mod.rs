//! The simulated pass as the controller sees it, and the truth its valves are scored against.
//!
//! The simulator implements the hardware traits of `sflm-control` (`ARCHITECTURE.md`): a
//! program that runs the controller on a simulated pass or a recording and reports against the
//! truth needs `sflm-core`, `sflm-control`, `sflm-sim` and `sflm-io`, not the evaluation bench.
//!
//! * `setup.rs` — [`SimPass`]: the one set-up of a simulated pass (scene, trajectory, canopy
//!   band, mount) that `sflm run` and `sflm eval spray` share.
//! * `frames.rs` — [`SimFrames`], the pass as a [`sflm_control::FrameSource`].
//! * `schedule.rs` — [`WallSchedule`] (per nozzle, the state along the wall), [`CommandLog`]
//!   (what the valves were sent, in time) and [`TrueMotion`] (the odometer at any instant):
//!   every command takes effect one valve latency later, at the nozzle's wall position on the
//!   true trajectory ([`CommandLog::applied`]).
//! * `truth.rs` — [`ZoneTruth`], the true leaf fraction of every nozzle zone along the wall,
//!   cut out of a wall map (or, for the depth oracle, the fraction at canopy depth, cut out of
//!   a depth map).
//! * `score.rs` — [`score`] (missed canopy, wasted spray, saving), the [`oracle`], and
//!   [`against_truth`], a schedule scored beside the oracle and the depth oracle over a
//!   [`scored_stretch`].
//! * `error.rs` — [`TruthError`].
//!
//! # Example
//!
//! ```
//! use sflm_sim::pass::{WallSchedule, ZoneTruth, score};
//!
//! // One nozzle, a 10 cm-tall zone, 1 cm columns: leaves (half the zone) on 1.00 ..< 2.00 m.
//! let fractions: Vec<f64> = (0..300).map(|c| if (100..200).contains(&c) { 0.5 } else { 0.0 }).collect();
//! let truth = ZoneTruth::from_fractions(0.0, 0.01, vec![(1.0, 1.1)], vec![fractions])?;
//! // A nozzle open on 0.95 ..< 2.05 m.
//! let mut applied = WallSchedule::closed(1);
//! applied.push(0, 0.95, 1.0)?;
//! applied.push(0, 2.05, 0.0)?;
//! let s = score(&truth, &applied, 0.0, 3.0)?.overall();
//! assert_eq!(s.missed(), Some(0.0));
//! assert!((s.wasted().unwrap() - 0.1 / 1.1).abs() < 1e-9);
//! assert!((s.saving().unwrap() - (1.0 - 1.1 / 3.0)).abs() < 1e-9);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod error;
mod frames;
mod schedule;
mod score;
mod setup;
mod truth;

pub use error::TruthError;
pub use frames::SimFrames;
pub use schedule::{CommandLog, Edge, TRUE_MOTION_HZ, TrueMotion, WallSchedule};
pub use score::{
    LEAD_IN_M, NozzleScore, SprayScore, TruthScores, against_truth, oracle, score, scored_oracle, scored_stretch,
};
pub use setup::SimPass;
pub use truth::ZoneTruth;
