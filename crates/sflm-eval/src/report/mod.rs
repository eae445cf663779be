//! Table 1 and its figures: CSV, Markdown beside the paper's numbers, the error-coloured wall
//! map (the paper's Fig. 10, bare or as a figure with its title, axes and legend) and the
//! accuracy-against-speed plot.
//!
//! Every figure says what it shows: its title names the quantity, a line under it the pass
//! (preset, speed, profile, protocol: the caller's words), and a legend says what each colour
//! or mark means.
//!
//! `mod.rs` holds the tables and what every figure shares (the font, PNG output);
//! [`error_map`](error_map()) and its figure are in `error_map.rs`, the accuracy plot in `plot.rs`.
//!
//! Text in plots is drawn with DejaVu Sans, shipped in `assets/fonts/` and embedded in the
//! binary, so plots render the same on a machine without any font installed.

use std::fmt::Write as _;
use std::path::Path;

use image::{ImageFormat, RgbImage};
use plotters::prelude::*;

use crate::systems::Protocol;
use crate::{Confusion, EvalError};

mod error_map;
mod plot;

pub use error_map::{
    COLOUR_FN, COLOUR_FP, COLOUR_TN, COLOUR_TP, COLOUR_UNSCORED, ERROR_MAP_LEGEND, error_map, error_map_figure,
    error_map_within, write_error_map_figure,
};
pub use plot::{accuracy_plot, write_accuracy_plot};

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
    /// Confusion counts against the ground truth, over the cells the system is scored on.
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

/// Saves an RGB image as PNG (whatever the extension of `path`).
pub fn save_png(image: &RgbImage, path: &Path) -> Result<(), EvalError> {
    image
        .save_with_format(path, ImageFormat::Png)
        .map_err(|source| EvalError::Image {
            path: path.to_path_buf(),
            source,
        })
}

/// Registers the shipped font as plotters' `sans-serif` (`sflm_plot::ensure_font`), as
/// every plot does before it draws text.
pub fn ensure_font() -> Result<(), EvalError> {
    sflm_plot::ensure_font().map_err(|e| EvalError::Plot {
        what: "font",
        message: e.to_string(),
    })
}

pub use sflm_plot::{MAX_PLOT_PX, MIN_PLOT_PX};

#[cfg(test)]
mod tests;
