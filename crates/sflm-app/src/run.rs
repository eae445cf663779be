//! One run of the sprayer controller: frames and speed in, nozzle commands out, the records and
//! the report written whatever ends it.
//!
//! [`run`] resolves the flags ([`RunConfig::resolve`]) and calls [`run_config`], which opens the
//! input ([`Input`]), wires the speed ([`setup::speed_source`]), builds the controller, opens the valve
//! outputs and the records (`Outputs`) and runs the loop. Frames are read on a thread of their
//! own, so a stop request is heard while the input blocks and a live input that stalls engages
//! the frame fail-safe. Every way out of the loop goes through `Outputs::close` first: every
//! valve output is sent all-closed, then the records and the report are written.

use std::collections::VecDeque;
use std::fs;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use sflm_control::{Clock, Controller, LivePace, OutputReport, Prefetch, SourceError, Step, StepKind};

use crate::applied::AppliedMap;
use crate::config::RunConfig;
use crate::flags::RunArgs;
use crate::input::Input;
use crate::nozzle_plot::{Axis, timeline_plot};
use crate::outputs::{Optical, Outputs, percentiles};
use crate::overlay::depth_range_m;
use crate::pictures::{OverlaySink, Pictures};
use crate::report::Report;
use crate::sprayer::CanopyBand;
use crate::truth::against_truth;
use crate::{Context, Result, setup, signals};

/// How a run ended that did not end on an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// The stop signal that ended it, if one did.
    pub signal: Option<i32>,
    /// Something was not written or an output failed at the end (warned about).
    pub degraded: bool,
}

impl Outcome {
    /// The exit code: 128 + the signal, 3 when the run was degraded, else 0.
    pub fn exit_code(self) -> u8 {
        match (self.signal, self.degraded) {
            (Some(sig), _) => u8::try_from(128 + sig).unwrap_or(1),
            (None, true) => EXIT_DEGRADED,
            (None, false) => 0,
        }
    }
}

/// The exit code of a run that reached its end but could not write everything or left an
/// output failing (named in the warnings).
pub const EXIT_DEGRADED: u8 = 3;

/// Runs `sflm run ARGS`: how it ended, or the error that ended it (the valves closed and the
/// records written all the same).
pub fn run(args: &RunArgs) -> Result<Outcome> {
    run_config(&RunConfig::resolve(args)?)
}

/// What a client of a run sees as it goes — a cab monitor, a dashboard, a second camera's
/// supervisor: every step of the loop, after the valves were sent it and it was recorded.
pub trait Monitor {
    /// Step `step` is done; `sent` is what the valve outputs received (the controller's states,
    /// or the output fail-safe's), index 0 for nozzle 1.
    fn step(&mut self, step: &Step<'_>, sent: &[f32]);

    /// A warning the run also writes to standard error and, when it has one, to the events log
    /// (a skipped frame, a fail-safe engaged or released, an output failing or back).
    fn warning(&mut self, _text: &str) {}

    /// The run has ended and every valve output was sent all-closed; `all_took_it` is false
    /// when a valve output did not (its board must close on its heartbeat timeout).
    fn closed(&mut self, _all_took_it: bool) {}
}

/// A run nobody watches but its records.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoMonitor;

impl Monitor for NoMonitor {
    fn step(&mut self, _: &Step<'_>, _: &[f32]) {}
}

/// Runs the resolved configuration `config`.
pub fn run_config(config: &RunConfig) -> Result<Outcome> {
    run_with(config, &mut NoMonitor)
}

/// Runs the resolved configuration `config`, showing every step to `monitor`.
pub fn run_with(config: &RunConfig, monitor: &mut dyn Monitor) -> Result<Outcome> {
    let started = Instant::now();
    let clock = Clock::new();
    let mut input = Input::open(config, clock)?;
    let (mut speed_source, mut speed_setup) = setup::speed_source(config, &mut input, clock)?;
    let speed_what = speed_setup
        .as_ref()
        .map_or_else(|| "the input's trajectory".to_string(), |s| s.what.clone());
    let canopy_m = config.canopy_m(&input)?;
    let auto_canopy = config.canopy_band(&input)? == CanopyBand::Auto;
    let mut controller = Controller::new(config.controller_config(&input)?).context("controller configuration")?;

    for dir in [&config.mask_out, &config.overlay].into_iter().flatten() {
        if dir.extension().is_some_and(|e| e.eq_ignore_ascii_case("y4m")) {
            continue;
        }
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let pictures = Pictures {
        masks: config.mask_out.clone(),
        overlay: config.overlay.as_ref().map(|p| {
            if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("y4m")) {
                OverlaySink::Y4m(p.clone(), None)
            } else {
                OverlaySink::Dir(p.clone())
            }
        }),
        names: input.names.take(),
        fps: input.fps,
        focal_px: input.intrinsics.focal_px,
        depth_range_m: depth_range_m(canopy_m.0, canopy_m.1),
        threshold_pct: config.threshold_pct,
        zones: controller.zones().spans().to_vec(),
        pending: Default::default(),
    };
    let stop = signals::install()?;
    install_panic_hook();
    let live = std::io::stderr().is_terminal() && !config.quiet;
    let applied = config
        .applied
        .as_ref()
        .map(|_| AppliedMap::new(controller.config().delay.offset_m, config.zone_heights(&input)));
    let mut out = Outputs::new(config, live, pictures, applied)?;
    if let Some(s) = speed_setup.as_mut() {
        out.taps = s.taps.take();
        out.optical = s.optical.clone().map(|(sensor, tx)| Optical {
            sensor,
            tx,
            focal_px: input.intrinsics.focal_px,
            times: VecDeque::with_capacity(64),
            scratch: Vec::new(),
            sent: 0,
        });
    }
    // Frames are read on a thread of their own: a stop request is heard while the input blocks,
    // and a live input (a camera, a pipe, a file played in real time) that stalls engages the
    // frame fail-safe after the frame timeout. Files played as fast as possible wait as long as
    // a frame takes to decode, so that a slow disk never changes what the run decides.
    let timeout = config
        .live_input()
        .then(|| Duration::from_secs_f64(config.frame_timeout_s));
    let mut frames =
        Prefetch::spawn(input.take_frames(), stop.clone(), timeout).context("starting the frame reader")?;
    let mut sink_error: Option<crate::Error> = None;
    // Arrival of the frame being processed (after a hold until its time, with --realtime).
    let arrived = std::cell::Cell::new(Instant::now());
    let mut on_step = |step: &Step<'_>| -> Result<(), SourceError> {
        if step.kind == StepKind::Frame {
            out.latencies_us.push(arrived.get().elapsed().as_secs_f32() * 1e6);
        }
        if let Err(e) = out.step(step) {
            sink_error.get_or_insert(e);
            return Err("a record failed".into());
        }
        monitor.step(step, &out.sent);
        for w in out.warnings.drain(..) {
            monitor.warning(&w);
        }
        Ok(())
    };
    // A live input runs the valves on the wall clock, whatever the frames do; a file played as
    // fast as possible on its own time, so that the same file gives the same commands.
    let result = if config.live_input() {
        let pace = if config.realtime { LivePace::Hold } else { LivePace::AsTheyCome };
        let mut mark = || arrived.set(Instant::now());
        controller.run_live(&mut frames, speed_source.as_mut(), pace, &mut mark, &mut on_step)
    } else {
        let mut mark = |_: f64| arrived.set(Instant::now());
        controller.run_paced(&mut frames, speed_source.as_mut(), &mut mark, &mut on_step)
    };
    let signal = signals::received();
    // Every way out of the loop ends here: the valves first, then the records.
    let closed = out.close();
    for w in out.warnings.drain(..) {
        monitor.warning(&w);
    }
    monitor.closed(matches!(closed, Ok(true)));
    let mut problems = out.finish();
    // A source error still leaves the logs and the report written, then reports the error.
    let elapsed_s = started.elapsed().as_secs_f64();
    let latency = percentiles(&mut out.latencies_us);
    let outputs: Vec<OutputReport> = out.bank.reports().cloned().collect();
    let truth = against_truth(config, &input, controller.config(), &out.commands, out.last.0);
    let report = Report {
        config,
        setup: &input,
        controller: &controller,
        stats: out.timeline.stats(),
        truth: &truth,
        outputs: &outputs,
        output_fail_safes: out.bank.episodes(),
        records_lost: out.nozzle_log.as_ref().map_or(0, |r| r.lost) + out.events.as_ref().map_or(0, |r| r.lost),
        pictures_lost: out.pictures_lost,
        canopy_m,
        auto_canopy,
        speed: speed_what,
        speed_events: out.speed_events,
        optical_readings: out.optical.as_ref().map_or(0, |o| o.sent),
        elapsed_s,
        latency_us: latency,
        stopped_by: match (&result, signal, &sink_error) {
            (_, _, Some(_)) => "a record that could not be written".to_string(),
            (Err(_), _, _) => "an error".to_string(),
            (Ok(()), Some(sig), _) => signals::name(sig).to_string(),
            (Ok(()), None, _) => "the end of the input".to_string(),
        },
        interrupted: signal.is_some(),
        error: result
            .as_ref()
            .err()
            .map(|e| sflm_control::outputs::error_chain(e))
            .or_else(|| sink_error.as_ref().map(|e| format!("{e:#}"))),
    };
    // The report before the table: a closed or full standard output must not lose it.
    if let Some(dir) = &config.report {
        let subject = report.plot_subject();
        if let Err(e) = report.write(dir) {
            problems.push(format!("{e:#}"));
        }
        for (axis, name) in [(Axis::Distance, "nozzles.png"), (Axis::Time, "nozzles_time.png")] {
            let path = dir.join(name);
            if out.timeline.span().is_some()
                && let Err(e) = timeline_plot(&out.timeline, axis, &subject, 900, 480)
                    .and_then(|img| img.save(&path).map_err(crate::Error::from))
                    .with_context(|| format!("writing {}", path.display()))
            {
                problems.push(format!("{e:#}"));
            }
        }
    }
    if !config.quiet {
        let mut stdout = std::io::stdout().lock();
        if let Err(e) = stdout.write_all(report.text().as_bytes()).and_then(|()| stdout.flush()) {
            problems.push(format!("printing the summary on standard output: {e}"));
        }
    }
    match &closed {
        Ok(false) => problems.push("a valve output did not take the all-closed state at the end".into()),
        Ok(true) => {}
        Err(e) => problems.push(format!("{e:#}")),
    }
    for r in &outputs {
        if r.failing {
            problems.push(format!("output {} was failing at the end", r.name));
        }
    }
    for p in &problems {
        let _ = writeln!(std::io::stderr(), "warning: {p}");
    }
    if let Some(e) = sink_error {
        return Err(e);
    }
    result.context("running the controller")?;
    if let Some(sig) = signal {
        let _ = writeln!(
            std::io::stderr(),
            "stopped by {}: the valves were sent all-closed, the logs and the report written",
            signals::name(sig)
        );
    }
    Ok(Outcome {
        signal,
        degraded: !problems.is_empty(),
    })
}

/// On a panic, every valve output is sent all-closed before anything else (the unwinding that
/// follows drops the outputs, which close them again): a bug must not leave nozzles open. A
/// panic the image decoder raises on a corrupt file is caught and skipped as a bad frame
/// (`sflm_io::catch_decoder_panic`): it closes nothing.
fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if sflm_io::panic_is_contained() {
            return default(info);
        }
        let closed = sflm_io::valves::close_all_now();
        default(info);
        let _ = writeln!(
            std::io::stderr(),
            "sflm: internal error; {closed} valve outputs were sent all-closed"
        );
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts the frames it sees and the steps with a nozzle open, and hears the end.
    #[derive(Default)]
    struct Cab {
        frames: u64,
        open_steps: u64,
        warnings: Vec<String>,
        closed: Option<bool>,
    }

    impl Monitor for Cab {
        fn step(&mut self, step: &Step<'_>, sent: &[f32]) {
            if step.kind == StepKind::Frame {
                self.frames += 1;
            }
            self.open_steps += u64::from(sent.iter().any(|&s| s > 0.0));
        }
        fn warning(&mut self, text: &str) {
            self.warnings.push(text.to_string());
        }
        fn closed(&mut self, all_took_it: bool) {
            assert!(self.closed.is_none(), "closed once");
            self.closed = Some(all_took_it);
        }
    }

    #[test]
    fn the_default_run_as_a_library_writes_the_binarys_golden_nozzle_log_and_shows_every_step() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("nozzles.csv");
        let config = RunConfig::resolve(&RunArgs {
            nozzles_out: Some(log.clone()),
            report: Some(dir.path().join("report")),
            quiet: true,
            ..RunArgs::default()
        })
        .unwrap();
        let mut cab = Cab::default();
        let outcome = run_with(&config, &mut cab).unwrap();
        assert_eq!(outcome.exit_code(), 0);
        assert_eq!(cab.frames, 151, "20 m at 2 m/s, 15 fps");
        assert!(cab.open_steps > 100);
        assert_eq!(cab.closed, Some(true));
        assert!(cab.warnings.is_empty(), "{:?}", cab.warnings);
        // summary.json reads back into the type that wrote it.
        let text = std::fs::read_to_string(dir.path().join("report/summary.json")).unwrap();
        let summary: crate::report::Summary = serde_json::from_str(&text).unwrap();
        assert_eq!(
            (summary.frames, summary.nozzles, summary.per_nozzle.len()),
            (151, 10, 10)
        );
        assert!(summary.truth.available && summary.truth.note.is_none());
        let (saving, oracle, depth) = (
            summary.overall.saving_by_distance,
            summary.overall.oracle_saving.unwrap(),
            summary.overall.depth_oracle_saving.unwrap(),
        );
        // The run can save more than the oracle by distance: the oracle is scored on the truth.
        assert!(saving > 0.15 && oracle > 0.15, "{saving} {oracle}");
        assert!((0.0..oracle).contains(&depth), "{depth} {oracle}");
        assert!(summary.truth.depth_oracle.is_some() && summary.truth.depth_oracle_note.is_none());
        assert_eq!(summary.stopped_by, "the end of the input");
        let golden =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../sflm-cli/tests/golden/default_nozzles.csv");
        assert!(
            std::fs::read(&log).unwrap() == std::fs::read(&golden).unwrap(),
            "the library's nozzle log differs from sflm run's golden file {}",
            golden.display()
        );
    }
}
