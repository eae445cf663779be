//! Everything a step of the run is written to, from what the valves were sent: the valve
//! outputs through the [`OutputBank`] and its fail-safe, the nozzle log, the events log, the
//! pictures, the spray statistics, the command log the truth is scored on and the as-applied
//! map. What the run's client shows (a live line, the warnings) is its `Monitor`'s: this
//! module prints nothing.
//!
//! The order is the safety invariant: the valves are sent first, and everything after records
//! what they received; a record that fails never changes it ([`RecordFailure`]); at the end,
//! whatever ended the run, [`Outputs::close`] sends every valve output all-closed.
//!
//! Nothing here blocks the loop on the outside world: the logs are written by threads of their
//! own through bounded queues ([`RecordQueue`]), the log outputs (`terminal`, `csv:`) too
//! ([`QueuedSink`]); a full queue drops the line, counted and reported at the end. The rows
//! queued are the states sent, in order: only a drop (counted) can make the log differ.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, sync_channel};
use std::time::Duration;

use sflm_control::{FailSafe, FusionEventKind, NozzleSink, OutputBank, OutputRole, Step, StepKind};
use sflm_sim::pass::CommandLog;

use crate::applied::AppliedMap;
use crate::config::RunConfig;
use crate::nozzle_plot::Timeline;
use crate::pictures::Pictures;
use crate::queue::{Queue, QueuedSink};
use crate::records::{Record, RecordFailure, Written, utc_now};
use crate::speed::Tap;
use crate::{Context, Result, bail};

/// Everything a step is written to: the valve outputs (through the [`OutputBank`] and its
/// fail-safe), the nozzle log, the events log, the live line, the pictures and the report's
/// statistics — all of them from the states the valves were sent.
pub(crate) struct Outputs {
    pub(crate) nozzle_log: Option<RecordQueue>,
    pub(crate) events: Option<RecordQueue>,
    pub(crate) last_row: Vec<f32>,
    pub(crate) line: String,
    /// Processing time of each frame, from its arrival to its nozzle commands, µs.
    pub(crate) latencies_us: Vec<f32>,
    /// Where the current status minute's latencies start, and when it started.
    pub(crate) status_from: (usize, f64),
    /// Every state change of what the valves were sent, and their open time and distance, for
    /// the report and its plots.
    pub(crate) timeline: Timeline,
    pub(crate) pictures: Pictures,
    pub(crate) bank: OutputBank,
    /// What the valves were sent at the last step (the commanded states without outputs).
    pub(crate) sent: Vec<f32>,
    /// Every change of what the valves were sent, for the score against the truth.
    pub(crate) commands: CommandLog,
    /// The as-applied map, if asked.
    pub(crate) applied: Option<(PathBuf, AppliedMap)>,
    /// The fusion's events and fixes, and where optical readings go.
    pub(crate) taps: Option<Receiver<Tap>>,
    /// Clock time minus frame time, once the fusion has been asked: where optical readings go.
    pub(crate) offset_s: Option<f64>,
    /// Speed events logged, for the report.
    pub(crate) speed_events: u64,
    /// What a record that cannot be written does to the run.
    pub(crate) record_failure: RecordFailure,
    /// Pictures (masks, overlay frames) that could not be written.
    pub(crate) pictures_lost: u64,
    /// The last step: time, frame, odometer, speed (for the closing row).
    pub(crate) last: (f64, u64, f64, f64),
    /// Warnings since the run's monitor last took them.
    pub(crate) warnings: Vec<String>,
    /// The log outputs behind queues, to wait for at the end (their writers' end), and what
    /// their queues dropped.
    pub(crate) queued: Vec<(String, Receiver<()>)>,
    pub(crate) queued_dropped: Arc<AtomicU64>,
}

/// A record (the nozzle log, the events log) written line by line on a thread of its own.
pub(crate) struct RecordQueue {
    path: PathBuf,
    queue: Queue<String, Record>,
    /// Failures and recoveries, as the writer met them.
    status: Receiver<Written>,
    /// Lines lost: the record's own (once back at the end) and the queue's drops.
    pub(crate) lost: u64,
}

/// Lines a record may fall behind by before they are dropped: a few seconds of a run.
const RECORD_QUEUE: usize = 4096;

impl RecordQueue {
    /// `record` (already created, its header written) on a writer thread.
    fn new(record: Record) -> Result<Self> {
        let path = record.path().to_path_buf();
        let (tell, status) = sync_channel::<Written>(64);
        let queue = Queue::spawn(
            "sflm-record",
            RECORD_QUEUE,
            record,
            move |r: &mut Record, line: String| match r.line(&line) {
                Written::Ok | Written::Lost => {}
                w => {
                    let _ = tell.try_send(w);
                }
            },
        )
        .with_context(|| format!("starting the writer of {}", path.display()))?;
        Ok(Self {
            path,
            queue,
            status,
            lost: 0,
        })
    }

    fn path(&self) -> &Path {
        &self.path
    }

    /// Queues `line` (dropped and counted when the writer is behind).
    fn line(&mut self, line: String) {
        self.queue.send(line);
    }

    /// A failure or recovery the writer met, if any since the last call.
    fn status(&mut self) -> Option<Written> {
        self.status.try_recv().ok()
    }

    /// Waits up to `wait` for the writer to finish: the lines lost, and whether it finished.
    fn finish(&mut self, wait: Duration) -> bool {
        let record = self.queue.finish(wait);
        self.lost = self.queue.dropped() + record.as_ref().map_or(0, |r| r.lost);
        record.is_some()
    }
}

/// How long the end of a run waits for a writer (a record, a log output) to finish what is
/// queued: a writer blocked longer (an unread pipe) is left behind, its lines counted as lost.
pub(crate) const WRITER_WAIT: Duration = Duration::from_secs(2);

/// Seconds of stream time between two status lines in the events log.
const STATUS_EVERY_S: f64 = 60.0;

impl Outputs {
    /// Opens the records the configuration names over the valve outputs `sinks` (opened by
    /// the run from `config.outputs`, or a client's own, or a test's): an output of role
    /// [`OutputRole::Log`] is written on a thread of its own ([`QueuedSink`]).
    pub(crate) fn with_sinks(
        config: &RunConfig,
        pictures: Pictures,
        applied: Option<AppliedMap>,
        sinks: Vec<Box<dyn NozzleSink + Send>>,
    ) -> Result<Self> {
        let nozzles = config.nozzles;
        let (output_fail_safe, record_failure) = (config.output_fail_safe, config.record_failure);
        let mut warnings = Vec::new();
        // The report directory first: the records of a config file lie inside it.
        let events = match &config.report {
            Some(dir) => {
                fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
                Some(RecordQueue::new(Record::create(&dir.join("events.log"))?)?)
            }
            None => None,
        };
        let nozzle_log = match &config.nozzles_out {
            Some(path) => {
                let mut log = Record::create(path)?;
                let mut header = String::from("t_s,frame,odometer_m,speed_mps");
                for n in 1..=nozzles {
                    let _ = write!(header, ",n{n}");
                }
                // Written here, before the pass: a disk already full is heard of at once.
                if let Written::Failed(e) = log.line(&header) {
                    let what = format!("writing the nozzle log {}", path.display());
                    match record_failure {
                        RecordFailure::Stop => {
                            bail!("{what} failed: {e} (safety.record_failure = stop: not starting)")
                        }
                        RecordFailure::Continue => warnings.push(format!(
                            "{what} failed: {e}; the run goes on without it (lost rows are counted in the report; safety.record_failure = continue)"
                        )),
                    }
                }
                Some(RecordQueue::new(log)?)
            }
            None => None,
        };
        let queued_dropped = Arc::new(AtomicU64::new(0));
        let mut queued = Vec::new();
        let sinks = sinks
            .into_iter()
            .map(|sink| -> Result<Box<dyn NozzleSink + Send>> {
                if sink.role() != OutputRole::Log {
                    return Ok(sink);
                }
                let name = sink.name().to_string();
                let (q, done) = QueuedSink::new(sink, queued_dropped.clone())
                    .with_context(|| format!("starting the writer of --output {name}"))?;
                queued.push((name, done));
                Ok(Box::new(q))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            nozzle_log,
            events,
            last_row: vec![f32::NAN; nozzles],
            line: String::new(),
            latencies_us: Vec::with_capacity(1 << 14),
            status_from: (0, 0.0),
            timeline: Timeline::new(nozzles),
            pictures,
            bank: OutputBank::new(nozzles, sinks, output_fail_safe),
            sent: vec![0.0; nozzles],
            commands: CommandLog::new(nozzles),
            applied: config.applied.clone().zip(applied),
            taps: None,
            offset_s: None,
            speed_events: 0,
            record_failure,
            pictures_lost: 0,
            warnings,
            last: (0.0, 0, 0.0, 0.0),
            queued,
            queued_dropped,
        })
    }

    /// What the records' writers met since the last step: a failure (warned about, and the run
    /// goes on or stops as configured) or a recovery.
    fn record_status(&mut self, t_s: f64) -> Result<()> {
        for which in [true, false] {
            loop {
                let record = if which {
                    self.nozzle_log.as_mut()
                } else {
                    self.events.as_mut()
                };
                let Some(r) = record else { break };
                let Some(w) = r.status() else { break };
                let path = r.path().display().to_string();
                match w {
                    Written::Failed(e) => {
                        let what = match which {
                            true => format!("writing the nozzle log {path}"),
                            false => format!("writing {path}"),
                        };
                        self.record_failed(t_s, &what, &e)?;
                    }
                    Written::Recovered { lost } => {
                        let text = match which {
                            true => format!("the nozzle log {path} works again ({lost} rows lost)"),
                            false => format!("{path} works again ({lost} lines lost)"),
                        };
                        self.warn(&text);
                        self.log(t_s, &text);
                    }
                    Written::Ok | Written::Lost => {}
                }
            }
        }
        Ok(())
    }

    /// A line of the events log (queued).
    pub(crate) fn log(&mut self, t_s: f64, text: &str) {
        if let Some(events) = self.events.as_mut() {
            events.line(format!("t={t_s:.3}s {} {text}", utc_now()));
        }
    }

    /// A warning: the monitor's and the events log's.
    fn event(&mut self, t_s: f64, text: &str) {
        self.warn(text);
        self.log(t_s, text);
    }

    /// A warning for the run's monitor (which shows it: this module prints nothing).
    fn warn(&mut self, text: &str) {
        self.warnings.push(text.to_string());
    }

    /// A record could not be written: warned about, and the run goes on or stops as configured.
    fn record_failed(&mut self, t_s: f64, what: &str, e: &dyn std::fmt::Display) -> Result<()> {
        match self.record_failure {
            RecordFailure::Continue => {
                self.warn(&format!(
                    "{what} failed: {e}; the records are incomplete from t = {t_s:.3} s (lost lines are counted in the report), spraying goes on (safety.record_failure = continue)"
                ));
                Ok(())
            }
            RecordFailure::Stop => Err(crate::err!(
                "{what} failed: {e}; stopping the run with the valves closed (safety.record_failure = stop)"
            )),
        }
    }

    /// The fusion's events (logged), fixes (to the as-applied map) and its clock's offset.
    fn speed(&mut self) {
        while let Some(tap) = self.taps.as_ref().and_then(|t| t.try_recv().ok()) {
            match tap {
                Tap::Event(e) => {
                    self.speed_events += 1;
                    let text = format!("speed: {}", e.text);
                    match e.kind {
                        // Every rejected sentence goes to the log file, not to the monitor.
                        FusionEventKind::DeviceRejected { .. } | FusionEventKind::BadReading { .. } => {
                            self.log(e.t_s, &text)
                        }
                        _ => self.event(e.t_s, &text),
                    }
                }
                Tap::Fix(odometer_m, fix) => {
                    if let Some((_, map)) = self.applied.as_mut() {
                        map.push_fix(odometer_m, fix);
                    }
                }
                Tap::Offset(offset_s) => self.offset_s = Some(offset_s),
            }
        }
    }

    /// Everything one step of the loop sends and records: the valves first.
    pub(crate) fn step(&mut self, step: &Step<'_>) -> Result<()> {
        // What the valves are sent is what everything below records.
        if self.bank.is_empty() {
            self.sent.copy_from_slice(step.states);
        } else {
            let sent = self.bank.send(step.t_s, step.states);
            self.sent.copy_from_slice(sent);
            let events: Vec<String> = self.bank.drain_events().map(|e| e.to_string()).collect();
            for e in events {
                self.event(step.t_s, &e);
            }
        }
        self.speed();
        self.record_status(step.t_s)?;
        self.last = (step.t_s, step.index, step.odometer_m, step.speed_mps);
        if let Some((_, map)) = self.applied.as_mut() {
            map.push(step.t_s, step.odometer_m, &self.sent);
        }
        self.commands.record(step.t_s, &self.sent);
        self.timeline.push(step.t_s, step.odometer_m, &self.sent);
        if let Err(e) = self.pictures.frame(step) {
            self.pictures_lost += 1;
            if self.pictures_lost == 1 {
                self.record_failed(step.t_s, "writing a picture", &format!("{e:#}"))?;
            }
        }
        match step.kind {
            StepKind::Skipped => {
                let reason = step.reason.unwrap_or("unusable frame");
                self.event(step.t_s, &format!("frame {} skipped: {reason}", step.index));
            }
            // Logged when they begin (the fail-safe change below), not at every step.
            StepKind::NoSpeed | StepKind::Stalled | StepKind::Frame | StepKind::Tick => {}
        }
        for note in step.commands {
            self.log(step.t_s, note);
        }
        if step.fail_safe_changed {
            let why = match step.kind {
                StepKind::NoSpeed => format!("no usable speed ({})", step.reason.unwrap_or("no sensor")),
                StepKind::Stalled => step.reason.unwrap_or("no frame").to_string(),
                _ => "too many unusable frames in a row".to_string(),
            };
            let text = match step.fail_safe {
                Some(action) => format!(
                    "fail-safe engaged: {why} (frame {}): every nozzle {}",
                    step.index,
                    match action {
                        FailSafe::Closed => "closed",
                        FailSafe::Open => "open",
                        FailSafe::Hold => "held as it was",
                    }
                ),
                None => format!("fail-safe released at frame {}", step.index),
            };
            self.event(step.t_s, &text);
        }
        let changed = self.sent.iter().zip(&self.last_row).any(|(a, b)| a != b);
        // A stall repeats the last step's time: a row only when it changed the states.
        if !matches!(step.kind, StepKind::Tick | StepKind::Stalled) || changed {
            self.row(step.t_s, step.index, step.odometer_m, step.speed_mps);
        }
        if step.kind == StepKind::Frame && step.t_s - self.status_from.1 >= STATUS_EVERY_S {
            self.status(step);
        }
        Ok(())
    }

    /// A row of the nozzle log with what the valves were sent (queued).
    fn row(&mut self, t_s: f64, index: u64, odometer_m: f64, speed_mps: f64) {
        self.last_row.copy_from_slice(&self.sent);
        let Some(log) = self.nozzle_log.as_mut() else {
            return;
        };
        self.line.clear();
        let _ = write!(self.line, "{t_s:.6},{index},{odometer_m:.6},{speed_mps:.6}");
        for &s in &self.sent {
            let _ = write!(self.line, ",{s}");
        }
        log.line(self.line.clone());
    }

    /// The status line of the last minute, in the events log: frames, fail-safes and latency.
    fn status(&mut self, step: &Step<'_>) {
        let mut window = self.latencies_us[self.status_from.0..].to_vec();
        self.status_from = (self.latencies_us.len(), step.t_s);
        let Some((p50, p99, max)) = percentiles(&mut window) else {
            return;
        };
        let text = format!(
            "status: frames={} latency_p50_us={p50:.0} latency_p99_us={p99:.0} latency_max_us={max:.0} (last {} frames) outputs_failing={}",
            step.index + 1,
            window.len(),
            self.bank.reports().filter(|r| r.failing).count()
        );
        self.log(step.t_s, &text)
    }

    /// The end of the run, whatever ended it: every valve output is sent all-closed (a failing
    /// one retried once more), and the nozzle log's last row says so. Returns whether every
    /// valve output took it.
    pub(crate) fn close(&mut self) -> bool {
        let (t_s, index, odometer_m, speed_mps) = self.last;
        let all = self.bank.close_all(t_s);
        let events: Vec<String> = self.bank.drain_events().map(|e| e.to_string()).collect();
        for e in events {
            self.event(t_s, &e);
        }
        self.sent.fill(0.0);
        self.commands.record(t_s, &self.sent);
        self.timeline.push(t_s, odometer_m, &self.sent);
        if let Some((_, map)) = self.applied.as_mut() {
            map.push(t_s, odometer_m, &self.sent);
        }
        self.row(t_s, index, odometer_m, speed_mps);
        if !all {
            let failing: Vec<String> = self
                .bank
                .reports()
                .filter(|r| r.failing && r.role == OutputRole::Valves)
                .map(|r| r.name.clone())
                .collect();
            self.event(
                t_s,
                &format!(
                    "could not send the all-closed state to {}: its board must close on its heartbeat timeout (docs/VALVES.md)",
                    failing.join(", ")
                ),
            );
        }
        all
    }

    /// After [`Outputs::close`]: waits for the writers (records, log outputs) to finish what is
    /// queued, [`WRITER_WAIT`] at most each, writes the as-applied map and the overlay's end;
    /// what fails is warned about and counted, never lost silently. The problems, and the
    /// notes for the monitor.
    pub(crate) fn finish(&mut self) -> (Vec<String>, Vec<String>) {
        let (mut problems, mut notes) = (Vec::new(), Vec::new());
        if let Some((path, map)) = self.applied.as_mut() {
            map.finish();
            if let Err(e) = map.write(path) {
                problems.push(format!("{e:#}"));
            } else if !map.has_gps() {
                notes.push(format!(
                    "{}: {} nozzle-on segments; no GPS source, so no coordinates: positions along the row in metres",
                    path.display(),
                    map.segments()
                ));
            }
        }
        let (lost, error) = self.pictures.finish(WRITER_WAIT);
        self.pictures_lost += lost;
        problems.extend(error);
        // The log outputs' queues close with the bank (its reports are read before this).
        let nozzles = self.sent.len();
        drop(std::mem::replace(
            &mut self.bank,
            OutputBank::new(nozzles, Vec::new(), FailSafe::Closed),
        ));
        for (name, done) in self.queued.drain(..) {
            if matches!(done.recv_timeout(WRITER_WAIT), Err(RecvTimeoutError::Timeout)) {
                problems.push(format!(
                    "output {name} was still blocked at the end (a terminal stopped, a pipe nobody reads): its last lines are lost"
                ));
            }
        }
        let dropped = self.queued_dropped.load(Ordering::Relaxed);
        if dropped > 0 {
            problems.push(format!(
                "{dropped} changes not written to the log outputs (their writer was behind: a stopped terminal, a slow pipe)"
            ));
        }
        for r in self.nozzle_log.iter_mut().chain(self.events.iter_mut()) {
            if !r.finish(WRITER_WAIT) {
                problems.push(format!(
                    "{}: its writer was still blocked at the end (a stalled disk): its last lines are lost",
                    r.path().display()
                ));
            }
            if r.lost > 0 {
                problems.push(format!("{}: {} lines lost", r.path().display(), r.lost));
            }
        }
        if self.pictures_lost > 0 {
            problems.push(format!(
                "{} pictures (masks, overlay frames) not written",
                self.pictures_lost
            ));
        }
        (problems, notes)
    }

    /// Lines the writers' queues dropped (records and log outputs).
    pub(crate) fn queue_drops(&self) -> u64 {
        self.nozzle_log
            .iter()
            .chain(self.events.iter())
            .map(|r| r.queue.dropped())
            .sum::<u64>()
            + self.queued_dropped.load(Ordering::Relaxed)
    }

    /// Lines of the records lost so far (known in full after [`Outputs::finish`]).
    pub(crate) fn records_lost(&self) -> u64 {
        self.nozzle_log
            .iter()
            .chain(self.events.iter())
            .map(|r| r.lost)
            .sum::<u64>()
            + self.queued_dropped.load(Ordering::Relaxed)
    }
}

/// Median and 99th percentile, µs.
pub(crate) fn percentiles(values: &mut [f32]) -> Option<(f32, f32, f32)> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f32::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    Some((at(0.5), at(0.99), values[values.len() - 1]))
}

#[cfg(test)]
mod tests {
    //! The output fail-safe and the records, in process: valve sinks that record what they were
    //! sent, one that fails for a while, a nozzle log on a file, and steps as the loop makes them.

    use std::path::Path;
    use std::sync::{Arc, Mutex};

    use sflm_control::{NozzleSink, SourceError, Step, StepKind};
    use sflm_core::{CanopyMap, CanopyThreshold, ShiftMap};

    use super::*;
    use crate::flags::RunArgs;
    use crate::sprayer::SprayerFile;

    /// What a sink received: `(t_s, states)` per write.
    type Received = Arc<Mutex<Vec<(f64, Vec<f32>)>>>;

    /// A valve output that takes every state, and fails to write while `t_s` lies in `fails`.
    struct Valves {
        name: String,
        got: Received,
        fails: std::ops::Range<f64>,
    }

    impl NozzleSink for Valves {
        fn name(&self) -> &str {
            &self.name
        }
        fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
            if self.fails.contains(&t_s) {
                return Err("board unplugged".into());
            }
            self.got.lock().unwrap().push((t_s, states.to_vec()));
            Ok(())
        }
    }

    fn valves(name: &str, fails: std::ops::Range<f64>) -> (Box<dyn NozzleSink + Send>, Received) {
        let got = Received::default();
        let sink = Valves {
            name: name.into(),
            got: got.clone(),
            fails,
        };
        (Box::new(sink), got)
    }

    fn no_pictures() -> Pictures {
        Pictures {
            masks: None,
            overlay: None,
            names: None,
            fps: 15.0,
            focal_px: 500.0,
            depth_range_m: (0.5, 3.0),
            threshold_pct: 15.0,
            zones: Vec::new(),
            pending: Default::default(),
            writer: None,
        }
    }

    /// Sends `states` as the frame step `k` at `t_s` through `out`.
    fn frame(out: &mut Outputs, k: u64, t_s: f64, states: &[f32]) -> Result<()> {
        let (shifts, canopy) = (ShiftMap::new(), CanopyMap::new());
        out.step(&Step {
            kind: StepKind::Frame,
            index: k,
            t_s,
            odometer_m: 2.0 * t_s,
            speed_mps: 2.0,
            gap_frames: Some(1),
            baseline_m: Some(0.13),
            leaf_fractions: &[],
            states,
            reason: None,
            fail_safe: None,
            fail_safe_changed: false,
            frame: None,
            decided_frame: None,
            decided_m: None,
            plan: &[],
            shifts: &shifts,
            canopy: &canopy,
            canopy_band: CanopyThreshold::new(1.0, 2.0).unwrap(),
            overrides: sflm_control::OverrideState::NONE,
            commands: &[],
        })
    }

    fn config(args: RunArgs) -> RunConfig {
        RunConfig::from_parts(&args, &SprayerFile::default()).unwrap()
    }

    #[test]
    fn a_failing_valve_output_closes_the_others_and_the_log_says_what_they_received() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("nozzles.csv");
        let config = config(RunArgs {
            nozzles_out: Some(log.clone()),
            nozzles: Some(2),
            ..RunArgs::default()
        });
        let (good, good_got) = valves("good", f64::INFINITY..f64::INFINITY);
        let (flaky, _) = valves("flaky", 1.0..2.0);
        let mut out = Outputs::with_sinks(&config, no_pictures(), None, vec![good, flaky]).unwrap();
        let open = [1.0, 1.0];
        for k in 0..40u64 {
            frame(&mut out, k, k as f64 / 10.0, &open).unwrap();
        }
        assert!(out.close(), "every valve output took the all-closed state");
        let got = good_got.lock().unwrap();
        // While the flaky board failed (from t = 1 s until a retry wrote), the good one was
        // sent the output fail-safe, all closed, in the very step the failure happened (the
        // last write of each step is what it holds).
        let during: Vec<_> = got.iter().filter(|(t, _)| (1.0..2.0).contains(t)).collect();
        assert_eq!(during.len(), 11, "{during:?}");
        for w in during.windows(2).filter(|w| w[0].0 != w[1].0) {
            assert_eq!(w[0].1, [0.0, 0.0], "{during:?}");
        }
        assert_eq!(during.last().unwrap().1, [0.0, 0.0]);
        assert!(got.iter().any(|(t, s)| *t < 1.0 && s == &[1.0, 1.0]));
        assert!(
            got.iter().any(|(t, s)| *t >= 2.0 && s == &[1.0, 1.0]),
            "open again once it works"
        );
        assert_eq!(got.last().unwrap().1, [0.0, 0.0], "closed at the end");
        drop(got);
        let reports: Vec<_> = out.bank.reports().cloned().collect();
        assert_eq!(reports[1].episodes, 1);
        // What a monitor is told, as standard error is.
        assert!(
            out.warnings[0].starts_with("output flaky (valves) failed: board unplugged"),
            "{:?}",
            out.warnings
        );
        assert!(out.warnings[1].contains("works again"), "{:?}", out.warnings);
        assert_eq!(out.bank.episodes(), 1);
        // The nozzle log holds what the valves were sent, not what the controller commanded.
        let _ = out.finish();
        let text = fs::read_to_string(&log).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(rows[0], "t_s,frame,odometer_m,speed_mps,n1,n2");
        assert!(
            rows.iter()
                .any(|r| r.starts_with("1.000000,10,") && r.ends_with(",0,0")),
            "{text}"
        );
        assert!(
            rows.iter().any(|r| r.starts_with("0.500000,5,") && r.ends_with(",1,1")),
            "{text}"
        );
        assert!(
            rows.last().unwrap().ends_with(",0,0"),
            "the last row says all closed: {text}"
        );
        // The statistics count what the valves were sent: open 0..1 s and from the recovery on.
        let open_s = out.timeline.stats().nozzles()[0].open_s;
        assert!(open_s > 1.5 && open_s < 3.0, "{open_s}");
    }

    #[test]
    fn a_nozzle_log_that_cannot_be_written_changes_nothing_the_valves_get() {
        let full = Path::new("/dev/full");
        if !full.exists() {
            return;
        }
        let config = config(RunArgs {
            nozzles_out: Some(full.to_path_buf()),
            nozzles: Some(1),
            ..RunArgs::default()
        });
        let (valves_out, got) = valves("valves", f64::INFINITY..f64::INFINITY);
        let mut out = Outputs::with_sinks(&config, no_pictures(), None, vec![valves_out]).unwrap();
        for k in 0..10u64 {
            let s = if k < 5 { [1.0] } else { [0.0] };
            // `continue` by default: the run goes on.
            frame(&mut out, k, k as f64 / 10.0, &s).unwrap();
        }
        out.close();
        let got = got.lock().unwrap();
        let states: Vec<f32> = got.iter().map(|(_, s)| s[0]).collect();
        assert_eq!(&states[..10], &[1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(out.finish().0.iter().any(|p| p.contains("lines lost")));
        assert!(out.nozzle_log.as_ref().unwrap().lost > 0);
    }

    #[test]
    fn a_full_disk_before_the_pass_with_record_failure_stop_refuses_to_start() {
        let full = Path::new("/dev/full");
        if !full.exists() {
            return;
        }
        let args = RunArgs {
            nozzles_out: Some(full.to_path_buf()),
            nozzles: Some(1),
            record_failure: Some(RecordFailure::Stop),
            ..RunArgs::default()
        };
        let (valves_out, got) = valves("valves", f64::INFINITY..f64::INFINITY);
        // A disk already full before the pass: refused at the start.
        let e = Outputs::with_sinks(&config(args), no_pictures(), None, vec![valves_out]);
        assert!(e.is_err_and(|e| e.to_string().contains("not starting")));
        assert!(got.lock().unwrap().is_empty());
    }

    #[test]
    fn the_fusions_taps_reach_the_events_log_and_the_as_applied_map() {
        let dir = tempfile::tempdir().unwrap();
        let config = config(RunArgs {
            report: Some(dir.path().join("report")),
            applied: Some(dir.path().join("applied.geojson")),
            nozzles: Some(2),
            ..RunArgs::default()
        });
        let applied = AppliedMap::new(0.5, vec![Some((0.8, 1.5)), Some((1.5, 2.2))]);
        let mut out = Outputs::with_sinks(&config, no_pictures(), Some(applied), Vec::new()).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        out.taps = Some(rx);
        let event = sflm_control::FusionEvent {
            t_s: 0.25,
            sensor: Some(0),
            kind: FusionEventKind::Dropped,
            text: "gpsd:127.0.0.1:2947 silent for 1.5 s: dropped".into(),
        };
        tx.send(Tap::Offset(12.5)).unwrap();
        tx.send(Tap::Event(event)).unwrap();
        let fix = sflm_control::GeoFix {
            lat_deg: 43.0,
            lon_deg: 3.0,
            course_deg: Some(90.0),
        };
        tx.send(Tap::Fix(0.4, fix)).unwrap();
        frame(&mut out, 0, 0.3, &[1.0, 0.0]).unwrap();
        frame(&mut out, 1, 0.4, &[1.0, 0.0]).unwrap();
        assert_eq!(out.speed_events, 1);
        assert_eq!(out.offset_s, Some(12.5));
        out.close();
        assert!(out.finish().0.is_empty());
        let log = fs::read_to_string(dir.path().join("report/events.log")).unwrap();
        // The run's seconds, then the UTC wall-clock time (RFC 3339), then the event.
        let line = log
            .lines()
            .find(|l| l.contains("speed: gpsd"))
            .expect("the speed event");
        let mut words = line.splitn(3, ' ');
        assert_eq!(words.next(), Some("t=0.250s"), "{line}");
        let utc = words.next().unwrap();
        assert!(utc.ends_with('Z') && humantime::parse_rfc3339(utc).is_ok(), "{line}");
        assert!(
            words.next().unwrap().starts_with("speed: gpsd:127.0.0.1:2947 silent"),
            "{line}"
        );
        let (_, map) = out.applied.as_ref().unwrap();
        assert!(map.has_gps());
    }
}
