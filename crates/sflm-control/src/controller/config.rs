//! [`ControllerConfig`]: everything the loop needs, with the paper's defaults, and the range
//! checks of the loop's own parameters (the parts' configurations check themselves).

use sflm_core::{CanopyThreshold, Direction, Intrinsics, SflmProfile, check_range};

use super::failsafe::FailSafe;
use crate::auto_canopy::AutoCanopyConfig;
use crate::decision::{DecisionConfig, Proportional};
use crate::delay::DelayConfig;
use crate::error::Error;
use crate::zones::Zones;

/// Everything the loop needs; [`ControllerConfig::new`] fills the paper's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// The camera; frames must have its size.
    pub intrinsics: Intrinsics,
    /// Image motion of the static scene from an older frame to a newer one, travelling forwards.
    pub direction: Direction,
    /// The canopy's distance band, metres from the camera; with
    /// [`ControllerConfig::auto_canopy`], the band to start from until the tracker is confident
    /// (make it generous: the tracker sees only the shifts the search range holds).
    pub canopy: CanopyThreshold,
    /// `--canopy auto`: find the band from the shifts of each matched frame and follow it
    /// slowly ([`CanopyTracker`](crate::CanopyTracker)); `None` keeps [`ControllerConfig::canopy`].
    pub auto_canopy: Option<AutoCanopyConfig>,
    /// Each nozzle's image rows.
    pub zones: Zones,
    /// How SfLM runs: matcher sizes, band, refinements, frame pairing, invalid cells, green mask
    /// (on the newest frame, paper §4.1). The ring holds `max_gap + 1` frames. Default
    /// [`SflmProfile::full`]: the paper's sizes with sub-pixel shifts and the texture and
    /// uniqueness tests, which cut the false canopy of the paper's profile (`docs/RESULTS.md`).
    pub sflm: SflmProfile,
    /// Threshold, hysteresis, margins, minimum lengths.
    pub decision: DecisionConfig,
    /// Camera-to-nozzle offset and valve latencies.
    pub delay: DelayConfig,
    /// Below this speed every nozzle is closed, m/s.
    pub min_speed_mps: f64,
    /// Interval of the valve ticks between frames, seconds (`0` for none, else `0.0005 ..= 1`):
    /// [`Controller::run`](crate::Controller::run) advances the delay line at these instants too, so valve commands are
    /// not quantised to the distance between frames (13 cm at 2 m/s and 15 fps).
    pub tick_s: f64,
    /// More than this many unusable frames in a row ([`BadFrame`](crate::BadFrame)) engage the fail-safe,
    /// `0 ..= 1000`.
    pub max_bad_frames: u32,
    /// What the nozzles do while the fail-safe for frames is engaged.
    pub fail_safe: FailSafe,
    /// What the nozzles do while no speed is usable (the speed source returns [`NoSpeed`](crate::NoSpeed)).
    pub no_speed: FailSafe,
    /// Decide on the slice of the band that looks at the wall travelled since the last matched
    /// frame (centred on the optical axis, at least 3 cell columns), one cell column at a time:
    /// each column's zone fractions decide the few centimetres of wall it looks at, at that
    /// wall position, in the order the nozzles reach them — as the oracle decides each column
    /// of the truth. On by default; off, every zone is decided once per frame on the 0.5–1 m
    /// of wall the whole band spans, which misses small leaves (their share of the band stays
    /// under the threshold) and sprays more (`docs/RESULTS.md`, spray accuracy).
    pub slice: bool,
    /// Proportional mode (PWM valves): an open nozzle's duty follows its zone's leaf fraction
    /// (in steps of 5 %, at least 5 %) instead of being fully open; `None` for on/off valves.
    pub proportional: Option<Proportional>,
}

impl ControllerConfig {
    /// The paper's matcher sizes (§3.5: 200 px band, 16-px strips and windows, 3×3 median;
    /// 64 candidates, far edge shifting at least 16 px, frames up to 30 apart) with the
    /// refinements beyond the paper on ([`SflmProfile::full`]), the default
    /// decision, nozzles 0.5 m behind the camera with 50 ms valves, nozzles closed below
    /// 0.1 m/s (a walking pace a tractor does not spray at), valve ticks every 2 ms (4 mm at
    /// 2 m/s), and every nozzle closed after more than 3 unusable frames in a row.
    pub fn new(intrinsics: Intrinsics, direction: Direction, canopy: CanopyThreshold, zones: Zones) -> Self {
        Self {
            intrinsics,
            direction,
            canopy,
            auto_canopy: None,
            zones,
            sflm: SflmProfile::standard(),
            decision: DecisionConfig::default(),
            delay: DelayConfig {
                offset_m: 0.5,
                open_latency_s: 0.05,
                close_latency_s: 0.05,
            },
            min_speed_mps: 0.1,
            tick_s: 0.002,
            max_bad_frames: 3,
            fail_safe: FailSafe::Closed,
            no_speed: FailSafe::Closed,
            slice: true,
            proportional: None,
        }
    }

    /// The loop's own parameters in range, in the order they are reported: the minimum speed,
    /// the frames a pair may span, the valve ticks, the bad frames tolerated, the proportional
    /// mapping.
    pub(super) fn check_ranges(&self) -> Result<(), Error> {
        check_range("min_speed_mps", self.min_speed_mps, 0.0, 100.0)?;
        check_range("max_gap", self.sflm.max_gap as f64, 1.0, 1000.0)?;
        if self.tick_s != 0.0 {
            check_range("tick_s", self.tick_s, 0.0005, 1.0)?;
        }
        check_range("max_bad_frames", self.max_bad_frames as f64, 0.0, 1000.0)?;
        if let Some(p) = self.proportional {
            Proportional::new(p.zero_pct, p.full_pct)?;
        }
        Ok(())
    }
}
