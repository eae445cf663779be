//! The real-time loop: frames and speed in, nozzle commands out.
//!
//! Per frame `k` (see the architecture sketch):
//! 1. the frame is converted to luma (Rec. 601) into a ring of the last `max_gap + 1` frames
//!    (`2·max_gap + 1`, and the colours, with [`SflmProfile::both_sides`]);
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
//! [`Controller::run_paced`] lets a pacer sleep until each step's time (`--realtime`).
//!
//! **Bad frames and the fail-safe.** A source returns a [`BadFrame`] for a frame it could not
//! deliver (corrupt, missing, cut short); the loop skips it ([`StepKind::Skipped`], with its
//! reason), counts it, and after more than [`ControllerConfig::max_bad_frames`] in a row
//! engages the [`FailSafe`] (every nozzle closed, open, or held) until the next good frame.
//! Any other source error stops the loop.
//!
//! **Proportional mode.** With [`ControllerConfig::proportional`], the decider's open intervals
//! carry a duty from the zone's leaf fraction, in 5 % steps, revised as the fraction changes.
//!
//! Every buffer is allocated in [`Controller::new`]; a frame in steady state allocates nothing.

use sflm_core::{
    CanopyEstimator, CanopyMap, CanopyState, CanopyThreshold, Direction, Intrinsics, LumaView, SearchPlanner,
    SearchRange, SflmProfile, ShiftMap,
};
use thiserror::Error;

use crate::auto_canopy::{AutoCanopyConfig, CanopyTracker};
use crate::decision::{Decider, DecisionConfig, Proportional, Transition};
use crate::delay::{DelayConfig, DelayLine};
use crate::device::NoSpeed;
use crate::error::{Error, check};
use crate::source::{BadFrame, FrameRef, FrameSource, SourceError, SpeedSample, SpeedSource, Stalled};
use crate::stats::SprayStats;
use crate::zones::Zones;

/// Why the loop stopped.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum LoopError {
    /// The frame source failed.
    #[error("the frame source failed {}", after_frame(*after))]
    Frame {
        /// The last frame processed, if any.
        after: Option<u64>,
        /// The source's error.
        #[source]
        source: SourceError,
    },
    /// The speed source failed.
    #[error("the speed source failed at frame {frame} (t = {t_s} s)")]
    Speed {
        /// The frame whose speed was asked.
        frame: u64,
        /// Its time.
        t_s: f64,
        /// The source's error.
        #[source]
        source: SourceError,
    },
    /// A frame of another size than the camera's.
    #[error("frame {frame} is {width_px}×{height_px} px, expected {expected_width_px}×{expected_height_px} px")]
    FrameSize {
        /// The frame.
        frame: u64,
        /// Its width.
        width_px: usize,
        /// Its height.
        height_px: usize,
        /// The camera's width.
        expected_width_px: usize,
        /// The camera's height.
        expected_height_px: usize,
    },
    /// A frame buffer shorter than its size says.
    #[error("frame {frame} holds {len} bytes, expected at least {needed} (packed RGB)")]
    FrameBuffer {
        /// The frame.
        frame: u64,
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// Frame times must increase.
    #[error("frame {frame} at t = {t_s} s does not follow the previous frame at t = {previous_s} s")]
    Time {
        /// The frame.
        frame: u64,
        /// Its time.
        t_s: f64,
        /// The previous frame's time.
        previous_s: f64,
    },
    /// The core refused the configuration (at `frame`, or at construction when `None`).
    #[error("matching failed {}", at_frame(*frame))]
    Core {
        /// The frame, `None` at construction.
        frame: Option<u64>,
        /// The core's error.
        #[source]
        source: sflm_core::Error,
    },
    /// The controller's logic refused a configuration or an input.
    #[error("the controller failed {}", at_frame(*frame))]
    Control {
        /// The frame, `None` at construction.
        frame: Option<u64>,
        /// The controller's error.
        #[source]
        source: Error,
    },
    /// The camera's frames are too small for the matcher's band and strips.
    #[error(
        "the camera's frames are {width_px}×{height_px} px, too small for the matcher (expected at least {min_width_px}×{min_height_px} px: the band is {min_width_px} px wide, matcher.band_width_px, and a strip {min_height_px} px tall)"
    )]
    FrameTooSmall {
        /// Width of the camera's frames.
        width_px: usize,
        /// Their height.
        height_px: usize,
        /// The narrowest frame the band fits in.
        min_width_px: usize,
        /// The lowest frame a strip fits in.
        min_height_px: usize,
    },
    /// The caller's step handler (a nozzle bank, a log) failed.
    #[error("the output failed at frame {frame}")]
    Sink {
        /// The frame.
        frame: u64,
        /// The handler's error.
        #[source]
        source: SourceError,
    },
}

/// `after frame 10`, or `before the first frame`.
fn after_frame(frame: Option<u64>) -> String {
    match frame {
        Some(k) => format!("after frame {k}"),
        None => "before the first frame".into(),
    }
}

/// `at frame 10`, or `at set-up`.
fn at_frame(frame: Option<u64>) -> String {
    match frame {
        Some(k) => format!("at frame {k}"),
        None => "at set-up".into(),
    }
}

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
    /// slowly ([`CanopyTracker`]); `None` keeps [`ControllerConfig::canopy`].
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
    /// [`Controller::run`] advances the delay line at these instants too, so valve commands are
    /// not quantised to the distance between frames (13 cm at 2 m/s and 15 fps).
    pub tick_s: f64,
    /// More than this many unusable frames in a row ([`BadFrame`]) engage the fail-safe,
    /// `0 ..= 1000`.
    pub max_bad_frames: u32,
    /// What the nozzles do while the fail-safe for frames is engaged.
    pub fail_safe: FailSafe,
    /// What the nozzles do while no speed is usable (the speed source returns [`NoSpeed`]).
    pub no_speed: FailSafe,
    /// Decide on the slice of the band that looks at the wall travelled since the last matched
    /// frame (centred on the optical axis, at least 3 cell columns), rather than on the whole
    /// band: each stretch of wall is decided once, from the cells that look at it, instead of
    /// the 0.5–1 m of wall the band spans. Off by default: it saves more product but misses a
    /// little more canopy at stops (`docs/RESULTS.md`, spray accuracy).
    pub slice: bool,
    /// Proportional mode (PWM valves): an open nozzle's duty follows its zone's leaf fraction
    /// (in steps of 5 %, at least 5 %) instead of being fully open; `None` for on/off valves.
    pub proportional: Option<Proportional>,
}

/// What every nozzle does while the fail-safe is engaged; below the minimum speed they close
/// whatever this says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FailSafe {
    /// Close every nozzle (no product on what was not seen). The default.
    #[default]
    Closed,
    /// Open every nozzle fully (never miss canopy: continuous spraying).
    Open,
    /// Keep every nozzle as it was when the fail-safe engaged.
    Hold,
}

impl FailSafe {
    /// Sets `states` to what this fail-safe applies: all 0, all 1, or (hold) as they are.
    pub fn apply(self, states: &mut [f32]) {
        match self {
            FailSafe::Closed => states.fill(0.0),
            FailSafe::Open => states.fill(1.0),
            FailSafe::Hold => {}
        }
    }

    /// The name used in configuration files and flags: `closed`, `open`, `hold`.
    pub fn as_str(self) -> &'static str {
        match self {
            FailSafe::Closed => "closed",
            FailSafe::Open => "open",
            FailSafe::Hold => "hold",
        }
    }
}

impl std::str::FromStr for FailSafe {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "closed" => Ok(FailSafe::Closed),
            "open" => Ok(FailSafe::Open),
            "hold" => Ok(FailSafe::Hold),
            _ => Err(format!("invalid fail-safe {s:?} (expected closed, open or hold)")),
        }
    }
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
            slice: false,
            proportional: None,
        }
    }
}

/// What a step of the loop was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepKind {
    /// A frame was processed.
    Frame,
    /// A valve tick between frames: the delay line advanced, no frame was read.
    Tick,
    /// The source could not deliver a frame ([`BadFrame`]); it was skipped.
    Skipped,
    /// No usable speed ([`NoSpeed`]): the frame (or tick) was not processed, the no-speed
    /// fail-safe applies.
    NoSpeed,
    /// No frame came for longer than the source's timeout ([`Stalled`]): the frame fail-safe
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
    /// [`Controller::shifts`]), `None` when the frame was not matched.
    pub baseline_m: Option<f64>,
    /// Leaf fraction of each zone at the last matched frame, index 0 for nozzle 1.
    pub leaf_fractions: &'a [f64],
    /// What each nozzle applies from now on (after the delay line, the fail-safe and the
    /// minimum-speed rule).
    pub states: &'a [f32],
    /// Why the frame was skipped ([`StepKind::Skipped`]) or no speed was usable
    /// ([`StepKind::NoSpeed`]).
    pub reason: Option<&'a str>,
    /// The fail-safe in force, if engaged.
    pub fail_safe: Option<FailSafe>,
    /// The fail-safe engaged or was released at this step.
    pub fail_safe_changed: bool,
    /// The frame ([`StepKind::Frame`]), for outputs that draw on it.
    pub frame: Option<FrameRef<'a>>,
    /// The frame the decision of this step was made on (the frame [`Step::canopy`] and
    /// [`Step::shifts`] belong to), when it matched a pair: this step's frame, or with
    /// [`SflmProfile::both_sides`] the frame a gap before it.
    pub decided_frame: Option<FrameRef<'a>>,
    /// The odometer of [`Step::decided_frame`], metres: where the camera was when it saw what
    /// was decided.
    pub decided_m: Option<f64>,
    /// The shift map of the last matched frame (this frame's when `gap_frames` is set).
    pub shifts: &'a ShiftMap,
    /// Its canopy map.
    pub canopy: &'a CanopyMap,
    /// The canopy band in force ([`Controller::canopy_band`]).
    pub canopy_band: CanopyThreshold,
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
    /// Frames the source could not deliver ([`BadFrame`]), skipped.
    pub bad_frames: u64,
    /// Times a fail-safe engaged (frames or speed).
    pub fail_safes: u64,
    /// Steps with no usable speed ([`NoSpeed`]).
    pub no_speed: u64,
    /// Times the source stalled ([`Stalled`]: no frame within its timeout), once per stall.
    pub stalls: u64,
    /// Valve ticks between frames.
    pub ticks: u64,
}

/// One frame of the ring.
#[derive(Debug, Clone, Default)]
struct Slot {
    luma: Vec<u8>,
    /// Frame number and time.
    index: u64,
    t_s: f64,
    /// The frame's colours, kept only when a frame is decided after newer ones arrived
    /// ([`SflmProfile::both_sides`]).
    rgb: Vec<u8>,
    odometer_m: f64,
}

/// A band pixel at or below this luma is dark: a covered lens or no light.
const EXPOSURE_DARK: u8 = 12;
/// A band pixel at or above this luma is saturated: the sun in the lens, a runaway exposure.
const EXPOSURE_BRIGHT: u8 = 243;

/// The loop; see the [module documentation](self).
#[derive(Debug)]
pub struct Controller {
    config: ControllerConfig,
    estimator: CanopyEstimator,
    planner: SearchPlanner,
    ring: Vec<Slot>,
    /// Frames pushed into the ring so far.
    pushed: usize,
    last_t_s: Option<f64>,
    last_index: Option<u64>,
    interval_s: Option<f64>,
    fractions: Vec<f64>,
    decider: Decider,
    plan: Vec<Transition>,
    delay: DelayLine,
    states: Vec<f32>,
    /// The duty last planned per nozzle (proportional mode).
    duty: Vec<f32>,
    stats: SprayStats,
    counters: LoopCounters,
    /// Time of the last step (frame, tick or skip) the valves were advanced to.
    actuated_s: Option<f64>,
    /// Speed and odometer then.
    actuated: SpeedSample,
    bad_in_a_row: u32,
    /// The last frame processed or skipped (the index of the ticks after it).
    last_seen: Option<u64>,
    fail_safe: Option<FailSafe>,
    /// The no-speed fail-safe, while engaged.
    speed_fail: Option<FailSafe>,
    /// A fail-safe engaged or was released since the last step given out.
    changed: bool,
    reason: String,
    /// The canopy band in force (tracked with `auto_canopy`).
    band: CanopyThreshold,
    /// The odometer of the last decision.
    decided_m: Option<f64>,
    tracker: Option<CanopyTracker>,
    room_px: usize,
    /// Columns `c0..c1` converted to luma.
    luma_cols: (usize, usize),
    /// The ring slot of the frame decided at this frame, for its step.
    decided_slot: Option<usize>,
}

impl Controller {
    /// A controller with every buffer allocated, or the first parameter out of range.
    pub fn new(config: ControllerConfig) -> Result<Self, LoopError> {
        let core = |source| LoopError::Core { frame: None, source };
        let control = |source| LoopError::Control { frame: None, source };
        check("min_speed_mps", config.min_speed_mps, 0.0, 100.0).map_err(control)?;
        check("max_gap", config.sflm.max_gap as f64, 1.0, 1000.0).map_err(control)?;
        if config.tick_s != 0.0 {
            check("tick_s", config.tick_s, 0.0005, 1.0).map_err(control)?;
        }
        check("max_bad_frames", config.max_bad_frames as f64, 0.0, 1000.0).map_err(control)?;
        if let Some(p) = config.proportional {
            Proportional::new(p.zero_pct, p.full_pct).map_err(control)?;
        }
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
        let (x0, x1) = band.resolve(w).map_err(core)?;
        // The older frame is read at x − d (leftward) or x + d (rightward), d <= room_px; the
        // per-pixel decision reads its boxes' half width beyond the band on both sides.
        let pad = config.sflm.pixel.map_or(0, |p| p.radius_x);
        let luma_cols = if config.sflm.both_sides {
            // The newer frame is read on the other side.
            (x0.saturating_sub(room_px + pad), (x1 + room_px + pad).min(w))
        } else {
            match direction {
                Direction::Leftward => (x0 - room_px.min(x0), (x1 + pad).min(w)),
                Direction::Rightward => (x0.saturating_sub(pad), (x1 + room_px + pad).min(w)),
            }
        };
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
        // Validates the planner's own parameters once.
        planner.plan(1.0, 0.1).map(|_| ()).or_else(|e| match e {
            sflm_core::Error::InsufficientOverlap { .. } => Ok(()),
            e => Err(core(e)),
        })?;
        let tracker = config
            .auto_canopy
            .map(CanopyTracker::new)
            .transpose()
            .map_err(control)?;
        let decider = Decider::new(config.decision, nozzles).map_err(control)?;
        let delay = DelayLine::new(config.delay, nozzles).map_err(control)?;
        // With `both_sides` frame k − n is decided at frame k, against k − 2n and k.
        let (slots, keep_rgb) = match config.sflm.both_sides {
            // The colours too: the green mask and the step's decided frame read them.
            true => (2 * config.sflm.max_gap + 1, true),
            false => (config.sflm.max_gap + 1, false),
        };
        let ring = (0..slots)
            .map(|_| Slot {
                luma: vec![0; w * h],
                rgb: if keep_rgb { vec![0; 3 * w * h] } else { Vec::new() },
                index: 0,
                t_s: 0.0,
                odometer_m: 0.0,
            })
            .collect();
        // Warm every buffer up with the widest search, so that no frame allocates: one match of
        // two blank frames (whose map is all clear: every shift ties at the smallest, 0).
        {
            let blank = vec![0; w * h];
            let view = LumaView::new(&blank, w, h).map_err(core)?;
            estimator
                .match_pair(&view, &view, SearchRange::new(0, room_px.max(1)).map_err(core)?)
                .map_err(core)?;
            let rgb = config.sflm.green.map(|_| vec![0; 3 * w * h]);
            let other = config.sflm.both_sides.then_some((&view, 1.0));
            estimator
                .classify(&view, &view, 1.0, 1.0, config.canopy, rgb.as_deref(), other)
                .map_err(core)?;
        }
        Ok(Self {
            estimator,
            planner,
            ring,
            pushed: 0,
            last_t_s: None,
            last_index: None,
            interval_s: None,
            fractions,
            decider,
            plan: Vec::with_capacity(4 * nozzles),
            delay,
            states: vec![0.0; nozzles],
            duty: vec![0.0; nozzles],
            stats: SprayStats::new(nozzles),
            counters: LoopCounters::default(),
            actuated_s: None,
            actuated: SpeedSample {
                speed_mps: 0.0,
                odometer_m: 0.0,
            },
            bad_in_a_row: 0,
            last_seen: None,
            fail_safe: None,
            speed_fail: None,
            changed: false,
            reason: String::with_capacity(256),
            band: config.canopy,
            decided_m: None,
            tracker,
            room_px,
            luma_cols,
            decided_slot: None,
            config,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Open time and distance per nozzle so far.
    pub fn stats(&self) -> &SprayStats {
        &self.stats
    }

    /// What became of the frames so far.
    pub fn counters(&self) -> LoopCounters {
        self.counters
    }

    /// Transitions the delay line commanded late (camera too close to the nozzles).
    pub fn late_transitions(&self) -> u64 {
        self.delay.late_transitions()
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
        self.tracker.as_ref().is_some_and(|t| t.current().is_some())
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
        let k = frame.index;
        let control = |source| LoopError::Control { frame: Some(k), source };
        let core = |source| LoopError::Core { frame: Some(k), source };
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
        check("speed_mps", speed.speed_mps, 0.0, 100.0).map_err(control)?;
        let moving = speed.speed_mps >= self.config.min_speed_mps && speed.speed_mps > 0.0;
        check("odometer_m", speed.odometer_m, f64::MIN, f64::MAX).map_err(control)?;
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
        if let Some(last) = self.ring_slot(0).map(|s| s.odometer_m)
            && speed.odometer_m < last
        {
            return Err(control(Error::Reversing {
                what: "odometer_m",
                from_m: last,
                to_m: speed.odometer_m,
            }));
        }
        // Into the ring (pushed only once the frame is known to be usable).
        let cap = self.ring.len();
        let head = self.pushed % cap;
        let slot = &mut self.ring[head];
        // Only the columns a match reads: the band, and the room beside it on the side the
        // older frame is searched (the other columns stay 0 and are never read).
        let (c0, c1) = self.luma_cols;
        for (row, rgb) in slot.luma.chunks_exact_mut(w).zip(frame.rgb.chunks_exact(3 * w)) {
            for (y, p) in row[c0..c1].iter_mut().zip(rgb[3 * c0..3 * c1].chunks_exact(3)) {
                // Rec. 601 luma, as the evaluation's panorama computes it.
                *y = ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32 + 128) >> 8) as u8;
            }
        }
        if let Some(reason) = self.unusable(head, moving) {
            // Not pushed: the next frame pairs with the frames before this one.
            let bad = BadFrame {
                index: k,
                t_s: Some(frame.t_s),
                reason: reason.to_string(),
            };
            return self.skip(&bad, Some(speed));
        }
        self.last_t_s = Some(frame.t_s);
        self.last_index = Some(k);
        self.last_seen = Some(k);
        self.counters.frames += 1;
        self.ring[head].odometer_m = speed.odometer_m;
        self.ring[head].index = k;
        self.ring[head].t_s = frame.t_s;
        if !self.ring[head].rgb.is_empty() {
            self.ring[head].rgb.copy_from_slice(&frame.rgb[..3 * w * h]);
        }
        self.pushed += 1;

        let mut gap_frames = None;
        let mut matched_baseline_m = None;
        let mut decided_slot = None;
        let both = self.config.sflm.both_sides;
        if !moving {
            self.counters.below_min_speed += 1;
        } else if let Some(interval_s) = self.interval_s {
            match self.planner.plan(speed.speed_mps, interval_s) {
                Ok(plan) if plan.gap_frames * (1 + usize::from(both)) < self.pushed => {
                    // Frame A is the newest, or with `both_sides` the frame a gap before it
                    // (between an older frame B and the newest).
                    let g = plan.gap_frames;
                    let mid = if both { (head + cap - g) % cap } else { head };
                    let older = (mid + cap - g) % cap;
                    let position_m = self.ring[mid].odometer_m;
                    let baseline_m = position_m - self.ring[older].odometer_m;
                    let newer_m = speed.odometer_m - position_m;
                    // With `both_sides` a longer gap puts frame A before the last one decided:
                    // nothing new to decide (decisions go forwards along the row).
                    let forwards = self.decided_m.is_none_or(|d| position_m > d);
                    if baseline_m > 0.0 && (!both || newer_m > 0.0) && forwards {
                        let a = LumaView::new(&self.ring[mid].luma, w, h).map_err(core)?;
                        let b = LumaView::new(&self.ring[older].luma, w, h).map_err(core)?;
                        let newest = LumaView::new(&self.ring[head].luma, w, h).map_err(core)?;
                        let shifts = self.estimator.match_pair(&a, &b, plan.search).map_err(core)?;
                        let focal_px = self.config.intrinsics.focal_px;
                        if let Some(t) = &mut self.tracker
                            && let Some(band) = t.update(shifts, focal_px, baseline_m)
                        {
                            self.band = band;
                            self.planner = self.config.sflm.planner(focal_px, band, self.room_px);
                        }
                        let rgb = if both { &self.ring[mid].rgb[..] } else { frame.rgb };
                        let other = both.then_some((&newest, newer_m));
                        self.estimator
                            .classify(&a, &b, focal_px, baseline_m, self.band, Some(rgb), other)
                            .map_err(core)?;
                        let cols = self.config.slice.then(|| self.slice_columns(position_m, focal_px));
                        let canopy = self.estimator.canopy();
                        match cols {
                            Some(cols) => self.config.zones.leaf_fractions_in(canopy, cols, &mut self.fractions),
                            None => self.config.zones.leaf_fractions(canopy, &mut self.fractions),
                        }
                        .map_err(control)?;
                        self.decided_m = Some(position_m);
                        self.plan.clear();
                        self.decider
                            .update(position_m, &self.fractions, &mut self.plan)
                            .map_err(control)?;
                        self.plan_duties(position_m);
                        for t in &self.plan {
                            self.delay.plan(*t).map_err(control)?;
                        }
                        self.counters.matched += 1;
                        gap_frames = Some(plan.gap_frames);
                        matched_baseline_m = Some(baseline_m);
                        decided_slot = Some(mid);
                    } else {
                        self.counters.no_pair += 1;
                    }
                }
                Ok(_) => self.counters.no_pair += 1,
                Err(sflm_core::Error::InsufficientOverlap { .. }) => self.counters.no_overlap += 1,
                Err(e) => return Err(core(e)),
            }
        } else {
            self.counters.no_pair += 1;
        }
        if self.fail_safe.take().is_some() {
            self.changed = true;
        }
        self.bad_in_a_row = 0;
        self.actuate(frame.t_s, speed).map_err(control)?;
        self.decided_slot = decided_slot;
        let mut step = self.step(StepKind::Frame, k, frame.t_s, speed, false);
        step.gap_frames = gap_frames;
        step.baseline_m = matched_baseline_m;
        step.frame = Some(*frame);
        if step.decided_m.is_some() && step.decided_frame.is_none() {
            // The newest frame was decided (its colours are not kept in the ring).
            step.decided_frame = Some(*frame);
        }
        Ok(step)
    }

    /// The cell columns looking at the wall travelled since the last decision: centred on the
    /// principal point, `Δodometer · f / Z` pixels wide at the canopy's distance `Z` (the band's
    /// harmonic centre), at least 3 columns, at most the band.
    fn slice_columns(&self, odometer_m: f64, focal_px: f64) -> std::ops::Range<usize> {
        let g = self.estimator.canopy().geometry();
        let b = self.band;
        let z = 2.0 / (1.0 / b.near_m + 1.0 / b.far_m);
        let travel = self.decided_m.map_or(f64::INFINITY, |d| (odometer_m - d).max(0.0));
        let pitch = g.pitch_x_px as f64;
        let width_cols = (travel * focal_px / z / pitch).ceil().clamp(3.0, g.cols as f64) as usize;
        let centre = (self.config.intrinsics.cx_px - g.first_x_px as f64) / pitch;
        let c0 = (centre - width_cols as f64 / 2.0)
            .round()
            .clamp(0.0, (g.cols - width_cols) as f64) as usize;
        c0..c0 + width_cols
    }

    /// Why the frame just converted into ring slot `head` cannot be used, if it cannot: a frozen
    /// camera (the band identical to the previous frame's while moving: no parallax to measure,
    /// every leaf would read as far), or a frame black or blown out over the band (a covered lens,
    /// the sun in the lens: no texture, shifts of noise).
    fn unusable(&self, head: usize, moving: bool) -> Option<&'static str> {
        let w = self.config.intrinsics.width_px;
        let (c0, c1) = self.luma_cols;
        let rows = || self.ring[head].luma.chunks_exact(w).map(|r| &r[c0..c1]);
        if moving && self.pushed > 0 {
            let cap = self.ring.len();
            let previous = &self.ring[(self.pushed - 1) % cap].luma;
            if rows()
                .zip(previous.chunks_exact(w).map(|r| &r[c0..c1]))
                .all(|(a, b)| a == b)
            {
                return Some("frozen: identical to the previous frame while moving (the camera repeats a frame)");
            }
        }
        // Every 4th row is enough to tell a frame with no picture from one with a dark corner.
        let (mut dark, mut bright, mut all) = (0usize, 0usize, 0usize);
        for row in rows().step_by(4) {
            all += row.len();
            dark += row.iter().filter(|&&y| y <= EXPOSURE_DARK).count();
            bright += row.iter().filter(|&&y| y >= EXPOSURE_BRIGHT).count();
        }
        let limit = all - all / 50;
        if all > 0 && dark >= limit {
            Some("black: 98 % of the band at luma 12 or less (lens covered, no light)")
        } else if all > 0 && bright >= limit {
            Some("blown out: 98 % of the band at luma 243 or more (sun in the lens, exposure)")
        } else {
            None
        }
    }

    /// The source has delivered no frame for `waited_s` ([`Stalled`]): engages the frame
    /// fail-safe at once (counted once per stall), without moving the valves' clock, until the
    /// next frame.
    pub fn stall(&mut self, waited_s: f64) -> Step<'_> {
        let engage = self.fail_safe.is_none();
        if engage {
            self.fail_safe = Some(self.config.fail_safe);
            self.counters.fail_safes += 1;
            self.counters.stalls += 1;
            self.config.fail_safe.apply(&mut self.states);
            if let Some(p) = self.actuated_s {
                self.stats.record(p, self.actuated.odometer_m, &self.states);
            }
        }
        self.reason.clear();
        let _ = std::fmt::Write::write_fmt(
            &mut self.reason,
            format_args!("no frame for {waited_s:.2} s (the camera or the stream stalled)"),
        );
        let index = self.last_seen.unwrap_or(0);
        let t_s = self.actuated_s.unwrap_or(0.0);
        let sample = self.actuated;
        self.step(StepKind::Stalled, index, t_s, sample, engage)
    }

    /// Advances the valves to `t_s` and `speed`: the delay line's commands, overridden by the
    /// fail-safe when engaged and by the minimum-speed rule; records the statistics.
    fn actuate(&mut self, t_s: f64, speed: SpeedSample) -> Result<(), Error> {
        let commanded = self.delay.advance(speed.odometer_m, speed.speed_mps)?;
        // A usable speed again: the no-speed fail-safe is released.
        if self.speed_fail.take().is_some() {
            self.changed = true;
        }
        let moving = speed.speed_mps >= self.config.min_speed_mps && speed.speed_mps > 0.0;
        match (moving, self.fail_safe) {
            (false, _) => self.states.fill(0.0),
            (true, None) => self.states.copy_from_slice(commanded),
            (true, Some(action)) => action.apply(&mut self.states),
        }
        self.stats.record(t_s, speed.odometer_m, &self.states);
        self.actuated_s = Some(t_s);
        self.actuated = speed;
        Ok(())
    }

    /// A valve tick between frames at `t_s` (after the last step, before the next frame):
    /// advances the delay line to the odometer `speed` gives and returns the valves' states.
    pub fn tick(&mut self, t_s: f64, speed: SpeedSample) -> Result<Step<'_>, LoopError> {
        let index = self.last_seen.unwrap_or(0);
        let control = |source| LoopError::Control {
            frame: Some(index),
            source,
        };
        check("speed_mps", speed.speed_mps, 0.0, 100.0).map_err(control)?;
        if let Some(previous_s) = self.actuated_s
            && (t_s.is_nan() || t_s <= previous_s)
        {
            return Err(LoopError::Time {
                frame: index,
                t_s,
                previous_s,
            });
        }
        self.counters.ticks += 1;
        self.actuate(t_s, speed).map_err(control)?;
        Ok(self.step(StepKind::Tick, index, t_s, speed, false))
    }

    /// A frame the source could not deliver: counts it, engages the fail-safe after more than
    /// [`ControllerConfig::max_bad_frames`] in a row, and advances the valves to `t_s` when the
    /// source gave the frame's time (else they stay as they are).
    pub fn skip(&mut self, bad: &BadFrame, speed: Option<SpeedSample>) -> Result<Step<'_>, LoopError> {
        self.counters.bad_frames += 1;
        self.last_seen = Some(bad.index);
        self.bad_in_a_row = self.bad_in_a_row.saturating_add(1);
        let engage = self.fail_safe.is_none() && self.bad_in_a_row > self.config.max_bad_frames;
        if engage {
            self.fail_safe = Some(self.config.fail_safe);
            self.counters.fail_safes += 1;
        }
        self.reason.clear();
        self.reason.push_str(&bad.reason);
        let t_s = match (bad.t_s, speed, self.actuated_s) {
            (Some(t), Some(sample), previous) if previous.is_none_or(|p| t > p) => {
                let control = |source| LoopError::Control {
                    frame: Some(bad.index),
                    source,
                };
                check("speed_mps", sample.speed_mps, 0.0, 100.0).map_err(control)?;
                self.actuate(t, sample).map_err(control)?;
                t
            }
            (t, _, previous) => {
                if engage {
                    // Apply the fail-safe now, without moving the valves' clock.
                    self.config.fail_safe.apply(&mut self.states);
                    if let Some(p) = previous {
                        self.stats.record(p, self.actuated.odometer_m, &self.states);
                    }
                }
                previous.or(t).unwrap_or(0.0)
            }
        };
        let sample = speed.unwrap_or(self.actuated);
        Ok(self.step(StepKind::Skipped, bad.index, t_s, sample, engage))
    }

    /// No usable speed at `t_s` (the speed source returned [`NoSpeed`]): engages the no-speed
    /// fail-safe ([`ControllerConfig::no_speed`]) until a speed is usable again; the frame, if
    /// any, is not processed. The statistics count the time now, and the distance travelled
    /// meanwhile, with these states, when a speed is back.
    pub fn no_speed(&mut self, t_s: f64, index: u64, reason: &str) -> Step<'_> {
        self.counters.no_speed += 1;
        let mut engaged = false;
        if self.speed_fail.is_none() {
            self.speed_fail = Some(self.config.no_speed);
            self.counters.fail_safes += 1;
            engaged = true;
        }
        self.config.no_speed.apply(&mut self.states);
        let t_s = match self.actuated_s {
            Some(p) if t_s.is_nan() || t_s <= p => p,
            _ => t_s,
        };
        self.stats.record(t_s, self.actuated.odometer_m, &self.states);
        self.actuated_s = Some(t_s);
        self.last_seen = Some(index);
        self.reason.clear();
        self.reason.push_str(reason);
        let sample = SpeedSample {
            speed_mps: 0.0,
            odometer_m: self.actuated.odometer_m,
        };
        self.step(StepKind::NoSpeed, index, t_s, sample, engaged)
    }

    /// A step; `changed` also takes the fail-safe changes pending since the last step.
    fn step(&mut self, kind: StepKind, index: u64, t_s: f64, speed: SpeedSample, changed: bool) -> Step<'_> {
        let changed = changed | std::mem::take(&mut self.changed);
        let (w, h) = (self.config.intrinsics.width_px, self.config.intrinsics.height_px);
        let decided = self.decided_slot.take().map(|i| &self.ring[i]);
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
            states: &self.states,
            reason,
            fail_safe: self.speed_fail.or(self.fail_safe),
            fail_safe_changed: changed,
            frame: None,
            decided_frame: decided.filter(|s| !s.rgb.is_empty()).map(|s| FrameRef {
                index: s.index,
                t_s: s.t_s,
                rgb: &s.rgb,
                width_px: w,
                height_px: h,
            }),
            decided_m: decided.map(|s| s.odometer_m),
            shifts: self.estimator.shifts(),
            canopy: self.estimator.canopy(),
            canopy_band: self.band,
        }
    }

    /// In proportional mode, turns the decider's open transitions into duties and plans a duty
    /// change for every open nozzle whose leaf fraction moved by a step.
    fn plan_duties(&mut self, position_m: f64) {
        let Some(p) = self.config.proportional else {
            return;
        };
        let duty = |f: f64| ((p.duty(f) * 20.0).round() / 20.0).clamp(0.05, 1.0) as f32;
        let planned = self.plan.len();
        for t in &mut self.plan {
            if t.value > 0.0 {
                t.value = duty(self.fractions[t.nozzle]);
                self.duty[t.nozzle] = t.value;
            }
        }
        for i in 0..self.fractions.len() {
            if !self.decider.is_above_threshold(i) || self.plan[..planned].iter().any(|t| t.nozzle == i) {
                continue;
            }
            let d = duty(self.fractions[i]);
            if d != self.duty[i] {
                self.duty[i] = d;
                self.plan.push(Transition {
                    nozzle: i,
                    from_m: position_m,
                    value: d,
                });
            }
        }
    }

    /// The ring slot of the frame `back` frames before the newest, if it was filled.
    fn ring_slot(&self, back: usize) -> Option<&Slot> {
        (back < self.pushed && back < self.ring.len()).then(|| {
            let cap = self.ring.len();
            &self.ring[(self.pushed - 1 - back) % cap]
        })
    }

    /// Runs the loop to the end of `frames`, calling `on_step` after every step: each frame,
    /// each skipped frame and each valve tick between frames, in time order.
    pub fn run(
        &mut self,
        frames: &mut dyn FrameSource,
        speed: &mut dyn SpeedSource,
        on_step: &mut dyn FnMut(&Step<'_>) -> Result<(), SourceError>,
    ) -> Result<(), LoopError> {
        self.run_paced(frames, speed, &mut |_| {}, on_step)
    }

    /// [`Controller::run`], calling `pace(t_s)` before each step at stream time `t_s`: a
    /// pacer that sleeps until then plays a file as a camera delivers it, and applies the valve
    /// ticks at their time (the frame is read ahead, processed at its time).
    pub fn run_paced(
        &mut self,
        frames: &mut dyn FrameSource,
        speed: &mut dyn SpeedSource,
        pace: &mut dyn FnMut(f64),
        on_step: &mut dyn FnMut(&Step<'_>) -> Result<(), SourceError>,
    ) -> Result<(), LoopError> {
        loop {
            let after = self.last_index;
            let frame = match frames.next_frame() {
                Ok(Some(frame)) => frame,
                Ok(None) => return Ok(()),
                Err(source) => {
                    if let Some(stalled) = source.downcast_ref::<Stalled>() {
                        let step = self.stall(stalled.waited_s);
                        let index = step.index;
                        on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
                        continue;
                    }
                    let Some(bad) = source.downcast_ref::<BadFrame>() else {
                        return Err(LoopError::Frame { after, source });
                    };
                    let sample = match bad.t_s {
                        Some(t) if self.actuated_s.is_none_or(|p| t > p) => {
                            self.ticks_until(t, speed, pace, on_step)?;
                            pace(t);
                            match speed.at(t) {
                                Ok(sample) => Some(sample),
                                Err(source) if source.is::<NoSpeed>() => None,
                                Err(source) => {
                                    return Err(LoopError::Speed {
                                        frame: bad.index,
                                        t_s: t,
                                        source,
                                    });
                                }
                            }
                        }
                        _ => None,
                    };
                    let step = self.skip(bad, sample)?;
                    let index = step.index;
                    on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
                    continue;
                }
            };
            if frame.t_s.is_finite() {
                self.ticks_until(frame.t_s, speed, pace, on_step)?;
            }
            pace(frame.t_s);
            let sample = match speed.at(frame.t_s) {
                Ok(sample) => sample,
                Err(source) => match source.downcast_ref::<NoSpeed>() {
                    Some(no) => {
                        let step = self.no_speed(frame.t_s, frame.index, &no.reason);
                        let index = step.index;
                        on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
                        continue;
                    }
                    None => {
                        return Err(LoopError::Speed {
                            frame: frame.index,
                            t_s: frame.t_s,
                            source,
                        });
                    }
                },
            };
            let step = match self.misfit(&frame) {
                // A frame of another size among the camera's (a stray file in a directory, a
                // stream that changes size): skipped like any unusable frame.
                Some(reason) => {
                    let bad = BadFrame {
                        index: frame.index,
                        t_s: Some(frame.t_s),
                        reason,
                    };
                    self.skip(&bad, Some(sample))?
                }
                None => self.process(&frame, sample)?,
            };
            let index = step.index;
            on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
        }
    }

    /// Why `frame` does not fit the camera (size, buffer), if it does not.
    fn misfit(&self, frame: &FrameRef<'_>) -> Option<String> {
        let (w, h) = (self.config.intrinsics.width_px, self.config.intrinsics.height_px);
        if (frame.width_px, frame.height_px) != (w, h) {
            Some(format!(
                "{}×{} px, expected the camera's {w}×{h} px",
                frame.width_px, frame.height_px
            ))
        } else if frame.rgb.len() < 3 * w * h {
            Some(format!(
                "{} bytes, expected at least {} (packed RGB of {w}×{h} px)",
                frame.rgb.len(),
                3 * w * h
            ))
        } else {
            None
        }
    }

    /// The valve ticks after the last step and before `t_s`.
    fn ticks_until(
        &mut self,
        t_s: f64,
        speed: &mut dyn SpeedSource,
        pace: &mut dyn FnMut(f64),
        on_step: &mut dyn FnMut(&Step<'_>) -> Result<(), SourceError>,
    ) -> Result<(), LoopError> {
        let (Some(mut t), tick_s) = (self.actuated_s, self.config.tick_s) else {
            return Ok(());
        };
        if tick_s <= 0.0 {
            return Ok(());
        }
        // At most one second of ticks per gap: a stream that pauses longer does not flood.
        let limit = (1.0 / tick_s).ceil() as usize;
        for _ in 0..limit {
            t += tick_s;
            if t >= t_s - 0.25 * tick_s {
                break;
            }
            pace(t);
            let index = self.last_seen.unwrap_or(0);
            let step = match speed.at(t) {
                Ok(sample) => self.tick(t, sample)?,
                Err(source) => match source.downcast_ref::<NoSpeed>() {
                    Some(no) => self.no_speed(t, index, &no.reason),
                    None => {
                        return Err(LoopError::Speed {
                            frame: index,
                            t_s: t,
                            source,
                        });
                    }
                },
            };
            on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::{ConstantSpeed, TrajectoryPoint, TrajectorySpeed};
    use crate::zones::RowSpan;

    /// A synthetic wall seen by a camera of focal `F_PX` at `fps`: the upper half of the image
    /// sees a textured plane `NEAR_M` away (canopy), the lower half one `FAR_M` away (the row
    /// behind); content moves rightward as the camera travels at `speed_mps`.
    struct Wall {
        width: usize,
        height: usize,
        fps: f64,
        speed_mps: f64,
        frames: u64,
        next: u64,
        rgb: Vec<u8>,
        /// Upper half canopy only when the camera is past this odometer, metres.
        canopy_from_m: f64,
        /// Upper half canopy only before this odometer, metres.
        canopy_to_m: f64,
        /// Positions along the row instead of `speed_mps · t`, if given.
        trajectory: Option<TrajectorySpeed>,
        /// Frames delivered as [`BadFrame`]s.
        bad: std::ops::Range<u64>,
    }

    const F_PX: f64 = 200.0;
    const NEAR_M: f64 = 1.0;
    const FAR_M: f64 = 4.0;

    fn texture(x: f64, y: usize, salt: u64) -> u8 {
        // Value noise along x (1-px cells, linear interpolation), hashed per row band.
        let cell = x.floor() as i64;
        let h = |c: i64| {
            let mut v = (c as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ ((y / 4) as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9)
                ^ salt;
            v ^= v >> 29;
            v = v.wrapping_mul(0x94D0_49BB_1331_11EB);
            (v >> 56) as f64
        };
        let t = x - cell as f64;
        (h(cell) * (1.0 - t) + h(cell + 1) * t) as u8
    }

    impl Wall {
        fn new(frames: u64, speed_mps: f64) -> Self {
            let (width, height) = (320, 96);
            Self {
                width,
                height,
                fps: 20.0,
                speed_mps,
                frames,
                next: 0,
                rgb: vec![0; width * height * 3],
                canopy_from_m: f64::NEG_INFINITY,
                canopy_to_m: f64::INFINITY,
                trajectory: None,
                bad: 0..0,
            }
        }

        fn intrinsics(&self) -> Intrinsics {
            Intrinsics::new(
                F_PX,
                self.width as f64 / 2.0,
                self.height as f64 / 2.0,
                self.width,
                self.height,
            )
            .unwrap()
        }
    }

    impl FrameSource for Wall {
        fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
            if self.next >= self.frames {
                return Ok(None);
            }
            let k = self.next;
            self.next += 1;
            let t_s = k as f64 / self.fps;
            if self.bad.contains(&k) {
                return Err(Box::new(BadFrame {
                    index: k,
                    t_s: Some(t_s),
                    reason: format!("frame{k}.png is corrupt"),
                }));
            }
            let x_m = match &mut self.trajectory {
                Some(t) => t.at(t_s)?.odometer_m,
                None => self.speed_mps * t_s,
            };
            let canopy = (self.canopy_from_m..self.canopy_to_m).contains(&x_m);
            for y in 0..self.height {
                let upper = y < self.height / 2 && canopy;
                let z = if upper { NEAR_M } else { FAR_M };
                for x in 0..self.width {
                    // Mirrored pinhole, so that content moves rightward as the camera moves
                    // +x: u = cx − f (X − x_cam) / Z, i.e. X = x_cam − (u − cx) Z / f. The
                    // texture has 3-px cells at its plane's distance.
                    let world = x_m - (x as f64 - self.width as f64 / 2.0) * z / F_PX;
                    let v = texture(world * F_PX / z / 3.0, y, upper as u64);
                    let i = (y * self.width + x) * 3;
                    self.rgb[i] = v / 2;
                    self.rgb[i + 1] = v;
                    self.rgb[i + 2] = v / 3;
                }
            }
            Ok(Some(FrameRef {
                index: k,
                t_s,
                rgb: &self.rgb,
                width_px: self.width,
                height_px: self.height,
            }))
        }
    }

    /// Four nozzles over the image rows, nozzle 1 the lowest.
    fn config(wall: &Wall) -> ControllerConfig {
        let q = wall.height as f64 / 4.0;
        let spans: Vec<RowSpan> = (0..4)
            .map(|i| RowSpan {
                top_px: (3 - i) as f64 * q,
                bottom_px: (4 - i) as f64 * q,
            })
            .collect();
        let zones = Zones::from_rows(&spans, wall.height).unwrap();
        let mut c = ControllerConfig::new(
            wall.intrinsics(),
            Direction::Rightward,
            CanopyThreshold::new(0.7, 1.5).unwrap(),
            zones,
        );
        c.sflm.band_width_px = 120;
        c.delay.offset_m = 0.5;
        c
    }

    /// [`config`] with thresholds above what the canopy's edge gives the zone below it: the wall
    /// is 96 px tall, so the row of cells along that edge (a quarter of their pitch canopy is
    /// enough for a cell) is 17 % of the 24-row zone, over the default 15 %.
    fn config_edge_safe(wall: &Wall) -> ControllerConfig {
        let mut c = config(wall);
        c.decision.on_pct = 30.0;
        c.decision.off_pct = 20.0;
        c
    }

    /// The states at every frame.
    fn run(wall: &mut Wall, config: ControllerConfig, speed: f64) -> (Controller, Vec<Vec<f32>>) {
        let (c, steps) = run_steps(wall, config, speed);
        let log = steps
            .into_iter()
            .filter(|s| s.0 == StepKind::Frame)
            .map(|s| s.2)
            .collect();
        (c, log)
    }

    /// Kind, odometer and states at every step (frames and ticks).
    fn run_steps(
        wall: &mut Wall,
        config: ControllerConfig,
        speed: f64,
    ) -> (Controller, Vec<(StepKind, f64, Vec<f32>)>) {
        let mut c = Controller::new(config).unwrap();
        let mut speed = ConstantSpeed::new(speed, 0.0).unwrap();
        let mut log = Vec::new();
        c.run(wall, &mut speed, &mut |s| {
            log.push((s.kind, s.odometer_m, s.states.to_vec()));
            Ok(())
        })
        .unwrap();
        (c, log)
    }

    #[test]
    fn a_wall_with_canopy_in_its_upper_half_opens_only_the_upper_nozzles() {
        let mut wall = Wall::new(60, 1.0);
        let mut config = config(&wall);
        // The 16-px strips centred on rows 48 and 52 straddle the canopy's edge and take the
        // near plane's shift: nozzle 2's zone (rows 48 ..< 72) reads 2 of 6 strips as canopy
        // (33 %), the matcher's footprint, so the threshold here sits above that.
        config.decision.on_pct = 50.0;
        config.decision.off_pct = 40.0;
        let (c, log) = run(&mut wall, config, 1.0);
        let counters = c.counters();
        assert_eq!(counters.frames, 60);
        // The first two gaps of frames have no frame on both sides of them yet.
        assert!(counters.matched >= 52, "{counters:?}");
        // After the nozzles have passed the offset, nozzles 3 and 4 (upper) open, 1 and 2 not.
        let last = log.last().unwrap();
        assert_eq!(last, &vec![0.0, 0.0, 1.0, 1.0], "{log:?}");
        assert!(log.iter().all(|s| s[0] == 0.0 && s[1] == 0.0));
        // Nothing opens before the nozzles reach the first wall position seen (offset 0.5 m
        // minus margin and latency, at 1 m/s and 20 fps: about 8 frames).
        assert!(log[..5].iter().all(|s| s.iter().all(|&v| v == 0.0)), "{log:?}");
        let stats = c.stats();
        assert_eq!(stats.saving_by_distance(0), 1.0);
        assert!(stats.saving_by_distance(3) < 0.25, "{}", stats.saving_by_distance(3));
        assert!((stats.total_m() - 59.0 / 20.0).abs() < 1e-9);
    }

    #[test]
    fn the_delay_line_opens_where_the_canopy_starts() {
        let mut wall = Wall::new(80, 1.0);
        wall.canopy_from_m = 1.5;
        let mut config = config(&wall);
        // The wall switches texture at once when the camera passes a position, so the two
        // frames of a pair show different walls there: the per-pixel decision (which needs the
        // canopy in both) would see it one frame late. These tests are about the valves' timing,
        // so they match with the cells alone.
        config.sflm = SflmProfile {
            band_width_px: config.sflm.band_width_px,
            ..SflmProfile::full()
        };
        let (offset, margin) = (config.delay.offset_m, config.decision.margin_before_m);
        let latency_m = config.delay.open_latency_s * 1.0;
        let (c, log) = run_steps(&mut wall, config, 1.0);
        let first_open = log.iter().find(|s| s.2[3] > 0.0).expect("nozzle 4 opens");
        // The nozzles face the odometer minus the offset. The canopy is seen at the first frame
        // past it (5 cm apart at 1 m/s and 20 fps); the valve is commanded at the tick (2 mm
        // apart) its latency ahead of that.
        let wall_m = first_open.1 - offset;
        let want = 1.5 - margin - latency_m;
        assert!(
            wall_m >= want - 0.002 - 1e-9 && wall_m <= want + 0.05 + 0.002,
            "opened at wall {wall_m} m, want ≈ {want}"
        );
        // Ticks between frames 50 ms apart, every 2 ms: 24 per gap.
        assert_eq!(c.counters().ticks, 79 * 24);
        assert!(log.iter().any(|s| s.0 == StepKind::Tick && s.2[3] > 0.0));
    }

    #[test]
    fn below_the_minimum_speed_every_nozzle_closes() {
        let mut wall = Wall::new(40, 0.05);
        let mut config = config(&wall);
        config.min_speed_mps = 0.1;
        config.delay.offset_m = 0.0;
        let (c, log) = run(&mut wall, config, 0.05);
        assert!(log.iter().all(|s| s.iter().all(|&v| v == 0.0)));
        assert_eq!(c.counters().below_min_speed, 40);
        assert_eq!(c.stats().overall_by_time(), 1.0);
    }

    #[test]
    fn bad_frames_are_refused_with_their_sizes() {
        let wall = Wall::new(1, 1.0);
        let mut c = Controller::new(config(&wall)).unwrap();
        let rgb = vec![0u8; 10 * 10 * 3];
        let frame = FrameRef {
            index: 3,
            t_s: 0.0,
            rgb: &rgb,
            width_px: 10,
            height_px: 10,
        };
        let speed = SpeedSample {
            speed_mps: 1.0,
            odometer_m: 0.0,
        };
        let e = c.process(&frame, speed).unwrap_err();
        assert_eq!(e.to_string(), "frame 3 is 10×10 px, expected 320×96 px");
        let frame = FrameRef {
            width_px: 320,
            height_px: 96,
            ..frame
        };
        assert!(matches!(
            c.process(&frame, speed),
            Err(LoopError::FrameBuffer { needed: 92160, .. })
        ));
    }

    #[test]
    fn time_and_odometer_must_go_forwards() {
        let mut wall = Wall::new(2, 1.0);
        let mut c = Controller::new(config(&wall)).unwrap();
        let s = |odometer_m| SpeedSample {
            speed_mps: 1.0,
            odometer_m,
        };
        let f0 = wall.next_frame().unwrap().unwrap();
        let f0 = FrameRef { t_s: 1.0, ..f0 };
        let rgb = f0.rgb.to_vec();
        c.process(&f0, s(1.0)).unwrap();
        let same = FrameRef { rgb: &rgb, ..f0 };
        assert!(matches!(c.process(&same, s(1.0)), Err(LoopError::Time { .. })));
        let later = FrameRef { t_s: 2.0, ..same };
        assert!(matches!(
            c.process(&later, s(0.5)),
            Err(LoopError::Control {
                source: Error::Reversing { .. },
                ..
            })
        ));
    }

    /// Speed `v(t)` integrated at 1 ms into a trajectory.
    fn trajectory(duration_s: f64, v: impl Fn(f64) -> f64) -> Vec<TrajectoryPoint> {
        let dt = 0.001;
        let mut x = 0.0;
        (0..=(duration_s / dt) as usize)
            .map(|i| {
                let t = i as f64 * dt;
                let p = TrajectoryPoint {
                    t_s: t,
                    x_m: x,
                    speed_mps: v(t),
                };
                x += 0.5 * (v(t) + v(t + dt)) * dt;
                p
            })
            .collect()
    }

    #[test]
    fn the_valves_open_and_close_where_planned_through_a_stop_and_go() {
        // 1 m/s², up to 1 m/s, cruise, down to a stop at 2 m, 1 s standing, and away again:
        // the nozzles (0.5 m behind) reach the canopy's start while braking and its end while
        // accelerating.
        let v = |t: f64| match t {
            t if t < 1.0 => t,
            t if t < 2.5 => 1.0,
            t if t < 3.5 => 3.5 - t,
            t if t < 4.5 => 0.0,
            t if t < 5.5 => t - 4.5,
            _ => 1.0,
        };
        let points = trajectory(8.0, v);
        let truth = TrajectorySpeed::new(points.clone()).unwrap();
        let mut wall = Wall::new(160, 0.0);
        wall.canopy_from_m = 1.6;
        wall.canopy_to_m = 2.2;
        wall.trajectory = Some(truth.clone());
        let mut config = config(&wall);
        // The wall switches texture at once when the camera passes a position (see
        // `the_delay_line_opens_where_the_canopy_starts`): the cells alone.
        config.sflm = SflmProfile {
            band_width_px: config.sflm.band_width_px,
            ..SflmProfile::full()
        };
        let (offset, lat_on, lat_off) = (
            config.delay.offset_m,
            config.delay.open_latency_s,
            config.delay.close_latency_s,
        );
        let decision = config.decision;
        let mut c = Controller::new(config).unwrap();
        let mut speed = TrajectorySpeed::new(points).unwrap();
        let mut steps = Vec::new();
        c.run(&mut wall, &mut speed, &mut |s| {
            steps.push((
                s.kind,
                s.t_s,
                s.odometer_m,
                s.leaf_fractions[3],
                s.states[3],
                s.gap_frames.is_some(),
                s.leaf_fractions.to_vec(),
            ));
            Ok(())
        })
        .unwrap();
        // Where the plan puts the edges: the same decision on the fractions of the matched
        // frames, each transition replacing what was planned at or after it.
        let mut decider = Decider::new(decision, 4).unwrap();
        let mut plan: Vec<(f64, f32)> = Vec::new();
        let mut out = Vec::new();
        for s in steps.iter().filter(|s| s.0 == StepKind::Frame && s.5) {
            out.clear();
            decider.update(s.2, &s.6, &mut out).unwrap();
            for t in out.iter().filter(|t| t.nozzle == 3) {
                while plan.last().is_some_and(|p| p.0 >= t.from_m) {
                    plan.pop();
                }
                if plan.last().map_or(0.0, |p| p.1) != t.value {
                    plan.push((t.from_m, t.value));
                }
            }
        }
        assert_eq!(plan.len(), 2, "one open interval: {plan:?}");
        let (plan_on, plan_off) = (plan[0].0, plan[1].0);
        // Where the valve really opened and closed: the wall the nozzles faced a latency after
        // the command, on the true trajectory.
        // Where the valve really opened and closed: the wall the nozzles faced a latency after
        // the command, on the true trajectory. Below the minimum speed (the stop) every nozzle
        // closes; the plan resumes where it was when the sprayer moves again.
        let mut truth = truth;
        let edges: Vec<_> = steps
            .windows(2)
            .filter(|w| (w[0].4 > 0.0) != (w[1].4 > 0.0))
            .map(|w| w[1].clone())
            .collect();
        let (on, off) = (&edges[0], &edges[edges.len() - 1]);
        let opened_m = truth.at(on.1 + lat_on).unwrap().odometer_m - offset;
        let closed_m = truth.at(off.1 + lat_off).unwrap().odometer_m - offset;
        // Braking and accelerating at 1 m/s² between ticks 2 ms apart: within 2 mm.
        assert!(
            (opened_m - plan_on).abs() < 0.002,
            "opened at {opened_m}, planned {plan_on}"
        );
        assert!(
            (closed_m - plan_off).abs() < 0.002,
            "closed at {closed_m}, planned {plan_off}"
        );
        // The opening fell while braking, the closing while accelerating away, and in between
        // the nozzle closed for the stop only.
        assert!(on.1 > 2.5 && on.1 < 3.5, "opened at t = {} s", on.1);
        assert!(off.1 > 4.5 && off.1 < 5.5, "closed at t = {} s", off.1);
        assert_eq!(edges.len(), 4, "{edges:?}");
        // Speed falls below 0.1 m/s at 3.4 s and climbs above it at 4.6 s.
        assert!(edges[1].1 >= 3.4 && edges[2].1 <= 4.61, "{edges:?}");
    }

    #[test]
    fn more_bad_frames_in_a_row_than_allowed_engage_the_fail_safe() {
        for fail_safe in [FailSafe::Closed, FailSafe::Open, FailSafe::Hold] {
            let mut wall = Wall::new(80, 1.0);
            wall.bad = 40..46;
            let mut config = config_edge_safe(&wall);
            config.fail_safe = fail_safe;
            config.max_bad_frames = 3;
            let mut c = Controller::new(config).unwrap();
            let mut speed = ConstantSpeed::new(1.0, 0.0).unwrap();
            let mut log = Vec::new();
            c.run(&mut wall, &mut speed, &mut |s| {
                log.push((
                    s.kind,
                    s.index,
                    s.states.to_vec(),
                    s.fail_safe,
                    s.fail_safe_changed,
                    s.reason.map(String::from),
                ));
                Ok(())
            })
            .unwrap();
            let counters = c.counters();
            assert_eq!(counters.bad_frames, 6);
            assert_eq!(counters.fail_safes, 1);
            assert_eq!(counters.frames, 74);
            let skipped: Vec<_> = log.iter().filter(|s| s.0 == StepKind::Skipped).collect();
            assert_eq!(skipped.len(), 6);
            assert_eq!(skipped[0].5.as_deref(), Some("frame40.png is corrupt"));
            // Frames 40, 41, 42 are tolerated; the 4th in a row (43) engages it.
            assert!(skipped[..3].iter().all(|s| s.3.is_none() && !s.4));
            assert!(skipped[3].4 && skipped[3].3 == Some(fail_safe), "{fail_safe:?}");
            let before = log.iter().rev().find(|s| s.1 == 39).unwrap().2.clone();
            assert_eq!(
                before,
                vec![0.0, 0.0, 1.0, 1.0],
                "the upper nozzles open before the outage"
            );
            let during: Vec<_> = log.iter().filter(|s| s.3.is_some()).collect();
            assert!(!during.is_empty());
            for s in &during {
                let want = match fail_safe {
                    FailSafe::Closed => vec![0.0; 4],
                    FailSafe::Open => vec![1.0; 4],
                    FailSafe::Hold => before.clone(),
                };
                assert_eq!(s.2, want, "{fail_safe:?}");
            }
            // The next good frame releases it.
            let release = log.iter().find(|s| s.0 == StepKind::Frame && s.1 == 46).unwrap();
            assert!(release.4 && release.3.is_none());
        }
    }

    /// What goes wrong with frames `at` of a [`Wall`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Fault {
        /// The previous good frame again.
        Frozen,
        /// Every pixel 0.
        Black,
        /// Every pixel 255.
        Blown,
        /// An 8×8 frame.
        Small,
        /// Three timeouts before the frame.
        Stall,
    }

    struct Faulty {
        wall: Wall,
        fault: Fault,
        at: std::ops::Range<u64>,
        keep: Vec<u8>,
        buf: Vec<u8>,
        stalls: u32,
    }

    impl Faulty {
        fn new(wall: Wall, fault: Fault, at: std::ops::Range<u64>, stalls: u32) -> Self {
            Self {
                wall,
                fault,
                at,
                keep: Vec::new(),
                buf: Vec::new(),
                stalls,
            }
        }
    }

    impl FrameSource for Faulty {
        fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
            if self.fault == Fault::Stall && self.at.contains(&self.wall.next) && self.stalls > 0 {
                self.stalls -= 1;
                return Err(Box::new(Stalled {
                    waited_s: 0.5 * f64::from(3 - self.stalls),
                }));
            }
            let Some(f) = self.wall.next_frame()? else {
                return Ok(None);
            };
            let (index, t_s) = (f.index, f.t_s);
            let (mut w, mut h) = (f.width_px, f.height_px);
            self.buf.clear();
            self.buf.extend_from_slice(f.rgb);
            if self.at.contains(&index) {
                match self.fault {
                    Fault::Frozen => self.buf.copy_from_slice(&self.keep),
                    Fault::Black => self.buf.fill(0),
                    Fault::Blown => self.buf.fill(255),
                    Fault::Small => {
                        (w, h) = (8, 8);
                        self.buf.truncate(3 * 64);
                    }
                    Fault::Stall => {}
                }
            } else {
                self.keep.clone_from(&self.buf);
            }
            Ok(Some(FrameRef {
                index,
                t_s,
                rgb: &self.buf,
                width_px: w,
                height_px: h,
            }))
        }
    }

    #[test]
    fn frozen_black_blown_out_and_odd_sized_frames_are_skipped_and_engage_the_fail_safe() {
        for (fault, word) in [
            (Fault::Frozen, "frozen"),
            (Fault::Black, "black"),
            (Fault::Blown, "blown out"),
            (Fault::Small, "8×8 px, expected the camera's"),
        ] {
            let wall = Wall::new(80, 1.0);
            let mut config = config_edge_safe(&wall);
            config.max_bad_frames = 3;
            let mut c = Controller::new(config).unwrap();
            let mut source = Faulty::new(wall, fault, 40..46, 0);
            let mut speed = ConstantSpeed::new(1.0, 0.0).unwrap();
            let mut log = Vec::new();
            c.run(&mut source, &mut speed, &mut |s| {
                log.push((
                    s.kind,
                    s.index,
                    s.states.to_vec(),
                    s.fail_safe,
                    s.reason.map(String::from),
                ));
                Ok(())
            })
            .unwrap_or_else(|e| panic!("{fault:?}: the run must go on: {e}"));
            let counters = c.counters();
            assert_eq!((counters.bad_frames, counters.fail_safes), (6, 1), "{fault:?}");
            let skipped: Vec<_> = log.iter().filter(|s| s.0 == StepKind::Skipped).collect();
            assert_eq!(skipped.len(), 6, "{fault:?}");
            assert!(
                skipped[0].4.as_deref().unwrap().contains(word),
                "{fault:?}: {:?}",
                skipped[0].4
            );
            // The 4th in a row closes every nozzle; the next good frame releases the fail-safe.
            assert_eq!(skipped[3].3, Some(FailSafe::Closed), "{fault:?}");
            assert!(skipped[3..].iter().all(|s| s.2 == [0.0; 4]), "{fault:?}");
            let after = log.iter().find(|s| s.0 == StepKind::Frame && s.1 == 46).unwrap();
            assert_eq!(after.3, None, "{fault:?}");
            // The upper nozzles open again once the pairs are whole (the skipped frames were
            // never pushed into the ring, so frame 46 pairs with frames before 40).
            assert_eq!(log.last().unwrap().2, [0.0, 0.0, 1.0, 1.0], "{fault:?}");
        }
    }

    #[test]
    fn a_stalled_source_closes_the_nozzles_at_once_until_the_next_frame() {
        let wall = Wall::new(80, 1.0);
        let mut c = Controller::new(config_edge_safe(&wall)).unwrap();
        let mut source = Faulty::new(wall, Fault::Stall, 40..41, 3);
        let mut speed = ConstantSpeed::new(1.0, 0.0).unwrap();
        let mut log = Vec::new();
        c.run(&mut source, &mut speed, &mut |s| {
            log.push((
                s.kind,
                s.index,
                s.t_s,
                s.states.to_vec(),
                s.fail_safe,
                s.fail_safe_changed,
            ));
            Ok(())
        })
        .unwrap();
        let stalls: Vec<_> = log.iter().filter(|s| s.0 == StepKind::Stalled).collect();
        assert_eq!(stalls.len(), 3);
        let before = log.iter().rev().find(|s| s.0 == StepKind::Frame && s.1 == 39).unwrap();
        assert_eq!(before.3, [0.0, 0.0, 1.0, 1.0]);
        // The first timeout engages it (once), with the valves' clock where it was.
        assert!(stalls[0].5 && stalls[0].4 == Some(FailSafe::Closed));
        assert!(stalls.iter().all(|s| s.3 == [0.0; 4] && s.2 <= 39.0 / 15.0 + 0.01));
        assert!(!stalls[1].5 && !stalls[2].5);
        let counters = c.counters();
        assert_eq!((counters.stalls, counters.fail_safes, counters.bad_frames), (1, 1, 0));
        let next = log.iter().find(|s| s.0 == StepKind::Frame && s.1 == 40).unwrap();
        assert!(next.5 && next.4.is_none(), "released by the next frame");
    }

    #[test]
    fn errors_name_frames_in_words() {
        let e = LoopError::Frame {
            after: Some(10),
            source: "bad frame marker".into(),
        };
        assert_eq!(e.to_string(), "the frame source failed after frame 10");
        let e = LoopError::Frame {
            after: None,
            source: "x".into(),
        };
        assert_eq!(e.to_string(), "the frame source failed before the first frame");
        let wall = Wall::new(1, 1.0);
        let mut config = config(&wall);
        config.intrinsics = Intrinsics::new(560.0, 0.5, 0.5, 1, 1).unwrap();
        let e = Controller::new(config).unwrap_err().to_string();
        assert!(
            e.starts_with("the camera's frames are 1×1 px, too small for the matcher (expected at least"),
            "{e}"
        );
    }

    #[test]
    fn proportional_mode_gives_duties_from_the_leaf_fraction() {
        let mut wall = Wall::new(60, 1.0);
        let mut cfg = config(&wall);
        cfg.proportional = Some(Proportional::new(0.0, 100.0).unwrap());
        // The paper's profile: its strips straddling the canopy's edge give nozzle 2 a partial
        // leaf fraction (the refinements of the default profile measure that edge sharper).
        cfg.sflm = SflmProfile {
            band_width_px: cfg.sflm.band_width_px,
            ..SflmProfile::paper()
        };
        let mut c = Controller::new(cfg).unwrap();
        let mut speed = ConstantSpeed::new(1.0, 0.0).unwrap();
        let mut log = Vec::new();
        c.run(&mut wall, &mut speed, &mut |s| {
            if s.kind == StepKind::Frame {
                log.push((s.leaf_fractions.to_vec(), s.states.to_vec()));
            }
            Ok(())
        })
        .unwrap();
        // The wall does not change along the row: the duty applied at the end is the one the
        // leaf fraction gives, in 5 % steps.
        let (fractions, states) = log.last().unwrap();
        for (n, (&f, &d)) in fractions.iter().zip(states).enumerate() {
            assert_eq!(d * 20.0, (d * 20.0).round(), "nozzle {}: {d}", n + 1);
            // Between the thresholds (10 and 15 %) the hysteresis decides.
            if f * 100.0 > 15.0 || (d > 0.0 && f * 100.0 >= 10.0) {
                assert!((d as f64 - f).abs() <= 0.1, "nozzle {}: duty {d}, leaf {f}", n + 1);
            } else {
                assert_eq!(d, 0.0, "nozzle {}: leaf {f}", n + 1);
            }
        }
        assert_eq!(states[0], 0.0);
        assert!(states[1] > 0.0 && states[1] < 0.5, "{states:?}");
        assert!(states[3] >= 0.9, "{states:?}");
    }

    #[test]
    fn auto_canopy_finds_the_near_plane_and_the_same_nozzles_open() {
        let mut wall = Wall::new(80, 1.0);
        let mut cfg = config(&wall);
        cfg.decision.on_pct = 50.0;
        cfg.decision.off_pct = 40.0;
        // A generous start around the near plane at 1 m (the far one is at 4 m).
        cfg.canopy = CanopyThreshold::new(0.6, 1.6).unwrap();
        cfg.auto_canopy = Some(AutoCanopyConfig::default());
        let mut c = Controller::new(cfg).unwrap();
        assert!(!c.canopy_tracked());
        let mut speed = ConstantSpeed::new(1.0, 0.0).unwrap();
        let mut last = Vec::new();
        c.run(&mut wall, &mut speed, &mut |s| {
            last = s.states.to_vec();
            Ok(())
        })
        .unwrap();
        assert!(c.canopy_tracked());
        let band = c.canopy_band();
        assert!(band.near_m < NEAR_M && band.far_m > NEAR_M, "{band:?}");
        assert!(
            band.near_m > 0.6 && band.far_m < 1.6,
            "narrower than the start: {band:?}"
        );
        assert_eq!(last, vec![0.0, 0.0, 1.0, 1.0]);
    }

    /// A constant speed with an outage: [`NoSpeed`] for `t` in `outage`.
    struct Outage {
        inner: ConstantSpeed,
        outage: std::ops::Range<f64>,
    }

    impl SpeedSource for Outage {
        fn at(&mut self, t_s: f64) -> Result<SpeedSample, SourceError> {
            if self.outage.contains(&t_s) {
                return Err(Box::new(NoSpeed {
                    t_s,
                    reason: "every sensor silent".into(),
                }));
            }
            self.inner.at(t_s)
        }
    }

    #[test]
    fn no_usable_speed_engages_its_own_fail_safe_until_a_speed_is_back() {
        for action in [FailSafe::Closed, FailSafe::Open, FailSafe::Hold] {
            let mut wall = Wall::new(80, 1.0);
            let mut cfg = config_edge_safe(&wall);
            cfg.no_speed = action;
            let mut c = Controller::new(cfg).unwrap();
            let mut speed = Outage {
                inner: ConstantSpeed::new(1.0, 0.0).unwrap(),
                outage: 2.0..2.5,
            };
            let mut log = Vec::new();
            c.run(&mut wall, &mut speed, &mut |s| {
                log.push((
                    s.kind,
                    s.t_s,
                    s.states.to_vec(),
                    s.fail_safe,
                    s.fail_safe_changed,
                    s.reason.map(String::from),
                ));
                Ok(())
            })
            .unwrap();
            let counters = c.counters();
            assert_eq!(counters.fail_safes, 1, "{action:?}");
            // Frames 40 ..= 49 (2.0 ..< 2.5 s) and the ticks between them.
            let during: Vec<_> = log.iter().filter(|s| s.0 == StepKind::NoSpeed).collect();
            assert_eq!(counters.no_speed as usize, during.len());
            assert!(
                during.len() > 10 && during.iter().all(|s| (2.0..2.5).contains(&s.1)),
                "{action:?}"
            );
            assert_eq!(counters.frames, 70, "the 10 frames without a speed are not processed");
            assert!(during[0].4 && during[0].3 == Some(action));
            assert_eq!(during[0].5.as_deref(), Some("every sensor silent"));
            let before = log.iter().rev().find(|s| s.1 < 2.0).unwrap().2.clone();
            assert_eq!(before, vec![0.0, 0.0, 1.0, 1.0]);
            let want = match action {
                FailSafe::Closed => vec![0.0; 4],
                FailSafe::Open => vec![1.0; 4],
                FailSafe::Hold => before.clone(),
            };
            assert!(during.iter().all(|s| s.2 == want && s.3 == Some(action)), "{action:?}");
            // The first step with a speed releases it.
            let after = log.iter().find(|s| s.1 >= 2.5).unwrap();
            assert!(after.4 && after.3.is_none(), "{after:?}");
            // The distance travelled through the outage is learnt when the speed is back and
            // counted with the fail-safe's states: the whole 3.95 m pass is there.
            assert!((c.stats().total_m() - 3.95).abs() < 1e-6, "{}", c.stats().total_m());
            let open_m = c.stats().nozzles()[0].open_m;
            match action {
                FailSafe::Open => assert!(
                    (open_m - 0.5).abs() < 0.01,
                    "nozzle 1 open in the outage only: {open_m}"
                ),
                _ => assert_eq!(open_m, 0.0),
            }
        }
    }
}
