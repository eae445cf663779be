//! From the costs of one cell to its shift: argmin, sub-pixel parabola, uniqueness, texture.
//!
//! The argmin keeps the first minimum (the smallest shift) on ties, in every kernel.

use crate::params::{Confidence, MatchConfig};
use crate::shiftmap::{Cell, CellStatus};

/// A cost value the kernels produce: `u16` for the projection kernel's fast path, `u32` elsewhere.
pub(crate) trait Cost: Copy + Ord + Into<u32> {
    /// A value larger than any real cost, for padded lanes.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    const PAD: Self;
}

impl Cost for u16 {
    const PAD: Self = u16::MAX;
}

impl Cost for u32 {
    const PAD: Self = u32::MAX;
}

/// Index and value of the first minimum (scalar specification).
pub(crate) fn argmin<T: Cost>(costs: &[T]) -> (usize, T) {
    let mut best = 0;
    let mut best_cost = costs[0];
    for (i, &c) in costs.iter().enumerate().skip(1) {
        if c < best_cost {
            best = i;
            best_cost = c;
        }
    }
    (best, best_cost)
}

/// Smallest cost among shifts at least two candidates away from `best` (scalar specification).
pub(crate) fn second_non_adjacent<T: Cost>(costs: &[T], best: usize) -> Option<T> {
    costs
        .iter()
        .enumerate()
        .filter(|(i, _)| i.abs_diff(best) >= 2)
        .map(|(_, &c)| c)
        .min()
}

/// What turns a cell's costs into a [`Cell`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Selector {
    /// Shift of candidate 0.
    pub min_px: usize,
    /// Number of real candidates (the cost slices may be padded beyond).
    pub n: usize,
    pub subpixel: bool,
    pub confidence: Option<Confidence>,
    /// Pixels per cell: turns cost and texture sums into means per pixel.
    pub pixels: f32,
}

impl Selector {
    pub fn new(config: &MatchConfig, pixels_per_cell: usize) -> Self {
        Self {
            min_px: config.search.min_px(),
            n: config.search.len(),
            subpixel: config.refine.subpixel,
            confidence: config.refine.confidence,
            pixels: pixels_per_cell as f32,
        }
    }

    /// The cell, given its real costs, the argmin, the best non-adjacent cost (needed only with
    /// the confidence test) and the texture sum of frame A over the cell.
    #[inline]
    pub fn finish<T: Cost>(&self, costs: &[T], best: usize, best_cost: T, second: Option<T>, texture_sum: u32) -> Cell {
        let c0: u32 = best_cost.into();
        let mut shift = (self.min_px + best) as f32;
        if self.subpixel && best > 0 && best + 1 < self.n {
            let cm = Into::<u32>::into(costs[best - 1]) as f32;
            let cp = Into::<u32>::into(costs[best + 1]) as f32;
            let denom = cm - 2.0 * c0 as f32 + cp;
            if denom > 0.0 {
                shift += (0.5 * (cm - cp) / denom).clamp(-0.5, 0.5);
            }
        }
        let mut status = CellStatus::Valid;
        if let Some(conf) = self.confidence {
            if (texture_sum as f32) < conf.min_texture * self.pixels {
                status = CellStatus::LowTexture;
            } else if conf.max_uniqueness_ratio < 1.0
                && let Some(second) = second
                && c0 as f32 >= conf.max_uniqueness_ratio * Into::<u32>::into(second) as f32
            {
                status = CellStatus::Ambiguous;
            }
        }
        Cell {
            shift_px: shift,
            cost: c0 as f32 / self.pixels,
            status,
        }
    }

    /// Whether `finish` needs the best non-adjacent cost.
    pub fn needs_second(&self) -> bool {
        self.confidence.is_some_and(|c| c.max_uniqueness_ratio < 1.0)
    }

    /// Scalar path: argmin, second best and finish in one call.
    pub fn select_scalar<T: Cost>(&self, costs: &[T], texture_sum: u32) -> Cell {
        let costs = &costs[..self.n];
        let (best, best_cost) = argmin(costs);
        let second = if self.needs_second() {
            second_non_adjacent(costs, best)
        } else {
            None
        };
        self.finish(costs, best, best_cost, second, texture_sum)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{Refinements, SearchRange};

    fn selector(subpixel: bool, confidence: Option<Confidence>, n: usize) -> Selector {
        let config = MatchConfig {
            search: SearchRange::new(10, 10 + n - 1).unwrap(),
            refine: Refinements {
                subpixel,
                confidence,
                median: false,
            },
            ..MatchConfig::default()
        };
        Selector::new(&config, 4)
    }

    #[test]
    fn argmin_keeps_the_first_minimum() {
        assert_eq!(argmin(&[5u32, 3, 3, 4]), (1, 3));
        assert_eq!(argmin(&[1u16]), (0, 1));
    }

    #[test]
    fn second_skips_the_neighbours() {
        assert_eq!(second_non_adjacent(&[9u32, 2, 1, 2, 8, 7], 2), Some(7));
        assert_eq!(second_non_adjacent(&[9u32, 1, 2], 1), None);
    }

    #[test]
    fn parabola_finds_the_vertex() {
        // Costs sampled from (x - 2.3)^2 at x = 0..5: the vertex lies 0.3 px right of index 2.
        let costs: Vec<u32> = (0..6).map(|x| ((x as f32 - 2.3).powi(2) * 1000.0) as u32).collect();
        let cell = selector(true, None, 6).select_scalar(&costs, 0);
        assert!((cell.shift_px - 12.3).abs() < 0.01, "{}", cell.shift_px);
        let plain = selector(false, None, 6).select_scalar(&costs, 0);
        assert_eq!(plain.shift_px, 12.0);
    }

    #[test]
    fn minimum_at_the_edge_is_not_refined() {
        let cell = selector(true, None, 3).select_scalar(&[1u32, 5, 9], 0);
        assert_eq!(cell.shift_px, 10.0);
    }

    #[test]
    fn confidence_marks_flat_and_ambiguous_cells() {
        let conf = Confidence {
            min_texture: 1.0,
            max_uniqueness_ratio: 0.8,
        };
        let s = selector(false, Some(conf), 6);
        // Texture 3 over 4 pixels = 0.75 < 1.0.
        assert_eq!(
            s.select_scalar(&[9u32, 1, 9, 9, 9, 9], 3).status,
            CellStatus::LowTexture
        );
        // Best 8, second 9 (non-adjacent): 8 >= 0.8 * 9 → ambiguous.
        assert_eq!(
            s.select_scalar(&[20u32, 8, 20, 20, 9, 20], 40).status,
            CellStatus::Ambiguous
        );
        // Best 2, second 9: unique.
        let cell = s.select_scalar(&[20u32, 2, 20, 20, 9, 20], 40);
        assert_eq!(cell.status, CellStatus::Valid);
        assert_eq!(cell.cost, 0.5);
        // Two perfect matches are ambiguous.
        assert_eq!(
            s.select_scalar(&[0u32, 5, 5, 0, 5, 5], 40).status,
            CellStatus::Ambiguous
        );
    }
}
