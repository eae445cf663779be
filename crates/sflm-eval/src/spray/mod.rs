//! Spray accuracy in simulation (the paper's §4.4 future work): what each nozzle actually
//! sprayed, at the nozzle's position, against the true leaf fraction of its zone.
//!
//! [`run_pass`] renders a simulated pass in memory, drives [`sflm_control::Controller`] over it
//! and scores three things along the wall, each a [`WallSchedule`] (per nozzle, the state it
//! applies from each wall position on):
//!
//! * **applied** — what the valves did: every command a [`Step`](sflm_control::Step) gives takes effect one valve
//!   latency later (`DelayConfig::open_latency_s` / `close_latency_s`), and the nozzle's wall
//!   position at that instant is taken on the **true** trajectory (`x(t) − offset_m`). States
//!   are piecewise constant between consecutive steps, so the score follows whatever sequence of
//!   steps the loop gives (frames, or sub-frame ticks between them).
//! * **planned** — where the same controller's decisions put each edge: the controller's own
//!   [`Decider`](sflm_control::Decider) rerun on the leaf fractions of its matched steps, with the rule of
//!   [`sflm_control::DelayLine::plan`] (a transition replaces what was planned at or after it).
//!   Applied against planned isolates the delay line ([`align`]).
//! * **oracle** — the same decision rule (threshold, hysteresis, margins, minimum lengths) on the
//!   *true* fractions, sampled at every truth column, with perfect timing ([`oracle`]).
//! * **depth oracle** — the same rule with perfect timing on what a perfect depth sensor sees
//!   in the controller's canopy band (every surface at canopy depth: leaves, shoots, trunks,
//!   cordons, wires, posts; [`ZoneTruth::from_depth`]), scored against the leaf truth
//!   ([`scored_oracle`]). SfLM against it is what the depth map costs; it against the oracle is
//!   what leaf against wood at canopy depth costs.
//!
//! The truth ([`ZoneTruth`]) is the simulator's exact wall map ([`sflm_sim::truth_wall`], the one the
//! comparison bench scores against as `gt_wall.png`), cut into the nozzle zones' height bands — the
//! [`ZoneLayout`](sflm_control::ZoneLayout) over the preset's canopy heights that `sflm run` uses.
//!
//! [`against_truth`] scores any pass's applied schedule beside the oracle over a stretch
//! ([`scored_stretch`]); `sflm run` calls it on what its valves were sent when its input has a
//! truth (the simulated pass, a recording with `gt_wall.png`).
//!
//! [`score`] integrates along the wall, per nozzle: **missed canopy** = leaf area passed with
//! the valve closed / leaf area; **wasted** = distance open over a truth column with no leaf /
//! distance open; **saving** = 1 − distance open / distance (continuous spraying is every
//! nozzle open over the whole stretch). A duty between 0 and 1 counts as that fraction open.
//!
//! # Example
//!
//! ```
//! use sflm_eval::spray::{WallSchedule, ZoneTruth, score};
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
//!
//! # Files
//!
//! The pass as the controller's input and the scoring against the truth
//! ([`sflm_sim::pass::SimFrames`], [`WallSchedule`], [`ZoneTruth`], [`score`], [`oracle`],
//! [`against_truth`]…) live in [`sflm_sim::pass`], so that `sflm run` needs no evaluation crate;
//! what this module's own types and functions take is re-exported here.
//!
//! * `pass.rs` — [`run_pass`] ([`SprayOptions`] → [`SprayReport`]), the planned schedule,
//!   [`footprint_oracle`] and [`align`].
//! * `output.rs` — the report as CSV ([`csv_string`]), JSON ([`to_json`]) and a text table
//!   ([`table`]).

mod output;
mod pass;

use sflm_control::LoopError;
use sflm_core::OutOfRange;
use sflm_sim::SimError;
pub use sflm_sim::pass::{
    CommandLog, LEAD_IN_M, NozzleScore, SprayScore, TruthError, WallSchedule, ZoneTruth, against_truth, oracle, score,
    scored_oracle, scored_stretch,
};
use thiserror::Error;

pub use output::{CSV_HEADER, csv_string, table, to_json};
pub use pass::{Alignment, MATCH_WINDOW_M, SprayOptions, SprayReport, align, footprint_oracle, run_pass};

/// Why a spray evaluation could not run.
///
/// A parameter out of range and two inputs of different nozzle counts are the truth's own
/// refusals ([`TruthError::Parameter`], [`TruthError::Nozzles`]), carried by [`SprayError::Truth`]
/// with their message as is.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SprayError {
    /// The simulator refused the scene.
    #[error("the simulator refused the pass")]
    Sim(#[from] SimError),
    /// A schedule, the truth, a score or a parameter was refused.
    #[error(transparent)]
    Truth(#[from] TruthError),
    /// The controller refused its configuration or an input.
    #[error("the controller")]
    Control(#[from] sflm_control::Error),
    /// The controller's loop stopped.
    #[error("the controller's loop")]
    Loop(#[from] LoopError),
}

impl From<OutOfRange> for SprayError {
    fn from(e: OutOfRange) -> Self {
        SprayError::Truth(e.into())
    }
}

/// [`sflm_core::check_range`] in this module's error.
fn check(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), SprayError> {
    Ok(sflm_core::check_range(name, value, min, max)?)
}
