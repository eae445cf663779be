//! The valve outputs of a run and their health: what every output is sent at each step, what
//! happens while one fails, and the all-closed state every exit path ends with.
//!
//! The rules, in one place:
//!
//! * **A failure is an episode, not a flip.** An output whose write fails is *failing* until a
//!   retry really writes: before each retry the bank calls [`NozzleSink::force_next`], so an
//!   `Ok` from a sink that had nothing new to write (a log, a board between heartbeats) is never
//!   taken for recovery. Each episode is counted and reported once when it begins and once when
//!   it ends ([`OutputEvent`]).
//! * **Retries back off.** A failing output is retried — reopened ([`NozzleSink::reopen`]), then
//!   written — [`RETRY_FIRST_S`] after it failed, then at doubling intervals up to
//!   [`RETRY_MAX_S`], on the loop's clock: an unplugged board that comes back on the same path is
//!   found again within [`RETRY_MAX_S`].
//! * **Only valves fail the valves.** While an output of role [`OutputRole::Valves`] fails, the
//!   other valve outputs get the output fail-safe (closed, open or held: the nozzles must not be
//!   driven by half the boom's outputs); an output of role [`OutputRole::Log`] that fails is
//!   logged and retried and changes nothing the valves are sent.
//! * **What is recorded is what was sent.** [`OutputBank::send`] returns the states the valve
//!   outputs were given, which is what the nozzle log and the statistics must record. A failing
//!   valve output itself is given nothing: its board closes every valve after its heartbeat
//!   timeout (`docs/VALVES.md`).
//! * **Every exit ends closed.** [`OutputBank::close_all`] gives every output an all-closed state
//!   (a forced write, a failing output reopened once first); the run calls it on every way out —
//!   end of input, error, signal — before it writes its report.

use crate::controller::FailSafe;
use crate::device::{NozzleSink, OutputRole};

/// Seconds from a failure to the first retry.
pub const RETRY_FIRST_S: f64 = 0.1;

/// The longest interval between two retries of a failing output, seconds: a board plugged back
/// is driven again within this.
pub const RETRY_MAX_S: f64 = 5.0;

/// What happened to an output at a step, for the events log.
#[derive(Debug, Clone, PartialEq)]
pub enum OutputEvent {
    /// An output's write failed: an episode begins.
    Failed {
        /// The output.
        output: String,
        /// Valves or log.
        role: OutputRole,
        /// The error, with its sources.
        error: String,
        /// What the other valve outputs get meanwhile (`None` for a log output: nothing changes).
        fail_safe: Option<FailSafe>,
        /// When, on the loop's clock.
        t_s: f64,
    },
    /// A failing output wrote again: the episode ends.
    Recovered {
        /// The output.
        output: String,
        /// Valves or log.
        role: OutputRole,
        /// How long it failed, seconds.
        after_s: f64,
        /// When, on the loop's clock.
        t_s: f64,
    },
}

impl std::fmt::Display for OutputEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            OutputEvent::Failed {
                output,
                role,
                error,
                fail_safe,
                ..
            } => {
                write!(f, "output {output} ({}) failed: {error}", role.as_str())?;
                match fail_safe {
                    Some(action) => write!(
                        f,
                        "; the other valve outputs get the output fail-safe (every nozzle {})",
                        action.as_str()
                    ),
                    None => f.write_str("; the valves are not affected, retrying"),
                }
            }
            OutputEvent::Recovered {
                output, role, after_s, ..
            } => write!(
                f,
                "output {output} ({}) works again after {after_s:.2} s",
                role.as_str()
            ),
        }
    }
}

/// One output's record over the run.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputReport {
    /// The output.
    pub name: String,
    /// Valves or log.
    pub role: OutputRole,
    /// Failure episodes (from a failed write to the retry that wrote).
    pub episodes: u64,
    /// Failed writes and reopens, every retry's included.
    pub errors: u64,
    /// Retries (a reopen and a forced write), successful or not.
    pub retries: u64,
    /// Time spent failing, seconds on the loop's clock (up to the last step).
    pub failing_s: f64,
    /// Whether it was failing at the end.
    pub failing: bool,
}

#[derive(Debug, Clone, Copy)]
enum Health {
    Working,
    Failing { since_s: f64, retry_s: f64, backoff_s: f64 },
}

struct Output {
    sink: Box<dyn NozzleSink + Send>,
    role: OutputRole,
    health: Health,
    report: OutputReport,
}

/// Every output of a run, their health and the output fail-safe ([module doc](self)).
pub struct OutputBank {
    outputs: Vec<Output>,
    fail_safe: FailSafe,
    /// What the valve outputs were last sent (for `hold`).
    sent: Vec<f32>,
    to_send: Vec<f32>,
    closed: Vec<f32>,
    events: Vec<OutputEvent>,
    last_t_s: Option<f64>,
}

impl std::fmt::Debug for OutputBank {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutputBank")
            .field("outputs", &self.reports().collect::<Vec<_>>())
            .field("fail_safe", &self.fail_safe)
            .finish_non_exhaustive()
    }
}

impl OutputBank {
    /// A bank of `nozzles` states over `sinks`; `fail_safe` is what the valve outputs get while
    /// one of them fails.
    pub fn new(nozzles: usize, sinks: Vec<Box<dyn NozzleSink + Send>>, fail_safe: FailSafe) -> Self {
        let outputs = sinks
            .into_iter()
            .map(|sink| {
                let role = sink.role();
                Output {
                    report: OutputReport {
                        name: sink.name().to_string(),
                        role,
                        episodes: 0,
                        errors: 0,
                        retries: 0,
                        failing_s: 0.0,
                        failing: false,
                    },
                    sink,
                    role,
                    health: Health::Working,
                }
            })
            .collect();
        Self {
            outputs,
            fail_safe,
            sent: vec![0.0; nozzles],
            to_send: vec![0.0; nozzles],
            closed: vec![0.0; nozzles],
            events: Vec::with_capacity(8),
            last_t_s: None,
        }
    }

    /// Whether there are no outputs.
    pub fn is_empty(&self) -> bool {
        self.outputs.is_empty()
    }

    /// Whether a valve output is failing now (the others get the output fail-safe).
    pub fn valves_failing(&self) -> bool {
        self.outputs
            .iter()
            .any(|o| o.role == OutputRole::Valves && matches!(o.health, Health::Failing { .. }))
    }

    /// Sends `states` (what the controller commands from `t_s` on) to every output and returns
    /// what the valve outputs were sent: `states`, or the output fail-safe's states while a
    /// valve output fails. Failing outputs whose back-off is over are retried with the same
    /// states. Failures and recoveries are queued for [`drain_events`](Self::drain_events).
    pub fn send(&mut self, t_s: f64, states: &[f32]) -> &[f32] {
        self.account(t_s);
        self.fill(states);
        let mut newly_failed = false;
        for o in &mut self.outputs {
            match o.health {
                Health::Failing { retry_s, .. } if t_s >= retry_s => {
                    Self::retry(o, t_s, &self.to_send, &mut self.events, false);
                }
                Health::Failing { .. } => {}
                Health::Working => {
                    newly_failed |= Self::write(o, t_s, &self.to_send, self.fail_safe, &mut self.events);
                }
            }
        }
        if newly_failed {
            // A valve output failed just now: the others get the fail-safe at once, not a step late.
            self.fill(states);
            for o in &mut self.outputs {
                if matches!(o.health, Health::Working) {
                    o.sink.force_next();
                    Self::write(o, t_s, &self.to_send, self.fail_safe, &mut self.events);
                }
            }
        }
        self.sent.copy_from_slice(&self.to_send);
        &self.sent
    }

    /// Gives every output an all-closed state now — a failing one is retried first, whatever its
    /// back-off — and returns whether every valve output took it. Called on every exit path.
    pub fn close_all(&mut self, t_s: f64) -> bool {
        self.account(t_s);
        let mut all = true;
        for o in &mut self.outputs {
            match o.health {
                Health::Failing { .. } => Self::retry(o, t_s, &self.closed, &mut self.events, true),
                Health::Working => {
                    o.sink.force_next();
                    Self::write(o, t_s, &self.closed, self.fail_safe, &mut self.events);
                }
            }
            if o.role == OutputRole::Valves {
                all &= matches!(o.health, Health::Working);
            }
        }
        self.sent.fill(0.0);
        all
    }

    /// The failures and recoveries since the last call, oldest first.
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, OutputEvent> {
        self.events.drain(..)
    }

    /// Each output's record.
    pub fn reports(&self) -> impl Iterator<Item = &OutputReport> {
        self.outputs.iter().map(|o| &o.report)
    }

    /// Failure episodes of every output.
    pub fn episodes(&self) -> u64 {
        self.outputs.iter().map(|o| o.report.episodes).sum()
    }

    /// Adds the time since the last step to every failing output.
    fn account(&mut self, t_s: f64) {
        if let Some(last) = self.last_t_s {
            let dt = (t_s - last).max(0.0);
            for o in &mut self.outputs {
                if matches!(o.health, Health::Failing { .. }) {
                    o.report.failing_s += dt;
                }
            }
        }
        if t_s.is_finite() && self.last_t_s.is_none_or(|l| t_s > l) {
            self.last_t_s = Some(t_s);
        }
    }

    /// `to_send`: `states`, or the fail-safe applied to what was last sent while a valve fails.
    fn fill(&mut self, states: &[f32]) {
        if self.valves_failing() {
            self.to_send.copy_from_slice(&self.sent);
            self.fail_safe.apply(&mut self.to_send);
        } else {
            self.to_send.copy_from_slice(states);
        }
    }

    /// Writes `states` to a working output; on failure starts an episode and returns whether it
    /// was a valve output.
    fn write(o: &mut Output, t_s: f64, states: &[f32], fail_safe: FailSafe, events: &mut Vec<OutputEvent>) -> bool {
        let Err(e) = o.sink.apply(t_s, states) else {
            return false;
        };
        o.report.errors += 1;
        o.report.episodes += 1;
        o.report.failing = true;
        o.health = Health::Failing {
            since_s: t_s,
            retry_s: t_s + RETRY_FIRST_S,
            backoff_s: RETRY_FIRST_S,
        };
        events.push(OutputEvent::Failed {
            output: o.report.name.clone(),
            role: o.role,
            error: error_chain(e.as_ref()),
            fail_safe: (o.role == OutputRole::Valves).then_some(fail_safe),
            t_s,
        });
        o.role == OutputRole::Valves
    }

    /// Retries a failing output: reopens it, then forces a write of `states`; a failure doubles
    /// the back-off (not when `closing`: there is no next retry).
    fn retry(o: &mut Output, t_s: f64, states: &[f32], events: &mut Vec<OutputEvent>, closing: bool) {
        let Health::Failing { since_s, backoff_s, .. } = o.health else {
            return;
        };
        o.report.retries += 1;
        let result = o.sink.reopen().and_then(|()| {
            o.sink.force_next();
            o.sink.apply(t_s, states)
        });
        match result {
            Ok(()) => {
                o.health = Health::Working;
                o.report.failing = false;
                events.push(OutputEvent::Recovered {
                    output: o.report.name.clone(),
                    role: o.role,
                    after_s: (t_s - since_s).max(0.0),
                    t_s,
                });
            }
            Err(_) => {
                o.report.errors += 1;
                let backoff_s = if closing {
                    backoff_s
                } else {
                    (backoff_s * 2.0).min(RETRY_MAX_S)
                };
                o.health = Health::Failing {
                    since_s,
                    retry_s: t_s + backoff_s,
                    backoff_s,
                };
            }
        }
    }
}

/// An error and its sources, `: `-separated; a source the message already ends with is not
/// repeated.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(err) = source {
        let part = err.to_string();
        if !text.ends_with(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        source = err.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::source::SourceError;

    /// What a fake output was given, and whether it fails.
    #[derive(Debug, Default)]
    struct Wire {
        fail: bool,
        written: Vec<(f64, Vec<f32>)>,
        reopens: u32,
    }

    /// A sink that, like the real ones, writes nothing when the states did not change.
    struct Fake {
        name: String,
        role: OutputRole,
        wire: Arc<Mutex<Wire>>,
        last: Option<Vec<f32>>,
    }

    impl NozzleSink for Fake {
        fn name(&self) -> &str {
            &self.name
        }
        fn role(&self) -> OutputRole {
            self.role
        }
        fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
            if self.last.as_deref() == Some(states) {
                return Ok(());
            }
            let mut w = self.wire.lock().unwrap();
            if w.fail {
                return Err("broken pipe".into());
            }
            w.written.push((t_s, states.to_vec()));
            self.last = Some(states.to_vec());
            Ok(())
        }
        fn force_next(&mut self) {
            self.last = None;
        }
        fn reopen(&mut self) -> Result<(), SourceError> {
            let mut w = self.wire.lock().unwrap();
            w.reopens += 1;
            if w.fail { Err("no such device".into()) } else { Ok(()) }
        }
    }

    fn fake(name: &str, role: OutputRole) -> (Box<dyn NozzleSink + Send>, Arc<Mutex<Wire>>) {
        let wire = Arc::new(Mutex::new(Wire::default()));
        let sink = Fake {
            name: name.into(),
            role,
            wire: wire.clone(),
            last: None,
        };
        (Box::new(sink), wire)
    }

    const OPEN: [f32; 3] = [1.0, 1.0, 0.0];

    #[test]
    fn a_failing_log_never_changes_what_the_valves_are_sent_and_does_not_flap() {
        let (log, log_wire) = fake("terminal", OutputRole::Log);
        let (board, board_wire) = fake("serial:/dev/pts/9", OutputRole::Valves);
        let mut bank = OutputBank::new(3, vec![log, board], FailSafe::Closed);
        bank.send(0.0, &OPEN);
        log_wire.lock().unwrap().fail = true;
        // A change the log cannot write, then 2 s of 2 ms ticks with the same states: the log
        // writes nothing new, which must not pass for a recovery.
        const CHANGED: [f32; 3] = [1.0, 0.0, 0.0];
        let mut events = Vec::new();
        for i in 1..=1000 {
            let sent = bank.send(i as f64 * 0.002, &CHANGED).to_vec();
            assert_eq!(sent, CHANGED, "tick {i}: the valves must get what is commanded");
            events.extend(bank.drain_events());
        }
        // The board was written twice (the first states and the change): no flapping.
        assert_eq!(board_wire.lock().unwrap().written.len(), 2);
        assert_eq!(events.len(), 1, "{events:?}");
        assert!(matches!(&events[0], OutputEvent::Failed { fail_safe: None, .. }));
        let log_report = bank.reports().next().unwrap().clone();
        assert_eq!(log_report.episodes, 1);
        assert!(log_report.failing);
        // Back-off: retries at 0.1, 0.3, 0.7, 1.5 s after the failure (0.1 doubling), not every tick.
        assert_eq!(log_report.retries, 4, "{log_report:?}");
        assert_eq!(log_wire.lock().unwrap().reopens, 4);
        // Back again: one recovery, then it records the states.
        log_wire.lock().unwrap().fail = false;
        for i in 1001..=3000 {
            bank.send(i as f64 * 0.002, &CHANGED);
            events.extend(bank.drain_events());
        }
        assert_eq!(events.len(), 2, "{events:?}");
        assert!(matches!(&events[1], OutputEvent::Recovered { .. }), "{events:?}");
        assert!(!bank.reports().next().unwrap().failing);
        let written = &log_wire.lock().unwrap().written;
        assert_eq!(written.last().unwrap().1, CHANGED);
    }

    #[test]
    fn a_failing_valve_output_gives_the_others_the_fail_safe_until_it_writes_again() {
        let (a, a_wire) = fake("serial:/dev/ttyUSB0", OutputRole::Valves);
        let (b, b_wire) = fake("udp:127.0.0.1:8888", OutputRole::Valves);
        let (log, log_wire) = fake("csv:valves.csv", OutputRole::Log);
        let mut bank = OutputBank::new(3, vec![a, b, log], FailSafe::Closed);
        assert_eq!(bank.send(0.0, &OPEN), OPEN);
        a_wire.lock().unwrap().fail = true;
        // The step it fails (a change, which it cannot write), the others are sent all-closed.
        assert_eq!(bank.send(0.002, &[1.0, 0.0, 0.0]), [0.0; 3]);
        assert_eq!(b_wire.lock().unwrap().written.last().unwrap(), &(0.002, vec![0.0; 3]));
        assert_eq!(log_wire.lock().unwrap().written.last().unwrap(), &(0.002, vec![0.0; 3]));
        assert!(bank.valves_failing());
        for i in 2..500 {
            assert_eq!(bank.send(i as f64 * 0.002, &OPEN), [0.0; 3]);
        }
        // The board is plugged back: found at the next retry (within the back-off), reopened.
        a_wire.lock().unwrap().fail = false;
        let mut t = 1.0;
        while bank.valves_failing() {
            t += 0.002;
            assert!(t < 1.0 + RETRY_MAX_S + 0.01, "not retried within the longest back-off");
            bank.send(t, &OPEN);
        }
        assert_eq!(bank.send(t + 0.002, &OPEN), OPEN);
        assert_eq!(a_wire.lock().unwrap().written.last().unwrap().1, OPEN);
        assert_eq!(b_wire.lock().unwrap().written.last().unwrap().1, OPEN);
        let events: Vec<_> = bank.drain_events().collect();
        assert_eq!(events.len(), 2, "{events:?}");
        assert!(events[0].to_string().contains("every nozzle closed"), "{}", events[0]);
        let r = bank.reports().next().unwrap();
        assert_eq!((r.episodes, r.failing), (1, false));
        assert!(r.failing_s > 0.99 && r.failing_s < 1.0 + RETRY_MAX_S, "{r:?}");
    }

    #[test]
    fn hold_keeps_what_the_valves_were_last_sent() {
        let (a, a_wire) = fake("serial:a", OutputRole::Valves);
        let (b, _) = fake("serial:b", OutputRole::Valves);
        let mut bank = OutputBank::new(3, vec![a, b], FailSafe::Hold);
        bank.send(0.0, &OPEN);
        a_wire.lock().unwrap().fail = true;
        assert_eq!(bank.send(0.002, &[0.0, 0.0, 1.0]), OPEN);
        assert_eq!(bank.send(0.004, &[0.0, 0.0, 1.0]), OPEN);
    }

    #[test]
    fn close_all_closes_every_output_and_retries_a_failing_one_first() {
        let (a, a_wire) = fake("serial:a", OutputRole::Valves);
        let (b, b_wire) = fake("udp:b", OutputRole::Valves);
        let mut bank = OutputBank::new(3, vec![a, b], FailSafe::Open);
        bank.send(0.0, &OPEN);
        b_wire.lock().unwrap().fail = true;
        bank.send(0.002, &OPEN);
        b_wire.lock().unwrap().fail = false;
        // Within b's back-off: close_all retries it anyway.
        assert!(bank.close_all(0.004));
        assert_eq!(a_wire.lock().unwrap().written.last().unwrap(), &(0.004, vec![0.0; 3]));
        assert_eq!(b_wire.lock().unwrap().written.last().unwrap(), &(0.004, vec![0.0; 3]));
        // A board still gone: reported, so the run can say the valves may not have closed.
        b_wire.lock().unwrap().fail = true;
        bank.send(0.006, &OPEN);
        assert!(!bank.close_all(0.008));
        // Already all-closed on the wire: close_all still writes (a forced frame).
        let n = a_wire.lock().unwrap().written.len();
        bank.close_all(0.010);
        assert_eq!(a_wire.lock().unwrap().written.len(), n + 1);
    }
}
