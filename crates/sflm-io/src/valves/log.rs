//! Nozzle states as text: a CSV row or a terminal line on every change.
//!
//! `sflm run --nozzles-out` already writes a row for every step of the loop (with the frame,
//! odometer and speed); these write only the changes, which is what a valve board would have
//! been told, for a bench without hardware.

use std::fmt::Write as _;
use std::io::Write;

use sflm_control::{NozzleSink, OutputRole, SourceError};

use super::error::OutputError;
use super::link::check_nozzles;

/// What both sinks do with a call's `states` (already checked to be `last`'s count): nothing if
/// they are the `last` written; else the line `format` puts in the cleared buffer `line`, written
/// to `out` and flushed (an error names `output`), and the states remembered as `last`.
fn write_change(
    out: &mut impl Write,
    output: &str,
    last: &mut Option<Vec<f32>>,
    line: &mut String,
    states: &[f32],
    format: impl FnOnce(&mut String),
) -> Result<(), OutputError> {
    if last.as_deref() == Some(states) {
        return Ok(());
    }
    line.clear();
    format(line);
    writeln!(out, "{line}")
        .and_then(|()| out.flush())
        .map_err(|source| OutputError::Write {
            output: output.to_string(),
            source,
        })?;
    match last {
        Some(l) => l.copy_from_slice(states),
        None => *last = Some(states.to_vec()),
    }
    Ok(())
}

/// Opens a CSV output's writer again after a failure (a FIFO whose reader came back, a disk
/// with room again): appends, never truncates.
pub type Reopen<W> = Box<dyn FnMut() -> std::io::Result<W> + Send>;

/// Changes of state as CSV: header `t_s,n1,…,nN`, then a row at the first call and at every
/// change, `t_s` with 0.1 ms, states as the loop gives them (0/1, or a duty `0 ..= 1`). Each row
/// is flushed, so the file is whole up to the last change if the program stops.
pub struct CsvSink<W: Write> {
    name: String,
    out: W,
    last: Option<Vec<f32>>,
    nozzles: usize,
    line: String,
    reopen: Option<Reopen<W>>,
}

impl<W: Write> std::fmt::Debug for CsvSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CsvSink")
            .field("name", &self.name)
            .field("nozzles", &self.nozzles)
            .finish_non_exhaustive()
    }
}

impl<W: Write> CsvSink<W> {
    /// Writes the header of `nozzles` (`1 ..= 64`) columns to `out`; `name` names it in errors.
    pub fn new(name: String, mut out: W, nozzles: usize) -> Result<Self, OutputError> {
        check_nozzles(&name, nozzles)?;
        let mut header = String::from("t_s");
        for n in 1..=nozzles {
            header.push_str(&format!(",n{n}"));
        }
        writeln!(out, "{header}")
            .and_then(|()| out.flush())
            .map_err(|source| OutputError::Write {
                output: name.clone(),
                source,
            })?;
        Ok(Self {
            name,
            out,
            last: None,
            nozzles,
            line: String::new(),
            reopen: None,
        })
    }

    /// With a way to open the writer again after a failure ([`NozzleSink::reopen`]); without one
    /// a retry writes to the same writer.
    pub fn with_reopen(mut self, reopen: Reopen<W>) -> Self {
        self.reopen = Some(reopen);
        self
    }

    /// The writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

impl<W: Write> NozzleSink for CsvSink<W> {
    fn name(&self) -> &str {
        &self.name
    }

    fn role(&self) -> OutputRole {
        OutputRole::Log
    }

    fn force_next(&mut self) {
        self.last = None;
    }

    fn reopen(&mut self) -> Result<(), SourceError> {
        if let Some(reopen) = self.reopen.as_mut() {
            self.out = reopen().map_err(|source| OutputError::Open {
                output: self.name.clone(),
                source,
            })?;
        }
        Ok(())
    }

    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        OutputError::check_state_count(&self.name, states, self.nozzles)?;
        write_change(
            &mut self.out,
            &self.name,
            &mut self.last,
            &mut self.line,
            states,
            |line| {
                let _ = write!(line, "{t_s:.4}");
                for s in states {
                    let _ = write!(line, ",{s}");
                }
            },
        )?;
        Ok(())
    }
}

/// Changes of state as one compact line each, `t=  12.345s |..##5.|`: nozzle 1 first, `.`
/// closed, `#` fully open, a digit `1 ..= 9` for a duty in tenths.
#[derive(Debug)]
pub struct TerminalSink<W: Write> {
    out: W,
    last: Option<Vec<f32>>,
    nozzles: usize,
    line: String,
}

impl<W: Write> TerminalSink<W> {
    /// A sink of `nozzles` (`1 ..= 64`) states writing to `out` (the standard output for
    /// `terminal`).
    pub fn new(out: W, nozzles: usize) -> Result<Self, OutputError> {
        check_nozzles("terminal", nozzles)?;
        Ok(Self {
            out,
            last: None,
            nozzles,
            line: String::new(),
        })
    }

    /// The writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// The character of one state on a terminal line.
fn state_char(s: f32) -> char {
    if s >= 1.0 {
        '#'
    } else if s > 0.0 {
        // 1 ..= 9: a duty above 0 never shows as closed, one below 1 never as fully open.
        let tenths = (s * 10.0).round().clamp(1.0, 9.0) as u32;
        char::from_digit(tenths, 10).unwrap_or('?')
    } else {
        '.'
    }
}

impl<W: Write> NozzleSink for TerminalSink<W> {
    fn name(&self) -> &str {
        "terminal"
    }

    fn role(&self) -> OutputRole {
        OutputRole::Log
    }

    fn force_next(&mut self) {
        self.last = None;
    }

    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        OutputError::check_state_count("terminal", states, self.nozzles)?;
        write_change(
            &mut self.out,
            "terminal",
            &mut self.last,
            &mut self.line,
            states,
            |line| {
                let _ = write!(line, "t={t_s:8.3}s |");
                line.extend(states.iter().map(|&s| state_char(s)));
                line.push('|');
            },
        )?;
        Ok(())
    }
}
