//! The run's records on disk — the nozzle log and the events log — written line by line so that
//! a crash or a signal loses at most the line being written, and degrading instead of stopping
//! the sprayer when the disk fills up or a file cannot be written.
//!
//! A record that fails to write is *failing*: the lines meanwhile are lost and counted, the
//! failure is reported once, every later line is tried again (a failed write costs one system
//! call), and the first line that goes through is preceded by a line break, so that a line cut
//! by the failure never runs into the next one. What the run does meanwhile is
//! [`RecordFailure`]: by default it goes on spraying, since what the valves do never depends on
//! the records.
//!
//! **Two clocks.** Every line of the events log carries the run's own seconds (`t=12.345s`,
//! the stream's time, the same for the same file) and the UTC wall-clock time it was written
//! at, RFC 3339 to the millisecond ([`utc_now`]: `2026-12-25T13:05:00.123Z`), so that a
//! service's records line up with the tractor's other logs; its first line (`run started`) ties
//! the run's second 0 to the wall clock. The nozzle log keeps the run's seconds alone: its
//! bytes are the same from run to run and from a file as from the same stream on standard
//! input (the golden files, the tests that compare them), and its readers take every column
//! after the fourth as a nozzle.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use crate::{Context, Result};

/// What a run does when a record (nozzle log, events log, masks, overlay, report) cannot be
/// written: `continue` (the default) keeps spraying with the records incomplete, counted and
/// warned about; `stop` ends the run (the valves closed first), for farms where a pass without
/// its as-applied record must not happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RecordFailure {
    /// Keep spraying; the records are incomplete.
    #[default]
    Continue,
    /// Stop the run.
    Stop,
}

impl std::str::FromStr for RecordFailure {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "continue" => Ok(Self::Continue),
            "stop" => Ok(Self::Stop),
            _ => Err(format!(
                "invalid record failure action {s:?} (expected continue or stop)"
            )),
        }
    }
}

impl RecordFailure {
    /// `continue` or `stop`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Continue => "continue",
            Self::Stop => "stop",
        }
    }
}

/// The UTC wall-clock time now, RFC 3339 to the millisecond (`2026-12-25T13:05:00.123Z`).
pub fn utc_now() -> humantime::Rfc3339Timestamp {
    humantime::format_rfc3339_millis(std::time::SystemTime::now())
}

/// What became of a line.
#[derive(Debug)]
pub enum Written {
    /// Written.
    Ok,
    /// The first failure of an episode: report it.
    Failed(io::Error),
    /// Lost again, the record still failing.
    Lost,
    /// Written after `lost` lost lines: report the recovery.
    Recovered {
        /// Lines lost in the episode.
        lost: u64,
    },
}

/// One record file.
#[derive(Debug)]
pub struct Record {
    path: PathBuf,
    file: File,
    failing: bool,
    lost_now: u64,
    /// Lines lost over the run.
    pub lost: u64,
    /// Failure episodes over the run.
    pub episodes: u64,
    buf: Vec<u8>,
}

impl Record {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            failing: false,
            lost_now: 0,
            lost: 0,
            episodes: 0,
            buf: Vec::with_capacity(256),
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `line` and a line break in one write.
    pub fn line(&mut self, line: &str) -> Written {
        self.buf.clear();
        if self.failing {
            // The failed write may have left part of a line.
            self.buf.push(b'\n');
        }
        self.buf.extend_from_slice(line.as_bytes());
        self.buf.push(b'\n');
        match self.file.write_all(&self.buf) {
            Ok(()) if self.failing => {
                self.failing = false;
                Written::Recovered {
                    lost: std::mem::take(&mut self.lost_now),
                }
            }
            Ok(()) => Written::Ok,
            Err(e) => {
                self.lost += 1;
                self.lost_now += 1;
                if self.failing {
                    Written::Lost
                } else {
                    self.failing = true;
                    self.episodes += 1;
                    Written::Failed(e)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_disk_loses_lines_counts_them_and_never_errors() {
        let mut r = Record::create(Path::new("/dev/full")).unwrap();
        assert!(matches!(r.line("t_s,frame"), Written::Failed(_)));
        assert!(matches!(r.line("0.0,0"), Written::Lost));
        assert_eq!((r.lost, r.episodes, r.failing), (2, 1, true));
    }

    #[test]
    fn a_recovered_record_starts_on_a_new_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        let mut r = Record::create(&path).unwrap();
        assert!(matches!(r.line("a"), Written::Ok));
        r.failing = true;
        r.lost_now = 2;
        assert!(matches!(r.line("b"), Written::Recovered { lost: 2 }));
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "a\n\nb\n");
    }
}
