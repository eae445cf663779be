//! Criterion benches of the matchers on fixed, seeded frame pairs.
//!
//! `cargo bench -p sflm-core --bench matchers` — one group per matcher, one entry per row of the
//! configuration tables below, each at every CPU level this machine has (`scalar` is the
//! specification, the SIMD level is what runs by default). Each iteration is one whole pair:
//! projection or blocks, argmin, refinements, 3×3 median and the canopy threshold; for the
//! per-pixel disparity, prefilter, every shift of every pixel, tests and sub-pixel.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sflm_core::{
    Band, BlockMatcher, BlockParams, CanopyEstimator, CanopyMap, CanopyThreshold, Confidence, CpuLevel, Direction,
    DisparityMatcher, DisparityParams, InvalidPolicy, LumaView, MatchConfig, Matcher, ProjectionMatcher,
    ProjectionParams, Refinements, SearchRange, SflmProfile, ShiftMap,
};

/// A seeded pair: a near layer (shift 30 px) over a far layer (shift 8 px), both of smooth
/// noise, with sensor noise added to each frame. `A(x) = B(x − d)`.
fn pair(w: usize, h: usize, seed: u64) -> (Vec<u8>, Vec<u8>) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let tw = w + 64;
    let mut layer = || {
        let raw: Vec<f32> = (0..tw * h).map(|_| rng.r#gen::<f32>() * 255.0).collect();
        // Horizontal then vertical 3-tap box blur.
        let mut t = raw.clone();
        for y in 0..h {
            for x in 1..tw - 1 {
                t[y * tw + x] = (raw[y * tw + x - 1] + raw[y * tw + x] + raw[y * tw + x + 1]) / 3.0;
            }
        }
        let mut u = t.clone();
        for y in 1..h - 1 {
            for x in 0..tw {
                u[y * tw + x] = (t[(y - 1) * tw + x] + t[y * tw + x] + t[(y + 1) * tw + x]) / 3.0;
            }
        }
        u
    };
    let (near, far) = (layer(), layer());
    let mut a = vec![0u8; w * h];
    let mut b = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            // Leaves cover the frame in vertical bands of 60 px with gaps of 40 px (in B's frame).
            let is_near = |bx: usize| (bx / 50) % 5 < 3;
            let bval = |bx: usize| {
                if is_near(bx) {
                    near[y * tw + bx]
                } else {
                    far[y * tw + bx]
                }
            };
            let bx = x + 32;
            b[y * w + x] = (bval(bx) + rng.gen_range(-2.0..2.0)).clamp(0.0, 255.0) as u8;
            // A at x sees what B sees at x - d, d depending on the layer there.
            let an = bx - 30;
            let av = if is_near(an) {
                near[y * tw + an]
            } else {
                far[y * tw + bx - 8]
            };
            a[y * w + x] = (av + rng.gen_range(-2.0..2.0)).clamp(0.0, 255.0) as u8;
        }
    }
    (a, b)
}

/// A seeded leafy pair for the whole estimator: leaves (discs of radius 8–28 px covering about
/// half the frame, shift 30 px) over a far layer (shift 8 px), both of smooth noise, sensor noise
/// on each frame, and frame A's colours (the leaves green, the rest brown-grey). The per-pixel
/// decision's work depends on how much leaf edge the band holds: the discs give about as much as
/// the simulated passes. `A(x) = B(x − d)`.
fn leafy_pair(w: usize, h: usize, seed: u64) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let tw = w + 64;
    let mut leaf = vec![false; tw * h];
    while leaf.iter().filter(|&&l| l).count() * 2 < tw * h {
        let (cx, cy) = (rng.gen_range(0..tw) as i64, rng.gen_range(0..h) as i64);
        let r = rng.gen_range(8..=28i64);
        for y in (cy - r).max(0)..(cy + r + 1).min(h as i64) {
            for x in (cx - r).max(0)..(cx + r + 1).min(tw as i64) {
                if (x - cx).pow(2) + (y - cy).pow(2) <= r * r {
                    leaf[y as usize * tw + x as usize] = true;
                }
            }
        }
    }
    let noise = |rng: &mut Pcg64| -> Vec<f32> {
        let raw: Vec<f32> = (0..tw * h).map(|_| rng.r#gen::<f32>() * 255.0).collect();
        let mut t = raw.clone();
        for y in 1..h - 1 {
            for x in 1..tw - 1 {
                t[y * tw + x] = (raw[y * tw + x - 1]
                    + raw[y * tw + x]
                    + raw[y * tw + x + 1]
                    + raw[(y - 1) * tw + x]
                    + raw[(y + 1) * tw + x])
                    / 5.0;
            }
        }
        t
    };
    let (near, far) = (noise(&mut rng), noise(&mut rng));
    let (mut a, mut b, mut rgb) = (vec![0u8; w * h], vec![0u8; w * h], vec![0u8; 3 * w * h]);
    for y in 0..h {
        for x in 0..w {
            let bx = x + 32;
            let bv = if leaf[y * tw + bx] {
                near[y * tw + bx]
            } else {
                far[y * tw + bx]
            };
            b[y * w + x] = (bv + rng.gen_range(-2.0..2.0)).clamp(0.0, 255.0) as u8;
            let an = bx - 30;
            let is_leaf = leaf[y * tw + an];
            let av = if is_leaf {
                near[y * tw + an]
            } else {
                far[y * tw + bx - 8]
            };
            let v = (av + rng.gen_range(-2.0..2.0)).clamp(0.0, 255.0);
            a[y * w + x] = v as u8;
            let px = if is_leaf {
                [v * 0.45, v, v * 0.35]
            } else {
                [v, v * 0.8, v * 0.6]
            };
            for (k, c) in px.into_iter().enumerate() {
                rgb[3 * (y * w + x) + k] = c as u8;
            }
        }
    }
    (a, b, rgb)
}

struct Case {
    name: &'static str,
    width: usize,
    height: usize,
    band: usize,
    refine: fn() -> Refinements,
}

const PROJECTION: &[Case] = &[
    Case {
        name: "paper_480x640_band200_64",
        width: 480,
        height: 640,
        band: 200,
        refine: Refinements::paper,
    },
    Case {
        name: "full_480x640_band200_64",
        width: 480,
        height: 640,
        band: 200,
        refine: || Refinements::full(Confidence::PROJECTION),
    },
];

const BLOCK: &[Case] = &[
    Case {
        name: "paper_640x480_full_64",
        width: 640,
        height: 480,
        band: 640 - 64,
        refine: Refinements::paper,
    },
    Case {
        name: "paper_640x480_band200_64",
        width: 640,
        height: 480,
        band: 200,
        refine: Refinements::paper,
    },
    Case {
        name: "full_640x480_band200_64",
        width: 640,
        height: 480,
        band: 200,
        refine: || Refinements::full(Confidence::BLOCK),
    },
];

fn levels() -> Vec<CpuLevel> {
    CpuLevel::all_supported()
}

fn bench_group(c: &mut Criterion, group: &str, cases: &[Case], make: fn(MatchConfig) -> Box<dyn Matcher>) {
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(1));
    for case in cases {
        let (a, b) = pair(case.width, case.height, 42);
        for cpu in levels() {
            let config = MatchConfig {
                search: SearchRange::new(0, 63).expect("valid range"),
                direction: Direction::Leftward,
                // A band narrower than the frame is centred; the full-frame case starts at column 64,
                // the first with a match for every candidate (leftward motion).
                band: Band {
                    x0_px: (case.band == case.width - 64).then_some(64),
                    width_px: case.band,
                },
                refine: (case.refine)(),
                cpu,
            };
            let mut matcher = make(config);
            let va = LumaView::new(&a, case.width, case.height).expect("pair size");
            let vb = LumaView::new(&b, case.width, case.height).expect("pair size");
            let threshold = CanopyThreshold::new(1.0, 2.0).expect("valid band");
            let mut map = ShiftMap::new();
            let mut canopy = CanopyMap::new();
            g.bench_function(BenchmarkId::new(case.name, cpu.as_str()), |bench| {
                bench.iter(|| {
                    matcher.match_pair(&va, &vb, &mut map).expect("bench pair fits");
                    // f·b = 40 px·m: canopy 1..2 m is shifts 20..40 px (the near layer).
                    canopy.update(&map, 400.0, 0.1, threshold, InvalidPolicy::Clear);
                    std::hint::black_box(canopy.canopy_fraction())
                })
            });
        }
    }
    g.finish();
}

fn projection(c: &mut Criterion) {
    bench_group(c, "projection", PROJECTION, |config| {
        Box::new(ProjectionMatcher::new(ProjectionParams::default(), config).expect("valid params"))
    });
}

fn block(c: &mut Criterion) {
    bench_group(c, "block", BLOCK, |config| {
        Box::new(BlockMatcher::new(BlockParams::default(), config).expect("valid params"))
    });
}

/// The whole default profile (`SflmProfile::standard`: frame B aligned, cells, canopy band,
/// per-pixel decision against the frames on both sides of A) on a 480×640 portrait pair, against
/// the paper's profile through the same estimator, at the search of 15 fps and 1 m/s (0..63) and
/// of 3 m/s (0..107: a canopy at 1.2–1.85 m, f = 560 px, the background's shifts included).
/// `one side` is the default profile with frame B alone (as `sflm pair` runs it), `depth_only`
/// the default without the vegetation index (`--no-colour`). Frame B stands in for the frame on
/// A's other side. The pair is [`leafy_pair`]'s: the per-pixel work depends on the leaf edges.
fn estimator(c: &mut Criterion) {
    let (w, h) = (480, 640);
    let (a, b, rgb) = leafy_pair(w, h, 11);
    let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
    let mut group = c.benchmark_group("estimator");
    group.throughput(Throughput::Elements(1));
    let threshold = CanopyThreshold::new(1.2, 1.85).unwrap();
    let cases = [
        ("standard", SflmProfile::standard(), true),
        ("standard_one_side", SflmProfile::standard(), false),
        ("standard_depth_only", SflmProfile::standard().without_colour(), true),
        ("paper", SflmProfile::paper(), false),
    ];
    for (name, profile, both) in cases {
        for (max, baseline_m) in [(63, 0.0667), (107, 0.2)] {
            let mut e = CanopyEstimator::new(profile, Direction::Leftward).unwrap();
            let search = SearchRange::new(0, max).unwrap();
            group.bench_function(BenchmarkId::new(name, format!("480x640_band200_0..{max}")), |bench| {
                bench.iter(|| {
                    e.match_pair(&va, &vb, search).unwrap();
                    let other = both.then_some((&vb, baseline_m));
                    e.classify(&va, &vb, 560.0, baseline_m, threshold, Some(&rgb), other)
                        .unwrap()
                        .canopy_fraction()
                })
            });
        }
    }
    group.finish();
}

/// The per-pixel disparity (`sflm pair --disparity`, default parameters) at the size of the
/// Middlebury motorcycle pair that the peer bench scores (741×500, its true shifts 0..60) and
/// at 640×480 over 0..63 and 0..127, leftward and rightward.
const DISPARITY: &[(usize, usize, usize, Direction)] = &[
    (741, 500, 60, Direction::Leftward),
    (640, 480, 63, Direction::Leftward),
    (640, 480, 63, Direction::Rightward),
    (640, 480, 127, Direction::Leftward),
];

fn disparity(c: &mut Criterion) {
    let mut group = c.benchmark_group("disparity");
    group.throughput(Throughput::Elements(1));
    for &(w, h, max, direction) in DISPARITY {
        let (a, b) = pair(w, h, 5);
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        let search = SearchRange::new(0, max).unwrap();
        for cpu in levels() {
            let mut m = DisparityMatcher::new(DisparityParams::default()).unwrap();
            m.set_cpu(cpu);
            let name = format!("{w}x{h}_0..{max}_{}", direction.as_str());
            group.bench_function(BenchmarkId::new(name, cpu.as_str()), |bench| {
                bench.iter(|| {
                    m.compute(&va, &vb, search, direction).unwrap();
                    std::hint::black_box(m.shifts()[w * h / 2])
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, projection, block, estimator, disparity);
criterion_main!(benches);
