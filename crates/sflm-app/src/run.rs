//! One run of the sprayer controller: frames and speed in, nozzle commands out, the records and
//! the report written whatever ends it.
//!
//! [`run`] resolves the flags ([`RunConfig::resolve`]) and calls [`run_with`], which goes
//! through four stages, each a function of its own:
//!
//! 1. **assemble** (`assemble`): the valve outputs are opened first, then the input — on a
//!    thread, so that a stop while it blocks (a Y4M header that never comes) is heard —, the
//!    speed, the controller, the records (`Outputs`) and the frame reader;
//! 2. **loop** (`run_loop`): the controller on the wall clock for a live input, on the
//!    stream's time for a file ([`Controller::run_live`], [`Controller::run_paced`]); every
//!    step sent to the valves first, then recorded, then shown to the [`Monitor`];
//! 3. **close** (`close`): whatever ended the loop, every valve output is sent all-closed and
//!    the logs get their closing rows; the writers finish what is queued;
//! 4. **report** (`report`): `summary.json`, the plots and the end table, handed to the
//!    monitor; a run in which too few frames were usable is an error, not a saving.
//!
//! The library prints nothing and installs no process-wide hook: the [`Monitor`] is told
//! everything (the binary's prints it), and a [`Stop`] is how the caller ends a run (the
//! binary's signal handling calls it).

use std::fs;
use std::time::{Duration, Instant};

use sflm_control::{
    Clock, ConstantSpeed, Controller, FrameRef, FrameSource, LivePace, LoopError, NozzleSink, OutputReport, Prefetch,
    SourceError, SpeedSource, Step, StepKind,
};
use sflm_core::Intrinsics;
use sflm_io::open_output;
use sflm_io::switch::WorkSwitch;

use crate::applied::AppliedMap;
use crate::config::RunConfig;
use crate::flags::RunArgs;
use crate::input::{Input, TruthSource};
use crate::nozzle_plot::{Axis, timeline_plot};
use crate::optical::Optical;
use crate::outputs::{Outputs, percentiles};
use crate::overlay::depth_range_m;
use crate::pictures::{OverlaySink, Pictures};
use crate::report::Report;
use crate::signals::{self, Stop};
use crate::sprayer::CanopyBand;
use crate::truth::against_truth;
use crate::{Context, Result, setup};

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

/// The share of the frames delivered that must be usable (processed, not skipped) for a run to
/// claim a saving: fewer, and the fail-safe drove the pass, so the run is an error.
pub const MIN_USABLE_SHARE: f64 = 0.5;

/// What a run is, told to its [`Monitor`] before the first step.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct RunDescription {
    /// The input (`simulated june pass, 20 m at 2 m/s, 15 fps`).
    pub input: String,
    /// Where the speed comes from.
    pub speed: String,
    /// Nozzles.
    pub nozzles: usize,
    /// The outputs (`serial:/dev/ttyUSB0`, `terminal`), valve and log.
    pub outputs: Vec<String>,
    /// The valves run on the wall clock (a camera, a pipe, `--realtime`); else on the file's time.
    pub live: bool,
    /// The valve tick, seconds.
    pub tick_s: f64,
    /// A live input with no frame for this long engages the frame fail-safe.
    pub frame_timeout_s: Option<f64>,
    /// The work switch (its URI, with the port bound for a UDP one), if the run has one: every
    /// nozzle is closed until it says on.
    pub work_switch: Option<String>,
    /// What a monitor needs to draw the overlay ([`crate::overlay::overlay_image`]): each
    /// nozzle's image rows, index 0 for nozzle 1.
    pub zones: Vec<sflm_control::RowSpan>,
    /// The camera's focal length, pixels (shifts to metres).
    pub focal_px: f64,
    /// The overlay's depth colour scale, metres ([`crate::overlay::depth_range_m`]).
    pub depth_range_m: (f64, f64),
    /// The opening threshold at the start, percent of the zone's leaf area.
    pub threshold_pct: f64,
}

/// The end of a run, told to its [`Monitor`] after the report was written.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub struct RunEnd<'a> {
    /// The end table and headline (what `sflm run` prints on standard output).
    pub table: &'a str,
    /// What was not written, or failed at the end (each a warning).
    pub problems: &'a [String],
    /// The stop signal that ended the run, if one did.
    pub signal: Option<i32>,
}

/// What a client of a run sees as it goes — a cab monitor, a dashboard, a second camera's
/// supervisor, the binary's terminal: the run's description, every step of the loop after the
/// valves were sent it and it was recorded, the warnings, the end. The run itself prints
/// nothing: a monitor that prints must not block (the loop waits for it), so it queues.
pub trait Monitor {
    /// The run is assembled and its loop starts.
    fn start(&mut self, _run: &RunDescription) {}

    /// The operator's way in: the queue whose commands (master off / auto / all-on, a nozzle
    /// forced on / off / auto, the threshold, the canopy band, a mark) the loop takes at every
    /// valve tick and frame, range-checked, each written to the events log (asked once, before
    /// the loop starts; `None`: no commands). Keep the [`CommandSender`](sflm_control::CommandSender)
    /// of [`sflm_control::command_queue`] and send from any thread: a full queue refuses at once.
    fn commands(&mut self) -> Option<sflm_control::CommandQueue> {
        None
    }

    /// Step `step` is done; `sent` is what the valve outputs received (the controller's states,
    /// or the output fail-safe's), index 0 for nozzle 1.
    fn step(&mut self, step: &Step<'_>, sent: &[f32]);

    /// A warning the run also writes, when it has one, to the events log (a skipped frame, a
    /// fail-safe engaged or released, an output failing or back).
    fn warning(&mut self, _text: &str) {}

    /// A note (no coordinates for the as-applied map, …).
    fn note(&mut self, _text: &str) {}

    /// The run has ended and every valve output was sent all-closed; `all_took_it` is false
    /// when a valve output did not (its board must close on its heartbeat timeout).
    fn closed(&mut self, _all_took_it: bool) {}

    /// The report is written: the table, the problems, the signal that stopped the run.
    fn finished(&mut self, _end: &RunEnd<'_>) {}
}

/// A run nobody watches but its records.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoMonitor;

impl Monitor for NoMonitor {
    fn step(&mut self, _: &Step<'_>, _: &[f32]) {}
}

/// Runs `sflm run ARGS` until its end or `stop`: how it ended, or the error that ended it (the
/// valves closed and the records written all the same).
pub fn run(args: &RunArgs, stop: &Stop, monitor: &mut dyn Monitor) -> Result<Outcome> {
    run_with(&RunConfig::resolve(args)?, stop, monitor)
}

/// Runs the resolved configuration `config`, showing every step to `monitor`, until the end of
/// the input or `stop`.
pub fn run_with(config: &RunConfig, stop: &Stop, monitor: &mut dyn Monitor) -> Result<Outcome> {
    run_with_sinks(config, stop, monitor, Vec::new())
}

/// [`run_with`] with valve or log outputs of the caller's own beside `config.outputs` (a
/// client's board driver, a test's recorder): they get what every output gets, through the
/// same output fail-safe; a sink of role [`sflm_control::OutputRole::Log`] is written on a
/// thread of its own.
pub fn run_with_sinks(
    config: &RunConfig,
    stop: &Stop,
    monitor: &mut dyn Monitor,
    sinks: Vec<Box<dyn NozzleSink + Send>>,
) -> Result<Outcome> {
    let started = Instant::now();
    let mut run = assemble(config, stop, sinks)?;
    if let Some(queue) = monitor.commands() {
        run.controller.attach_commands(queue);
    }
    monitor.start(&run.description);
    let ended = run_loop(&mut run, config, monitor);
    let closed = close(&mut run, monitor);
    report(config, run, ended, closed, stop, monitor, started)
}

/// Everything a run is made of, assembled.
pub(crate) struct Assembled {
    input: Input,
    controller: Controller,
    speed: Box<dyn SpeedSource>,
    speed_what: String,
    canopy_m: (f64, f64),
    auto_canopy: bool,
    out: Outputs,
    optical: Option<Optical>,
    frames: Prefetch,
    description: RunDescription,
    /// The work switch's reader, kept until the run ends.
    _work_switch: Option<WorkSwitch>,
}

/// Stage 1: the valve outputs, the input (a stop while it opens is heard), the speed, the
/// controller, the records and the frame reader.
fn assemble(config: &RunConfig, stop: &Stop, extra: Vec<Box<dyn NozzleSink + Send>>) -> Result<Assembled> {
    let clock = Clock::new();
    // The valve outputs first: a stop while the input opens still ends with them all-closed.
    let mut sinks = config
        .outputs
        .iter()
        .map(|uri| open_output(uri, config.nozzles).with_context(|| format!("--output {uri}")))
        .collect::<Result<Vec<_>>>()?;
    sinks.extend(extra);
    let (mut input, opened) = open_input(config, clock, stop)?;
    let (speed, mut speed_setup) = match opened {
        true => setup::speed_source(config, &mut input, clock)?,
        // Nothing will move: the stop ends the loop at its first wait.
        false => (
            Box::new(ConstantSpeed::new(0.0, 0.0).context("a standing speed")?) as _,
            None,
        ),
    };
    let speed_what = speed_setup
        .as_ref()
        .map_or_else(|| "the input's trajectory".to_string(), |s| s.what.clone());
    let canopy_m = config.canopy_m(&input)?;
    let auto_canopy = config.canopy_band(&input)? == CanopyBand::Auto;
    let mut controller = Controller::new(config.controller_config(&input)?).context("controller configuration")?;
    // The work switch closes every nozzle from now until it says on (fail closed).
    let work_switch = match &config.work_switch {
        Some(uri) => {
            let (switch, queue) = WorkSwitch::open(uri).context("--work-switch")?;
            controller.attach_work_switch(queue);
            Some(switch)
        }
        None => None,
    };
    let work_switch_name = work_switch.as_ref().map(|w| match w.local_addr() {
        Some(a) => format!("udp:{a}"),
        None => w.name().to_string(),
    });
    let pictures = pictures(config, &mut input, &controller, canopy_m)?;
    let applied = config
        .applied
        .as_ref()
        .map(|_| AppliedMap::new(controller.config().delay.offset_m, config.zone_heights(&input)));
    let outputs: Vec<String> = sinks.iter().map(|s| s.name().to_string()).collect();
    let mut out = Outputs::with_sinks(config, pictures, applied, sinks)?;
    let mut optical = None;
    if let Some(s) = speed_setup.as_mut() {
        out.taps = s.taps.take();
        optical = s
            .optical
            .clone()
            .map(|(sensor, tx)| Optical::new(sensor, tx, input.intrinsics.focal_px));
    }
    // Frames are read on a thread of their own: a stop request is heard while the input blocks,
    // and a live input (a camera, a pipe, a file played in real time) that stalls engages the
    // frame fail-safe after the frame timeout. Files played as fast as possible wait as long as
    // a frame takes to decode, so that a slow disk never changes what the run decides.
    let live = config.live_input();
    let timeout = live.then(|| Duration::from_secs_f64(config.frame_timeout_s));
    let frames = Prefetch::spawn(input.take_frames(), stop.flag(), timeout).context("starting the frame reader")?;
    let description = RunDescription {
        input: input.what.clone(),
        speed: speed_what.clone(),
        nozzles: config.nozzles,
        outputs,
        live,
        tick_s: controller.config().tick_s,
        frame_timeout_s: live.then_some(config.frame_timeout_s),
        work_switch: work_switch_name.clone(),
        zones: controller.zones().spans().to_vec(),
        focal_px: input.intrinsics.focal_px,
        depth_range_m: depth_range_m(canopy_m.0, canopy_m.1),
        threshold_pct: config.threshold_pct,
    };
    // The first line ties the run's second 0 to the wall clock (the line's UTC time).
    out.log(
        0.0,
        &format!(
            "run started: {}; speed from {}; {} nozzles; outputs [{}]; valves on {}; UTC from the system clock",
            description.input,
            description.speed,
            description.nozzles,
            description.outputs.join(", "),
            match live {
                true => "the wall clock",
                false => "the input's time",
            }
        ),
    );
    if let Some(name) = &work_switch_name {
        out.log(
            0.0,
            &format!("work switch {name}: every nozzle closed until it says on"),
        );
    }
    Ok(Assembled {
        input,
        controller,
        speed,
        speed_what,
        canopy_m,
        auto_canopy,
        out,
        optical,
        frames,
        description,
        _work_switch: work_switch,
    })
}

/// Opens the input on a thread of its own and waits for it, or for `stop`: the input and true,
/// or, stopped first, a stand-in with no frames and false (the thread, blocked in a read, is
/// left to the end of the process).
fn open_input(config: &RunConfig, clock: Clock, stop: &Stop) -> Result<(Input, bool)> {
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let theirs = config.clone();
    std::thread::Builder::new()
        .name("sflm-open".into())
        .spawn(move || {
            let _ = tx.send(Input::open(&theirs, clock));
        })
        .context("starting the input's opener")?;
    loop {
        match rx.recv_timeout(sflm_control::prefetch::POLL) {
            Ok(opened) => return opened.map(|i| (i, true)),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if stop.requested() => {
                return Ok((stand_in(config)?, false));
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                crate::bail!("--input {}: opening it failed without an error (a panic)", config.input)
            }
        }
    }
}

/// An input that never opened (a stop came first): no frames, the camera the flags give or a
/// nominal one, so that the run ends as every run does — closed, logged, reported.
fn stand_in(config: &RunConfig) -> Result<Input> {
    let (w, h) = (640, 480);
    let intrinsics = match (config.focal_px, config.hfov_deg) {
        (Some(f), _) => Intrinsics::new(f, w as f64 / 2.0, h as f64 / 2.0, w, h),
        (None, Some(hfov)) => Intrinsics::from_hfov(hfov, w, h),
        (None, None) => Intrinsics::from_hfov(60.0, w, h),
    }
    .context("the camera of an input that never opened")?;
    Ok(Input {
        what: format!("{} (stopped before it opened)", config.input),
        frames: Box::new(NoFrames),
        trajectory: None,
        intrinsics,
        direction: config.direction.unwrap_or(sflm_core::Direction::Rightward),
        canopy: None,
        mount: None,
        heights_m: None,
        fps: config.fps.unwrap_or(15.0),
        names: None,
        truth: TruthSource::None("an input that never opened"),
    })
}

/// No frames.
struct NoFrames;

impl FrameSource for NoFrames {
    fn next_frame(&mut self) -> std::result::Result<Option<FrameRef<'_>>, SourceError> {
        Ok(None)
    }
}

/// The per-frame pictures the configuration asks for, their directories made.
fn pictures(config: &RunConfig, input: &mut Input, controller: &Controller, canopy_m: (f64, f64)) -> Result<Pictures> {
    let is_y4m = |p: &std::path::Path| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("y4m"));
    for dir in [&config.mask_out, &config.overlay].into_iter().flatten() {
        if !is_y4m(dir) {
            fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
    }
    Ok(Pictures {
        masks: config.mask_out.clone(),
        overlay: config.overlay.as_ref().map(|p| match is_y4m(p) {
            true => OverlaySink::Y4m(p.clone()),
            false => OverlaySink::Dir(p.clone()),
        }),
        names: input.names.take(),
        fps: input.fps,
        focal_px: input.intrinsics.focal_px,
        depth_range_m: depth_range_m(canopy_m.0, canopy_m.1),
        threshold_pct: config.threshold_pct,
        zones: controller.zones().spans().to_vec(),
        pending: Default::default(),
        writer: None,
    })
}

/// How the loop ended: its own result, and the record that failed, if one stopped it.
struct Ended {
    result: std::result::Result<(), LoopError>,
    sink_error: Option<crate::Error>,
}

/// Stage 2: the loop, every step sent and recorded ([`Outputs::step`]), read by the optical
/// sensor and shown to `monitor`.
fn run_loop(run: &mut Assembled, config: &RunConfig, monitor: &mut dyn Monitor) -> Ended {
    let Assembled {
        controller,
        speed,
        out,
        optical,
        frames,
        ..
    } = run;
    let mut sink_error: Option<crate::Error> = None;
    // Arrival of the frame being processed (after a hold until its time, with --realtime).
    let arrived = std::cell::Cell::new(Instant::now());
    let mut on_step = |step: &Step<'_>| -> std::result::Result<(), SourceError> {
        if step.kind == StepKind::Frame {
            out.latencies_us.push(arrived.get().elapsed().as_secs_f32() * 1e6);
        }
        if let Err(e) = out.step(step) {
            sink_error.get_or_insert(e);
            return Err("a record failed".into());
        }
        if let (Some(o), Some(offset)) = (optical.as_mut(), out.offset_s) {
            o.step(step, offset);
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
        let pace = if config.realtime {
            LivePace::Hold
        } else {
            LivePace::AsTheyCome
        };
        let mut mark = || arrived.set(Instant::now());
        controller.run_live(frames, speed.as_mut(), pace, &mut mark, &mut on_step)
    } else {
        let mut mark = |_: f64| arrived.set(Instant::now());
        controller.run_paced(frames, speed.as_mut(), &mut mark, &mut on_step)
    };
    Ended { result, sink_error }
}

/// Stage 3: every valve output all-closed, the logs' closing rows; whether every valve output
/// took it.
fn close(run: &mut Assembled, monitor: &mut dyn Monitor) -> bool {
    let closed = run.out.close();
    for w in run.out.warnings.drain(..) {
        monitor.warning(&w);
    }
    monitor.closed(closed);
    closed
}

/// Why the run claims no saving, if too few of its frames were usable: every frame skipped (a
/// first image of another size, a `meta.json` that gives the wrong size) is a pass the
/// fail-safe drove, not a saving.
fn unusable(controller: &Controller, stopped: bool) -> Option<String> {
    let c = controller.counters();
    let delivered = c.frames + c.bad_frames;
    if delivered == 0 {
        return (!stopped).then(|| match c.no_speed {
            0 => "no frame came from the input".to_string(),
            _ => "no frame was processed: none had a usable speed (the no-speed fail-safe drove the pass)".to_string(),
        });
    }
    ((c.frames as f64) < MIN_USABLE_SHARE * delivered as f64).then(|| {
        format!(
            "only {} of {delivered} frames were usable ({} skipped; at least {:.0} % must be): the fail-safe drove the pass",
            c.frames,
            c.bad_frames,
            100.0 * MIN_USABLE_SHARE
        )
    })
}

/// Stage 4: the writers finished, `summary.json`, the plots and the table (to the monitor),
/// and how the run ended.
fn report(
    config: &RunConfig,
    mut run: Assembled,
    ended: Ended,
    closed: bool,
    stop: &Stop,
    monitor: &mut dyn Monitor,
    started: Instant,
) -> Result<Outcome> {
    let Ended { result, sink_error } = ended;
    let signal = stop.signal();
    let out = &mut run.out;
    // The operator's marks go on the as-applied map where they were dropped.
    if let Some((_, map)) = out.applied.as_mut() {
        for a in run.controller.commands() {
            if let sflm_control::Command::Mark(text) = &a.command {
                map.push_mark(a.t_s, a.odometer_m, text);
            }
        }
    }
    let outputs: Vec<OutputReport> = out.bank.reports().cloned().collect();
    let output_fail_safes = out.bank.episodes();
    let (mut problems, notes) = out.finish();
    for n in &notes {
        monitor.note(n);
    }
    let elapsed_s = started.elapsed().as_secs_f64();
    let latency = percentiles(&mut out.latencies_us);
    let truth = against_truth(config, &run.input, run.controller.config(), &out.commands, out.last.0);
    let unusable = unusable(&run.controller, stop.requested());
    let report = Report {
        config,
        setup: &run.input,
        controller: &run.controller,
        stats: out.timeline.stats(),
        truth: &truth,
        outputs: &outputs,
        output_fail_safes,
        records_lost: out.records_lost(),
        pictures_lost: out.pictures_lost,
        canopy_m: run.canopy_m,
        auto_canopy: run.auto_canopy,
        speed: run.speed_what.clone(),
        speed_events: out.speed_events,
        optical_readings: run.optical.as_ref().map_or(0, |o| o.sent),
        elapsed_s,
        latency_us: latency,
        stopped_by: match (&result, signal, &sink_error) {
            (_, _, Some(_)) => "a record that could not be written".to_string(),
            (Err(_), _, _) => "an error".to_string(),
            (Ok(()), Some(sig), _) => signals::name(sig).to_string(),
            (Ok(()), None, _) if stop.requested() => "a stop request".to_string(),
            (Ok(()), None, _) => "the end of the input".to_string(),
        },
        interrupted: stop.requested(),
        error: result
            .as_ref()
            .err()
            .map(|e| sflm_control::outputs::error_chain(e))
            .or_else(|| sink_error.as_ref().map(|e| format!("{e:#}")))
            .or_else(|| unusable.clone()),
        unusable: unusable.clone(),
        queue_drops: out.queue_drops(),
    };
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
    if !closed {
        problems.push("a valve output did not take the all-closed state at the end".into());
    }
    for r in &outputs {
        if r.failing {
            problems.push(format!("output {} was failing at the end", r.name));
        }
    }
    let table = report.text();
    monitor.finished(&RunEnd {
        table: &table,
        problems: &problems,
        signal,
    });
    if let Some(e) = sink_error {
        return Err(e);
    }
    result.context("running the controller")?;
    if let Some(why) = unusable {
        crate::bail!("{why}");
    }
    Ok(Outcome {
        signal,
        degraded: !problems.is_empty(),
    })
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

    /// An operator on the run's command channel: master off at frame 60, a threshold out of
    /// range, then auto again at frame 90.
    struct Operator {
        sender: sflm_control::CommandSender,
        queue: Option<sflm_control::CommandQueue>,
        frames: u64,
        open_after_off: u64,
        steps_after_off: u64,
        open_after_auto: u64,
        notes: Vec<String>,
    }

    impl Monitor for Operator {
        fn commands(&mut self) -> Option<sflm_control::CommandQueue> {
            self.queue.take()
        }
        fn step(&mut self, step: &Step<'_>, sent: &[f32]) {
            self.notes.extend(step.commands.iter().cloned());
            let open = sent.iter().any(|&s| s > 0.0);
            if (61..90).contains(&self.frames) {
                self.steps_after_off += 1;
                self.open_after_off += u64::from(open);
            } else if self.frames > 91 {
                self.open_after_auto += u64::from(open);
            }
            if step.kind == StepKind::Frame {
                self.frames += 1;
                let send = |c: &str| self.sender.send(c.parse().unwrap()).unwrap();
                match self.frames {
                    60 => {
                        send("master off");
                        send("threshold 120");
                    }
                    90 => send("master auto"),
                    _ => {}
                }
            }
        }
    }

    #[test]
    fn commands_from_the_monitor_reach_the_valves_at_the_next_step_and_the_events_log() {
        let dir = tempfile::tempdir().unwrap();
        let config = RunConfig::resolve(&RunArgs {
            report: Some(dir.path().join("report")),
            quiet: true,
            ..RunArgs::default()
        })
        .unwrap();
        let (sender, queue) = sflm_control::command_queue(16).unwrap();
        let mut op = Operator {
            sender,
            queue: Some(queue),
            frames: 0,
            open_after_off: 0,
            steps_after_off: 0,
            open_after_auto: 0,
            notes: Vec::new(),
        };
        run_with(&config, &Stop::new(), &mut op).unwrap();
        assert!(op.steps_after_off > 0);
        assert_eq!(op.open_after_off, 0, "a nozzle was sent open under master off");
        assert!(op.open_after_auto > 0, "master auto did not give the plan back");
        assert_eq!(op.notes.len(), 3, "{:?}", op.notes);
        assert!(op.notes[0].contains("master off"), "{:?}", op.notes);
        assert!(
            op.notes[1].starts_with("command refused") && op.notes[1].contains("120"),
            "{:?}",
            op.notes
        );
        let log = std::fs::read_to_string(dir.path().join("report/events.log")).unwrap();
        for note in &op.notes {
            assert!(log.contains(note.as_str()), "{note} not in the events log:\n{log}");
        }
        // And the report: the two applied in order, the refusal counted.
        let text = std::fs::read_to_string(dir.path().join("report/summary.json")).unwrap();
        let summary: crate::report::Summary = serde_json::from_str(&text).unwrap();
        assert_eq!(summary.commands.len(), 2, "{:?}", summary.commands);
        assert!(summary.commands[0].contains("master off") && summary.commands[1].contains("master auto"));
        assert_eq!(summary.commands_refused, 1);
    }

    /// An operator who drops a mark at frame 60.
    struct Marker {
        sender: sflm_control::CommandSender,
        queue: Option<sflm_control::CommandQueue>,
        frames: u64,
    }

    impl Monitor for Marker {
        fn commands(&mut self) -> Option<sflm_control::CommandQueue> {
            self.queue.take()
        }
        fn step(&mut self, step: &Step<'_>, _sent: &[f32]) {
            if step.kind == StepKind::Frame {
                self.frames += 1;
                if self.frames == 60 {
                    self.sender.send("mark row 12: missing vines".parse().unwrap()).unwrap();
                }
            }
        }
    }

    #[test]
    fn a_mark_from_the_monitor_is_on_the_as_applied_map_where_it_was_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let applied = dir.path().join("applied.geojson");
        let config = RunConfig::resolve(&RunArgs {
            report: Some(dir.path().join("report")),
            applied: Some(applied.clone()),
            quiet: true,
            ..RunArgs::default()
        })
        .unwrap();
        let (sender, queue) = sflm_control::command_queue(4).unwrap();
        let mut op = Marker {
            sender,
            queue: Some(queue),
            frames: 0,
        };
        run_with(&config, &Stop::new(), &mut op).unwrap();
        let map: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&applied).unwrap()).unwrap();
        let marks: Vec<&serde_json::Value> = map["features"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| f["properties"]["mark"].is_string())
            .collect();
        assert_eq!(marks.len(), 1, "{map}");
        let p = &marks[0]["properties"];
        assert_eq!(p["mark"], "row 12: missing vines");
        // Frame 60 of the default pass at 2 m/s and 15 fps: about 8 m along the row, 4 s in.
        let (at_m, time_s) = (p["at_m"].as_f64().unwrap(), p["time_s"].as_f64().unwrap());
        assert!((7.0..9.0).contains(&at_m) && (3.5..4.5).contains(&time_s), "{p}");
        // The default pass has no GPS: no geometry.
        assert!(marks[0]["geometry"].is_null());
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
        let outcome = run_with(&config, &Stop::new(), &mut cab).unwrap();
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
