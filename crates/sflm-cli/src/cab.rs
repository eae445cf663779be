//! The terminal's side of `sflm run`: the [`Monitor`] that shows a run in the cab — the live
//! line on standard error (when it is a terminal), the warnings and notes, the end table on
//! standard output — without ever making the loop wait for the terminal. Everything goes through
//! a bounded queue to a writer thread ([`sflm_app::queue::Queue`]): a terminal stopped with
//! Ctrl-S (XOFF) or a pipe nobody reads costs lines (counted, said at the end), never a late
//! valve command.

use std::io::Write;
use std::time::{Duration, Instant};

use sflm_app::queue::Queue;
use sflm_app::run::{Monitor, RunEnd};
use sflm_app::signals;
use sflm_control::{Step, StepKind};

/// Lines standard error may fall behind by before they are dropped.
const QUEUE: usize = 512;

/// How long the end of the run waits for standard error and standard output to take the last
/// lines and the table: a terminal still stopped after that loses them.
const WAIT: Duration = Duration::from_secs(2);

/// What goes to standard error: a line (with its end), or the live line (its `\r` first).
enum Text {
    Line(String),
    Live(String),
}

/// The cab's monitor ([module doc](self)).
pub struct Cab {
    stderr: Queue<Text, bool>,
    live: bool,
    last_live: Option<Instant>,
    line: String,
    /// The table could not be written to standard output (a closed or full one, a stopped one).
    pub stdout_failed: bool,
    quiet: bool,
}

impl Cab {
    /// A monitor; `live`: a live line on standard error (a terminal, not `--quiet`); `quiet`:
    /// no end table.
    pub fn new(live: bool, quiet: bool) -> anyhow::Result<Self> {
        let stderr = Queue::spawn("sflm-stderr", QUEUE, false, |shown: &mut bool, t: Text| {
            let mut err = std::io::stderr().lock();
            let _ = match t {
                Text::Line(l) if *shown => {
                    *shown = false;
                    writeln!(err, "\n{l}")
                }
                Text::Line(l) => writeln!(err, "{l}"),
                Text::Live(l) => {
                    *shown = true;
                    write!(err, "\r{l}").and_then(|()| err.flush())
                }
            };
        })?;
        Ok(Self {
            stderr,
            live,
            last_live: None,
            line: String::new(),
            stdout_failed: false,
            quiet,
        })
    }

    fn say(&mut self, text: String) {
        self.stderr.send(Text::Line(text));
    }

    /// A line on standard error, as it is (through the queue, as every line).
    pub fn line(&mut self, text: String) {
        self.say(text);
    }
}

impl Monitor for Cab {
    fn step(&mut self, step: &Step<'_>, sent: &[f32]) {
        if !self.live || step.kind != StepKind::Frame {
            return;
        }
        if self.last_live.is_some_and(|t| t.elapsed() < Duration::from_millis(100)) {
            return;
        }
        self.last_live = Some(Instant::now());
        self.line.clear();
        self.line.push_str(&format!(
            "frame {:5}  {:7.2} m  {:4.2} m/s  ",
            step.index, step.odometer_m, step.speed_mps
        ));
        // Nozzle N (the highest) first, as on the boom.
        for &s in sent.iter().rev() {
            self.line.push(match s {
                s if s >= 1.0 => '█',
                s if s > 0.0 => '▒',
                _ => '·',
            });
        }
        self.stderr.send(Text::Live(self.line.clone()));
    }

    fn warning(&mut self, text: &str) {
        self.say(format!("warning: {text}"));
    }

    fn note(&mut self, text: &str) {
        self.say(format!("note: {text}"));
    }

    fn finished(&mut self, end: &RunEnd<'_>) {
        if !self.quiet {
            // On a thread too: a standard output nobody reads must not hold the end.
            let table = end.table.to_string();
            let (tx, rx) = std::sync::mpsc::sync_channel(1);
            let _ = std::thread::Builder::new().name("sflm-stdout".into()).spawn(move || {
                let mut out = std::io::stdout().lock();
                let _ = tx.send(out.write_all(table.as_bytes()).and_then(|()| out.flush()));
            });
            match rx.recv_timeout(WAIT) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => {
                    self.stdout_failed = true;
                    self.say(format!("warning: printing the summary on standard output: {e}"));
                }
                Err(_) => {
                    self.stdout_failed = true;
                    self.say(format!(
                        "warning: printing the summary on standard output: still blocked after {} s (the report was written)",
                        WAIT.as_secs()
                    ));
                }
            }
        }
        for p in end.problems {
            self.say(format!("warning: {p}"));
        }
        if let Some(sig) = end.signal {
            self.say(format!(
                "stopped by {}: the valves were sent all-closed, the logs and the report written",
                signals::name(sig)
            ));
        }
        if self.live {
            self.stderr.send(Text::Line(String::new()));
        }
    }
}

impl Cab {
    /// Waits for standard error to take what is queued ([`WAIT`] at most); the lines dropped.
    pub fn finish(&mut self) -> u64 {
        let dropped = self.stderr.dropped();
        self.stderr.finish(WAIT);
        dropped
    }
}
