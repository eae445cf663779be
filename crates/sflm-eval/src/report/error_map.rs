//! The error-coloured wall map (the paper's Fig. 10): bare, one pixel per cell, or as a figure
//! with its title, axes in metres and a legend of what each colour means.

use std::path::Path;

use image::{Rgb, RgbImage};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use sflm_plot::draw_fitted;

use super::{MAX_PLOT_PX, MIN_PLOT_PX, ensure_font, save_png};
use crate::{Confusion, EvalError, WallMap};

/// Error-map colour of a true positive (leaf found): mid grey, as the paper's Fig. 10.
pub const COLOUR_TP: [u8; 3] = [128, 128, 128];
/// Error-map colour of a true negative (bare wall left bare): white.
pub const COLOUR_TN: [u8; 3] = [255, 255, 255];
/// Error-map colour of a false positive (over-estimation): red.
pub const COLOUR_FP: [u8; 3] = [220, 30, 30];
/// Error-map colour of a false negative (under-estimation, or nothing measured): blue.
pub const COLOUR_FN: [u8; 3] = [30, 70, 220];
/// Error-map colour of a cell the system is not scored on (the IR barrier's map off its
/// receivers' rows under the paper's protocol): pale yellow.
pub const COLOUR_UNSCORED: [u8; 3] = [250, 236, 180];

/// The paper's Fig. 10 for any system: each pixel of the wall coloured by its confusion class,
/// [`COLOUR_TP`] grey, [`COLOUR_TN`] white, [`COLOUR_FP`] red, [`COLOUR_FN`] blue. Same
/// orientation as the maps (row 0 at the top of the wall).
pub fn error_map(estimate: &WallMap, truth: &WallMap) -> Result<RgbImage, EvalError> {
    error_map_within(estimate, truth, None)
}

/// [`error_map`] over the cells `scored` marks (leaf = scored; `None` = all), the others
/// [`COLOUR_UNSCORED`]; the three maps must have the same geometry.
pub fn error_map_within(estimate: &WallMap, truth: &WallMap, scored: Option<&WallMap>) -> Result<RgbImage, EvalError> {
    // Checks the geometries.
    counts_within(estimate, truth, scored)?;
    let g = estimate.geometry();
    let mut img = RgbImage::new(g.width_px as u32, g.height_px as u32);
    for (i, (px, (&e, &t))) in img
        .pixels_mut()
        .zip(estimate.leaves().iter().zip(truth.leaves()))
        .enumerate()
    {
        *px = Rgb(match (e, t) {
            _ if scored.is_some_and(|s| !s.leaves()[i]) => COLOUR_UNSCORED,
            (true, true) => COLOUR_TP,
            (false, false) => COLOUR_TN,
            (true, false) => COLOUR_FP,
            (false, true) => COLOUR_FN,
        });
    }
    Ok(img)
}

fn counts_within(estimate: &WallMap, truth: &WallMap, scored: Option<&WallMap>) -> Result<Confusion, EvalError> {
    match scored {
        Some(scored) => Confusion::compare_within(estimate, truth, scored),
        None => Confusion::compare(estimate, truth),
    }
}

/// What each colour of an error map means, for legends, in the order of [`COLOUR_TP`] ….
pub const ERROR_MAP_LEGEND: [([u8; 3], &str); 4] = [
    (COLOUR_TP, "leaf found (true positive)"),
    (COLOUR_TN, "bare wall left bare (true negative)"),
    (COLOUR_FP, "leaf where there is none (false positive)"),
    (COLOUR_FN, "leaf missed or not measured (false negative)"),
];

/// The narrowest an error map is drawn in [`error_map_figure`], pixels.
const FIGURE_MAP_MIN_PX: usize = 900;
/// The widest (and highest) an error map is drawn in [`error_map_figure`], pixels.
const FIGURE_MAP_MAX_PX: usize = 4000;

/// [`error_map_within`] as a figure that reads on its own: `title` above it (what the map is
/// of: the system, the preset, the speed, as the caller words it), the map between axes in
/// metres (position along the row, height above the ground), and below it a legend: what each
/// colour means ([`ERROR_MAP_LEGEND`]) and how much of the scored wall it covers, then the TPR,
/// FPR and accuracy over the scored cells (and, with `scored`, how much of the wall that is).
///
/// The map is drawn pixel for pixel (nearest neighbour), enlarged by a whole factor when it is
/// narrower than 900 px and sampled down by one when a side exceeds 4000 px, so its colours stay
/// exactly [`COLOUR_TP`], [`COLOUR_TN`], [`COLOUR_FP`], [`COLOUR_FN`] and [`COLOUR_UNSCORED`].
pub fn error_map_figure(
    estimate: &WallMap,
    truth: &WallMap,
    scored: Option<&WallMap>,
    title: &str,
) -> Result<RgbImage, EvalError> {
    let map = error_map_within(estimate, truth, scored)?;
    let counts = counts_within(estimate, truth, scored)?;
    let g = estimate.geometry();
    let (w, h) = (g.width_px, g.height_px);
    let side = w.max(h);
    let (up, down) = if side > FIGURE_MAP_MAX_PX {
        (1, side.div_ceil(FIGURE_MAP_MAX_PX))
    } else {
        (FIGURE_MAP_MIN_PX.div_ceil(w).min(FIGURE_MAP_MAX_PX / side).max(1), 1)
    };
    let (map_w, map_h) = (w.div_ceil(down) * up, h.div_ceil(down) * up);
    let scale = (map_w as f64 / 900.0).clamp(1.0, 3.0);
    let px = |v: f64| (v * scale).round() as u32;
    let (margin, title_h, x_labels, y_labels, legend_h) = (px(14.0), px(40.0), px(40.0), px(60.0), px(92.0));
    let width = (y_labels + map_w as u32 + 2 * margin).clamp(MIN_PLOT_PX, MAX_PLOT_PX);
    let height = (title_h + map_h as u32 + x_labels + legend_h).clamp(MIN_PLOT_PX, MAX_PLOT_PX);
    ensure_font()?;
    let plot_err = |e: &dyn std::fmt::Display| EvalError::Plot {
        what: "error map",
        message: e.to_string(),
    };
    let (x0, y0) = (g.origin_x_m, g.origin_y_m);
    let (x1, y1) = (x0 + w as f64 * g.resolution_m, y0 + h as f64 * g.resolution_m);
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    let (cols, rows) = {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let font = |size: f64| ("sans-serif", size * scale).into_font();
        let (head, rest) = root.split_vertically(title_h);
        draw_fitted(&head, title, 20.0 * scale, (width / 2) as i32).map_err(|e| plot_err(&e))?;
        let (chart_area, legend_area) = rest.split_vertically(map_h as u32 + x_labels);
        let mut chart = ChartBuilder::on(&chart_area)
            .margin_left(margin)
            .margin_right(margin)
            .x_label_area_size(x_labels)
            .y_label_area_size(y_labels)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err(&e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("position along the row (m)")
            .y_desc("height (m)")
            .x_label_formatter(&|v| format!("{v:.1}"))
            .y_label_formatter(&|v| format!("{v:.1}"))
            .label_style(font(12.0))
            .axis_desc_style(font(13.0))
            .draw()
            .map_err(|e| plot_err(&e))?;
        let range = chart.plotting_area().get_pixel_range();
        // The legend: two columns of colour, meaning and share of the wall, then the rates.
        let total = counts.total().max(1) as f64;
        let shares = [counts.tp, counts.tn, counts.fp, counts.fn_];
        let (row_h, swatch) = (px(24.0), px(14.0) as i32);
        let col_w = (width - 2 * margin) / 2;
        for (i, ((colour, meaning), n)) in ERROR_MAP_LEGEND.iter().zip(shares).enumerate() {
            let x = (margin + (i as u32 % 2) * col_w) as i32;
            let y = (px(10.0) + (i as u32 / 2) * row_h) as i32;
            let [r, g, b] = *colour;
            legend_area
                .draw(&Rectangle::new(
                    [(x, y), (x + 2 * swatch, y + swatch)],
                    RGBColor(r, g, b).filled(),
                ))
                .map_err(|e| plot_err(&e))?;
            legend_area
                .draw(&Rectangle::new(
                    [(x, y), (x + 2 * swatch, y + swatch)],
                    BLACK.stroke_width(1),
                ))
                .map_err(|e| plot_err(&e))?;
            let of = if scored.is_some() {
                "of the scored wall"
            } else {
                "of the wall"
            };
            let text = format!("{meaning}: {:.1} % {of}", 100.0 * n as f64 / total);
            legend_area
                .draw(&Text::new(
                    text,
                    (x + 2 * swatch + px(8.0) as i32, y + swatch / 2),
                    font(13.0).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
                ))
                .map_err(|e| plot_err(&e))?;
        }
        let pct = |r: Option<f64>| r.map_or("—".to_string(), |v| format!("{:.1} %", 100.0 * v));
        let mut rates = format!(
            "TPR {}, FPR {}, accuracy {}",
            pct(counts.tpr()),
            pct(counts.fpr()),
            pct(counts.accuracy())
        );
        if scored.is_some() {
            let share = 100.0 * counts.total() as f64 / g.len().max(1) as f64;
            rates.push_str(&format!(
                " on the scored {share:.1} % of the wall (pale yellow: not scored)"
            ));
        }
        legend_area
            .draw(&Text::new(
                rates,
                (margin as i32, (px(10.0) + 2 * row_h) as i32 + swatch / 2),
                font(13.0).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
        range
    };
    let mut img = RgbImage::from_raw(width, height, buf).ok_or_else(|| EvalError::Plot {
        what: "error map",
        message: "plot buffer of the wrong size".into(),
    })?;
    // The map itself, pixel for pixel, into the plotting area the axes frame.
    let (rw, rh) = (
        (cols.end - cols.start).max(1) as usize,
        (rows.end - rows.start).max(1) as usize,
    );
    for dy in 0..rh {
        for dx in 0..rw {
            let (x, y) = (cols.start + dx as i32, rows.start + dy as i32);
            if x < 0 || y < 0 || x as u32 >= width || y as u32 >= height {
                continue;
            }
            let (mx, my) = ((dx * w / rw).min(w - 1), (dy * h / rh).min(h - 1));
            img.put_pixel(x as u32, y as u32, *map.get_pixel(mx as u32, my as u32));
        }
    }
    Ok(img)
}

/// Draws [`error_map_figure`] and saves it as PNG at `path`.
pub fn write_error_map_figure(
    path: &Path,
    estimate: &WallMap,
    truth: &WallMap,
    scored: Option<&WallMap>,
    title: &str,
) -> Result<(), EvalError> {
    save_png(&error_map_figure(estimate, truth, scored, title)?, path)
}
