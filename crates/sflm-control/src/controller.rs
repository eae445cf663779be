//! The real-time loop: frames and speed in, nozzle commands out.
//!
//! Per frame `k` (see the architecture sketch):
//! 1. the frame is converted to luma (Rec. 601) into a ring of the last `max_gap + 1` frames;
//! 2. the [`SearchPlanner`] chooses, at the current speed, the older frame `k − n` to pair with
//!    and the shifts to search;
//! 3. the [`ProjectionMatcher`] measures the shifts **from frame `k` to frame `k − n`** (so the
//!    map lies on the newest frame, whose colours the optional [`GreenMask`](sflm_core::GreenMask) reads; the image
//!    motion is therefore the reverse of the scene's forward motion);
//! 4. the [`CanopyMap`] keeps the cells in the canopy band, for the baseline measured by the
//!    odometer between the two frames, optionally AND-ed with the green mask;
//! 5. [`Zones::leaf_fractions`] gives each nozzle's leaf fraction, which the [`Decider`] turns
//!    into a plan at wall position `odometer(k)` (the centred band looks along the optical axis);
//! 6. the [`DelayLine`] commands each valve when its nozzle reaches that position.
//!
//! Below [`ControllerConfig::min_speed_mps`] nothing is matched and every nozzle is closed (a
//! standing or backing sprayer must not spray); the plan ahead of the nozzles is kept. A frame
//! that cannot be paired yet (the ring is still filling) or whose plan the band cannot hold
//! (too fast for the overlap) is counted and leaves the plan as it was.
//!
//! Every buffer is allocated in [`Controller::new`]; a frame in steady state allocates nothing.

use sflm_core::{
    CanopyMap, CanopyState, CanopyThreshold, Direction, Intrinsics, LumaView, MatchConfig, Matcher, ProjectionMatcher,
    SearchPlanner, SearchRange, SflmProfile, ShiftMap,
};
use thiserror::Error;

use crate::decision::{Decider, DecisionConfig, Transition};
use crate::delay::{DelayConfig, DelayLine};
use crate::error::{Error, check};
use crate::source::{FrameRef, FrameSource, SourceError, SpeedSample, SpeedSource};
use crate::stats::SprayStats;
use crate::zones::Zones;

/// Why the loop stopped.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum LoopError {
    /// The frame source failed.
    #[error("the frame source failed after frame {after:?}")]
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
    #[error("matching failed at frame {frame:?}")]
    Core {
        /// The frame, `None` at construction.
        frame: Option<u64>,
        /// The core's error.
        #[source]
        source: sflm_core::Error,
    },
    /// The controller's logic refused a configuration or an input.
    #[error("the controller failed at frame {frame:?}")]
    Control {
        /// The frame, `None` at construction.
        frame: Option<u64>,
        /// The controller's error.
        #[source]
        source: Error,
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

/// Everything the loop needs; [`ControllerConfig::new`] fills the paper's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// The camera; frames must have its size.
    pub intrinsics: Intrinsics,
    /// Image motion of the static scene from an older frame to a newer one, travelling forwards.
    pub direction: Direction,
    /// The canopy's distance band, metres from the camera.
    pub canopy: CanopyThreshold,
    /// Each nozzle's image rows.
    pub zones: Zones,
    /// How SfLM runs: matcher sizes, band, refinements, frame pairing, invalid cells, green mask
    /// (on the newest frame, paper §4.1). The ring holds `max_gap + 1` frames.
    pub sflm: SflmProfile,
    /// Threshold, hysteresis, margins, minimum lengths.
    pub decision: DecisionConfig,
    /// Camera-to-nozzle offset and valve latencies.
    pub delay: DelayConfig,
    /// Below this speed every nozzle is closed, m/s.
    pub min_speed_mps: f64,
}

impl ControllerConfig {
    /// The paper's matcher profile (§3.5: 200 px band, 16-px strips and windows, 3×3 median;
    /// 64 candidates, far edge shifting at least 16 px, frames up to 30 apart), the default
    /// decision, nozzles 0.5 m behind the camera with 50 ms valves, and nozzles closed below
    /// 0.1 m/s (a walking pace a tractor does not spray at).
    pub fn new(intrinsics: Intrinsics, direction: Direction, canopy: CanopyThreshold, zones: Zones) -> Self {
        Self {
            intrinsics,
            direction,
            canopy,
            zones,
            sflm: SflmProfile::paper(),
            decision: DecisionConfig::default(),
            delay: DelayConfig {
                offset_m: 0.5,
                open_latency_s: 0.05,
                close_latency_s: 0.05,
            },
            min_speed_mps: 0.1,
        }
    }
}

/// What one frame gave, borrowed from the controller until the next frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<'a> {
    /// The frame.
    pub index: u64,
    /// Its time, seconds.
    pub t_s: f64,
    /// Odometer at the frame, metres.
    pub odometer_m: f64,
    /// Speed at the frame, m/s.
    pub speed_mps: f64,
    /// The gap `n` of the pair matched at this frame, `None` when it was not matched.
    pub gap_frames: Option<usize>,
    /// Leaf fraction of each zone at the last matched frame, index 0 for nozzle 1.
    pub leaf_fractions: &'a [f64],
    /// What each nozzle applies from now on (after the delay line and the minimum-speed rule).
    pub states: &'a [f32],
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
}

/// One frame of the ring.
#[derive(Debug, Clone, Default)]
struct Slot {
    luma: Vec<u8>,
    odometer_m: f64,
}

/// The loop; see the [module documentation](self).
#[derive(Debug)]
pub struct Controller {
    config: ControllerConfig,
    matcher: ProjectionMatcher,
    planner: SearchPlanner,
    ring: Vec<Slot>,
    /// Frames pushed into the ring so far.
    pushed: usize,
    last_t_s: Option<f64>,
    last_index: Option<u64>,
    interval_s: Option<f64>,
    shifts: ShiftMap,
    canopy: CanopyMap,
    green: Vec<bool>,
    fractions: Vec<f64>,
    decider: Decider,
    plan: Vec<Transition>,
    delay: DelayLine,
    states: Vec<f32>,
    stats: SprayStats,
    counters: LoopCounters,
}

fn reverse(d: Direction) -> Direction {
    match d {
        Direction::Leftward => Direction::Rightward,
        Direction::Rightward => Direction::Leftward,
    }
}

impl Controller {
    /// A controller with every buffer allocated, or the first parameter out of range.
    pub fn new(config: ControllerConfig) -> Result<Self, LoopError> {
        let core = |source| LoopError::Core { frame: None, source };
        let control = |source| LoopError::Control { frame: None, source };
        check("min_speed_mps", config.min_speed_mps, 0.0, 100.0).map_err(control)?;
        check("max_gap", config.sflm.max_gap as f64, 1.0, 1000.0).map_err(control)?;
        let (w, h) = (config.intrinsics.width_px, config.intrinsics.height_px);
        let band = config.sflm.band();
        // Frame k is matched against the older frame k − n: content moves the other way.
        let direction = reverse(config.direction);
        let match_config = MatchConfig {
            search: SearchRange::default(),
            direction,
            band,
            refine: config.sflm.refine,
            ..MatchConfig::default()
        };
        let room_px = SearchPlanner::room_px(&band, w, direction).map_err(core)?;
        let match_config = MatchConfig {
            search: SearchRange::new(0, room_px.clamp(1, 63)).map_err(core)?,
            ..match_config
        };
        let matcher = ProjectionMatcher::new(config.sflm.projection, match_config).map_err(core)?;
        let grid = matcher.grid(w, h).map_err(core)?;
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
        let decider = Decider::new(config.decision, nozzles).map_err(control)?;
        let delay = DelayLine::new(config.delay, nozzles).map_err(control)?;
        let ring = (0..=config.sflm.max_gap)
            .map(|_| Slot {
                luma: vec![0; w * h],
                odometer_m: 0.0,
            })
            .collect();
        // Warm the map buffers up to the grid's size so that the first frames allocate nothing.
        let cells = grid.len();
        let shifts = ShiftMap::from_parts(
            grid,
            vec![0.0; cells],
            vec![0.0; cells],
            vec![sflm_core::CellStatus::Valid; cells],
        )
        .map_err(core)?;
        let mut canopy = CanopyMap::new();
        canopy.update(&shifts, 1.0, 1.0, config.canopy, config.sflm.policy);
        let green = vec![false; cells];
        Ok(Self {
            matcher,
            planner,
            ring,
            pushed: 0,
            last_t_s: None,
            last_index: None,
            interval_s: None,
            shifts,
            canopy,
            green,
            fractions,
            decider,
            plan: Vec::with_capacity(4 * nozzles),
            delay,
            states: vec![0.0; nozzles],
            stats: SprayStats::new(nozzles),
            counters: LoopCounters::default(),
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
        &self.canopy
    }

    /// The shift map of the last matched frame (on that frame, shifts towards the older one).
    pub fn shifts(&self) -> &ShiftMap {
        &self.shifts
    }

    /// Each nozzle's image rows.
    pub fn zones(&self) -> &Zones {
        &self.config.zones
    }

    /// Processes one frame with the speed at its time.
    pub fn process(&mut self, frame: &FrameRef<'_>, speed: SpeedSample) -> Result<Step<'_>, LoopError> {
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
        check("odometer_m", speed.odometer_m, f64::MIN, f64::MAX).map_err(control)?;
        if let Some(previous_s) = self.last_t_s {
            if !frame.t_s.is_finite() || frame.t_s <= previous_s {
                return Err(LoopError::Time {
                    frame: k,
                    t_s: frame.t_s,
                    previous_s,
                });
            }
            self.interval_s = Some(frame.t_s - previous_s);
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
        self.last_t_s = Some(frame.t_s);
        self.last_index = Some(k);
        self.counters.frames += 1;

        // Into the ring.
        let cap = self.ring.len();
        let head = self.pushed % cap;
        let slot = &mut self.ring[head];
        for (y, p) in slot.luma.iter_mut().zip(frame.rgb.chunks_exact(3)) {
            // Rec. 601 luma, as the evaluation's panorama computes it.
            *y = ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32 + 128) >> 8) as u8;
        }
        slot.odometer_m = speed.odometer_m;
        self.pushed += 1;

        let moving = speed.speed_mps >= self.config.min_speed_mps && speed.speed_mps > 0.0;
        let mut gap_frames = None;
        if !moving {
            self.counters.below_min_speed += 1;
        } else if let Some(interval_s) = self.interval_s {
            match self.planner.plan(speed.speed_mps, interval_s) {
                Ok(plan) if plan.gap_frames < self.pushed => {
                    let older = (head + cap - plan.gap_frames) % cap;
                    let baseline_m = speed.odometer_m - self.ring[older].odometer_m;
                    if baseline_m > 0.0 {
                        let a = LumaView::new(&self.ring[head].luma, w, h).map_err(core)?;
                        let b = LumaView::new(&self.ring[older].luma, w, h).map_err(core)?;
                        self.matcher.set_search(plan.search);
                        self.matcher.match_pair(&a, &b, &mut self.shifts).map_err(core)?;
                        let focal_px = self.config.intrinsics.focal_px;
                        self.canopy.update(
                            &self.shifts,
                            focal_px,
                            baseline_m,
                            self.config.canopy,
                            self.config.sflm.policy,
                        );
                        if let Some(mask) = &self.config.sflm.green {
                            mask.cells(frame.rgb, w, h, self.canopy.geometry(), &mut self.green)
                                .map_err(core)?;
                            self.canopy.apply_green(&self.green);
                        }
                        self.config
                            .zones
                            .leaf_fractions(&self.canopy, &mut self.fractions)
                            .map_err(control)?;
                        self.plan.clear();
                        self.decider
                            .update(speed.odometer_m, &self.fractions, &mut self.plan)
                            .map_err(control)?;
                        for t in &self.plan {
                            self.delay.plan(*t).map_err(control)?;
                        }
                        self.counters.matched += 1;
                        gap_frames = Some(plan.gap_frames);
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
        let commanded = self.delay.advance(speed.odometer_m, speed.speed_mps).map_err(control)?;
        if moving {
            self.states.copy_from_slice(commanded);
        } else {
            self.states.fill(0.0);
        }
        self.stats.record(frame.t_s, speed.odometer_m, &self.states);
        Ok(Step {
            index: k,
            t_s: frame.t_s,
            odometer_m: speed.odometer_m,
            speed_mps: speed.speed_mps,
            gap_frames,
            leaf_fractions: &self.fractions,
            states: &self.states,
        })
    }

    /// The ring slot of the frame `back` frames before the newest, if it was filled.
    fn ring_slot(&self, back: usize) -> Option<&Slot> {
        (back < self.pushed && back < self.ring.len()).then(|| {
            let cap = self.ring.len();
            &self.ring[(self.pushed - 1 - back) % cap]
        })
    }

    /// Runs the loop to the end of `frames`, calling `on_step` after every frame.
    pub fn run(
        &mut self,
        frames: &mut dyn FrameSource,
        speed: &mut dyn SpeedSource,
        on_step: &mut dyn FnMut(&Step<'_>) -> Result<(), SourceError>,
    ) -> Result<(), LoopError> {
        loop {
            let after = self.last_index;
            let frame = match frames.next_frame() {
                Ok(Some(frame)) => frame,
                Ok(None) => return Ok(()),
                Err(source) => return Err(LoopError::Frame { after, source }),
            };
            let sample = speed.at(frame.t_s).map_err(|source| LoopError::Speed {
                frame: frame.index,
                t_s: frame.t_s,
                source,
            })?;
            let step = self.process(&frame, sample)?;
            let index = step.index;
            on_step(&step).map_err(|source| LoopError::Sink { frame: index, source })?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::ConstantSpeed;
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
    }

    const F_PX: f64 = 200.0;
    const NEAR_M: f64 = 1.0;
    const FAR_M: f64 = 4.0;

    fn texture(x: f64, y: usize, salt: u64) -> u8 {
        // Value noise along x (1-px cells, linear interpolation), hashed per row band.
        let cell = x.floor() as i64;
        let h = |c: i64| {
            let mut v =
                (c as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((y / 4) as u64 * 0xBF58_476D_1CE4_E5B9) ^ salt;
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
            let x_m = self.speed_mps * t_s;
            for y in 0..self.height {
                let upper = y < self.height / 2 && x_m >= self.canopy_from_m;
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

    fn run(wall: &mut Wall, config: ControllerConfig, speed: f64) -> (Controller, Vec<Vec<f32>>) {
        let mut c = Controller::new(config).unwrap();
        let mut speed = ConstantSpeed::new(speed, 0.0).unwrap();
        let mut log = Vec::new();
        c.run(wall, &mut speed, &mut |s| {
            log.push(s.states.to_vec());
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
        assert!(counters.matched >= 55, "{counters:?}");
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
        let config = config(&wall);
        let (offset, margin) = (config.delay.offset_m, config.decision.margin_before_m);
        let latency_m = config.delay.open_latency_s * 1.0;
        let (_, log) = run(&mut wall, config, 1.0);
        let first_open = log.iter().position(|s| s[3] > 0.0).expect("nozzle 4 opens");
        // At frame k the odometer is k / 20 m; the nozzles face k / 20 − offset.
        let wall_m = first_open as f64 / 20.0 - offset;
        let want = 1.5 - margin - latency_m;
        assert!(
            (wall_m - want).abs() <= 0.05 + 1e-9,
            "opened at wall {wall_m} m, want ≈ {want}"
        );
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
}
