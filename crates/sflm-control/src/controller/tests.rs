//! The controller's tests: a synthetic wall of two textured planes seen by a moving camera.

use sflm_core::{Direction, Intrinsics, SflmProfile};

use super::*;
use crate::auto_canopy::AutoCanopyConfig;
use crate::controller::LivePace;
use crate::decision::Proportional;
use crate::device::NoSpeed;
use crate::source::{ConstantSpeed, FrameSource, SourceError, SpeedSource, Stalled, TrajectoryPoint, TrajectorySpeed};
use crate::test_support::texture;
use crate::zones::RowSpan;

mod commands;
mod switch;

/// Runs `c` over `wall` at its constant speed, frames and valve ticks in time order as the
/// run loop gives them, calling `before(c, t_s)` before each step (where the run loop drains
/// its commands and the work switch) and keeping `row(step)` of each.
fn drive_rows<R>(
    c: &mut Controller,
    wall: &mut Wall,
    before: &mut dyn FnMut(&mut Controller, f64),
    row: impl Fn(&Step<'_>) -> R,
) -> Vec<R> {
    let (v, tick_s) = (wall.speed_mps, c.config().tick_s);
    let at = |t: f64| SpeedSample {
        speed_mps: v,
        odometer_m: v * t,
    };
    let mut rows = Vec::new();
    let mut last: Option<f64> = None;
    while let Some(frame) = wall.next_frame().unwrap() {
        if let Some(mut t) = last {
            loop {
                t += tick_s;
                if t >= frame.t_s - 0.25 * tick_s {
                    break;
                }
                before(c, t);
                rows.push(row(&c.tick(t, at(t)).unwrap()));
            }
        }
        before(c, frame.t_s);
        rows.push(row(&c.process(&frame, at(frame.t_s)).unwrap()));
        last = Some(frame.t_s);
    }
    rows
}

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

/// What the tests read of a [`Step`], owned.
#[derive(Debug, Clone)]
struct Logged {
    kind: StepKind,
    index: u64,
    t_s: f64,
    odometer_m: f64,
    /// The step matched a pair (`gap_frames` is set).
    matched: bool,
    leaf_fractions: Vec<f64>,
    states: Vec<f32>,
    reason: Option<String>,
    fail_safe: Option<FailSafe>,
    fail_safe_changed: bool,
}

/// Runs `c` over `frames` at `speed`, logging every step.
fn log_run(
    c: &mut Controller,
    frames: &mut dyn FrameSource,
    speed: &mut dyn SpeedSource,
) -> Result<Vec<Logged>, LoopError> {
    let mut log = Vec::new();
    c.run(frames, speed, &mut |s| {
        log.push(Logged {
            kind: s.kind,
            index: s.index,
            t_s: s.t_s,
            odometer_m: s.odometer_m,
            matched: s.gap_frames.is_some(),
            leaf_fractions: s.leaf_fractions.to_vec(),
            states: s.states.to_vec(),
            reason: s.reason.map(String::from),
            fail_safe: s.fail_safe,
            fail_safe_changed: s.fail_safe_changed,
        });
        Ok(())
    })?;
    Ok(log)
}

/// The states at every frame.
fn run(wall: &mut Wall, config: ControllerConfig, speed: f64) -> (Controller, Vec<Vec<f32>>) {
    let (c, steps) = run_steps(wall, config, speed);
    let log = steps
        .into_iter()
        .filter(|s| s.kind == StepKind::Frame)
        .map(|s| s.states)
        .collect();
    (c, log)
}

/// Every step (frames and ticks) of a run at a constant `speed`.
fn run_steps(wall: &mut Wall, config: ControllerConfig, speed: f64) -> (Controller, Vec<Logged>) {
    let mut c = Controller::new(config).unwrap();
    let mut speed = ConstantSpeed::new(speed, 0.0).unwrap();
    let log = log_run(&mut c, wall, &mut speed).unwrap();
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
    // so they match with the cells alone; and on the whole band: the wall changes everywhere
    // in the frame at once, so a cell column does not look at its own stretch of it.
    config.sflm = SflmProfile {
        band_width_px: config.sflm.band_width_px,
        ..SflmProfile::full()
    };
    config.slice = false;
    let (offset, margin) = (config.delay.offset_m, config.decision.margin_before_m);
    let latency_m = config.delay.open_latency_s * 1.0;
    let (c, log) = run_steps(&mut wall, config, 1.0);
    let first_open = log.iter().find(|s| s.states[3] > 0.0).expect("nozzle 4 opens");
    // The nozzles face the odometer minus the offset. The canopy is seen at the first frame
    // past it (5 cm apart at 1 m/s and 20 fps); the valve is commanded at the tick (2 mm
    // apart) its latency ahead of that.
    let wall_m = first_open.odometer_m - offset;
    let want = 1.5 - margin - latency_m;
    assert!(
        wall_m >= want - 0.002 - 1e-9 && wall_m <= want + 0.05 + 0.002,
        "opened at wall {wall_m} m, want ≈ {want}"
    );
    // Ticks between frames 50 ms apart, every 2 ms: 24 per gap.
    assert_eq!(c.counters().ticks, 79 * 24);
    assert!(log.iter().any(|s| s.kind == StepKind::Tick && s.states[3] > 0.0));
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
    // `the_delay_line_opens_where_the_canopy_starts`): the cells alone, on the whole band.
    config.sflm = SflmProfile {
        band_width_px: config.sflm.band_width_px,
        ..SflmProfile::full()
    };
    config.slice = false;
    let (offset, lat_on, lat_off) = (
        config.delay.offset_m,
        config.delay.open_latency_s,
        config.delay.close_latency_s,
    );
    let decision = config.decision;
    let mut c = Controller::new(config).unwrap();
    let mut speed = TrajectorySpeed::new(points).unwrap();
    let steps = log_run(&mut c, &mut wall, &mut speed).unwrap();
    // Where the plan puts the edges: the same decision on the fractions of the matched
    // frames, each transition replacing what was planned at or after it.
    let mut decider = Decider::new(decision, 4).unwrap();
    let mut plan: Vec<(f64, f32)> = Vec::new();
    let mut out = Vec::new();
    for s in steps.iter().filter(|s| s.kind == StepKind::Frame && s.matched) {
        out.clear();
        decider.update(s.odometer_m, &s.leaf_fractions, &mut out).unwrap();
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
    // the command, on the true trajectory. Below the minimum speed (the stop) every nozzle
    // closes; the plan resumes where it was when the sprayer moves again.
    let mut truth = truth;
    let edges: Vec<_> = steps
        .windows(2)
        .filter(|w| (w[0].states[3] > 0.0) != (w[1].states[3] > 0.0))
        .map(|w| w[1].clone())
        .collect();
    let (on, off) = (&edges[0], &edges[edges.len() - 1]);
    let opened_m = truth.at(on.t_s + lat_on).unwrap().odometer_m - offset;
    let closed_m = truth.at(off.t_s + lat_off).unwrap().odometer_m - offset;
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
    assert!(on.t_s > 2.5 && on.t_s < 3.5, "opened at t = {} s", on.t_s);
    assert!(off.t_s > 4.5 && off.t_s < 5.5, "closed at t = {} s", off.t_s);
    assert_eq!(edges.len(), 4, "{edges:?}");
    // Speed falls below 0.1 m/s at 3.4 s and climbs above it at 4.6 s.
    assert!(edges[1].t_s >= 3.4 && edges[2].t_s <= 4.61, "{edges:?}");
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
        let log = log_run(&mut c, &mut wall, &mut speed).unwrap();
        let counters = c.counters();
        assert_eq!(counters.bad_frames, 6);
        assert_eq!(counters.fail_safes, 1);
        assert_eq!(counters.frames, 74);
        let skipped: Vec<_> = log.iter().filter(|s| s.kind == StepKind::Skipped).collect();
        assert_eq!(skipped.len(), 6);
        assert_eq!(skipped[0].reason.as_deref(), Some("frame40.png is corrupt"));
        // Frames 40, 41, 42 are tolerated; the 4th in a row (43) engages it.
        assert!(
            skipped[..3]
                .iter()
                .all(|s| s.fail_safe.is_none() && !s.fail_safe_changed)
        );
        assert!(
            skipped[3].fail_safe_changed && skipped[3].fail_safe == Some(fail_safe),
            "{fail_safe:?}"
        );
        let before = log.iter().rev().find(|s| s.index == 39).unwrap().states.clone();
        assert_eq!(
            before,
            vec![0.0, 0.0, 1.0, 1.0],
            "the upper nozzles open before the outage"
        );
        let during: Vec<_> = log.iter().filter(|s| s.fail_safe.is_some()).collect();
        assert!(!during.is_empty());
        for s in &during {
            let want = match fail_safe {
                FailSafe::Closed => vec![0.0; 4],
                FailSafe::Open => vec![1.0; 4],
                FailSafe::Hold => before.clone(),
            };
            assert_eq!(s.states, want, "{fail_safe:?}");
        }
        // The next good frame releases it.
        let release = log.iter().find(|s| s.kind == StepKind::Frame && s.index == 46).unwrap();
        assert!(release.fail_safe_changed && release.fail_safe.is_none());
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
        let log =
            log_run(&mut c, &mut source, &mut speed).unwrap_or_else(|e| panic!("{fault:?}: the run must go on: {e}"));
        let counters = c.counters();
        assert_eq!((counters.bad_frames, counters.fail_safes), (6, 1), "{fault:?}");
        let skipped: Vec<_> = log.iter().filter(|s| s.kind == StepKind::Skipped).collect();
        assert_eq!(skipped.len(), 6, "{fault:?}");
        assert!(
            skipped[0].reason.as_deref().unwrap().contains(word),
            "{fault:?}: {:?}",
            skipped[0].reason
        );
        // The 4th in a row closes every nozzle; the next good frame releases the fail-safe.
        assert_eq!(skipped[3].fail_safe, Some(FailSafe::Closed), "{fault:?}");
        assert!(skipped[3..].iter().all(|s| s.states == [0.0; 4]), "{fault:?}");
        let after = log.iter().find(|s| s.kind == StepKind::Frame && s.index == 46).unwrap();
        assert_eq!(after.fail_safe, None, "{fault:?}");
        // The upper nozzles open again once the pairs are whole (the skipped frames were
        // never pushed into the ring, so frame 46 pairs with frames before 40).
        assert_eq!(log.last().unwrap().states, [0.0, 0.0, 1.0, 1.0], "{fault:?}");
    }
}

#[test]
fn a_stalled_source_closes_the_nozzles_at_once_until_the_next_frame() {
    let wall = Wall::new(80, 1.0);
    let mut c = Controller::new(config_edge_safe(&wall)).unwrap();
    let mut source = Faulty::new(wall, Fault::Stall, 40..41, 3);
    let mut speed = ConstantSpeed::new(1.0, 0.0).unwrap();
    let log = log_run(&mut c, &mut source, &mut speed).unwrap();
    let stalls: Vec<_> = log.iter().filter(|s| s.kind == StepKind::Stalled).collect();
    assert_eq!(stalls.len(), 3);
    let before = log
        .iter()
        .rev()
        .find(|s| s.kind == StepKind::Frame && s.index == 39)
        .unwrap();
    assert_eq!(before.states, [0.0, 0.0, 1.0, 1.0]);
    // The first timeout engages it (once), with the valves' clock where it was.
    assert!(stalls[0].fail_safe_changed && stalls[0].fail_safe == Some(FailSafe::Closed));
    assert!(
        stalls
            .iter()
            .all(|s| s.states == [0.0; 4] && s.t_s <= 39.0 / 15.0 + 0.01)
    );
    assert!(!stalls[1].fail_safe_changed && !stalls[2].fail_safe_changed);
    let counters = c.counters();
    assert_eq!((counters.stalls, counters.fail_safes, counters.bad_frames), (1, 1, 0));
    let next = log.iter().find(|s| s.kind == StepKind::Frame && s.index == 40).unwrap();
    assert!(
        next.fail_safe_changed && next.fail_safe.is_none(),
        "released by the next frame"
    );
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
    let log = log_run(&mut c, &mut wall, &mut speed).unwrap();
    // The wall does not change along the row: the duty applied at the end is the one the
    // leaf fraction gives, in 5 % steps.
    let last = log.iter().rev().find(|s| s.kind == StepKind::Frame).unwrap();
    let (fractions, states) = (&last.leaf_fractions, &last.states);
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
    let log = log_run(&mut c, &mut wall, &mut speed).unwrap();
    assert!(c.canopy_tracked());
    let band = c.canopy_band();
    assert!(band.near_m < NEAR_M && band.far_m > NEAR_M, "{band:?}");
    assert!(
        band.near_m > 0.6 && band.far_m < 1.6,
        "narrower than the start: {band:?}"
    );
    assert_eq!(log.last().unwrap().states, vec![0.0, 0.0, 1.0, 1.0]);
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
        let log = log_run(&mut c, &mut wall, &mut speed).unwrap();
        let counters = c.counters();
        assert_eq!(counters.fail_safes, 1, "{action:?}");
        // Frames 40 ..= 49 (2.0 ..< 2.5 s) and the ticks between them.
        let during: Vec<_> = log.iter().filter(|s| s.kind == StepKind::NoSpeed).collect();
        assert_eq!(counters.no_speed as usize, during.len());
        assert!(
            during.len() > 10 && during.iter().all(|s| (2.0..2.5).contains(&s.t_s)),
            "{action:?}"
        );
        assert_eq!(counters.frames, 70, "the 10 frames without a speed are not processed");
        assert!(during[0].fail_safe_changed && during[0].fail_safe == Some(action));
        assert_eq!(during[0].reason.as_deref(), Some("every sensor silent"));
        let before = log.iter().rev().find(|s| s.t_s < 2.0).unwrap().states.clone();
        assert_eq!(before, vec![0.0, 0.0, 1.0, 1.0]);
        let want = match action {
            FailSafe::Closed => vec![0.0; 4],
            FailSafe::Open => vec![1.0; 4],
            FailSafe::Hold => before.clone(),
        };
        assert!(
            during.iter().all(|s| s.states == want && s.fail_safe == Some(action)),
            "{action:?}"
        );
        // The first step with a speed releases it.
        let after = log.iter().find(|s| s.t_s >= 2.5).unwrap();
        assert!(after.fail_safe_changed && after.fail_safe.is_none(), "{after:?}");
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

/// [`Wall`] delivered as a camera does, each frame at its time on the wall clock from the first
/// call, and with a pause of `pause` before frame `paused`.
struct LiveWall {
    wall: Wall,
    start: Option<std::time::Instant>,
    paused: u64,
    pause: std::time::Duration,
}

impl FrameSource for LiveWall {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let start = *self.start.get_or_insert_with(std::time::Instant::now);
        let k = self.wall.next;
        let mut due = start + std::time::Duration::from_secs_f64(k as f64 / self.wall.fps);
        if k >= self.paused {
            due += self.pause;
        }
        std::thread::sleep(due.saturating_duration_since(std::time::Instant::now()));
        self.wall.next_frame()
    }
}

/// Runs `frames` live (read on their own thread, frame timeout `timeout`), logging every step
/// with the wall instant it was given out.
fn live_run(
    c: &mut Controller,
    frames: impl FrameSource + Send + 'static,
    pace: LivePace,
    timeout: Option<std::time::Duration>,
) -> Vec<(std::time::Instant, Logged)> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut p = crate::Prefetch::spawn(Box::new(frames), stop, timeout).unwrap();
    let mut speed = ConstantSpeed::new(1.0, 0.0).unwrap();
    let mut log = Vec::new();
    c.run_live(&mut p, &mut speed, pace, &mut || {}, &mut |s| {
        log.push((
            std::time::Instant::now(),
            Logged {
                kind: s.kind,
                index: s.index,
                t_s: s.t_s,
                odometer_m: s.odometer_m,
                matched: s.gap_frames.is_some(),
                leaf_fractions: s.leaf_fractions.to_vec(),
                states: s.states.to_vec(),
                reason: s.reason.map(String::from),
                fail_safe: s.fail_safe,
                fail_safe_changed: s.fail_safe_changed,
            },
        ));
        Ok(())
    })
    .unwrap();
    log
}

/// The wall time between two steps given out: its median and its longest, and where that was.
/// The machine that runs the tests is shared: a step the scheduler delays shows in the longest
/// gap, not in the median.
fn gaps(log: &[(std::time::Instant, Logged)]) -> (f64, f64, usize) {
    let mut g: Vec<(f64, usize)> = log
        .windows(2)
        .enumerate()
        .map(|(i, w)| ((w[1].0 - w[0].0).as_secs_f64(), i))
        .collect();
    let (longest, at) = g.iter().copied().fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
    g.sort_by(|a, b| a.0.total_cmp(&b.0));
    (g[(g.len() - 1) / 2].0, longest, at)
}

/// The longest gap allowed on the shared test machine (the tests run in parallel with others'
/// builds): far below the 300 ms pauses the frames take, and a board's timeout of three 100 ms
/// heartbeats.
const LONGEST_GAP_S: f64 = 0.1;

#[test]
fn valve_ticks_keep_their_period_while_live_input_pauses() {
    let wall = Wall::new(30, 1.0);
    let cfg = config_edge_safe(&wall);
    let tick_s = cfg.tick_s;
    let mut c = Controller::new(cfg).unwrap();
    let source = LiveWall {
        wall,
        start: None,
        paused: 15,
        pause: std::time::Duration::from_millis(300),
    };
    let log = live_run(
        &mut c,
        source,
        LivePace::AsTheyCome,
        Some(std::time::Duration::from_millis(500)),
    );
    // Through the 300 ms pause (under the frame timeout) the ticks go on on the clock, each
    // a tick after the last: the valves follow the odometer and the outputs their heartbeat.
    let (median, longest, at) = gaps(&log);
    assert!(
        median < tick_s + 0.005 && longest < LONGEST_GAP_S,
        "median {median} s, {longest} s without a step at step {at}: {:?}",
        &log[at.saturating_sub(2)..(at + 3).min(log.len())]
    );
    let pause: Vec<_> = log
        .iter()
        .filter(|(_, s)| s.kind == StepKind::Tick && (0.72..0.98).contains(&s.t_s))
        .collect();
    assert!(pause.len() > 100, "{} ticks in the pause", pause.len());
    assert!(pause.windows(2).all(|w| w[1].1.odometer_m > w[0].1.odometer_m));
    assert_eq!(c.counters().frames, 30);
    assert_eq!(c.counters().stalls, 0);
    // Steps in time order, frames late behind the clock included.
    assert!(log.windows(2).all(|w| w[1].1.t_s >= w[0].1.t_s));
}

#[test]
fn a_live_stall_engages_the_fail_safe_on_the_clock_and_the_ticks_go_on() {
    let wall = Wall::new(20, 1.0);
    let cfg = config_edge_safe(&wall);
    let mut c = Controller::new(cfg).unwrap();
    let source = LiveWall {
        wall,
        start: None,
        paused: 10,
        pause: std::time::Duration::from_millis(400),
    };
    let log = live_run(
        &mut c,
        source,
        LivePace::AsTheyCome,
        Some(std::time::Duration::from_millis(150)),
    );
    let stall = log
        .iter()
        .position(|(_, s)| s.kind == StepKind::Stalled)
        .expect("a stall");
    let (at, s) = &log[stall];
    assert!(s.fail_safe_changed && s.fail_safe == Some(FailSafe::Closed));
    // The stall came on the clock: 150 ms after the last frame step before it.
    let last_frame = log[..stall]
        .iter()
        .rev()
        .find(|(_, s)| s.kind == StepKind::Frame)
        .unwrap();
    let waited = *at - last_frame.0;
    assert!((0.14..0.2).contains(&waited.as_secs_f64()), "{waited:?}");
    // Ticks after it, every nozzle closed, until the next frame.
    let next_frame = stall
        + log[stall..]
            .iter()
            .position(|(_, s)| s.kind == StepKind::Frame)
            .unwrap();
    let ticks = &log[stall + 1..next_frame];
    assert!(ticks.len() > 50 && ticks.iter().all(|(_, s)| s.states == vec![0.0; 4]));
    assert_eq!(c.counters().stalls, 1);
}

#[test]
fn a_file_played_in_real_time_is_held_to_its_frames_times_with_ticks_between() {
    let wall = Wall::new(10, 1.0);
    let cfg = config_edge_safe(&wall);
    let mut c = Controller::new(cfg).unwrap();
    let start = std::time::Instant::now();
    let log = live_run(&mut c, wall, LivePace::Hold, None);
    let took = start.elapsed().as_secs_f64();
    // 10 frames at 20 fps: 0.45 s from the first to the last, the reader as fast as it goes.
    assert!((0.44..0.45 + LONGEST_GAP_S).contains(&took), "{took}");
    let (median, longest, _) = gaps(&log);
    assert!(median < 0.002 + 0.005 && longest < LONGEST_GAP_S, "{median} {longest}");
    let frames: Vec<_> = log.iter().filter(|(_, s)| s.kind == StepKind::Frame).collect();
    for (at, s) in &frames {
        let late = (*at - start).as_secs_f64() - s.t_s;
        assert!(
            (0.0..LONGEST_GAP_S).contains(&late),
            "frame {} at {late} s of its time",
            s.index
        );
    }
}
