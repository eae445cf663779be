//! Render speed of one frame (RGB, depth and ground truth, no PNG encoding), seeded.
//!
//! `nice -n 19 cargo bench -p sflm-sim --bench render`

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use sflm_sim::{CameraPath, Frame, MotionProfile, Renderer, Scene, Shutter, SimConfig, TrajectorySample};

/// (preset, width, height, rolling shutter + bounce at 3 m/s): the target is `june`
/// at 640×480 with the effects off, ≥ 100 frames/s.
const CASES: [(&str, usize, usize, bool); 4] = [
    ("june", 640, 480, false),
    ("april", 640, 480, false),
    ("lab", 640, 480, false),
    ("june", 640, 480, true),
];

fn render(c: &mut Criterion) {
    let mut group = c.benchmark_group("render");
    for (preset, w, h, rolling) in CASES {
        let mut config = SimConfig::preset(preset).expect("preset");
        config.seed = 7;
        config.length_m = 10.0;
        config.camera.width_px = w;
        config.camera.height_px = h;
        let speed_mps = 3.0;
        if rolling {
            config.camera.shutter = Shutter::Rolling;
            config.vibration.bounce_m = 0.02;
            config.motion = MotionProfile::Constant { speed_mps };
        }
        let scene = Scene::generate(&config).expect("scene");
        let k = config.camera.intrinsics().expect("intrinsics");
        let mut renderer = Renderer::new(k, config.camera.height_m);
        let path = CameraPath::new(&config);
        let z_near_m = scene.canopy_band_m().map_or(1.0, |b| b.0);
        let mut bands = Vec::new();
        let mut frame = Frame::default();
        let mut x = 0.0;
        let name = if rolling {
            format!("{preset}-rolling-bounce")
        } else {
            preset.to_string()
        };
        group.bench_with_input(BenchmarkId::new(name, format!("{w}x{h}")), &(), |b, _| {
            b.iter(|| {
                // Walk along the row so every iteration sees a different part of it.
                x = (x + 0.1) % config.length_m;
                let sample = TrajectorySample {
                    t_s: x / speed_mps,
                    x_m: x,
                    speed_mps,
                    encoder_ticks: 0,
                };
                path.bands(&k, &sample, z_near_m, &mut bands);
                renderer.render_bands(&scene, &bands, &mut frame);
                frame.rgb[0]
            })
        });
        assert_eq!((frame.width * frame.height), w * h);
    }
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
