//! Regression test: a steady stream of frames, and the speed fusion's ticks, allocate nothing
//! on the heap.
//!
//! A counting global allocator (a wrapper over [`System`]) counts `alloc`, `alloc_zeroed` and
//! `realloc` calls made on the current thread while counting is switched on, which it is only
//! around [`Controller::process`]. The controller is warmed up first (the ring filled, nozzles
//! opened and closed, the speed over its whole range, a slow-down below the minimum speed), then
//! [`COUNTED`] more frames, with nozzle transitions and speed changes, must allocate nothing;
//! so must the loop's look at its command queue before each step, when nothing was sent.
//!
//! The scene is synthetic and generated in the test into a buffer allocated once: a textured
//! leaf plane [`NEAR_M`] away over the upper half of the image, present along the row in
//! stretches of 0.6 m every 1.5 m, in front of a textured plane [`FAR_M`] away (the row behind).
//!
//! The fusion is asked for the speed at every valve tick (2 ms); its ticks are counted around
//! [`SpeedFusion::push`] and [`SpeedSource::at`] over passes in which sensors drop out, slip,
//! disagree and come back, so that every event is logged while counting.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use sflm_control::test_support::texture;
use sflm_control::{
    ActiveSource, AutoCanopyConfig, CanopyTracker, Command, Controller, ControllerConfig, FrameRef, FusionConfig,
    FusionEventKind, GeoFix, RowSpan, SensorConfig, SensorEvent, SensorMessage, SpeedFusion, SpeedReading, SpeedSample,
    SpeedSource, Zones, command_queue,
};
use sflm_core::{CanopyThreshold, CellStatus, Direction, GreenMask, GridGeometry, Intrinsics, ShiftMap};

/// Counts allocations of the threads that switched counting on.
struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: an allocation during thread teardown, after the slots are gone, is not ours.
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded unchanged to `System`, which upholds `GlobalAlloc`'s
// contract; the counting touches only const-initialised thread-locals without destructors,
// which never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: the caller's guarantees for `layout` are passed on as they are.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: `ptr` was allocated by `System` through this wrapper with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` through this wrapper with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` with counting on; returns its result and the allocations it made.
fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.with(Cell::get) - before)
}

const WIDTH: usize = 320;
const HEIGHT: usize = 240;
const F_PX: f64 = 250.0;
const FPS: f64 = 20.0;
const NEAR_M: f64 = 1.0;
const FAR_M: f64 = 4.0;
const NOZZLES: usize = 10;
/// Frames before counting: the ring (31 frames) and two cycles of the speed profile.
const WARM_UP: u64 = 300;
/// Frames counted.
const COUNTED: u64 = 300;

/// Leaves on the near plane at wall position `x_m`: 0.6 m of leaves every 1.5 m.
fn leafy(x_m: f64) -> bool {
    x_m.rem_euclid(1.5) < 0.6
}

/// Renders the camera at odometer `x_m` into `rgb` (allocated by the caller). Mirrored pinhole
/// so that content moves rightward as the camera travels: `X = x_cam − (u − cx)·Z/f`.
fn render(x_m: f64, rgb: &mut [u8]) {
    let cx = WIDTH as f64 / 2.0;
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            let at = |z: f64| x_m - (x as f64 + 0.5 - cx) * z / F_PX;
            let near = y < HEIGHT / 2 && leafy(at(NEAR_M));
            let (z, salt) = if near { (NEAR_M, 1) } else { (FAR_M, 2) };
            // 3-px texture cells at the plane's distance.
            let v = texture(at(z) * F_PX / z / 3.0, y, salt);
            let i = (y * WIDTH + x) * 3;
            // Leaves green, the row behind greyer, so the green mask has work to do.
            (rgb[i], rgb[i + 1], rgb[i + 2]) = if near { (v / 3, v, v / 4) } else { (v, v, v) };
        }
    }
}

/// Speed at frame `k`: 1 ± 0.3 m/s with a 2 s period, and a slow-down to 0.05 m/s (below the
/// minimum speed) for 10 frames every 150.
fn speed_mps(k: u64) -> f64 {
    if (120..130).contains(&(k % 150)) {
        0.05
    } else {
        1.0 + 0.3 * (std::f64::consts::TAU * k as f64 / 40.0).sin()
    }
}

fn config(green: bool) -> ControllerConfig {
    let q = HEIGHT as f64 / NOZZLES as f64;
    let spans: Vec<RowSpan> = (0..NOZZLES)
        .map(|i| RowSpan {
            top_px: (NOZZLES - 1 - i) as f64 * q,
            bottom_px: (NOZZLES - i) as f64 * q,
        })
        .collect();
    let zones = Zones::from_rows(&spans, HEIGHT).unwrap();
    let k = Intrinsics::new(F_PX, WIDTH as f64 / 2.0, HEIGHT as f64 / 2.0, WIDTH, HEIGHT).unwrap();
    let mut c = ControllerConfig::new(k, Direction::Rightward, CanopyThreshold::new(0.7, 1.5).unwrap(), zones);
    c.sflm.green = green.then(GreenMask::default);
    c
}

/// Valve ticks per frame interval (the loop's 2 ms at 15 fps would be 33).
const TICKS: usize = 8;

/// Warms a controller up, then counts the allocations of [`COUNTED`] frames and the valve
/// ticks between them, each step after a drain of the (empty) command queue.
fn steady_state_allocations(green: bool) -> u64 {
    let mut controller = Controller::new(config(green)).unwrap();
    let (commands, queue) = command_queue(16).unwrap();
    // A command in the warm-up: what it allocates (the log) is allocated by then.
    commands.send(Command::Master(sflm_control::Master::Auto)).unwrap();
    let mut refused = false;
    let mut rgb = vec![0u8; WIDTH * HEIGHT * 3];
    let mut odometer_m = 0.0;
    let (mut total, mut opened, mut closed) = (0u64, 0usize, 0usize);
    let mut previous = [0.0f32; NOZZLES];
    let mut matched_at_start = 0;
    for k in 0..WARM_UP + COUNTED {
        if k == WARM_UP {
            matched_at_start = controller.counters().matched;
            assert!(
                controller.stats().nozzles().iter().any(|n| n.open_m > 0.0),
                "the warm-up opened a nozzle"
            );
        }
        let v = speed_mps(k);
        let previous_odometer_m = odometer_m;
        if k > 0 {
            odometer_m += v / FPS;
        }
        render(odometer_m, &mut rgb);
        let frame = FrameRef {
            index: k,
            t_s: k as f64 / FPS,
            rgb: &rgb,
            width_px: WIDTH,
            height_px: HEIGHT,
        };
        let speed = SpeedSample {
            speed_mps: v,
            odometer_m,
        };
        let (states, n) = counted(|| {
            // The loop's valve ticks between the previous frame and this one.
            if k > 0 {
                for j in 1..TICKS {
                    let f = j as f64 / TICKS as f64;
                    let sample = SpeedSample {
                        speed_mps: v,
                        odometer_m: previous_odometer_m + f * (odometer_m - previous_odometer_m),
                    };
                    let t_s = (k as f64 - 1.0 + f) / FPS;
                    controller.drain_commands(&queue, t_s, &mut |r| refused |= r.is_err());
                    controller.tick(t_s, sample).unwrap();
                }
            }
            controller.drain_commands(&queue, frame.t_s, &mut |r| refused |= r.is_err());
            let step = controller.process(&frame, speed).unwrap();
            let mut s = [0.0f32; NOZZLES];
            s.copy_from_slice(step.states);
            s
        });
        if k >= WARM_UP {
            total += n;
            for (now, before) in states.iter().zip(&previous) {
                opened += (*now > 0.0 && *before == 0.0) as usize;
                closed += (*now == 0.0 && *before > 0.0) as usize;
            }
        }
        previous = states;
    }
    assert!(!refused && controller.counters().commands == 1);
    let matched = controller.counters().matched - matched_at_start;
    assert!(matched >= 100, "only {matched} frames matched while counting");
    assert!(
        opened >= 2 && closed >= 2,
        "the counted frames opened {opened} and closed {closed} nozzles; the test needs transitions"
    );
    total
}

#[test]
fn a_warmed_up_controller_allocates_nothing_per_frame() {
    assert_eq!(steady_state_allocations(false), 0, "heap allocations while counting");
}

#[test]
fn a_warmed_up_controller_with_the_green_mask_allocates_nothing_per_frame() {
    assert_eq!(steady_state_allocations(true), 0, "heap allocations while counting");
}

#[test]
fn the_canopy_tracker_allocates_nothing_per_update() {
    // Two planes, f·b = 60 px·m: the wall at 1.5 m (40 px) on 60 % of the cells, the row
    // behind at 4 m (15 px) on the rest; a second map with the wall at 1.0 m for the jumps.
    // The paper's projection grid: 16-px windows and strips every 4 px.
    let grid = GridGeometry::regular(50, 120, 0, (16, 16), (4, 4));
    let maps: Vec<ShiftMap> = [40.0f32, 60.0]
        .iter()
        .map(|&near| {
            let shifts = (0..grid.len())
                .map(|i| if i % 5 < 3 { near + (i % 7) as f32 - 3.0 } else { 15.0 })
                .collect();
            ShiftMap::from_parts(grid, shifts, vec![0.0; grid.len()], vec![CellStatus::Valid; grid.len()]).unwrap()
        })
        .collect();
    let mut tracker = CanopyTracker::new(AutoCanopyConfig::default()).unwrap();
    let (bands, n) = counted(|| {
        let mut given = 0;
        for k in 0..200 {
            // Mostly the wall at 1.5 m, single-frame jumps, then a lasting change at 1.0 m.
            let map = &maps[usize::from(k % 17 == 0 || k >= 150)];
            given += usize::from(tracker.update(map, 600.0, 0.1).is_some());
        }
        given
    });
    assert_eq!(n, 0, "heap allocations while counting");
    assert!(bands > 190, "{bands}");
    let band = tracker.current().unwrap();
    assert!(((band.near_m * band.far_m).sqrt() - 1.0).abs() < 0.05, "{band:?}");
}

/// The fusion's tick, seconds: the loop's valve ticks.
const FUSION_TICK_S: f64 = 0.002;
/// One pass of the fusion's scenario, seconds; the first pass warms up, the next are counted.
const PASS_S: f64 = 30.0;
/// Passes counted after the warm-up pass.
const PASSES_COUNTED: usize = 2;

/// What the sensors do at `u` seconds into a pass: the true speed, the encoder's factor (slip),
/// whether the encoder, GPS and optical camera report, and the optical speed.
struct Scenario {
    speed_mps: f64,
    encoder_factor: f64,
    encoder: bool,
    gps: bool,
    optical: Option<f64>,
}

fn scenario(u: f64) -> Scenario {
    // A step to 3 m/s that every sensor sees at once (the filter restarts), and back at the
    // start of the next pass.
    let speed_mps = if u >= 23.0 { 3.0 } else { 2.0 };
    // Total silence: encoder, optical and GPS drop out in turn, the constant takes over.
    let silent = (26.0..28.5).contains(&u);
    Scenario {
        speed_mps,
        // 15 % wheel slip.
        encoder_factor: if (5.0..8.0).contains(&u) { 1.15 } else { 1.0 },
        // Lost at 20 s, restored at 22 s (the backend's events), silent in between.
        encoder: !silent && !(20.0..22.0).contains(&u),
        // A GPS outage beyond its 1.5 s timeout.
        gps: !silent && !(10.0..13.0).contains(&u),
        // The optical estimate disagrees (a wrong canopy distance) for 3 s.
        optical: (!silent).then_some(if (15.0..18.0).contains(&u) {
            speed_mps * 1.3
        } else {
            speed_mps
        }),
    }
}

fn message(
    sensor: usize,
    t_s: f64,
    speed_mps: Option<f64>,
    odometer_m: Option<f64>,
    fix: Option<GeoFix>,
) -> SensorMessage {
    SensorMessage {
        sensor,
        t_s,
        event: SensorEvent::Reading(SpeedReading {
            t_s,
            speed_mps,
            odometer_m,
            fix,
        }),
    }
}

#[test]
fn the_speed_fusion_allocates_nothing_per_tick_through_dropouts_slip_and_recoveries() {
    let sensors = vec![
        SensorConfig::encoder("enc"),
        SensorConfig::gps("gps"),
        SensorConfig::optical("cam"),
        SensorConfig::constant("fallback", 1.0),
    ];
    let mut fusion = SpeedFusion::new(FusionConfig::default(), sensors, None).unwrap();
    // The backend's reasons, made before counting (a device's thread makes them, not the tick).
    let mut reasons: Vec<String> = (0..=PASSES_COUNTED)
        .map(|p| format!("gpiochip0 closed (pass {p})"))
        .collect();
    let fix = GeoFix {
        lat_deg: 46.2,
        lon_deg: 6.1,
        course_deg: Some(90.0),
    };
    let ticks_per_pass = (PASS_S / FUSION_TICK_S).round() as usize;
    let mut encoder_m = 0.0;
    let mut allocations = 0;
    let mut kinds: Vec<FusionEventKind> = Vec::new();
    let mut active = Vec::new();
    let mut answered = 0usize;
    for pass in 0..=PASSES_COUNTED {
        for k in 0..ticks_per_pass {
            let u = k as f64 * FUSION_TICK_S;
            let t = pass as f64 * PASS_S + u;
            let s = scenario(u);
            if k > 0 {
                encoder_m += FUSION_TICK_S * s.speed_mps * s.encoder_factor;
            }
            // Encoder at 100 Hz, optical at 15 fps, GPS at 5 Hz (its fix describes 0.1 s ago).
            let mut messages: [Option<SensorMessage>; 4] = [None, None, None, None];
            if s.encoder && k % 5 == 0 {
                messages[0] = Some(message(
                    0,
                    t,
                    Some(s.speed_mps * s.encoder_factor),
                    Some(encoder_m),
                    None,
                ));
            }
            if s.gps && k % 100 == 0 {
                let v = scenario((u - 0.1).max(0.0)).speed_mps;
                messages[1] = Some(message(1, t, Some(v), None, Some(fix)));
            }
            if let Some(v) = s.optical
                && k % 33 == 0
            {
                messages[2] = Some(message(2, t, Some(v), None, None));
            }
            if k == (20.0 / FUSION_TICK_S) as usize {
                let reason = reasons.pop().unwrap();
                messages[3] = Some(SensorMessage {
                    sensor: 0,
                    t_s: t,
                    event: SensorEvent::Lost { reason },
                });
            } else if k == (22.0 / FUSION_TICK_S) as usize {
                messages[3] = Some(SensorMessage {
                    sensor: 0,
                    t_s: t,
                    event: SensorEvent::Restored,
                });
            }
            let (sample, n) = counted(|| {
                for m in messages.iter_mut().filter_map(Option::take) {
                    fusion.push(m);
                }
                fusion.at(t).map(|s| s.speed_mps)
            });
            // The log is drained outside counting: the caller's copy of it is the caller's.
            let events = fusion.drain_events();
            if pass > 0 {
                allocations += n;
                answered += usize::from(sample.is_ok());
                kinds.extend(events.into_iter().map(|e| e.kind));
                active.push(fusion.active());
            }
        }
    }
    assert_eq!(allocations, 0, "heap allocations while counting");
    assert_eq!(answered, PASSES_COUNTED * ticks_per_pass, "every tick has a speed");
    let seen = |want: &dyn Fn(&FusionEventKind) -> bool| kinds.iter().filter(|k| want(k)).count();
    for (name, n) in [
        ("dropped", seen(&|k| *k == FusionEventKind::Dropped)),
        ("restored", seen(&|k| *k == FusionEventKind::Restored)),
        ("out-voted", seen(&|k| matches!(k, FusionEventKind::OutVoted { .. }))),
        ("readmitted", seen(&|k| *k == FusionEventKind::Readmitted)),
        (
            "slip begins",
            seen(&|k| matches!(k, FusionEventKind::SlipBegins { .. })),
        ),
        ("slip ends", seen(&|k| *k == FusionEventKind::SlipEnds)),
        (
            "reference reset",
            seen(&|k| matches!(k, FusionEventKind::ReferenceReset { .. })),
        ),
        (
            "active source",
            seen(&|k| matches!(k, FusionEventKind::ActiveSource { .. })),
        ),
        (
            "device lost",
            seen(&|k| matches!(k, FusionEventKind::DeviceLost { .. })),
        ),
        ("device restored", seen(&|k| *k == FusionEventKind::DeviceRestored)),
    ] {
        assert!(
            n >= PASSES_COUNTED,
            "{name}: {n} events while counting, want one per pass"
        );
    }
    for source in [
        ActiveSource::Encoder(0),
        ActiveSource::Reference,
        ActiveSource::Constant(3),
    ] {
        assert!(active.contains(&source), "the odometer never followed {source:?}");
    }
}

#[test]
fn the_counting_allocator_counts() {
    let (v, n) = counted(|| vec![1u8; 100]);
    assert_eq!((v.len(), n), (100, 1));
}
