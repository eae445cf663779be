//! The `--png` picture: the shift map over frame A, for people.
//!
//! Frame A is drawn in grey at its own size, so pixel coordinates are those of the CSV. Over the
//! band each cell's pitch rectangle (centre ± pitch / 2, so the rectangles tile without
//! overlapping) is tinted with the Turbo colour map of its shift, scaled over the search range;
//! a cell without a measurement is drawn darkened and hatched; outside the band the frame is
//! slightly dimmed. A colour bar from the smallest to the largest shift of the search runs along
//! the bottom rows, over the frame (there is no font yet, so the legend goes to standard error).

use image::{Rgb, RgbImage};
use sflm_core::{SearchRange, ShiftMap};

use sflm_plot::colour::{TURBO_SPAN, turbo, turbo_measured};

use crate::frames::Frame;

/// Height of the colour bar along the bottom, in pixels (never more than a quarter of the frame).
const BAR_HEIGHT_PX: usize = 12;
/// Weight of the colour over the grey frame in a valid cell.
const TINT_ALPHA: f32 = 0.6;
/// Brightness left outside the band.
const OUTSIDE_BAND_GAIN: f32 = 0.75;
/// Brightness left in a cell without a measurement.
const INVALID_GAIN: f32 = 0.35;
/// Period of the diagonal hatching of cells without a measurement, in pixels.
const HATCH_PERIOD_PX: usize = 6;

/// Where a shift lies on the colour scale of `search`, as an argument of `turbo`.
fn scale(shift_px: f32, search: SearchRange) -> f32 {
    let (lo, hi) = (search.min_px() as f32, search.max_px() as f32);
    let t = if hi > lo {
        ((shift_px - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    TURBO_SPAN.0 + t * (TURBO_SPAN.1 - TURBO_SPAN.0)
}

fn gain(grey: u8, g: f32) -> u8 {
    (grey as f32 * g).round() as u8
}

/// Draws `map` over `frame`; `band` is the analysed columns `x0..x1` of frame A.
pub fn shift_picture(frame: &Frame, map: &ShiftMap, band: (usize, usize), search: SearchRange) -> RgbImage {
    let (w, h) = (frame.width, frame.height);
    let g = map.geometry();
    let mut out = RgbImage::new(w as u32, h as u32);
    // The cell whose pitch rectangle holds pixel centre `p`, along one axis.
    let cell_index = |p: usize, first: f32, pitch: f32, count: usize| {
        let f = (p as f32 + 0.5 - first) / pitch + 0.5;
        (f >= 0.0 && f < count as f32).then_some(f as usize)
    };
    for y in 0..h {
        let row_cell = cell_index(y, g.first_y_px, g.pitch_y_px, g.rows);
        for x in 0..w {
            let grey = frame.pixels[y * w + x];
            let cell = row_cell.zip(cell_index(x, g.first_x_px, g.pitch_x_px, g.cols));
            let rgb = match cell {
                Some((row, col)) if (band.0..band.1).contains(&x) => {
                    let cell = map.cell(col, row);
                    if cell.is_valid() {
                        let c = turbo(scale(cell.shift_px, search));
                        c.map(|c| (TINT_ALPHA * c as f32 + (1.0 - TINT_ALPHA) * grey as f32).round() as u8)
                    } else if (x + y) % HATCH_PERIOD_PX == 0 {
                        [0; 3]
                    } else {
                        [gain(grey, INVALID_GAIN); 3]
                    }
                }
                _ => [gain(grey, OUTSIDE_BAND_GAIN); 3],
            };
            out.put_pixel(x as u32, y as u32, Rgb(rgb));
        }
    }
    draw_colour_bar(&mut out);
    out
}

/// The colour scale along the bottom rows, left = smallest shift, with a black line above it.
fn draw_colour_bar(img: &mut RgbImage) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let bar = BAR_HEIGHT_PX.min(h / 4);
    if bar == 0 {
        return;
    }
    for x in 0..w {
        let t = if w > 1 { x as f32 / (w - 1) as f32 } else { 0.5 };
        let c = turbo_measured(t);
        for y in h - bar..h {
            img.put_pixel(x as u32, y as u32, Rgb(c));
        }
        if h > bar {
            img.put_pixel(x as u32, (h - bar - 1) as u32, Rgb([0; 3]));
        }
    }
}

/// The legend of [`shift_picture`], for standard error.
pub fn legend(search: SearchRange) -> String {
    format!(
        "blue = {} px … green … red = {} px (search range); dark hatched = no measurement; dimmed = outside the band",
        search.min_px(),
        search.max_px()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shift_scale_runs_from_blue_to_red() {
        let search = SearchRange::new(0, 63).unwrap();
        let [r0, g0, b0] = turbo(scale(0.0, search));
        let [r1, g1, b1] = turbo(scale(63.0, search));
        assert!(b0 > 2 * r0 && b0 > 2 * g0, "{:?}", [r0, g0, b0]);
        assert!(r1 > 4 * b1 && r1 > 4 * g1, "{:?}", [r1, g1, b1]);
        assert_eq!(turbo(scale(100.0, search)), turbo(scale(63.0, search)));
        let [_, g, _] = turbo(0.5);
        assert!(g > 200, "{:?}", turbo(0.5));
        assert_eq!(turbo(-3.0), turbo(0.0));
        assert_eq!(turbo(f32::NAN), turbo(0.0));
    }
}
