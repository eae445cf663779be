//! Render speed of one frame (RGB, depth and ground truth, no PNG encoding), seeded.
//!
//! `nice -n 19 cargo bench -p sflm-sim --bench render`

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use sflm_sim::{Frame, Renderer, Scene, SimConfig};

/// (preset, width, height): the target is `june` at 640×480, ≥ 100 frames/s.
const CASES: [(&str, usize, usize); 3] = [("june", 640, 480), ("april", 640, 480), ("lab", 640, 480)];

fn render(c: &mut Criterion) {
    let mut group = c.benchmark_group("render");
    for (preset, w, h) in CASES {
        let mut config = SimConfig::preset(preset).expect("preset");
        config.seed = 7;
        config.length_m = 10.0;
        config.camera.width_px = w;
        config.camera.height_px = h;
        let scene = Scene::generate(&config).expect("scene");
        let mut renderer = Renderer::new(config.camera.intrinsics().expect("intrinsics"), config.camera.height_m);
        let mut frame = Frame::default();
        let mut x = 0.0;
        group.bench_with_input(BenchmarkId::new(preset, format!("{w}x{h}")), &(), |b, _| {
            b.iter(|| {
                // Walk along the row so every iteration sees a different part of it.
                x = (x + 0.1) % config.length_m;
                renderer.render(&scene, x, &mut frame);
                frame.rgb[0]
            })
        });
        assert_eq!((frame.width * frame.height), w * h);
    }
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
