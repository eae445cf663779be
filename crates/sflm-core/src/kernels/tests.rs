//! Each SIMD level of this CPU against the scalar specification, kernel by kernel, over sizes
//! with odd tails (the whole shift maps are compared in `tests/matchers.rs`).

use super::*;
use crate::shiftmap::CellStatus;
use rand::{Rng, SeedableRng};

/// The SIMD levels of this CPU, each compared with the scalar specification below (found once:
/// the tests ask in their innermost loops).
fn simd_levels() -> &'static [CpuLevel] {
    static LEVELS: std::sync::OnceLock<Vec<CpuLevel>> = std::sync::OnceLock::new();
    LEVELS.get_or_init(|| {
        let levels: Vec<_> = CpuLevel::all_supported().into_iter().filter(|l| l.has_simd()).collect();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            assert!(levels.contains(&CpuLevel::Avx2));
        }
        levels
    })
}

#[test]
fn sum_row_blocks_simd_equals_scalar() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
    let (width, height, stride) = (300, 40, 307);
    // Random pixels, and all 255 for the largest sums (16 rows: 4080).
    for saturated in [false, true] {
        let data: Vec<u8> = (0..stride * height)
            .map(|_| if saturated { 255 } else { rng.r#gen() })
            .collect();
        let view = LumaView::with_stride(&data, width, height, stride).unwrap();
        for len in [16, 17, 31, 32, 33, 47, 63, 64, 65, 201, 264, 300] {
            for x0 in [0, 3, width - len].into_iter().filter(|x0| x0 + len <= width) {
                for rb in [1, 2, 3, 4, 5, 7, 16] {
                    let n_blocks = height / rb;
                    for reversed in [false, true] {
                        let run = |cpu| {
                            // A sentinel past the blocks catches stores out of place.
                            let mut out = vec![0xABCDu16; n_blocks * len + 40];
                            let g = RowBlocks {
                                rows: rb,
                                count: n_blocks,
                                x0,
                                x1: x0 + len,
                                reversed,
                            };
                            sum_row_blocks(cpu, &view, &g, &mut out);
                            out
                        };
                        let spec = run(CpuLevel::Scalar);
                        assert!(spec[n_blocks * len..].iter().all(|&v| v == 0xABCD));
                        for &cpu in simd_levels() {
                            assert_eq!(run(cpu), spec, "{cpu:?} len {len} x0 {x0} rb {rb} reversed {reversed}");
                        }
                    }
                }
            }
        }
    }
}

/// The paper's profile: cells straight from the kernel's argmins, against `Selector::finish`.
#[test]
fn select_strip_fast_path_equals_finish() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    let (n, lanes) = (64, 64);
    // Past i32::MAX − 0xFFFF the vector version gives way to the scalar one.
    let big = (i32::MAX - 0xFFFF) as usize;
    for windows in [1, 7, 8, 9, 15, 16, 17, 47, 48] {
        for min_px in [0, 5, 1000, big, big + 1, i32::MAX as usize - 10, 1 << 40] {
            for pixels in [256.0f32, 1.0, 3.0, 91.0, 4096.0, 16_777_216.0] {
                let sel = Selector {
                    min_px,
                    n,
                    subpixel: false,
                    confidence: None,
                    pixels,
                };
                let best: Vec<u64> = (0..windows)
                    .map(|w| {
                        // Extreme costs on the first windows, and a second cost on some.
                        let cost = match w {
                            0 => 0,
                            1 => u16::MAX,
                            _ => rng.r#gen(),
                        };
                        let second = rng.gen_bool(0.5).then(|| rng.gen_bool(0.5).then(|| rng.r#gen()));
                        Best::pack(rng.gen_range(0..n), cost, second)
                    })
                    .collect();
                for cpu in std::iter::once(CpuLevel::Scalar).chain(simd_levels().iter().copied()) {
                    let mut costs = vec![0u16; windows * lanes];
                    let (mut shifts, mut cell_costs) = (vec![f32::NAN; windows], vec![f32::NAN; windows]);
                    let mut statuses = vec![CellStatus::Ambiguous; windows];
                    let mut out = CellsMut {
                        shifts: &mut shifts,
                        costs: &mut cell_costs,
                        statuses: &mut statuses,
                    };
                    select_strip_u16(cpu, &sel, &mut costs, lanes, &[], &best, &mut out);
                    for (w, &b) in best.iter().enumerate() {
                        let want = sel.finish(&costs[..n], Best::index(b), Best::cost(b), None, 0);
                        let what = format!("{cpu:?} windows {windows} min {min_px} pixels {pixels} window {w}");
                        assert_eq!(shifts[w].to_bits(), want.shift_px.to_bits(), "shift, {what}");
                        assert_eq!(cell_costs[w].to_bits(), want.cost.to_bits(), "cost, {what}");
                        assert_eq!(statuses[w], want.status, "status, {what}");
                    }
                }
            }
        }
    }
}

/// The projection costs of one strip at each level against the scalar specification: every
/// lane's cost and each window's argmin (the first minimum on ties: small values make many),
/// over bands, windows and candidate counts with odd tails.
#[test]
fn projection_costs_u16_simd_equals_scalar() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(13);
    for (window, window_stride) in [(16, 4), (7, 3), (5, 5), (12, 8), (1, 1)] {
        for band in [window, 37, 64, 101] {
            if band < window {
                continue;
            }
            for n in [1usize, 2, 5, 16, 17, 33, 48, 63, 64, 65, 100] {
                for (reversed, top) in [(false, 4080u16), (true, 4080), (false, 3), (true, 3)] {
                    let lanes = n.div_ceil(16) * 16;
                    let windows = (band - window) / window_stride + 1;
                    let g = ProjectionGeometry {
                        band,
                        a_len: band,
                        b_len: band + n - 1,
                        reversed,
                        n,
                        lanes,
                        window,
                        window_stride,
                        windows,
                        row_blocks_per_strip: 1,
                        row_block_step: 1,
                    };
                    let a: Vec<u16> = (0..band).map(|_| rng.gen_range(0..=top)).collect();
                    // Frame B's strip, then the zeros the vector loads read past it.
                    let mut b: Vec<u16> = (0..band + n - 1).map(|_| rng.gen_range(0..=top)).collect();
                    b.resize(band + lanes - 1, 0);
                    let run = |cpu| {
                        let mut partial = vec![0u16; (g.blocks().n_blocks + 1) * 64];
                        let mut costs = vec![0u16; windows * lanes];
                        let mut best = vec![0u64; windows];
                        projection_costs_u16(cpu, &g, &a, &b, &mut partial, &mut costs, &mut best, true, true);
                        (costs, best)
                    };
                    let (costs, best) = run(CpuLevel::Scalar);
                    for &cpu in simd_levels() {
                        let what = format!(
                            "{cpu:?} window {window}/{window_stride} band {band} n {n} reversed {reversed} top {top}"
                        );
                        let (c, b) = run(cpu);
                        assert_eq!(c, costs, "costs, {what}");
                        if lanes <= 64 {
                            for w in 0..windows {
                                assert_eq!(Best::index(b[w]), Best::index(best[w]), "index, {what} window {w}");
                                assert_eq!(Best::cost(b[w]), Best::cost(best[w]), "cost, {what} window {w}");
                                if let Some(second) = Best::second(b[w]) {
                                    assert_eq!(Some(second), Best::second(best[w]), "second, {what} window {w}");
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The block matcher's tile and block costs at each level against the scalar specification,
/// over tile sides, row lengths and candidate counts with odd tails (the padded lanes of the
/// tiles are unspecified; the blocks' are `u32::MAX`).
#[test]
fn tile_and_block_costs_simd_equal_scalar() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(17);
    for t in [1, 3, 4, 5, 10, 16] {
        for tiles_x in [1, 2, 7] {
            for n in [1usize, 5, 31, 32, 33, 64, 70] {
                for reversed in [false, true] {
                    let band = tiles_x * t + rng.gen_range(0..3);
                    let (per_block, step) = if tiles_x >= 2 { (2, 1) } else { (1, 1) };
                    let cols = (tiles_x - per_block) / step + 1;
                    let g = TileGeometry::new(t, per_block, step, cols, band, n, reversed);
                    let (lanes, a_len, b_stride, b_len) = (g.lanes, g.a_len, g.b_stride, band + n - 1);
                    assert_eq!((g.tiles_x, a_len, lanes), (tiles_x, tiles_x * t, n.div_ceil(32) * 32));
                    assert_eq!(b_stride, b_len + lanes - n);
                    let a_rows: Vec<u8> = (0..t * a_len).map(|_| rng.r#gen()).collect();
                    let mut b_rows = vec![0u8; t * b_stride];
                    for r in 0..t {
                        for v in &mut b_rows[r * b_stride..r * b_stride + b_len] {
                            *v = rng.r#gen();
                        }
                    }
                    let what = format!("t {t} tiles {tiles_x} n {n} reversed {reversed}");
                    let tiles = |cpu| {
                        let mut out = vec![0u16; tiles_x * lanes];
                        tile_costs(cpu, &g, &a_rows, &b_rows, &mut out);
                        out
                    };
                    let spec = tiles(CpuLevel::Scalar);
                    for &cpu in simd_levels() {
                        let got = tiles(cpu);
                        for tc in 0..tiles_x {
                            assert_eq!(
                                got[tc * lanes..tc * lanes + n],
                                spec[tc * lanes..tc * lanes + n],
                                "{cpu:?} {what} tile {tc}"
                            );
                        }
                    }
                    // Two rows of tiles, blocks from the second.
                    let two: Vec<u16> = spec.iter().chain(&spec).map(|&v| v ^ rng.gen_range(0..4)).collect();
                    let blocks = |cpu| {
                        let mut costs = vec![7u32; g.cols * lanes];
                        block_costs(cpu, &g, &two, 2 - per_block, &mut costs);
                        costs
                    };
                    let spec = blocks(CpuLevel::Scalar);
                    assert!(spec.chunks(lanes).all(|c| c[n..].iter().all(|&v| v == u32::MAX)));
                    for &cpu in simd_levels() {
                        assert_eq!(blocks(cpu), spec, "{cpu:?} {what} blocks");
                    }
                }
            }
        }
    }
}

/// The per-pixel disparity's column sums, box sums and argmins at each level against the scalar
/// specification, over candidate counts on both sides of each vector width and of the 256 lanes
/// up to which the AVX2 argmins are unrolled, box widths and row lengths with odd tails.
#[test]
fn disparity_kernels_simd_equal_scalar() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(23);
    for n in [1usize, 2, 15, 16, 17, 31, 32, 33, 61, 64, 65, 100, 255, 256, 257, 300] {
        for radius_x in [0, 1, 4, 7] {
            let lanes = n.div_ceil(32) * 32;
            let columns = 2 * radius_x + 1 + rng.gen_range(0..40);
            let g = DisparityGeometry {
                n,
                lanes,
                columns,
                radius_x,
            };
            let what = format!("n {n} radius {radius_x} columns {columns}");
            // Column sums: a first row added, then a row in and a row out, from random sums
            // (the wrapping arithmetic is exact whatever the start).
            let row = |rng: &mut rand_pcg::Pcg64| {
                let a: Vec<u16> = (0..columns).map(|_| rng.gen_range(0..127)).collect();
                let b: Vec<u16> = (0..g.b_len()).map(|_| rng.gen_range(0..127)).collect();
                (a, b)
            };
            let (add, sub) = (row(&mut rng), row(&mut rng));
            let start: Vec<u16> = (0..columns * lanes).map(|_| rng.r#gen()).collect();
            let columns_at = |cpu| {
                let mut cols = start.clone();
                disparity_columns(cpu, &g, (&add.0, &add.1), None, &mut cols);
                let first = cols.clone();
                disparity_columns(cpu, &g, (&sub.0, &sub.1), Some((&add.0, &add.1)), &mut cols);
                (first, cols)
            };
            let spec = columns_at(CpuLevel::Scalar);
            let mut only_sub = start.clone();
            disparity_columns(CpuLevel::Scalar, &g, (&sub.0, &sub.1), None, &mut only_sub);
            assert_eq!(spec.1, only_sub, "{what}: the row added first is taken away again");
            for &cpu in simd_levels() {
                assert_eq!(columns_at(cpu), spec, "{cpu:?} {what} columns");
            }
            // Box sums of random column sums (small, so that ties are common).
            let cols: Vec<u16> = (0..columns * lanes).map(|_| rng.gen_range(0..300)).collect();
            let boxes_at = |cpu| {
                // A sentinel past the boxes catches stores out of place.
                let mut costs = vec![0xABCDu16; (g.pixels() + 1) * lanes];
                disparity_boxes(cpu, &g, &cols, &mut costs);
                costs
            };
            let boxes = boxes_at(CpuLevel::Scalar);
            assert!(boxes[g.pixels() * lanes..].iter().all(|&v| v == 0xABCD));
            for &cpu in simd_levels() {
                assert_eq!(boxes_at(cpu), boxes, "{cpu:?} {what} boxes");
            }
            // Argmins: padded lanes hold anything (here the smallest values), `pad` hides them.
            let mut costs = boxes.clone();
            for (k, v) in costs.iter_mut().enumerate() {
                if k % lanes >= n {
                    *v = 0;
                }
            }
            let pad: Vec<u16> = (0..lanes).map(|k| if k < n { 0 } else { u16::MAX }).collect();
            for want_second in [false, true] {
                let picks_at = |cpu| {
                    let mut best = vec![0u64; g.pixels()];
                    disparity_picks(cpu, &g, &costs, &pad, want_second, &mut best);
                    best
                };
                let spec = picks_at(CpuLevel::Scalar);
                for &cpu in simd_levels() {
                    assert_eq!(picks_at(cpu), spec, "{cpu:?} {what} picks, second {want_second}");
                }
            }
        }
    }
}

/// The per-pixel decision's box residual of tile residual `(r, c)`, as simply as it can be
/// written: rows `r ..= r + 2·ry`, columns `c ..= c + 2·rx` from the first ones given.
fn naive_tile_box(a: (&[u8], usize), b: (&[u8], usize), r: usize, c: usize, rx: usize, ry: usize) -> u16 {
    let mut s = 0u32;
    for y in r..=r + 2 * ry {
        for x in c..=c + 2 * rx {
            s += a.0[y * a.1 + x].abs_diff(b.0[y * b.1 + x]) as u32;
        }
    }
    u16::try_from(s).expect("15 · 15 · 255 fits 16 bits")
}

/// Every SIMD level's tile kernel against the naive box: all radii, row counts 1 ..= 8, random
/// strides, random and saturated (255 against 0) residuals, a random `best` to fold into; the
/// rows past `rows` untouched. The buffers end at the last byte the kernel may read.
#[test]
fn tile_box_simd_equals_the_naive_box() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(18);
    let levels = simd_levels();
    assert!(!levels.is_empty() || cfg!(not(any(target_arch = "x86_64", target_arch = "aarch64"))));
    assert!(!tile_box(
        CpuLevel::Scalar,
        (&[0; 64], 32),
        (&[0; 64], 32),
        1,
        (0, 0),
        &mut [[0; 16]; 8]
    ));
    for case in 0..3 {
        for rx in 0..=7 {
            for ry in 0..=7 {
                for rows in 1..=8 {
                    let n = rows + 2 * ry;
                    let (sa, sb) = (rng.gen_range(32..80), rng.gen_range(32..80));
                    let fill = |len: usize, rng: &mut rand_pcg::Pcg64, v: u8| -> Vec<u8> {
                        (0..len).map(|_| if case == 2 { v } else { rng.r#gen() }).collect()
                    };
                    let a = fill((n - 1) * sa + 32, &mut rng, 255);
                    let b = fill((n - 1) * sb + 32, &mut rng, 0);
                    // Case 0 folds into random sums, the others into sums above any.
                    let start: [[u16; 16]; 8] = std::array::from_fn(|_| {
                        std::array::from_fn(|_| if case >= 1 { u16::MAX } else { rng.gen_range(0..4000) })
                    });
                    for &cpu in levels {
                        let mut best = start;
                        assert!(tile_box(cpu, (&a, sa), (&b, sb), rows, (rx, ry), &mut best), "{cpu:?}");
                        for (r, row) in best.iter().enumerate() {
                            for (c, &got) in row.iter().enumerate() {
                                let want = if r < rows {
                                    start[r][c].min(naive_tile_box((&a, sa), (&b, sb), r, c, rx, ry))
                                } else {
                                    start[r][c]
                                };
                                assert_eq!(got, want, "{cpu:?} case {case} r {rx},{ry} rows {rows} at {r},{c}");
                            }
                        }
                    }
                }
            }
        }
    }
}
