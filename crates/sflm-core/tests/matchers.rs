//! Integration tests of the matchers: known shifts, an exhaustive reference, SIMD equivalence.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sflm_core::{
    Band, BlockMatcher, BlockParams, CellStatus, Confidence, CpuLevel, Direction, Error, LumaView, MatchConfig,
    Matcher, ProjectionMatcher, ProjectionParams, Refinements, SearchRange, ShiftMap,
};

/// A smooth random texture (box-blurred noise, contrast-stretched), `w × h`, seeded.
fn texture(w: usize, h: usize, seed: u64) -> Vec<f32> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let noise: Vec<f32> = (0..w * h).map(|_| rng.r#gen::<f32>()).collect();
    let mut out = vec![0f32; w * h];
    let r = 2i64;
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let mut s = 0.0;
            let mut k = 0.0;
            for dy in -r..=r {
                for dx in -r..=r {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64 {
                        s += noise[(yy as usize) * w + xx as usize];
                        k += 1.0;
                    }
                }
            }
            out[y as usize * w + x as usize] = s / k;
        }
    }
    let (lo, hi) = out.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    out.iter().map(|v| (v - lo) / (hi - lo) * 235.0 + 10.0).collect()
}

/// Samples a `tw`-wide texture at column `x + offset` (linear interpolation), row `y`.
fn sample(tex: &[f32], tw: usize, x: f32, y: usize) -> f32 {
    let x0 = x.floor() as usize;
    let f = x - x0 as f32;
    tex[y * tw + x0] * (1.0 - f) + tex[y * tw + x0 + 1] * f
}

/// A pair moving `shift` px in `direction`: A(x) = B(x − d) for leftward.
fn shifted_pair(w: usize, h: usize, shift: f32, direction: Direction, seed: u64) -> (Vec<u8>, Vec<u8>) {
    let margin = shift.ceil() as usize + 2;
    let tw = w + 2 * margin;
    let tex = texture(tw, h, seed);
    let q = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    let mut a = vec![0u8; w * h];
    let mut b = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let base = (x + margin) as f32;
            b[y * w + x] = q(sample(&tex, tw, base, y));
            let ax = match direction {
                Direction::Leftward => base - shift,
                _ => base + shift,
            };
            a[y * w + x] = q(sample(&tex, tw, ax, y));
        }
    }
    // Content of A at x is content of B at x - d (leftward): A(x) = T(x - d + m), B(x - d) = T(x - d + m).
    (a, b)
}

fn run(m: &mut dyn Matcher, a: &[u8], b: &[u8], w: usize, h: usize) -> Result<ShiftMap, Error> {
    let mut map = ShiftMap::new();
    m.match_pair(&LumaView::new(a, w, h)?, &LumaView::new(b, w, h)?, &mut map)?;
    Ok(map)
}

fn improved() -> Refinements {
    Refinements {
        subpixel: true,
        confidence: Some(Confidence {
            min_texture: 1.0,
            max_uniqueness_ratio: 0.9,
        }),
        median: true,
    }
}

fn config(
    search: (usize, usize),
    direction: Direction,
    band: usize,
    refine: Refinements,
    cpu: CpuLevel,
) -> MatchConfig {
    MatchConfig {
        search: SearchRange::new(search.0, search.1).unwrap(),
        direction,
        band: Band {
            x0_px: None,
            width_px: band,
        },
        refine,
        cpu,
    }
}

fn cpus() -> Vec<CpuLevel> {
    CpuLevel::all_supported()
}

mod known_shift {
    use super::*;

    #[test]
    fn integer_shift_is_found_on_every_cell() {
        for cpu in cpus() {
            for direction in [Direction::Leftward, Direction::Rightward] {
                let (w, h) = (480, 96);
                let (a, b) = shifted_pair(w, h, 23.0, direction, 1);
                let c = config((0, 63), direction, 200, Refinements::paper(), cpu);
                let mut proj = ProjectionMatcher::new(ProjectionParams::default(), c).unwrap();
                let map = run(&mut proj, &a, &b, w, h).unwrap();
                assert!(
                    map.iter().all(|c| c.shift_px == 23.0),
                    "{cpu:?} {direction:?} projection"
                );
                let mut block = BlockMatcher::new(BlockParams::default(), c).unwrap();
                let map = run(&mut block, &a, &b, w, h).unwrap();
                assert!(map.iter().all(|c| c.shift_px == 23.0), "{cpu:?} {direction:?} block");
            }
        }
    }

    #[test]
    fn subpixel_shift_is_found_within_a_quarter_pixel() {
        for cpu in cpus() {
            for shift in [10.3f32, 17.5, 30.8] {
                let (w, h) = (480, 96);
                let (a, b) = shifted_pair(w, h, shift, Direction::Leftward, 2);
                let c = config((0, 63), Direction::Leftward, 200, improved(), cpu);
                for matcher in [
                    Box::new(ProjectionMatcher::new(ProjectionParams::default(), c).unwrap()) as Box<dyn Matcher>,
                    Box::new(BlockMatcher::new(BlockParams::default(), c).unwrap()),
                ] {
                    let mut matcher = matcher;
                    let map = run(matcher.as_mut(), &a, &b, w, h).unwrap();
                    let valid: Vec<_> = map.iter().filter(|c| c.is_valid()).collect();
                    assert!(valid.len() * 10 >= map.len() * 9, "most cells are textured and valid");
                    for cell in valid {
                        assert!(
                            (cell.shift_px - shift).abs() <= 0.25,
                            "{cpu:?} shift {shift}: {}",
                            cell.shift_px
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn textureless_cells_are_invalid_not_guessed() {
        for cpu in cpus() {
            let (w, h) = (480, 96);
            let (mut a, mut b) = shifted_pair(w, h, 12.0, Direction::Leftward, 3);
            // Rows 40.. are a flat grey wall with ±1 grey level of noise in both frames.
            let mut rng = Pcg64::seed_from_u64(9);
            for y in 40..h {
                for x in 0..w {
                    a[y * w + x] = 128 + rng.gen_range(0..=2) - 1;
                    b[y * w + x] = 128 + rng.gen_range(0..=2) - 1;
                }
            }
            let c = config((0, 63), Direction::Leftward, 200, improved(), cpu);
            let mut proj = ProjectionMatcher::new(ProjectionParams::default(), c).unwrap();
            let map = run(&mut proj, &a, &b, w, h).unwrap();
            let g = *map.geometry();
            for row in 0..g.rows {
                let (_, y) = g.centre(0, row);
                for col in 0..g.cols {
                    let cell = map.cell(col, row);
                    if y - g.footprint_h_px / 2.0 >= 40.0 {
                        assert_ne!(cell.status, CellStatus::Valid, "flat cell at row {row} was guessed");
                    } else if y + g.footprint_h_px / 2.0 <= 40.0 {
                        assert!(
                            cell.is_valid() && (cell.shift_px - 12.0).abs() <= 0.25,
                            "textured cell at row {row}: {cell:?}"
                        );
                    }
                }
            }
            let mut block = BlockMatcher::new(BlockParams::default(), c).unwrap();
            let map = run(&mut block, &a, &b, w, h).unwrap();
            let g = *map.geometry();
            for row in 0..g.rows {
                let (_, y) = g.centre(0, row);
                if y - g.footprint_h_px / 2.0 >= 40.0 {
                    for col in 0..g.cols {
                        assert_ne!(map.cell(col, row).status, CellStatus::Valid, "flat block at row {row}");
                    }
                }
            }
        }
    }

    #[test]
    fn two_layers_keep_their_own_shifts() {
        // Top half near (shift 30), bottom half far (shift 8): the grid tells them apart.
        let (w, h) = (480, 128);
        let (a_near, b_near) = shifted_pair(w, h, 30.0, Direction::Leftward, 4);
        let (a_far, b_far) = shifted_pair(w, h, 8.0, Direction::Leftward, 5);
        let mut a = a_far.clone();
        let mut b = b_far.clone();
        a[..64 * w].copy_from_slice(&a_near[..64 * w]);
        b[..64 * w].copy_from_slice(&b_near[..64 * w]);
        let c = config(
            (0, 63),
            Direction::Leftward,
            200,
            Refinements::paper(),
            CpuLevel::detect(),
        );
        let mut proj = ProjectionMatcher::new(ProjectionParams::default(), c).unwrap();
        let map = run(&mut proj, &a, &b, w, h).unwrap();
        let g = *map.geometry();
        for row in 0..g.rows {
            let (_, y) = g.centre(0, row);
            let want = if y + 8.0 <= 64.0 {
                Some(30.0)
            } else if y - 8.0 >= 64.0 {
                Some(8.0)
            } else {
                None
            };
            if let Some(want) = want {
                for col in 0..g.cols {
                    assert_eq!(map.cell(col, row).shift_px, want, "row {row} col {col}");
                }
            }
        }
    }
}

/// Obviously-correct references, written as directly as possible from the paper's description.
mod reference {
    use super::*;

    pub struct Raw {
        pub shift: usize,
        pub cost: u64,
    }

    /// Column of frame B that column `x` of frame A meets at candidate `d`.
    fn b_col(x: usize, d: usize, direction: Direction) -> usize {
        match direction {
            Direction::Leftward => x - d,
            _ => x + d,
        }
    }

    /// Origins `(x, y)` of the cells, row by row: `cell = (w, h)` px every `pitch` px over the
    /// band, from row 0.
    fn cells(w: usize, h: usize, c: &MatchConfig, cell: (usize, usize), pitch: (usize, usize)) -> Vec<(usize, usize)> {
        let (x0, x1) = c.band.resolve(w).unwrap();
        let mut out = Vec::new();
        let mut y0 = 0;
        while y0 + cell.1 <= h {
            let mut q = x0;
            while q + cell.0 <= x1 {
                out.push((q, y0));
                q += pitch.0;
            }
            y0 += pitch.1;
        }
        out
    }

    /// The first candidate of least `cost(d)`.
    fn first_argmin(c: &MatchConfig, cost: impl Fn(usize) -> u64) -> Raw {
        let mut best = (usize::MAX, u64::MAX);
        for d in c.search.min_px()..=c.search.max_px() {
            let cost = cost(d);
            if cost < best.1 {
                best = (d, cost);
            }
        }
        Raw {
            shift: best.0,
            cost: best.1,
        }
    }

    /// The paper's SfLM by its definition: per strip and window, column sums from the pixels,
    /// every candidate's 1-D MAE, first argmin.
    pub fn projection(a: &[u8], b: &[u8], w: usize, h: usize, p: ProjectionParams, c: &MatchConfig) -> Vec<Raw> {
        let windows = cells(w, h, c, (p.window, p.strip_height), (p.window_stride, p.strip_stride));
        windows
            .into_iter()
            .map(|(q, y0)| {
                let col_sum =
                    |img: &[u8], x: usize| -> i64 { (y0..y0 + p.strip_height).map(|y| img[y * w + x] as i64).sum() };
                first_argmin(c, |d| {
                    (q..q + p.window)
                        .map(|x| (col_sum(a, x) - col_sum(b, b_col(x, d, c.direction))).unsigned_abs())
                        .sum()
                })
            })
            .collect()
    }

    /// The 2-D block matcher by its definition.
    pub fn block(a: &[u8], b: &[u8], w: usize, h: usize, p: BlockParams, c: &MatchConfig) -> Vec<Raw> {
        let blocks = cells(w, h, c, (p.block, p.block), (p.grid, p.grid));
        blocks
            .into_iter()
            .map(|(q, y0)| {
                first_argmin(c, |d| {
                    let mut cost = 0u64;
                    for y in y0..y0 + p.block {
                        for x in q..q + p.block {
                            cost += a[y * w + x].abs_diff(b[y * w + b_col(x, d, c.direction)]) as u64;
                        }
                    }
                    cost
                })
            })
            .collect()
    }
}

/// `m`'s map of `(a, b)` is the reference's `want`: as many cells, the same shifts, and costs
/// the reference's sums over the `area` pixels of a cell.
fn equals_reference(
    m: &mut dyn Matcher,
    (a, b): (&[u8], &[u8]),
    (w, h): (usize, usize),
    want: &[reference::Raw],
    area: usize,
) -> Result<(), TestCaseError> {
    let map = run(m, a, b, w, h).unwrap();
    prop_assert_eq!(map.len(), want.len());
    for (got, want) in map.iter().zip(want) {
        prop_assert_eq!(got.shift_px, want.shift as f32);
        prop_assert_eq!(got.cost, want.cost as f32 / area as f32);
    }
    Ok(())
}

fn random_pair(w: usize, h: usize, seed: u64) -> (Vec<u8>, Vec<u8>) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let a = (0..w * h).map(|_| rng.r#gen()).collect();
    let b = (0..w * h).map(|_| rng.r#gen()).collect();
    (a, b)
}

fn arb_direction() -> impl Strategy<Value = Direction> {
    prop_oneof![Just(Direction::Leftward), Just(Direction::Rightward)]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// On random textures (uncorrelated frames, the hardest case for tie-breaking), the fast
    /// projection matcher gives exactly the reference's argmin and cost, on every CPU level.
    #[test]
    fn projection_matches_the_reference(
        seed in any::<u64>(),
        w in 60usize..140,
        h in 16usize..60,
        strip_height in 1usize..20,
        strip_stride in 1usize..7,
        window in 1usize..20,
        window_stride in 1usize..7,
        min in 0usize..6,
        n in 1usize..40,
        direction in arb_direction(),
    ) {
        let band = 40usize.min(w - min - n);
        prop_assume!(strip_height <= h && window <= band && (w - band) / 2 >= min + n);
        let (a, b) = random_pair(w, h, seed);
        let p = ProjectionParams { strip_height, strip_stride, window, window_stride };
        for cpu in cpus() {
            let c = config((min, min + n - 1), direction, band, Refinements::none(), cpu);
            let want = reference::projection(&a, &b, w, h, p, &c);
            let mut m = ProjectionMatcher::new(p, c).unwrap();
            equals_reference(&mut m, (&a, &b), (w, h), &want, strip_height * window)?;
        }
    }

    /// The same for the block matcher, whatever the block and grid (tiles of any side).
    #[test]
    fn block_matches_the_reference(
        seed in any::<u64>(),
        w in 60usize..120,
        h in 12usize..40,
        block in 1usize..14,
        grid in 1usize..9,
        min in 0usize..6,
        n in 1usize..40,
        direction in arb_direction(),
    ) {
        let band = 32usize.min(w - min - n);
        prop_assume!(block <= h && block <= band && (w - band) / 2 >= min + n);
        let (a, b) = random_pair(w, h, seed);
        let p = BlockParams { block, grid };
        for cpu in cpus() {
            let c = config((min, min + n - 1), direction, band, Refinements::none(), cpu);
            let want = reference::block(&a, &b, w, h, p, &c);
            let mut m = BlockMatcher::new(p, c).unwrap();
            equals_reference(&mut m, (&a, &b), (w, h), &want, block * block)?;
        }
    }
}

/// SIMD and scalar kernels give bit-identical shift maps, over sizes with odd tails.
mod simd_equivalence {
    use super::*;

    /// The equivalence tests below compare against every level `all_supported` lists: make sure
    /// the SIMD level of the machine (or of qemu, for the NEON cross test) is among them.
    #[test]
    fn the_simd_level_of_this_cpu_is_tested() {
        #[cfg(target_arch = "aarch64")]
        assert!(CpuLevel::all_supported().contains(&CpuLevel::Neon));
        #[cfg(target_arch = "x86_64")]
        {
            assert_eq!(
                CpuLevel::all_supported().contains(&CpuLevel::Avx2),
                std::arch::is_x86_feature_detected!("avx2")
            );
            assert_eq!(
                CpuLevel::all_supported().contains(&CpuLevel::Avx512),
                std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("avx2")
            );
        }
    }

    const CASES: &[(usize, usize, usize, u64)] = &[
        // (band width, search min, candidates, seed)
        (200, 0, 64, 1),
        (197, 3, 61, 2),
        (33, 0, 1, 3),
        (64, 5, 17, 4),
        (120, 1, 33, 5),
        (75, 0, 100, 6),
    ];

    /// The SIMD levels of this CPU, or `None` (said on stderr) when it has none to compare.
    fn simd_levels() -> Option<Vec<CpuLevel>> {
        let levels = CpuLevel::all_supported()[1..].to_vec();
        if levels.is_empty() {
            eprintln!("no SIMD level on this CPU: nothing to compare");
            return None;
        }
        Some(levels)
    }

    /// Every level of `levels` gives the scalar level's map, bit for bit; a failure names the
    /// level and `what`.
    fn assert_levels_agree(levels: &[CpuLevel], run_at: impl Fn(CpuLevel) -> ShiftMap, what: std::fmt::Arguments<'_>) {
        let scalar = run_at(CpuLevel::Scalar);
        for &simd in levels {
            assert!(maps_equal(&scalar, &run_at(simd)), "{simd:?} {what}");
        }
    }

    /// Projection sizes by name: strip height and stride, window and window stride.
    fn strips(strip_height: usize, strip_stride: usize, window: usize, window_stride: usize) -> ProjectionParams {
        ProjectionParams {
            strip_height,
            strip_stride,
            window,
            window_stride,
        }
    }

    /// Only the confidence tests, with these thresholds.
    fn confidence_only(min_texture: f32, max_uniqueness_ratio: f32) -> Refinements {
        Refinements {
            subpixel: false,
            confidence: Some(Confidence {
                min_texture,
                max_uniqueness_ratio,
            }),
            median: false,
        }
    }

    fn maps_equal(a: &ShiftMap, b: &ShiftMap) -> bool {
        a.geometry() == b.geometry()
            && a.iter().zip(b.iter()).all(|(x, y)| {
                x.shift_px.to_bits() == y.shift_px.to_bits()
                    && x.cost.to_bits() == y.cost.to_bits()
                    && x.status == y.status
            })
    }

    #[test]
    fn projection_simd_equals_scalar() {
        let Some(levels) = simd_levels() else {
            return;
        };
        for &(band, min, n, seed) in CASES {
            for direction in [Direction::Leftward, Direction::Rightward] {
                for refine in [Refinements::none(), Refinements::paper(), improved()] {
                    for params in [ProjectionParams::default(), strips(9, 3, 11, 5), strips(16, 16, 16, 16)] {
                        let (w, h) = (band + 2 * (min + n) + 7, 77);
                        let (a, b) = shifted_pair(w, h, (min + n / 2) as f32 + 0.4, direction, seed);
                        let run_at = |cpu| {
                            let mut m = ProjectionMatcher::new(
                                params,
                                config((min, min + n - 1), direction, band, refine, cpu),
                            )
                            .unwrap();
                            run(&mut m, &a, &b, w, h).unwrap()
                        };
                        let what = format_args!("{band} {min} {n} {direction:?} {params:?} {refine:?}");
                        assert_levels_agree(&levels, run_at, what);
                    }
                }
            }
        }
    }

    /// The AVX-512 path matches 32 strips at a time: frame heights around whole batches, strip
    /// sizes whose stride does and does not divide the height, every refinement alone and
    /// together, and pairs of very low contrast (many equal costs: the first minimum must win,
    /// and the neighbours and the second cost must be those of that minimum, as in the scalar
    /// specification).
    #[test]
    fn projection_simd_equals_scalar_across_strip_batches() {
        let Some(levels) = simd_levels() else {
            return;
        };
        let params = [
            ProjectionParams::default(),
            strips(12, 4, 8, 2),
            strips(5, 1, 16, 16),
            strips(16, 24, 16, 4),
        ];
        let mut rng = Pcg64::seed_from_u64(77);
        for (i, &h) in [16, 139, 140, 144, 301].iter().enumerate() {
            for (band, min, n) in [(200, 0, 64), (45, 2, 17), (96, 0, 1), (64, 1, 70)] {
                for direction in [Direction::Leftward, Direction::Rightward] {
                    for low_contrast in [false, true] {
                        let w = band + 2 * (min + n) + 9;
                        let (a, b) = if low_contrast {
                            let mut noise = || (0..w * h).map(|_| rng.gen_range(0..3u8)).collect::<Vec<_>>();
                            (noise(), noise())
                        } else {
                            shifted_pair(w, h, (min + n / 3) as f32, direction, i as u64)
                        };
                        for p in params {
                            if p.strip_height > h {
                                continue;
                            }
                            let texture_only = confidence_only(1.5, 1.0);
                            // Thresholds in the thick of the low-contrast pairs' values, so that a
                            // texture or a second-best cost off by one term flips cells.
                            let texture_near = confidence_only(0.3, 1.0);
                            let uniqueness_only = confidence_only(0.0, 0.97);
                            let subpixel_only = Refinements {
                                subpixel: true,
                                confidence: None,
                                median: false,
                            };
                            for refine in [
                                Refinements::paper(),
                                Refinements::none(),
                                improved(),
                                Refinements::full(Confidence::PROJECTION),
                                texture_only,
                                texture_near,
                                uniqueness_only,
                                subpixel_only,
                            ] {
                                let run_at = |cpu| {
                                    let c = config((min, min + n - 1), direction, band, refine, cpu);
                                    run(&mut ProjectionMatcher::new(p, c).unwrap(), &a, &b, w, h).unwrap()
                                };
                                let what =
                                    format_args!("h {h} band {band} {min}+{n} {direction:?} {p:?} low {low_contrast}");
                                assert_levels_agree(&levels, run_at, what);
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn block_simd_equals_scalar() {
        let Some(levels) = simd_levels() else {
            return;
        };
        for &(band, min, n, seed) in CASES {
            for direction in [Direction::Leftward, Direction::Rightward] {
                for refine in [Refinements::none(), improved()] {
                    for params in [
                        BlockParams::default(),
                        BlockParams { block: 15, grid: 10 },
                        BlockParams { block: 7, grid: 3 },
                    ] {
                        if params.block > band {
                            continue;
                        }
                        let (w, h) = (band + 2 * (min + n) + 5, 61);
                        let (a, b) = shifted_pair(w, h, (min + n / 2) as f32 + 0.3, direction, seed);
                        let run_at = |cpu| {
                            let mut m =
                                BlockMatcher::new(params, config((min, min + n - 1), direction, band, refine, cpu))
                                    .unwrap();
                            run(&mut m, &a, &b, w, h).unwrap()
                        };
                        assert_levels_agree(
                            &levels,
                            run_at,
                            format_args!("{band} {min} {n} {direction:?} {params:?}"),
                        );
                    }
                }
            }
        }
    }
}

mod errors {
    use super::*;

    #[test]
    fn sizes_must_match_and_fit() {
        let (a, b) = random_pair(300, 50, 1);
        let mut m = ProjectionMatcher::new(ProjectionParams::default(), MatchConfig::default()).unwrap();
        let mut map = ShiftMap::new();
        let va = LumaView::new(&a, 300, 50).unwrap();
        let vb = LumaView::new(&b[..300 * 40], 300, 40).unwrap();
        assert!(matches!(
            m.match_pair(&va, &vb, &mut map),
            Err(Error::SizeMismatch { .. })
        ));
        // Band 200 centred in 300 px leaves 50 px: a 64-candidate search does not fit.
        let err = m.match_pair(&va, &va, &mut map).unwrap_err();
        assert!(matches!(err, Error::SearchOutsideFrame { max_fit: 50, .. }), "{err}");
        assert!(err.to_string().contains("largest shift that fits"));
    }

    #[test]
    fn nonsense_parameters_are_refused() {
        let bad = [
            ProjectionParams {
                strip_stride: 0,
                ..ProjectionParams::default()
            },
            ProjectionParams {
                window_stride: 0,
                ..ProjectionParams::default()
            },
            ProjectionParams {
                strip_height: 0,
                ..ProjectionParams::default()
            },
            ProjectionParams {
                strip_height: 129,
                ..ProjectionParams::default()
            },
        ];
        for p in bad {
            assert!(
                matches!(
                    ProjectionMatcher::new(p, MatchConfig::default()),
                    Err(Error::Parameter(sflm_core::OutOfRange { .. }))
                ),
                "{p:?}"
            );
        }
        // A window wider than the band is refused once the frame is known.
        let p = ProjectionParams {
            window: 201,
            ..ProjectionParams::default()
        };
        let m = ProjectionMatcher::new(p, MatchConfig::default()).unwrap();
        assert!(matches!(
            m.layout(480, 640),
            Err(Error::Parameter(sflm_core::OutOfRange { name: "window", .. }))
        ));
        assert!(BlockMatcher::new(BlockParams { block: 0, grid: 10 }, MatchConfig::default()).is_err());
        assert!(BlockMatcher::new(BlockParams { block: 20, grid: 0 }, MatchConfig::default()).is_err());
    }
}

/// The per-pixel disparity: known shifts, the exhaustive reference, every CPU level.
mod disparity {
    use super::*;
    use sflm_core::{DisparityMatcher, DisparityParams};

    /// Shifts of `a` to `b` at `cpu` (`NaN`: not measured).
    fn shifts(
        p: DisparityParams,
        cpu: CpuLevel,
        (a, b): (&[u8], &[u8]),
        (w, h): (usize, usize),
        search: SearchRange,
        direction: Direction,
    ) -> Vec<f32> {
        let mut m = DisparityMatcher::new(p).unwrap();
        m.set_cpu(cpu);
        m.compute(
            &LumaView::new(a, w, h).unwrap(),
            &LumaView::new(b, w, h).unwrap(),
            search,
            direction,
        )
        .unwrap();
        assert_eq!((m.width(), m.height()), (w, h));
        m.shifts().to_vec()
    }

    /// Same bits, `NaN` equal to `NaN`.
    fn same(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// The reference, written to be as simple as possible: every pixel, every shift, every
    /// sample of the box, straight from the definition in `disparity.rs`'s module doc.
    fn reference(
        p: DisparityParams,
        (a, b): (&[u8], &[u8]),
        (w, h): (usize, usize),
        search: SearchRange,
        direction: Direction,
    ) -> Vec<f32> {
        let cap = p.prefilter_cap as i64;
        let at = |img: &[u8], x: i64, y: i64| {
            img[(y.clamp(0, h as i64 - 1) as usize) * w + x.clamp(0, w as i64 - 1) as usize] as i64
        };
        // x-Sobel, clipped and offset, edges repeated; then the filtered frame's edges repeated.
        let filtered = |img: &[u8], x: i64, y: i64| {
            let (x, y) = (x.clamp(0, w as i64 - 1), y.clamp(0, h as i64 - 1));
            let mut g = 0;
            for (dy, k) in [(-1, 1), (0, 2), (1, 1)] {
                g += k * (at(img, x + 1, y + dy) - at(img, x - 1, y + dy));
            }
            g.clamp(-cap, cap) + cap
        };
        let (rx, ry) = (p.radius_x as i64, p.radius_y as i64);
        let sign = if direction == Direction::Leftward { -1 } else { 1 };
        let measured = DisparityMatcher::measured_columns(w, search, direction);
        let mut out = vec![f32::NAN; w * h];
        for y in 0..h as i64 {
            for x in measured.clone() {
                let x = x as i64;
                let costs: Vec<i64> = (search.min_px()..=search.max_px())
                    .map(|d| {
                        let mut sum = 0;
                        for j in -ry..=ry {
                            for i in -rx..=rx {
                                let fb = filtered(b, x + i + sign * d as i64, y + j);
                                sum += (filtered(a, x + i, y + j) - fb).abs();
                            }
                        }
                        sum
                    })
                    .collect();
                let mut best = 0;
                for (k, &c) in costs.iter().enumerate() {
                    if c < costs[best] {
                        best = k;
                    }
                }
                let c0 = costs[best] as f32;
                let mut shift = (search.min_px() + best) as f32;
                if p.subpixel && best > 0 && best + 1 < costs.len() {
                    let (cm, cp) = (costs[best - 1] as f32, costs[best + 1] as f32);
                    let denom = cm - 2.0 * c0 + cp;
                    if denom > 0.0 {
                        shift += (0.5 * (cm - cp) / denom).clamp(-0.5, 0.5);
                    }
                }
                if let Some(conf) = p.confidence {
                    let mut texture = 0;
                    for j in -ry..=ry {
                        for i in -rx..=rx {
                            texture += (filtered(a, x + i, y + j) - cap).abs();
                        }
                    }
                    let area = ((2 * rx + 1) * (2 * ry + 1)) as f32;
                    let second = (0..costs.len())
                        .filter(|k| k.abs_diff(best) >= 2)
                        .map(|k| costs[k])
                        .min();
                    if (texture as f32) < conf.min_texture * area
                        || (conf.max_uniqueness_ratio < 1.0
                            && second.is_some_and(|s| c0 >= conf.max_uniqueness_ratio * s as f32))
                    {
                        continue;
                    }
                }
                out[y as usize * w + x as usize] = shift;
            }
        }
        out
    }

    fn params(radius_x: usize, radius_y: usize, tests: bool) -> DisparityParams {
        DisparityParams {
            radius_x,
            radius_y,
            confidence: tests.then(|| DisparityParams::default().confidence.unwrap()),
            ..DisparityParams::default()
        }
    }

    #[test]
    fn an_integer_shift_of_a_random_texture_is_found_at_every_pixel() {
        let (w, h) = (101, 37);
        for direction in [Direction::Leftward, Direction::Rightward] {
            for (shift, seed) in [(0usize, 1), (7, 2), (23, 3), (40, 4)] {
                let (a, b) = shifted_pair(w, h, shift as f32, direction, seed);
                let search = SearchRange::new(0, 47).unwrap();
                let measured = DisparityMatcher::measured_columns(w, search, direction);
                // Without the parabola the shift itself; with it (the default) within half a
                // pixel, the parabola through SAD costs being biased towards the lower neighbour.
                let integer = DisparityParams {
                    subpixel: false,
                    ..DisparityParams::default()
                };
                for (p, cpu) in [integer, DisparityParams::default()]
                    .into_iter()
                    .flat_map(|p| cpus().into_iter().map(move |c| (p, c)))
                {
                    let got = shifts(p, cpu, (&a, &b), (w, h), search, direction);
                    for y in 0..h {
                        for x in 0..w {
                            let s = got[y * w + x];
                            if measured.contains(&x) {
                                let ok = if p.subpixel {
                                    (s - shift as f32).abs() < 0.5
                                } else {
                                    s == shift as f32
                                };
                                // Within a box of the frame's edge the box repeats frame A's edge
                                // column, which has no match in B: not asserted there.
                                let edge = x <= p.radius_x || x + p.radius_x + 1 >= w;
                                assert!(ok || edge, "{cpu:?} {direction:?} shift {shift} at ({x}, {y}): {s}");
                            } else {
                                assert!(s.is_nan(), "{cpu:?} {direction:?} ({x}, {y}) is not measurable");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_flat_frame_is_not_measured() {
        let (w, h) = (64, 20);
        let flat = vec![128u8; w * h];
        let search = SearchRange::new(0, 15).unwrap();
        let got = shifts(
            DisparityParams::default(),
            CpuLevel::detect(),
            (&flat, &flat),
            (w, h),
            search,
            Direction::Leftward,
        );
        assert!(got.iter().all(|s| s.is_nan()));
    }

    /// Odd sizes and candidate counts on both sides of the 16- and 32-lane vectors.
    const CASES: &[(usize, usize, usize, usize, usize, usize, u64)] = &[
        // (width, height, search min, candidates, radius x, radius y, seed)
        (97, 23, 0, 61, 4, 4, 1),
        (61, 9, 3, 1, 0, 0, 2),
        (45, 17, 0, 31, 7, 7, 3),
        (83, 13, 5, 33, 2, 5, 4),
        (150, 11, 0, 97, 3, 1, 5),
        (40, 31, 2, 17, 1, 3, 6),
    ];

    #[test]
    fn every_cpu_level_gives_the_scalar_shifts() {
        for &(w, h, min, n, rx, ry, seed) in CASES {
            let search = SearchRange::new(min, min + n - 1).unwrap();
            for direction in [Direction::Leftward, Direction::Rightward] {
                // A textured pair with its true shift inside the search, and noise (ties).
                let (a, b) = shifted_pair(w, h, (min + n / 2) as f32, direction, seed);
                let (na, nb) = random_pair(w, h, seed);
                for (a, b) in [(&a, &b), (&na, &nb)] {
                    for tests in [false, true] {
                        let p = params(rx, ry, tests);
                        let scalar = shifts(p, CpuLevel::Scalar, (a, b), (w, h), search, direction);
                        for cpu in cpus() {
                            let got = shifts(p, cpu, (a, b), (w, h), search, direction);
                            assert!(same(&scalar, &got), "{cpu:?} {direction:?} {w}x{h} {search} r{rx}x{ry}");
                        }
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

        /// On random frames (uncorrelated: the hardest case for ties), every level gives exactly
        /// the exhaustive reference's shifts, tests and parabola included.
        #[test]
        fn disparity_matches_the_reference(
            seed in any::<u64>(),
            w in 20usize..70,
            h in 1usize..14,
            min in 0usize..6,
            n in 1usize..40,
            rx in 0usize..5,
            ry in 0usize..5,
            tests in any::<bool>(),
            subpixel in any::<bool>(),
            direction in arb_direction(),
        ) {
            let max = (min + n - 1).min(w - 1);
            let search = SearchRange::new(min.min(max), max).unwrap();
            let (a, b) = random_pair(w, h, seed);
            let p = DisparityParams { subpixel, ..params(rx, ry, tests) };
            let want = reference(p, (&a, &b), (w, h), search, direction);
            for cpu in cpus() {
                let got = shifts(p, cpu, (&a, &b), (w, h), search, direction);
                prop_assert!(same(&want, &got), "{:?}", cpu);
            }
        }
    }
}
