//! The recording's CSV files (`trajectory.csv`, the sensors' files) split into rows of numbers,
//! with their header checked; the reader and the trajectory share it.

use std::fs;
use std::path::Path;

use super::error::RecordingError;

/// A CSV file split into rows of numbers, with its header checked.
pub(super) fn read_csv(path: &Path, header_prefix: &[&str]) -> Result<(Vec<String>, Vec<Vec<f64>>), RecordingError> {
    let text = fs::read_to_string(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .trim()
        .split(',')
        .map(str::to_string)
        .collect();
    if header.len() < header_prefix.len() || header.iter().zip(header_prefix).any(|(a, b)| a != b) {
        return Err(RecordingError::Csv {
            path: path.to_path_buf(),
            line: 1,
            message: format!(
                "header {:?}, expected it to start with {}",
                header.join(","),
                header_prefix.join(",")
            ),
        });
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != header.len() {
            return Err(RecordingError::Csv {
                path: path.to_path_buf(),
                line: i + 2,
                message: format!("{} fields, expected {} (as the header)", fields.len(), header.len()),
            });
        }
        let mut row = Vec::with_capacity(fields.len());
        for (name, f) in header.iter().zip(&fields) {
            match f.trim().parse::<f64>() {
                Ok(x) if x.is_finite() => row.push(x),
                _ => {
                    return Err(RecordingError::Csv {
                        path: path.to_path_buf(),
                        line: i + 2,
                        message: format!("column {name}: {f:?} is not a finite number"),
                    });
                }
            }
        }
        rows.push(row);
    }
    Ok((header, rows))
}
