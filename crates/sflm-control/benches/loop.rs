//! Criterion bench of the controller's whole per-frame loop, [`Controller::process`], on
//! simulated frames, with its peer (the bare matcher) and its stages measured in the same run.
//!
//! `cargo bench -p sflm-control --bench loop` — one group per row of [`CASES`]. Every case
//! renders [`FRAMES`] frames of a seeded `june` pass (2 m/s, 15 fps, 10 nozzles over the
//! canopy's height, the scene's own canopy band, [`SflmProfile::paper`]) into memory before
//! timing, then cycles through them with increasing time and odometer so that the loop stays in
//! steady state: the ring is full, every frame is matched (frame `k` against `k − 1` at this
//! speed: the far edge shifts more than the profile's 16 px), nozzles open and close. One frame
//! in [`FRAMES`] (the wrap from the last frame back to the first) pairs two unrelated frames:
//! the work is the same, only its shifts are noise.
//!
//! Entries of each group, all one frame per iteration:
//! * `loop` — `Controller::process`: luma, pairing, matching, canopy map, green mask when the
//!   case has it, zones, decision, delay line, statistics;
//! * `match_pair` — the peer: `ProjectionMatcher::match_pair` alone on the same luma frames with
//!   the configuration the controller builds (reversed direction, band, refinements, the
//!   planner's search range at this speed);
//! * `luma`, `canopy`, `green`, `zones`, `decide_delay` — the loop's other stages, each alone,
//!   on the same data, for the breakdown in `docs/PERFORMANCE.md`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use sflm_control::{
    Controller, ControllerConfig, Decider, DelayLine, FrameRef, Mount, SpeedSample, SprayStats, Transition, ZoneLayout,
    Zones,
};
use sflm_core::{
    CanopyMap, CanopyThreshold, GreenMask, LumaView, MatchConfig, Matcher, ProjectionMatcher, SearchPlanner, ShiftMap,
    rgb_to_luma,
};
use sflm_sim::{Frame, MotionProfile, Orientation, Renderer, Scene, SimConfig, image_direction};

/// Frames rendered per case and cycled through.
const FRAMES: usize = 32;
/// Speed of the pass, m/s (the paper's field videos, §4.2).
const SPEED_MPS: f64 = 2.0;
/// Frame rate, frames per second (the paper's 640×480 stream, §4.1).
const FPS: f64 = 15.0;
/// Nozzles (the paper's prototype, §4.1).
const NOZZLES: usize = 10;
/// Seed of the scene.
const SEED: u64 = 7;

/// One configuration of the loop.
struct Case {
    name: &'static str,
    orientation: Orientation,
    green: bool,
}

const CASES: &[Case] = &[
    Case {
        name: "june_640x480",
        orientation: Orientation::Landscape,
        green: false,
    },
    Case {
        name: "june_640x480_green",
        orientation: Orientation::Landscape,
        green: true,
    },
    Case {
        name: "june_480x640",
        orientation: Orientation::Portrait,
        green: false,
    },
    Case {
        name: "june_480x640_green",
        orientation: Orientation::Portrait,
        green: true,
    },
];

/// A rendered pass and the controller configuration for it.
struct Pass {
    rgb: Vec<Vec<u8>>,
    luma: Vec<Vec<u8>>,
    width: usize,
    height: usize,
    config: ControllerConfig,
}

fn pass(case: &Case) -> Pass {
    let mut sim = SimConfig::preset("june").expect("june preset");
    sim.seed = SEED;
    sim.length_m = FRAMES as f64 * SPEED_MPS / FPS + 1.0;
    sim.camera.fps = FPS;
    sim.camera.orientation = case.orientation;
    sim.motion = MotionProfile::Constant { speed_mps: SPEED_MPS };
    sim.validate().expect("valid simulation");
    let k = sim.camera.intrinsics().expect("intrinsics");
    let scene = Scene::generate(&sim).expect("scene");
    let mut renderer = Renderer::new(k, sim.camera.height_m);
    let mut frame = Frame::default();
    let rgb: Vec<Vec<u8>> = (0..FRAMES)
        .map(|i| {
            renderer.render(&scene, i as f64 * SPEED_MPS / FPS, &mut frame);
            frame.rgb.clone()
        })
        .collect();
    let luma = rgb.iter().map(|f| luma_of(f)).collect();
    // As `sflm run` sets up a simulated pass.
    let (near_m, far_m) = scene.canopy_band_m().expect("june has leaves");
    let (bottom_m, top_m) = sim.canopy_heights_m();
    let mount = Mount {
        camera_height_m: sim.camera.height_m,
        wall_distance_m: sim.scene.wall_distance_m,
    };
    let layout = ZoneLayout {
        nozzles: NOZZLES,
        bottom_m,
        top_m,
    };
    let zones = Zones::from_geometry(&k, &mount, &layout).expect("zones");
    let canopy = CanopyThreshold::new(near_m, far_m).expect("canopy band");
    let mut config = ControllerConfig::new(k, image_direction(&k), canopy, zones);
    config.sflm.green = case.green.then(GreenMask::default);
    Pass {
        rgb,
        luma,
        width: k.width_px,
        height: k.height_px,
        config,
    }
}

/// Rec. 601 luma of a whole frame, for the peer matcher's frames (the controller's conversion).
fn luma_of(rgb: &[u8]) -> Vec<u8> {
    let mut luma = vec![0; rgb.len() / 3];
    rgb_to_luma(rgb, &mut luma);
    luma
}

/// The matcher the controller builds for `config`, with the planner's search at the pass's
/// speed, and the frame gap it pairs.
fn peer_matcher(config: &ControllerConfig) -> (ProjectionMatcher, usize) {
    let w = config.intrinsics.width_px;
    let band = config.sflm.band();
    let direction = config.direction.reversed();
    let room_px = SearchPlanner::room_px(&band, w, direction).expect("band fits");
    let plan = config
        .sflm
        .planner(config.intrinsics.focal_px, config.canopy, room_px)
        .plan(SPEED_MPS, 1.0 / FPS)
        .expect("the band holds the plan at this speed");
    let match_config = MatchConfig {
        search: plan.search,
        direction,
        band,
        refine: config.sflm.refine,
        ..MatchConfig::default()
    };
    let matcher = ProjectionMatcher::new(config.sflm.projection, match_config).expect("matcher");
    (matcher, plan.gap_frames)
}

/// Frame `i` of the endless pass: frame `i mod FRAMES` at time `i / FPS`.
fn sample(i: u64) -> (f64, SpeedSample) {
    let t_s = i as f64 / FPS;
    (
        t_s,
        SpeedSample {
            speed_mps: SPEED_MPS,
            odometer_m: t_s * SPEED_MPS,
        },
    )
}

fn bench_loop(c: &mut Criterion) {
    for case in CASES {
        let pass = pass(case);
        let (w, h) = (pass.width, pass.height);
        let mut g = c.benchmark_group(format!("loop/{}", case.name));
        g.throughput(Throughput::Elements(1));

        // The whole loop, warmed up over two cycles of the frames first.
        let mut controller = Controller::new(pass.config.clone()).expect("controller");
        let mut i = 0u64;
        let step = |controller: &mut Controller, i: &mut u64| {
            let (t_s, speed) = sample(*i);
            let frame = FrameRef {
                index: *i,
                t_s,
                rgb: &pass.rgb[*i as usize % FRAMES],
                width_px: w,
                height_px: h,
            };
            *i += 1;
            let step = controller.process(&frame, speed).expect("frame");
            std::hint::black_box(step.states[0])
        };
        for _ in 0..2 * FRAMES {
            step(&mut controller, &mut i);
        }
        // Every frame but the first is matched (the first two with the default profile, which
        // decides a frame once the next one arrived).
        let unmatched = if pass.config.sflm.both_sides { 2 } else { 1 };
        let counters = controller.counters();
        assert_eq!(
            counters.matched,
            counters.frames - unmatched,
            "every frame but the first is matched"
        );
        g.bench_function(BenchmarkId::new("loop", "process"), |b| {
            b.iter(|| step(&mut controller, &mut i))
        });
        let counters = controller.counters();
        assert_eq!(counters.matched, counters.frames - unmatched, "{counters:?}");

        // The peer: the bare matcher on the same frames and configuration.
        let (mut matcher, gap) = peer_matcher(&pass.config);
        assert_eq!(gap, 1, "the loop pairs consecutive frames at this speed");
        let mut shifts = ShiftMap::new();
        let view = |k: usize| LumaView::new(&pass.luma[k % FRAMES], w, h).expect("frame size");
        let mut k = gap;
        g.bench_function(BenchmarkId::new("match_pair", "peer"), |b| {
            b.iter(|| {
                k += 1;
                matcher
                    .match_pair(&view(k), &view(k + FRAMES - gap), &mut shifts)
                    .expect("pair");
                std::hint::black_box(shifts.shifts()[0])
            })
        });

        // The other stages, alone (the loop's own luma conversion, of the band and the search
        // room only, is inside `process` and not timed apart).
        let mut f = 0usize;
        let config = &pass.config;
        let focal_px = config.intrinsics.focal_px;
        let baseline_m = SPEED_MPS / FPS;
        let mut canopy = CanopyMap::new();
        g.bench_function(BenchmarkId::new("canopy", "update"), |b| {
            b.iter(|| {
                canopy.update(&shifts, focal_px, baseline_m, config.canopy, config.sflm.policy);
                std::hint::black_box(canopy.states()[0])
            })
        });
        if let Some(mask) = &config.sflm.green {
            let mut green = Vec::new();
            g.bench_function(BenchmarkId::new("green", "cells_and"), |b| {
                b.iter(|| {
                    f = (f + 1) % FRAMES;
                    mask.cells(&pass.rgb[f], w, h, canopy.geometry(), &mut green)
                        .expect("green");
                    canopy.apply_green(&green);
                    std::hint::black_box(canopy.states()[0])
                })
            });
        }
        let mut fractions = vec![0.0; NOZZLES];
        g.bench_function(BenchmarkId::new("zones", "leaf_fractions"), |b| {
            b.iter(|| {
                config.zones.leaf_fractions(&canopy, &mut fractions).expect("zones");
                std::hint::black_box(fractions[0])
            })
        });
        // Decision, delay line and statistics on fractions that toggle every 8 frames, so that
        // transitions are planned and commanded.
        let mut decider = Decider::new(config.decision, NOZZLES).expect("decider");
        let mut delay = DelayLine::new(config.delay, NOZZLES).expect("delay");
        let mut stats = SprayStats::new(NOZZLES);
        let mut plan: Vec<Transition> = Vec::with_capacity(4 * NOZZLES);
        let mut n = 0u64;
        g.bench_function(BenchmarkId::new("decide_delay", "update_plan_advance"), |b| {
            b.iter(|| {
                n += 1;
                let (t_s, speed) = sample(n);
                let value = if (n / 8).is_multiple_of(2) { 0.6 } else { 0.0 };
                fractions.fill(value);
                plan.clear();
                decider.update(speed.odometer_m, &fractions, &mut plan).expect("decide");
                for t in &plan {
                    delay.plan(*t).expect("plan");
                }
                let commanded = delay.advance(speed.odometer_m, speed.speed_mps).expect("advance");
                stats.record(t_s, speed.odometer_m, commanded);
                std::hint::black_box(commanded[0])
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench_loop);
criterion_main!(benches);
