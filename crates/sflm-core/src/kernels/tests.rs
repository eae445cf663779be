//! Each SIMD level of this CPU against the scalar specification, kernel by kernel, over sizes
//! with odd tails (the whole shift maps are compared in `tests/matchers.rs`).

use super::*;
use crate::shiftmap::CellStatus;
use rand::{Rng, SeedableRng};

/// The SIMD levels of this CPU, each compared with the scalar specification below.
fn simd_levels() -> Vec<CpuLevel> {
    let levels: Vec<_> = CpuLevel::all_supported().into_iter().filter(|l| l.has_simd()).collect();
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        assert!(levels.contains(&CpuLevel::Avx2));
    }
    levels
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
                        for cpu in simd_levels() {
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
                for cpu in std::iter::once(CpuLevel::Scalar).chain(simd_levels()) {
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
