//! The evaluation bench of sflm: the paper's Table 1 (four leaf detectors against a ground truth
//! of the same wall) rebuilt as library calls, so that `sflm eval` can rerun it at any speed.
//!
//! Everything is compared in *wall coordinates*: x along the row in the direction of travel,
//! height above the ground, 1 cm per pixel by default (the paper's maps, §4). The sensors are
//! simulated by `sflm-sim`; this crate reads its recordings only through the documented format
//! (`docs/RECORDING.md`, `sflm-sim`'s reader), so a real recording in the same layout is
//! evaluated the same way.
//!
//! # Brief overview
//!
//! * [`metrics`] — [`WallGeometry`] (size, origin, resolution), [`WallMap`] (binary leaf map
//!   with [`WallMap::fill_rect_m`] for sample footprints) and [`Confusion`] (TP/FP/TN/FN, TPR,
//!   FPR, accuracy: paper eqs. 1–3; an undefined rate is `None`, never NaN).
//! * [`segment`] — the paper's ground truth (§3.1): 11×11 Gaussian blur (σ = 2.0, OpenCV's
//!   default), leaves = not (260° < hue < 340° and saturation > 20 %).
//! * [`panorama`] — [`PanoramaBuilder`]: the central bands of contiguous frames, placed by the
//!   displacement measured with sflm-core's projection matcher, or by a given one (encoder).
//! * [`report`] — `table.csv` ([`report::CSV_HEADER`]), the Markdown table beside the paper's
//!   [`report::PAPER_TABLE`], the Fig. 10 error map and the accuracy-against-speed plot.
//! * [`recording`] — [`Recording::open`]: a recording directory (meta, trajectory, frames,
//!   sensor files, ground truth); `sflm_sim::recording`, re-exported. [`WallMap`] and
//!   [`WallGeometry`] are `sflm-sim`'s too (the simulator draws the truth).
//! * [`systems`] — the IR barrier, LIDAR, RGB-D and SfLM mapped into the wall, and the
//!   paper-style ground truth; [`Protocol`]: what area an IR or LIDAR sample stands for (its
//!   cell of the sensor's grid, as the paper's resolutions read, the IR then scored on its
//!   receivers' rows only, or its physical footprint).
//! * [`mod@bench`] — one pass evaluated into Table 1 rows ([`evaluate`]).
//! * [`spray`] — spray accuracy (§4.4): the controller on a simulated pass against the truth
//!   at each nozzle and an oracle ([`spray::run_pass`]: missed canopy, wasted spray, savings,
//!   alignment of the valves' edges); [`spray::against_truth`], the same score for any pass's
//!   valve schedule (what `sflm run` reports when its input has a truth), lives in
//!   `sflm_sim::pass` with the simulated pass as a frame source and is re-exported.
//!
//! # Example
//!
//! ```
//! use sflm_eval::report::{self, System, TableRow};
//! use sflm_eval::{Confusion, Protocol, WallGeometry, WallMap};
//!
//! // A 2 m × 1.5 m wall at 1 cm per pixel, leaves in its lower half.
//! let wall = WallGeometry::covering(0.0, 2.0, 0.0, 1.5, 0.01)?;
//! let mut truth = WallMap::new(wall);
//! truth.fill_rect_m(0.0, 2.0, 0.0, 0.75, true);
//! // A sensor that saw the leaves of the first metre only.
//! let mut seen = WallMap::new(wall);
//! seen.fill_rect_m(0.0, 1.0, 0.0, 0.75, true);
//! let counts = Confusion::compare(&seen, &truth)?;
//! assert_eq!(counts.tpr(), Some(0.5));
//! assert_eq!(counts.fpr(), Some(0.0));
//! let row = TableRow {
//!     system: System::Ir,
//!     speed_mps: 0.6,
//!     vertical_res: 4.0,
//!     horizontal_res_per_m: 60.0,
//!     counts,
//!     protocol: Protocol::default(), // the paper's
//! };
//! assert!(report::csv_string(&[row]).starts_with("system,speed_mps,"));
//! let errors = report::error_map(&seen, &truth)?; // grey / white / red / blue
//! assert_eq!(errors.dimensions(), (200, 150));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod bench;
mod error;
pub mod metrics;
pub mod panorama;
pub mod report;
pub mod segment;
pub mod spray;
pub mod systems;

pub use bench::{BenchOptions, PassReport, evaluate};
pub use error::EvalError;
pub use metrics::{Confusion, DEFAULT_RESOLUTION_M, WallGeometry, WallMap};
pub use panorama::{Panorama, PanoramaBuilder, PanoramaParams};
pub use report::{System, TableRow};
pub use segment::{SegmentParams, segment_leaves};
pub use sflm_sim::recording::{self, Recording, RecordingError};
pub use systems::{Protocol, SflmOptions, SystemError, SystemMap};
