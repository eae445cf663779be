//! Table 1 and its figures: CSV, Markdown beside the paper's numbers, the error-coloured wall
//! map (the paper's Fig. 10, bare or as a figure with its title, axes and legend) and the
//! accuracy-against-speed plot.
//!
//! Every figure says what it shows: its title names the quantity, a line under it the pass
//! (preset, speed, profile, protocol: the caller's words), and a legend says what each colour
//! or mark means.
//!
//! Text in plots is drawn with DejaVu Sans, shipped in `assets/fonts/` and embedded in the
//! binary, so plots render the same on a machine without any font installed.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::OnceLock;

use image::{ImageFormat, Rgb, RgbImage};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

use crate::systems::Protocol;
use crate::{Confusion, EvalError, WallMap};

/// The four leaf detectors of the paper's bench (§3.2–3.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum System {
    /// Infrared barrier (§3.2).
    Ir,
    /// 2-D LIDAR (§3.3).
    Lidar,
    /// RGB-D stereo camera (§3.4).
    Rgbd,
    /// Structure from Linear Motion (§3.5).
    Sflm,
}

impl System {
    /// The four systems in the paper's order.
    pub const ALL: [System; 4] = [System::Ir, System::Lidar, System::Rgbd, System::Sflm];

    /// The name in files: `ir`, `lidar`, `rgbd`, `sflm`.
    pub fn as_str(self) -> &'static str {
        match self {
            System::Ir => "ir",
            System::Lidar => "lidar",
            System::Rgbd => "rgbd",
            System::Sflm => "sflm",
        }
    }

    /// The name in tables and plots.
    pub fn label(self) -> &'static str {
        match self {
            System::Ir => "IR barrier",
            System::Lidar => "LIDAR",
            System::Rgbd => "RGB-D",
            System::Sflm => "SfLM",
        }
    }

    /// The system named `name` in files, if any.
    pub fn from_name(name: &str) -> Option<System> {
        System::ALL.into_iter().find(|s| s.as_str() == name)
    }

    fn colour(self) -> RGBColor {
        match self {
            System::Ir => RGBColor(230, 120, 0),
            System::Lidar => RGBColor(0, 140, 70),
            System::Rgbd => RGBColor(40, 90, 200),
            System::Sflm => RGBColor(200, 30, 60),
        }
    }
}

/// One line of our Table 1: a system at a speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableRow {
    /// The system.
    pub system: System,
    /// Cart speed, m/s.
    pub speed_mps: f64,
    /// Samples along the height of the wall (Table 1's "Vertical Res").
    pub vertical_res: f64,
    /// Samples per metre along the row (Table 1's "Horizontal Res").
    pub horizontal_res_per_m: f64,
    /// Confusion counts against the ground truth.
    pub counts: Confusion,
    /// What area of the wall an IR or LIDAR sample stood for (RGB-D and SfLM are mapped the
    /// same under both).
    pub protocol: Protocol,
}

/// Header of `table.csv`.
pub const CSV_HEADER: &str = "system,speed_mps,vertical_res,horizontal_res_per_m,tp,fp,tn,fn,tpr,fpr,acc,protocol";

/// `table.csv`: [`CSV_HEADER`], then one line per row; rates as fractions 0..1 with 6 decimals,
/// an empty field for an undefined rate (see [`Confusion`]); speeds and resolutions in Rust's
/// shortest round-trip form.
pub fn csv_string(rows: &[TableRow]) -> String {
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    let rate = |r: Option<f64>| r.map(|v| format!("{v:.6}")).unwrap_or_default();
    for r in rows {
        let c = r.counts;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            r.system.as_str(),
            r.speed_mps,
            r.vertical_res,
            r.horizontal_res_per_m,
            c.tp,
            c.fp,
            c.tn,
            c.fn_,
            rate(c.tpr()),
            rate(c.fpr()),
            rate(c.accuracy()),
            r.protocol.as_str()
        );
    }
    s
}

/// Writes [`csv_string`] to `path`.
pub fn write_csv(path: &Path, rows: &[TableRow]) -> Result<(), EvalError> {
    write_text(path, &csv_string(rows))
}

fn write_text(path: &Path, text: &str) -> Result<(), EvalError> {
    std::fs::write(path, text).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// One line of the paper's Table 1, as published.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRow {
    /// The system (the paper's "Stereo" is [`System::Rgbd`]).
    pub system: System,
    /// Cart speed, m/s.
    pub speed_mps: f64,
    /// Scan frequency, as printed.
    pub scan_freq: &'static str,
    /// Vertical resolution, as printed.
    pub vertical_res: &'static str,
    /// Horizontal resolution, as printed.
    pub horizontal_res: &'static str,
    /// True-positive rate, percent.
    pub tpr_pct: u8,
    /// False-positive rate, percent.
    pub fpr_pct: u8,
    /// Accuracy, percent.
    pub acc_pct: u8,
}

const fn paper(
    system: System,
    speed_mps: f64,
    scan_freq: &'static str,
    vertical_res: &'static str,
    horizontal_res: &'static str,
    rates: [u8; 3],
) -> PaperRow {
    PaperRow {
        system,
        speed_mps,
        scan_freq,
        vertical_res,
        horizontal_res,
        tpr_pct: rates[0],
        fpr_pct: rates[1],
        acc_pct: rates[2],
    }
}

/// The paper's Table 1 ("Comparison of proposed methods", §4 of the paper in
/// `shared/paper/sflm-canopy-profiling-2022.md`), the published numbers exactly: laboratory
/// bench, synthetic vineyard 1.5 m × 7 m, cart at 0.1 and 0.6 m/s.
pub const PAPER_TABLE: [PaperRow; 8] = [
    paper(System::Ir, 0.1, "30 Hz", "4 points", "350 lines/m", [83, 13, 85]),
    paper(System::Ir, 0.6, "30 Hz", "4 points", "60 lines/m", [56, 25, 68]),
    paper(System::Lidar, 0.1, "5 Hz", "80 points", "50 lines/m", [87, 22, 81]),
    paper(System::Lidar, 0.6, "5 Hz", "80 points", "8 lines/m", [79, 29, 74]),
    paper(System::Rgbd, 0.1, "10–30 fps", "600 pixel", "400 pixel/m", [84, 14, 85]),
    paper(System::Rgbd, 0.6, "10–30 fps", "600 pixel", "400 pixel/m", [84, 14, 85]),
    paper(
        System::Sflm,
        0.1,
        "10–30 fps",
        "2 × 160 points",
        "2 × 100 points/m",
        [83, 19, 82],
    ),
    paper(
        System::Sflm,
        0.6,
        "10–30 fps",
        "2 × 160 points",
        "2 × 100 points/m",
        [83, 19, 82],
    ),
];

/// The paper's line for `system` at `speed_mps` (within 1 mm/s), if the paper measured it.
pub fn paper_row(system: System, speed_mps: f64) -> Option<&'static PaperRow> {
    PAPER_TABLE
        .iter()
        .find(|p| p.system == system && (p.speed_mps - speed_mps).abs() < 1e-3)
}

/// Table 1 in Markdown: our figures, then the paper's beside them (— where the paper has no
/// measurement at that speed), and below the table the protocol the rows were mapped under
/// ([`Protocol::description`]). Rates in percent with one decimal.
pub fn markdown(rows: &[TableRow]) -> String {
    let mut s = String::from(
        "| system | speed (m/s) | vertical res | horizontal res (/m) | TPR | FPR | ACC \
         | paper vertical res | paper horizontal res | paper TPR | paper FPR | paper ACC |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let pct = |r: Option<f64>| r.map(|v| format!("{:.1}%", v * 100.0)).unwrap_or_else(|| "—".into());
    for r in rows {
        let c = r.counts;
        let _ = write!(
            s,
            "| {} | {} | {:.0} | {:.1} | {} | {} | {} ",
            r.system.label(),
            r.speed_mps,
            r.vertical_res,
            r.horizontal_res_per_m,
            pct(c.tpr()),
            pct(c.fpr()),
            pct(c.accuracy())
        );
        match paper_row(r.system, r.speed_mps) {
            Some(p) => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {}% | {}% | {}% |",
                    p.vertical_res, p.horizontal_res, p.tpr_pct, p.fpr_pct, p.acc_pct
                );
            }
            None => s.push_str("| — | — | — | — | — |\n"),
        }
    }
    s.push_str(
        "\nPaper columns: Table 1 of the paper (laboratory bench, 0.1 and 0.6 m/s); \
         rates are pixels of the wall map at about 1 cm per pixel.\n",
    );
    for p in Protocol::ALL {
        if rows.iter().any(|r| r.protocol == p) {
            let _ = writeln!(s, "Protocol {}: {}.", p.as_str(), p.description());
        }
    }
    s
}

/// Writes [`markdown`] to `path`.
pub fn write_markdown(path: &Path, rows: &[TableRow]) -> Result<(), EvalError> {
    write_text(path, &markdown(rows))
}

/// Error-map colour of a true positive (leaf found): mid grey, as the paper's Fig. 10.
pub const COLOUR_TP: [u8; 3] = [128, 128, 128];
/// Error-map colour of a true negative (bare wall left bare): white.
pub const COLOUR_TN: [u8; 3] = [255, 255, 255];
/// Error-map colour of a false positive (over-estimation): red.
pub const COLOUR_FP: [u8; 3] = [220, 30, 30];
/// Error-map colour of a false negative (under-estimation, or nothing measured): blue.
pub const COLOUR_FN: [u8; 3] = [30, 70, 220];

/// The paper's Fig. 10 for any system: each pixel of the wall coloured by its confusion class,
/// [`COLOUR_TP`] grey, [`COLOUR_TN`] white, [`COLOUR_FP`] red, [`COLOUR_FN`] blue. Same
/// orientation as the maps (row 0 at the top of the wall).
pub fn error_map(estimate: &WallMap, truth: &WallMap) -> Result<RgbImage, EvalError> {
    // Checks the geometry.
    Confusion::compare(estimate, truth)?;
    let g = estimate.geometry();
    let mut img = RgbImage::new(g.width_px as u32, g.height_px as u32);
    for (px, (&e, &t)) in img.pixels_mut().zip(estimate.leaves().iter().zip(truth.leaves())) {
        *px = Rgb(match (e, t) {
            (true, true) => COLOUR_TP,
            (false, false) => COLOUR_TN,
            (true, false) => COLOUR_FP,
            (false, true) => COLOUR_FN,
        });
    }
    Ok(img)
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

/// [`error_map`] as a figure that reads on its own: `title` above it (what the map is of: the
/// system, the preset, the speed, as the caller words it), the map between axes in metres
/// (position along the row, height above the ground), and below it a legend: what each colour
/// means ([`ERROR_MAP_LEGEND`]) and how much of the wall it covers, then the TPR, FPR and
/// accuracy.
///
/// The map is drawn pixel for pixel (nearest neighbour), enlarged by a whole factor when it is
/// narrower than 900 px and sampled down by one when a side exceeds 4000 px, so its colours stay
/// exactly [`COLOUR_TP`], [`COLOUR_TN`], [`COLOUR_FP`] and [`COLOUR_FN`].
pub fn error_map_figure(estimate: &WallMap, truth: &WallMap, title: &str) -> Result<RgbImage, EvalError> {
    let map = error_map(estimate, truth)?;
    let counts = Confusion::compare(estimate, truth)?;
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
        draw_fitted(
            &head,
            title,
            20.0 * scale,
            (width / 2) as i32,
            Pos::new(HPos::Center, VPos::Center),
        )
        .map_err(|e| plot_err(&e))?;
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
        let total = (counts.tp + counts.tn + counts.fp + counts.fn_).max(1) as f64;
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
            let text = format!("{meaning}: {:.1} % of the wall", 100.0 * n as f64 / total);
            legend_area
                .draw(&Text::new(
                    text,
                    (x + 2 * swatch + px(8.0) as i32, y + swatch / 2),
                    font(13.0).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
                ))
                .map_err(|e| plot_err(&e))?;
        }
        let pct = |r: Option<f64>| r.map_or("—".to_string(), |v| format!("{:.1} %", 100.0 * v));
        let rates = format!(
            "TPR {}, FPR {}, accuracy {}",
            pct(counts.tpr()),
            pct(counts.fpr()),
            pct(counts.accuracy())
        );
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

/// Draws `text` at `at` on `area` in `size` px, smaller if it would not fit the area's width.
fn draw_fitted<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    text: &str,
    size: f64,
    x: i32,
    pos: Pos,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let room = area.dim_in_pixel().0 as f64 * 0.96;
    let mut size = size;
    while size > 8.0 {
        let (tw, _) = area.estimate_text_size(text, &TextStyle::from(("sans-serif", size).into_font()))?;
        if (tw as f64) <= room {
            break;
        }
        size *= 0.92;
    }
    let y = area.dim_in_pixel().1 as i32 / 2;
    area.draw(&Text::new(
        text,
        (x, y),
        ("sans-serif", size).into_font().color(&BLACK).pos(pos),
    ))
}

/// Draws [`error_map_figure`] and saves it as PNG at `path`.
pub fn write_error_map_figure(path: &Path, estimate: &WallMap, truth: &WallMap, title: &str) -> Result<(), EvalError> {
    save_png(&error_map_figure(estimate, truth, title)?, path)
}

/// Saves an RGB image as PNG (whatever the extension of `path`).
pub fn save_png(image: &RgbImage, path: &Path) -> Result<(), EvalError> {
    image
        .save_with_format(path, ImageFormat::Png)
        .map_err(|source| EvalError::Image {
            path: path.to_path_buf(),
            source,
        })
}

/// The shipped font (DejaVu Sans; licence beside it in `assets/fonts/`).
static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// Registers the shipped font as plotters' `sans-serif`, once per process.
///
/// Every plot drawn with plotters' `("sans-serif", size)` font calls this first (the binary's
/// overlays and nozzle timeline too), so all of them use the shipped font.
pub fn ensure_font() -> Result<(), EvalError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    if *REGISTERED.get_or_init(|| register_font("sans-serif", FontStyle::Normal, FONT).is_ok()) {
        Ok(())
    } else {
        Err(EvalError::Plot {
            what: "font",
            message: "the shipped DejaVuSans.ttf does not parse".into(),
        })
    }
}

/// Smallest plot side accepted, pixels.
pub const MIN_PLOT_PX: u32 = 200;
/// Largest plot side accepted, pixels.
pub const MAX_PLOT_PX: u32 = 8192;

/// Accuracy against speed for every system in `rows`, `width × height` pixels: ours as filled
/// points joined by lines, the paper's Table 1 accuracies as hollow circles of the same colour.
/// Rows with an undefined accuracy are left out. The title says what is plotted; `subject`, on
/// the line under it, what it was measured on (`lab preset, SfLM paper profile`); the IR and
/// LIDAR protocol of the rows is added to it.
pub fn accuracy_plot(rows: &[TableRow], subject: &str, width: u32, height: u32) -> Result<RgbImage, EvalError> {
    for (name, v) in [("plot width_px", width), ("plot height_px", height)] {
        if !(MIN_PLOT_PX..=MAX_PLOT_PX).contains(&v) {
            return Err(EvalError::Parameter {
                name,
                value: v as f64,
                min: MIN_PLOT_PX as f64,
                max: MAX_PLOT_PX as f64,
            });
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
            Pos::new(HPos::Center, VPos::Center),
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
        draw_fitted(
            &line,
            &subject,
            15.0 * scale,
            centre,
            Pos::new(HPos::Center, VPos::Center),
        )
        .map_err(|e| plot_err(&e))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::WallGeometry;

    /// Rows shaped like the paper's: IR and LIDAR lose accuracy with speed.
    pub(crate) fn sample_rows() -> Vec<TableRow> {
        let mut rows = Vec::new();
        for (i, &speed) in [0.1, 0.6, 1.0, 2.0, 3.0].iter().enumerate() {
            for system in System::ALL {
                let loss = match system {
                    System::Ir => 40 * i as u64,
                    System::Lidar => 25 * i as u64,
                    _ => 2 * i as u64,
                };
                rows.push(TableRow {
                    system,
                    speed_mps: speed,
                    vertical_res: [4.0, 80.0, 600.0, 160.0][system as usize],
                    horizontal_res_per_m: 35.0 / speed,
                    counts: Confusion {
                        tp: 800 - loss,
                        fp: 100 + loss / 2,
                        tn: 900 - loss / 2,
                        fn_: 200 + loss,
                    },
                    protocol: Protocol::Paper,
                });
            }
        }
        rows
    }

    #[test]
    fn csv_columns_are_what_they_say() {
        let mut rows = sample_rows();
        rows.push(TableRow {
            system: System::Sflm,
            speed_mps: 0.25,
            vertical_res: 160.0,
            horizontal_res_per_m: 100.0,
            counts: Confusion::default(),
            protocol: Protocol::Footprint,
        });
        let csv = csv_string(&rows);
        let mut lines = csv.lines();
        assert_eq!(
            lines.next(),
            Some("system,speed_mps,vertical_res,horizontal_res_per_m,tp,fp,tn,fn,tpr,fpr,acc,protocol")
        );
        let header: Vec<&str> = CSV_HEADER.split(',').collect();
        let col = |name| header.iter().position(|&h| h == name).unwrap();
        let parsed: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(parsed.len(), rows.len());
        for (f, r) in parsed.iter().zip(&rows) {
            assert_eq!(f.len(), header.len());
            assert_eq!(System::from_name(f[col("system")]), Some(r.system));
            assert_eq!(f[col("speed_mps")].parse::<f64>().unwrap(), r.speed_mps);
            assert_eq!(f[col("vertical_res")].parse::<f64>().unwrap(), r.vertical_res);
            assert_eq!(
                f[col("horizontal_res_per_m")].parse::<f64>().unwrap(),
                r.horizontal_res_per_m
            );
            let n = |name| f[col(name)].parse::<u64>().unwrap();
            let c = Confusion {
                tp: n("tp"),
                fp: n("fp"),
                tn: n("tn"),
                fn_: n("fn"),
            };
            assert_eq!(c, r.counts);
            assert_eq!(Protocol::from_name(f[col("protocol")]), Some(r.protocol));
            for (name, want) in [("tpr", c.tpr()), ("fpr", c.fpr()), ("acc", c.accuracy())] {
                let got = f[col(name)];
                match want {
                    Some(v) => {
                        let g: f64 = got.parse().unwrap();
                        assert!((0.0..=1.0).contains(&g), "{name} is a fraction: {g}");
                        assert!((g - v).abs() < 1e-6, "{name}: {g} vs {v}");
                    }
                    None => assert_eq!(got, "", "undefined {name} is an empty field"),
                }
            }
        }
        assert!(
            ["ir", "lidar", "rgbd", "sflm"]
                .iter()
                .all(|n| csv.contains(&format!("\n{n},")))
        );
    }

    #[test]
    fn markdown_puts_the_papers_numbers_beside_ours() {
        let md = markdown(&sample_rows());
        let line = md.lines().find(|l| l.starts_with("| IR barrier | 0.6 ")).unwrap();
        assert!(line.contains("| 60 lines/m | 56% | 25% | 68% |"), "{line}");
        let line = md.lines().find(|l| l.starts_with("| SfLM | 0.1 ")).unwrap();
        assert!(line.contains("| 83% | 19% | 82% |"), "{line}");
        let line = md.lines().find(|l| l.starts_with("| RGB-D | 3 ")).unwrap();
        assert!(line.ends_with("| — | — | — | — | — |"), "{line}");
        // Ours: IR at 0.1 m/s is tp 800 fn 200 → 80.0 %.
        let line = md.lines().find(|l| l.starts_with("| IR barrier | 0.1 ")).unwrap();
        assert!(line.contains("| 80.0% |"), "{line}");
        assert!(
            md.contains("\nProtocol paper: each IR and LIDAR sample covers its cell"),
            "{md}"
        );
        assert!(!md.contains("Protocol footprint"), "only the rows' protocol: {md}");
        let columns = md.lines().next().unwrap().matches('|').count();
        assert!(
            md.lines()
                .take_while(|l| l.starts_with('|'))
                .all(|l| l.matches('|').count() == columns)
        );
    }

    #[test]
    fn paper_table_is_the_published_one() {
        assert_eq!(PAPER_TABLE.len(), 8);
        let p = paper_row(System::Lidar, 0.6).unwrap();
        assert_eq!(
            (p.tpr_pct, p.fpr_pct, p.acc_pct, p.horizontal_res),
            (79, 29, 74, "8 lines/m")
        );
        assert_eq!(paper_row(System::Rgbd, 0.1).unwrap().acc_pct, 85);
        assert!(paper_row(System::Sflm, 3.0).is_none());
    }

    #[test]
    fn error_map_colours_known_pixels() {
        let g = WallGeometry::new(4, 2, 0.0, 0.0, 0.01).unwrap();
        let truth = WallMap::from_leaves(g, vec![true, true, false, false, true, false, true, false]).unwrap();
        let est = WallMap::from_leaves(g, vec![true, false, true, false, false, false, true, true]).unwrap();
        let img = error_map(&est, &truth).unwrap();
        let want = [
            COLOUR_TP, COLOUR_FN, COLOUR_FP, COLOUR_TN, COLOUR_FN, COLOUR_TN, COLOUR_TP, COLOUR_FP,
        ];
        for (i, w) in want.iter().enumerate() {
            assert_eq!(&img.get_pixel(i as u32 % 4, i as u32 / 4).0, w, "pixel {i}");
        }
        // Through a PNG file and back.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("errors.png");
        save_png(&img, &path).unwrap();
        let back = image::open(&path).unwrap().to_rgb8();
        assert_eq!(back, img);
        let other = WallMap::new(WallGeometry::new(3, 2, 0.0, 0.0, 0.01).unwrap());
        assert!(matches!(
            error_map(&other, &truth),
            Err(EvalError::GeometryMismatch { .. })
        ));
    }

    #[test]
    fn error_map_figures_hold_the_map_and_a_legend_of_every_colour() {
        // A 60 × 20 wall: leaf in the left half of the truth, the estimate shifted 10 px right.
        let g = WallGeometry::new(60, 20, 1.0, 0.5, 0.01).unwrap();
        let half = |shift: usize| (0..60 * 20).map(move |i| (shift..30 + shift).contains(&(i % 60)));
        let truth = WallMap::from_leaves(g, half(0).collect()).unwrap();
        let est = WallMap::from_leaves(g, half(10).collect()).unwrap();
        let img = error_map_figure(&est, &truth, "a title").unwrap();
        // Enlarged to 900 px (15 × 60): each of the four classes covers its share of the map,
        // and its colour is also in the legend's swatch.
        assert!(img.width() >= 900 && img.height() > 300, "{:?}", img.dimensions());
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        // A legend swatch is 28 × 14 px at this size.
        let cell = 15 * 15;
        for (colour, columns) in [(COLOUR_TP, 20), (COLOUR_FP, 10), (COLOUR_FN, 10)] {
            let n = count(colour);
            let want = columns * 20 * cell;
            assert!(
                n >= want && n <= want + 28 * 14,
                "{colour:?}: {n} pixels, {want} in the map"
            );
        }
        assert!(count(COLOUR_TN) > 20 * 20 * cell);
        let other = WallMap::new(WallGeometry::new(3, 2, 0.0, 0.0, 0.01).unwrap());
        assert!(matches!(
            error_map_figure(&other, &truth, "mismatch"),
            Err(EvalError::GeometryMismatch { .. })
        ));
    }

    #[test]
    fn plot_renders_a_non_empty_png_of_the_requested_size() {
        let img = accuracy_plot(&sample_rows(), "sample rows", 800, 500).unwrap();
        assert_eq!(img.dimensions(), (800, 500));
        let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(non_white > 5_000, "{non_white} drawn pixels");
        // Every system's colour is on the plot.
        for s in System::ALL {
            let RGBColor(r, g, b) = s.colour();
            assert!(img.pixels().any(|p| p.0 == [r, g, b]), "{}", s.label());
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("accuracy.png");
        write_accuracy_plot(&path, &sample_rows(), "sample rows", 640, 400).unwrap();
        assert_eq!(image::open(&path).unwrap().to_rgb8().dimensions(), (640, 400));
        assert!(
            accuracy_plot(&[], "no rows", 640, 400).is_ok(),
            "no rows: axes and the paper's points"
        );
        assert!(matches!(
            accuracy_plot(&sample_rows(), "sample rows", 10, 400),
            Err(EvalError::Parameter { .. })
        ));
    }

    #[test]
    fn unwritable_paths_name_the_file() {
        let e = write_csv(Path::new("/nonexistent-dir/table.csv"), &sample_rows()).unwrap_err();
        assert!(e.to_string().contains("/nonexistent-dir/table.csv"), "{e}");
    }

    /// Renders the sample plot and error map to `$SFLM_EVAL_SAMPLES` (a directory), to look at.
    #[test]
    fn render_samples_when_asked() {
        let Some(dir) = std::env::var_os("SFLM_EVAL_SAMPLES") else {
            return;
        };
        let dir = Path::new(&dir);
        write_accuracy_plot(
            &dir.join("accuracy.png"),
            &sample_rows(),
            "sample rows, lab preset, SfLM paper profile",
            900,
            560,
        )
        .unwrap();
        let g = WallGeometry::covering(0.0, 3.0, 0.0, 1.5, 0.01).unwrap();
        let blob = |cx: f64, cy: f64, r: f64| {
            let mut m = WallMap::new(g);
            for row in 0..g.height_px {
                for col in 0..g.width_px {
                    let (x, y) = g.centre_m(col, row);
                    let wave = 0.05 * (x * 9.0).sin();
                    m.set(col, row, ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() < r + wave);
                }
            }
            m
        };
        let truth = blob(1.5, 0.8, 0.6);
        let est = blob(1.55, 0.75, 0.6);
        save_png(&error_map(&est, &truth).unwrap(), &dir.join("errors.png")).unwrap();
        write_error_map_figure(
            &dir.join("errors_figure.png"),
            &est,
            &truth,
            "SfLM error map: sample blob, 0.6 m/s",
        )
        .unwrap();
    }
}
