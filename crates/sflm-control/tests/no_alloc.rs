//! Regression test: a steady stream of frames allocates nothing on the heap.
//!
//! A counting global allocator (a wrapper over [`System`]) counts `alloc`, `alloc_zeroed` and
//! `realloc` calls made on the current thread while counting is switched on, which it is only
//! around [`Controller::process`]. The controller is warmed up first (the ring filled, nozzles
//! opened and closed, the speed over its whole range, a slow-down below the minimum speed), then
//! [`COUNTED`] more frames, with nozzle transitions and speed changes, must allocate nothing.
//!
//! The scene is synthetic and generated in the test into a buffer allocated once: a textured
//! leaf plane [`NEAR_M`] away over the upper half of the image, present along the row in
//! stretches of 0.6 m every 1.5 m, in front of a textured plane [`FAR_M`] away (the row behind).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use sflm_control::{
    AutoCanopyConfig, CanopyTracker, Controller, ControllerConfig, FrameRef, RowSpan, SpeedSample, Zones,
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

/// Value noise along x (1-unit cells, linear interpolation), hashed per 4-row band and plane.
fn texture(x: f64, y: usize, salt: u64) -> u8 {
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
/// ticks between them.
fn steady_state_allocations(green: bool) -> u64 {
    let mut controller = Controller::new(config(green)).unwrap();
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
                    controller.tick((k as f64 - 1.0 + f) / FPS, sample).unwrap();
                }
            }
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
    let grid = GridGeometry {
        cols: 50,
        rows: 120,
        first_x_px: 8.0,
        first_y_px: 8.0,
        pitch_x_px: 4.0,
        pitch_y_px: 4.0,
        footprint_w_px: 16.0,
        footprint_h_px: 16.0,
    };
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

#[test]
fn the_counting_allocator_counts() {
    let (v, n) = counted(|| vec![1u8; 100]);
    assert_eq!((v.len(), n), (100, 1));
}
