//! `trajectory.csv`: one [`TrajectorySample`] per frame, the one trajectory type of a pass —
//! what the motion profile samples (defined beside it, in `crate::motion`), what the writer writes, what the reader returns, and (as
//! [`TrajectorySample::point`]) what the controller's speed source reads.

use std::fmt::Write as _;
use std::path::Path;

use sflm_control::TrajectoryPoint;

use super::error::RecordingError;
pub use crate::motion::TrajectorySample;

/// Header of `trajectory.csv`.
pub const TRAJECTORY_HEADER: &str = "t_s,x_m,speed_mps,encoder_ticks";

impl TrajectorySample {
    /// The sample as the controller's speed source reads it (time, odometer, speed).
    pub fn point(&self) -> TrajectoryPoint {
        TrajectoryPoint {
            t_s: self.t_s,
            x_m: self.x_m,
            speed_mps: self.speed_mps,
        }
    }
}

/// The trajectory as the controller's speed source reads it.
pub fn trajectory_points(samples: &[TrajectorySample]) -> Vec<TrajectoryPoint> {
    samples.iter().map(TrajectorySample::point).collect()
}

/// `trajectory.csv` of `samples`: [`TRAJECTORY_HEADER`], then one row per sample (times,
/// positions and speeds to the microsecond / micrometre).
pub(crate) fn to_csv(samples: &[TrajectorySample]) -> String {
    let mut csv = format!("{TRAJECTORY_HEADER}\n");
    for s in samples {
        let _ = writeln!(csv, "{:.6},{:.6},{:.6},{}", s.t_s, s.x_m, s.speed_mps, s.encoder_ticks);
    }
    csv
}

/// Reads a trajectory CSV that need not belong to a recording (`sflm run --speed-source
/// csv:FILE`): a header naming `t_s`, `x_m` and `speed_mps` in any order (other columns
/// ignored, `encoder_ticks` read if present), then one row per sample, checked as a
/// recording's `trajectory.csv` is.
pub fn read_trajectory(path: &Path) -> Result<Vec<TrajectorySample>, RecordingError> {
    let (header, rows) = super::csv::read_csv(path, &[])?;
    if rows.is_empty() {
        return Err(RecordingError::Csv {
            path: path.to_path_buf(),
            line: 2,
            message: "no samples after the header".into(),
        });
    }
    from_rows(path, &header, &rows)
}

/// The samples of `trajectory.csv`'s rows, the columns found by name in `header` (a recording's
/// starts `t_s,x_m,speed_mps`): times and positions must not decrease, speeds not be negative.
/// `encoder_ticks` is 0 when the file has no such column (a hand-made recording).
pub(crate) fn from_rows(
    path: &Path,
    header: &[String],
    rows: &[Vec<f64>],
) -> Result<Vec<TrajectorySample>, RecordingError> {
    let column = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| RecordingError::Csv {
                path: path.to_path_buf(),
                line: 1,
                message: format!("the header {:?} has no column {name}", header.join(",")),
            })
    };
    let (it, ix, iv) = (column("t_s")?, column("x_m")?, column("speed_mps")?);
    let ticks = header.iter().position(|h| h == "encoder_ticks");
    let mut trajectory: Vec<TrajectorySample> = Vec::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        let sample = TrajectorySample {
            t_s: r[it],
            x_m: r[ix],
            speed_mps: r[iv],
            encoder_ticks: ticks.map_or(0, |c| r[c] as i64),
        };
        if let Some(prev) = trajectory.last()
            && (sample.t_s < prev.t_s || sample.x_m < prev.x_m)
        {
            return Err(RecordingError::Csv {
                path: path.to_path_buf(),
                line: i + 2,
                message: "time and position must not decrease from row to row".into(),
            });
        }
        if sample.speed_mps < 0.0 {
            return Err(RecordingError::Csv {
                path: path.to_path_buf(),
                line: i + 2,
                message: format!("speed_mps {} is negative (expected >= 0)", sample.speed_mps),
            });
        }
        trajectory.push(sample);
    }
    Ok(trajectory)
}
