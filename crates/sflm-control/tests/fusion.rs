//! Speed fusion against simulated sensors: nozzle alignment through encoder slip, wheel spin
//! and a GPS outage (`docs/RESULTS.md`, "Speed fusion"), and the optical speed on rendered
//! `june` frames.
//!
//! Run with `cargo test --release -p sflm-control --test fusion -- --nocapture` to see the
//! tables.

use sflm_control::{
    ControllerConfig, FrameRef, FrameSource, FusionConfig, FusionEventKind, Mount, SensorConfig, SensorEvent,
    SensorMessage, SourceError, SpeedFusion, SpeedReading, SpeedSource, TrajectoryPoint, TrajectorySpeed, ZoneLayout,
    Zones, optical_speed,
};
use sflm_core::CanopyThreshold;
use sflm_io::encoder::{TickCounter, TickReporter};
use sflm_sim::{Frame, GpsConfig, MotionProfile, Renderer, Scene, SimConfig, TrajectorySample, image_direction};

/// Seeded normal deviates (SplitMix64 and Box–Muller), so the run is the same everywhere.
struct Normal(u64);

impl Normal {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn sample(&mut self) -> f64 {
        let (u, v) = (self.unit().max(1e-300), self.unit());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// The pass of the figure.
const LENGTH_M: f64 = 100.0;
/// Valve ticks (the loop asks the speed every 5 ms: `ControllerConfig::tick_s`).
const TICK_S: f64 = 0.005;
/// Camera frames per second.
const FPS: f64 = 20.0;
/// Nozzles behind the camera, metres.
const OFFSETS_M: [f64; 2] = [0.5, 1.5];
/// The encoder's true ticks per metre (sflm-sim's default), and the one it is configured with:
/// 2 % off, as a worn tyre would make it.
const TICKS_PER_M: f64 = 1000.0;
const TICKS_PER_M_CONFIGURED: f64 = 980.0;
/// 15 % over-count (slip) for 2 s; wheel spin (1.5–2.1 ×) for 1 s; GPS silent for 5 s.
const SLIP: (f64, f64) = (15.0, 17.0);
const SPIN: (f64, f64) = (30.0, 31.0);
const OUTAGE: (f64, f64) = (38.0, 43.0);

/// How fast the wheel turns against the ground speed.
fn wheel_ratio(t: f64) -> f64 {
    if (SLIP.0..SLIP.1).contains(&t) {
        1.15
    } else if (SPIN.0..SPIN.1).contains(&t) {
        1.8 + 0.3 * (t * 9.0).sin()
    } else {
        1.0
    }
}

/// The true motion (`dt`-spaced), and the messages of an encoder (sensor 0) and a GPS
/// (sensor 1) in the order they are sent.
struct Run {
    dt: f64,
    true_odo: Vec<f64>,
    messages: Vec<SensorMessage>,
}

fn simulate(seed: u64) -> Run {
    let profile = MotionProfile::Trapezoid {
        cruise_mps: 2.0,
        accel_mps2: 0.5,
        decel_mps2: 0.5,
    };
    let gps = GpsConfig::default();
    let dt = 0.0005;
    let mut rng = Normal(seed);
    let mut messages = Vec::new();
    let mut reporter = TickReporter::new(TickCounter::new(TICKS_PER_M_CONFIGURED, 4, 0.5), 0, 100.0);
    let (mut x, mut wheel, mut ticks) = (0.0, 0.0, 0u64);
    let mut true_odo = vec![0.0];
    let mut speeds = vec![0.0];
    let mut next_fix = 0.0;
    let mut k = 0usize;
    loop {
        let t = k as f64 * dt;
        let v = profile.speed_at(t + dt / 2.0, LENGTH_M, 0);
        x += v * dt;
        wheel += v * wheel_ratio(t) * dt;
        k += 1;
        let t = k as f64 * dt;
        true_odo.push(x);
        speeds.push(profile.speed_at(t, LENGTH_M, 0));
        // Ticks at the instants the wheel passes each tick (linear within the step).
        while ((ticks + 1) as f64) / TICKS_PER_M <= wheel {
            ticks += 1;
            reporter.tick(t - (wheel - ticks as f64 / TICKS_PER_M) / (v * wheel_ratio(t)).max(1e-9));
        }
        if let Some(m) = reporter.poll(t) {
            messages.push(m);
        }
        // GPS: sflm-sim's default receiver (5 Hz, 0.05 m/s, 0.1 s late), silent in the outage;
        // stamped at reception, as a serial backend stamps it.
        if t >= next_fix - 1e-9 {
            next_fix += 1.0 / gps.rate_hz;
            if !(OUTAGE.0..OUTAGE.1).contains(&t) {
                let i = (((t - gps.latency_s) / dt).round().max(0.0)) as usize;
                let v_meas = (speeds[i] + gps.speed_sigma_mps * rng.sample()).max(0.0);
                messages.push(SensorMessage {
                    sensor: 1,
                    t_s: t,
                    event: SensorEvent::Reading(SpeedReading {
                        t_s: t,
                        speed_mps: Some(v_meas),
                        odometer_m: None,
                        fix: None,
                    }),
                });
            }
        }
        if x >= LENGTH_M || (t > 10.0 && v <= 0.0) {
            break;
        }
    }
    Run { dt, true_odo, messages }
}

/// The fused odometer at every valve tick, for the sensors `sensors` (others dropped).
fn fuse(run: &Run, sensors: &[usize], scale: f64) -> (Vec<f64>, SpeedFusion) {
    let configs: Vec<SensorConfig> = sensors
        .iter()
        .map(|&i| {
            if i == 0 {
                SensorConfig {
                    scale,
                    ..SensorConfig::encoder("wheel")
                }
            } else {
                SensorConfig::gps("gps")
            }
        })
        .collect();
    let mut f = SpeedFusion::new(FusionConfig::default(), configs, None).unwrap();
    let mut msgs = run.messages.iter().filter(|m| sensors.contains(&m.sensor)).peekable();
    let end = (run.true_odo.len() - 1) as f64 * run.dt;
    let mut out = Vec::new();
    let mut last = 0.0;
    for k in 0.. {
        let t = k as f64 * TICK_S;
        if t > end {
            break;
        }
        while let Some(m) = msgs.next_if(|m| m.t_s <= t) {
            let mut m = m.clone();
            m.sensor = sensors.iter().position(|&s| s == m.sensor).unwrap();
            f.push(m);
        }
        // No speed yet (before the first GPS fix) is the loop's fail-safe: the odometer holds.
        last = f.at(t).map_or(last, |s| s.odometer_m);
        out.push(last);
    }
    (out, f)
}

fn interp(series: &[f64], step: f64, t: f64) -> f64 {
    let u = (t / step).clamp(0.0, (series.len() - 1) as f64);
    let i = (u.floor() as usize).min(series.len() - 2);
    series[i] + (u - i as f64) * (series[i + 1] - series[i])
}

/// `|alignment error|` for every frame and nozzle, and whether the frame's window touches a
/// slip, spin or outage.
fn alignment(run: &Run, fused: &[f64], offset_m: f64) -> Vec<(f64, bool)> {
    let mut out = Vec::new();
    let end_m = *run.true_odo.last().unwrap();
    let mut j = 0;
    for k in 0.. {
        let t_cam = k as f64 / FPS;
        let x_cam = interp(&run.true_odo, run.dt, t_cam);
        if x_cam + offset_m > end_m - 1e-6 {
            break;
        }
        // The first moment the true odometer reaches x_cam + offset.
        while run.true_odo[j + 1] < x_cam + offset_m {
            j += 1;
        }
        let (a, b) = (run.true_odo[j], run.true_odo[j + 1]);
        let t_noz = (j as f64 + (x_cam + offset_m - a) / (b - a).max(1e-12)) * run.dt;
        let err = (interp(fused, TICK_S, t_noz) - interp(fused, TICK_S, t_cam)) - offset_m;
        let touches = |w: (f64, f64)| t_cam < w.1 && t_noz > w.0;
        out.push((err.abs(), touches(SLIP) || touches(SPIN) || touches(OUTAGE)));
    }
    out
}

fn stats(mut e: Vec<f64>) -> (f64, f64, f64) {
    e.sort_by(f64::total_cmp);
    let q = |p: f64| e[((e.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99), *e.last().unwrap())
}

#[test]
fn fusion_keeps_nozzles_aligned_through_slip_spin_and_a_gps_outage() {
    // The encoder's scale carries over from pass to pass: a first pass (other GPS noise)
    // learns it from 1, the pass of the figure starts from what it learnt.
    let (_, first) = fuse(&simulate(1), &[0, 1], 1.0);
    let learnt = first.status(0).unwrap().scale;
    let run = simulate(7);
    let systems: [(&str, &[usize], f64); 4] = [
        ("fusion", &[0, 1], learnt),
        ("fusion, scale from 1", &[0, 1], 1.0),
        ("encoder only", &[0], 1.0),
        ("GPS only", &[1], 1.0),
    ];
    println!(
        "scale learnt on the first pass: {learnt:.4} (true {:.4})",
        TICKS_PER_M_CONFIGURED / TICKS_PER_M
    );
    println!(
        "| system | nozzle | frames | median | p99 | max | max, windows touching slip/spin/outage | max, other windows |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut results = Vec::new();
    for (name, sensors, scale) in systems {
        let (fused, mut f) = fuse(&run, sensors, scale);
        if name == "fusion" {
            for e in f.drain_events() {
                println!("    {}", e.text);
            }
            println!(
                "    scale at the end: {:.4}; {:?}",
                f.status(0).unwrap().scale,
                f.counters(0).unwrap()
            );
        }
        for offset in OFFSETS_M {
            let a = alignment(&run, &fused, offset);
            let n = a.len();
            let worst_event = a.iter().filter(|x| x.1).map(|x| x.0).fold(0.0, f64::max);
            let worst_other = a.iter().filter(|x| !x.1).map(|x| x.0).fold(0.0, f64::max);
            let (med, p99, max) = stats(a.into_iter().map(|x| x.0).collect());
            println!(
                "| {name} | {offset} m | {n} | {:.2} cm | {:.2} cm | {:.2} cm | {:.2} cm | {:.2} cm |",
                med * 100.0,
                p99 * 100.0,
                max * 100.0,
                worst_event * 100.0,
                worst_other * 100.0
            );
            results.push((name, offset, med, p99, max));
        }
    }
    for &(name, offset, _, p99, max) in &results {
        match name {
            "fusion" => {
                assert!(
                    max <= 0.02,
                    "fusion, nozzle at {offset} m: max {:.2} cm > 2 cm",
                    max * 100.0
                );
                assert!(p99 <= 0.02, "fusion, nozzle at {offset} m: p99 {:.2} cm", p99 * 100.0);
            }
            // The baselines fail, or the test could not: slip drags the encoder, noise the GPS.
            "encoder only" | "GPS only" if offset == 1.5 => {
                assert!(max > 0.05, "{name} at {offset} m: max {:.2} cm", max * 100.0)
            }
            _ => {}
        }
    }
}

#[test]
fn fusion_logs_the_slip_spin_and_outage() {
    let run = simulate(7);
    let (_, mut f) = fuse(&run, &[0, 1], 1.0);
    let ev = f.drain_events();
    let at = |pred: &dyn Fn(&FusionEventKind) -> bool, from: f64, to: f64| {
        ev.iter().any(|e| pred(&e.kind) && (from..=to).contains(&e.t_s))
    };
    let slip = |k: &FusionEventKind| matches!(k, FusionEventKind::SlipBegins { .. });
    assert!(at(&slip, SLIP.0, SLIP.0 + 0.5), "slip begins");
    assert!(
        at(&|k| *k == FusionEventKind::SlipEnds, SLIP.1, SLIP.1 + 1.5),
        "slip ends"
    );
    assert!(at(&slip, SPIN.0, SPIN.0 + 0.5), "spin");
    assert!(
        at(&|k| *k == FusionEventKind::Dropped, OUTAGE.0, OUTAGE.0 + 3.0),
        "GPS dropped"
    );
    assert!(
        at(&|k| *k == FusionEventKind::Restored, OUTAGE.1, OUTAGE.1 + 0.5),
        "GPS restored"
    );
}

/// A simulated pass rendered frame by frame.
struct SimFrames {
    scene: Scene,
    renderer: Renderer,
    trajectory: Vec<TrajectorySample>,
    frame: Frame,
    next: usize,
}

impl FrameSource for SimFrames {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        let Some(s) = self.trajectory.get(self.next) else {
            return Ok(None);
        };
        self.renderer.render(&self.scene, s.x_m, &mut self.frame);
        self.next += 1;
        Ok(Some(FrameRef {
            index: (self.next - 1) as u64,
            t_s: s.t_s,
            rgb: &self.frame.rgb,
            width_px: self.frame.width,
            height_px: self.frame.height,
        }))
    }
}

#[test]
fn the_optical_speed_of_a_june_pass_is_within_a_tenth_of_the_truth() {
    let mut config = SimConfig::preset("june").unwrap();
    config.length_m = 12.0;
    let fps = config.camera.fps;
    config.motion = MotionProfile::Trapezoid {
        cruise_mps: 2.0,
        accel_mps2: 1.0,
        decel_mps2: 1.0,
    };
    config.validate().unwrap();
    let intrinsics = config.camera.intrinsics().unwrap();
    let scene = Scene::generate(&config).unwrap();
    let trajectory = config.motion.trajectory(config.length_m, fps, 1000.0, config.seed);
    let points = trajectory
        .iter()
        .map(|s| TrajectoryPoint {
            t_s: s.t_s,
            x_m: s.x_m,
            speed_mps: s.speed_mps,
        })
        .collect();
    let mut speed = TrajectorySpeed::new(points).unwrap();
    let wall = config.scene.wall_distance_m;
    let band_m = scene.canopy_band_m().unwrap_or((wall * 0.8, wall * 1.2));
    let band = CanopyThreshold::new(band_m.0, band_m.1).unwrap();
    let (bottom_m, top_m) = config.canopy_heights_m();
    let zones = Zones::from_geometry(
        &intrinsics,
        &Mount {
            camera_height_m: config.camera.height_m,
            wall_distance_m: wall,
        },
        &ZoneLayout {
            nozzles: 3,
            bottom_m,
            top_m,
        },
    )
    .unwrap();
    let cc = ControllerConfig::new(intrinsics, image_direction(&intrinsics), band, zones);
    let mut controller = sflm_control::Controller::new(cc).unwrap();
    let mut frames = SimFrames {
        renderer: Renderer::new(intrinsics, config.camera.height_m),
        scene,
        trajectory,
        frame: Frame::default(),
        next: 0,
    };
    let mut errors = Vec::new();
    let mut confidences = Vec::new();
    let mut scratch = Vec::new();
    controller
        .run(&mut frames, &mut speed, &mut |step| {
            if let (Some(n), Some(b)) = (step.gap_frames, step.baseline_m)
                && step.frame.is_some()
            {
                let dt = n as f64 / fps;
                let truth = b / dt;
                if truth > 0.5
                    && let Some(est) =
                        optical_speed(step.shifts, step.canopy, band, intrinsics.focal_px, dt, &mut scratch)
                {
                    errors.push((est.speed_mps - truth) / truth);
                    confidences.push(est.confidence);
                }
            }
            Ok(())
        })
        .unwrap();
    let bias = errors.iter().sum::<f64>() / errors.len() as f64;
    let (med, p99, max) = stats(errors.iter().map(|e| e.abs()).collect());
    let conf = confidences.iter().sum::<f64>() / confidences.len() as f64;
    println!(
        "optical speed, june, band {:.2}–{:.2} m, {} pairs above 0.5 m/s: bias {:+.1} %, |error| median {:.1} %, p99 {:.1} %, max {:.1} %; mean confidence {conf:.2}",
        band.near_m,
        band.far_m,
        errors.len(),
        bias * 100.0,
        med * 100.0,
        p99 * 100.0,
        max * 100.0
    );
    assert!(errors.len() > 50, "{}", errors.len());
    assert!(med < 0.1 && max < 0.25, "median {med}, max {max}");
}
