//! The accuracy-against-speed plot: each system's accuracy at each speed, beside the paper's.

use std::path::Path;

use image::RgbImage;
use plotters::prelude::*;

use sflm_plot::draw_fitted;

use super::{MAX_PLOT_PX, MIN_PLOT_PX, PAPER_TABLE, System, TableRow, ensure_font, save_png};
use crate::EvalError;

/// Accuracy against speed for every system in `rows`, `width × height` pixels: ours as filled
/// points joined by lines, the paper's Table 1 accuracies as hollow circles of the same colour.
/// Rows with an undefined accuracy are left out. The title says what is plotted; `subject`, on
/// the line under it, what it was measured on (`lab preset, SfLM paper profile`); the IR and
/// LIDAR protocol of the rows is added to it.
pub fn accuracy_plot(rows: &[TableRow], subject: &str, width: u32, height: u32) -> Result<RgbImage, EvalError> {
    for (name, v) in [("plot width_px", width), ("plot height_px", height)] {
        if !(MIN_PLOT_PX..=MAX_PLOT_PX).contains(&v) {
            return Err(EvalError::Parameter(sflm_core::OutOfRange {
                name,
                value: v as f64,
                min: MIN_PLOT_PX as f64,
                max: MAX_PLOT_PX as f64,
            }));
        }
    }
    ensure_font()?;
    let plot_err = |e: &dyn std::fmt::Display| EvalError::Plot {
        what: "accuracy against speed",
        message: e.to_string(),
    };
    let mut series: Vec<(System, Vec<(f64, f64)>)> = Vec::new();
    for system in System::ALL {
        let mut pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.system == system && r.speed_mps.is_finite())
            .filter_map(|r| r.counts.accuracy().map(|a| (r.speed_mps, a * 100.0)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        if !pts.is_empty() {
            series.push((system, pts));
        }
    }
    let speeds = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.0))
        .chain(PAPER_TABLE.iter().map(|p| p.speed_mps));
    let x_max = speeds.fold(0.0f64, f64::max) * 1.08 + 0.05;
    let y_min = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.1))
        .chain(PAPER_TABLE.iter().map(|p| p.acc_pct as f64))
        .fold(100.0f64, f64::min);
    let y_min = ((y_min - 5.0) / 10.0).floor().max(0.0) * 10.0;

    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let font = |size: f64| ("sans-serif", size).into_font();
        let scale = (height as f64 / 480.0).clamp(0.6, 4.0);
        // The legend sits in a column of its own right of the chart, so it never hides a point.
        let legend_w = ((150.0 * scale) as u32).min(width / 3);
        let (head, body) = root.split_vertically((64.0 * scale) as u32);
        let centre = (width / 2) as i32;
        let (title, line) = head.split_vertically((36.0 * scale) as u32);
        draw_fitted(
            &title,
            "Accuracy against cart speed, four leaf detectors",
            22.0 * scale,
            centre,
        )
        .map_err(|e| plot_err(&e))?;
        let mut protocols: Vec<&str> = Vec::new();
        for r in rows {
            if !protocols.contains(&r.protocol.as_str()) {
                protocols.push(r.protocol.as_str());
            }
        }
        let subject = match protocols.as_slice() {
            [] => subject.to_string(),
            p => format!("{subject}; IR and LIDAR under the {} protocol", p.join(" and ")),
        };
        draw_fitted(&line, &subject, 15.0 * scale, centre).map_err(|e| plot_err(&e))?;
        let (plot_area, legend_area) = body.split_horizontally(width - legend_w);
        let mut chart = ChartBuilder::on(&plot_area)
            .margin((12.0 * scale) as u32)
            .x_label_area_size((40.0 * scale) as u32)
            .y_label_area_size((52.0 * scale) as u32)
            .build_cartesian_2d(0.0..x_max, y_min..100.0)
            .map_err(|e| plot_err(&e))?;
        chart
            .configure_mesh()
            .x_desc("speed (m/s)")
            .y_desc("accuracy (%)")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(font(14.0 * scale))
            .axis_desc_style(font(16.0 * scale))
            .draw()
            .map_err(|e| plot_err(&e))?;
        let r = (4.0 * scale) as i32;
        for system in System::ALL {
            let colour = system.colour();
            chart
                .draw_series(
                    PAPER_TABLE
                        .iter()
                        .filter(|p| p.system == system)
                        .map(|p| Circle::new((p.speed_mps, p.acc_pct as f64), r + 2, colour.stroke_width(2))),
                )
                .map_err(|e| plot_err(&e))?;
        }
        for (system, pts) in &series {
            let colour = system.colour();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| plot_err(&e))?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, r, colour.filled())))
                .map_err(|e| plot_err(&e))?;
        }
        let step = (24.0 * scale) as i32;
        let top = (20.0 * scale) as i32;
        let style = font(14.0 * scale).color(&BLACK);
        for (i, system) in System::ALL.into_iter().enumerate() {
            let y = top + i as i32 * step;
            let colour = system.colour();
            legend_area
                .draw(&PathElement::new(vec![(4, y), (28, y)], colour.stroke_width(2)))
                .map_err(|e| plot_err(&e))?;
            legend_area
                .draw(&Circle::new((16, y), r, colour.filled()))
                .map_err(|e| plot_err(&e))?;
            legend_area
                .draw(&Text::new(
                    format!("{} (ours)", system.label()),
                    (36, y - step / 3),
                    style.clone(),
                ))
                .map_err(|e| plot_err(&e))?;
        }
        let y = top + 4 * step + step / 2;
        legend_area
            .draw(&Circle::new((16, y), r + 2, BLACK.stroke_width(2)))
            .map_err(|e| plot_err(&e))?;
        legend_area
            .draw(&Text::new("paper, Table 1", (36, y - step / 3), style.clone()))
            .map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
    }
    RgbImage::from_raw(width, height, buf).ok_or_else(|| EvalError::Plot {
        what: "accuracy against speed",
        message: "plot buffer of the wrong size".into(),
    })
}

/// Draws [`accuracy_plot`] and saves it as PNG at `path`.
pub fn write_accuracy_plot(
    path: &Path,
    rows: &[TableRow],
    subject: &str,
    width: u32,
    height: u32,
) -> Result<(), EvalError> {
    save_png(&accuracy_plot(rows, subject, width, height)?, path)
}
