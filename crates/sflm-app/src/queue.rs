//! Bounded queues to writer threads: what the loop hands to the outside world — the records,
//! the log outputs (`terminal`, `csv:`), the pictures, a client's terminal — goes through one,
//! so that a stopped terminal (XOFF), a pipe nobody reads or a disk that stalls costs dropped
//! items, counted and reported at the end, never a late valve command.
//!
//! [`Queue::send`] never blocks: a full queue drops the item and counts it. The writer thread
//! owns its state (a file, a sink) and hands it back when the queue is closed
//! ([`Queue::finish`]), or not at all if it is still blocked after the wait given: a thread
//! blocked in `write` cannot be interrupted portably, and the run must end all the same.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};

use std::time::Duration;

use sflm_control::{NozzleSink, OutputRole, SourceError};

/// A bounded queue to a writer thread ([module doc](self)).
#[derive(Debug)]
pub struct Queue<T, S> {
    tx: Option<SyncSender<T>>,
    back: Receiver<S>,
    dropped: u64,
}

impl<T: Send + 'static, S: Send + 'static> Queue<T, S> {
    /// A thread named `name` that gives every item to `each` with its `state`, `capacity` items
    /// queued at most.
    pub fn spawn(
        name: &str,
        capacity: usize,
        mut state: S,
        mut each: impl FnMut(&mut S, T) + Send + 'static,
    ) -> std::io::Result<Self> {
        let (tx, rx) = sync_channel::<T>(capacity);
        let (give_back, back) = sync_channel::<S>(1);
        std::thread::Builder::new().name(name.into()).spawn(move || {
            for item in rx {
                each(&mut state, item);
            }
            let _ = give_back.send(state);
        })?;
        Ok(Self {
            tx: Some(tx),
            back,
            dropped: 0,
        })
    }

    /// Queues `item`, or drops it (counted) when the queue is full or closed: false.
    pub fn send(&mut self, item: T) -> bool {
        let Some(tx) = &self.tx else {
            self.dropped += 1;
            return false;
        };
        match tx.try_send(item) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped += 1;
                false
            }
        }
    }

    /// Items dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Closes the queue and waits up to `wait` for the writer to finish what is queued: its
    /// state back, or `None` if it is still blocked (it is left to the end of the process).
    pub fn finish(&mut self, wait: Duration) -> Option<S> {
        self.tx = None;
        self.back.recv_timeout(wait).ok()
    }
}

/// What a [`QueuedSink`]'s writer is told.
// The states in a fixed array, so that a change queued allocates nothing.
#[allow(clippy::large_enum_variant)]
enum SinkMessage {
    /// States from `t_s` on: `len` of them.
    States {
        t_s: f64,
        states: [f32; MAX_STATES],
        len: usize,
        force: bool,
    },
    /// Open the output again.
    Reopen,
}

/// The most states a sink is given (the frame format's 64 nozzles).
const MAX_STATES: usize = 64;

/// What a [`QueuedSink`]'s writer shares with it: the error it met and not yet reported, and
/// while its last write failed, that error (until a write goes through: a retry that was only
/// queued is no recovery).
#[derive(Debug, Default)]
struct SinkShared {
    state: Mutex<SinkState>,
}

#[derive(Debug, Default)]
struct SinkState {
    new_error: Option<String>,
    failing: Option<String>,
}

/// A log output (`terminal`, `csv:`) written on a thread of its own through a [`Queue`]: the
/// loop hands it the states and goes on. Only changes are queued (and a forced write); an
/// error the writer met comes back at the next [`apply`](NozzleSink::apply), so the output
/// bank reports and retries it as it does any output; a full queue drops the change (counted
/// in the counter given to [`QueuedSink::new`]).
pub struct QueuedSink {
    name: String,
    queue: Queue<SinkMessage, Box<dyn NozzleSink + Send>>,
    shared: Arc<SinkShared>,
    last: Option<([f32; MAX_STATES], usize)>,
    force: bool,
    dropped: Arc<AtomicU64>,
}

impl std::fmt::Debug for QueuedSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QueuedSink")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

/// Queued changes a log output may fall behind by before they are dropped.
const SINK_QUEUE: usize = 256;

impl QueuedSink {
    /// `sink` (a log output) behind a queue; `dropped` counts what the queue drops. The
    /// receiver is disconnected when the writer has finished, after the sink is dropped.
    pub fn new(sink: Box<dyn NozzleSink + Send>, dropped: Arc<AtomicU64>) -> std::io::Result<(Self, Receiver<()>)> {
        let name = sink.name().to_string();
        let shared = Arc::new(SinkShared::default());
        let theirs = shared.clone();
        let (finished, done) = sync_channel::<()>(0);
        let queue = Queue::spawn(
            &format!("sflm-out-{}", name.split(':').next().unwrap_or("log")),
            SINK_QUEUE,
            sink,
            move |sink: &mut Box<dyn NozzleSink + Send>, m| {
                // Dropped with the thread's closure: the writer's end.
                let _ = &finished;
                // Only a forced write that went through ends a failure (a reopen, or a write of
                // nothing new, proves nothing: the bank retries with a forced write).
                let (result, proves) = match m {
                    SinkMessage::States {
                        t_s,
                        states,
                        len,
                        force,
                    } => {
                        if force {
                            sink.force_next();
                        }
                        (sink.apply(t_s, &states[..len]), force)
                    }
                    SinkMessage::Reopen => (sink.reopen(), false),
                };
                let mut st = theirs.state.lock().unwrap_or_else(|p| p.into_inner());
                match result {
                    Err(e) => {
                        let text = sflm_control::outputs::error_chain(&*e);
                        if st.failing.is_none() {
                            st.new_error = Some(text.clone());
                        }
                        st.failing = Some(text);
                    }
                    Ok(()) if proves => st.failing = None,
                    Ok(()) => {}
                }
            },
        )?;
        Ok((
            Self {
                name,
                queue,
                shared,
                last: None,
                force: false,
                dropped,
            },
            done,
        ))
    }

    /// The error the writer met since the last call, if any, or while it is failing its last.
    fn error(&self) -> Option<String> {
        let mut st = self.shared.state.lock().unwrap_or_else(|p| p.into_inner());
        st.new_error.take().or_else(|| st.failing.clone())
    }

    fn count_drop(&self, sent: bool) {
        if !sent {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl NozzleSink for QueuedSink {
    fn name(&self) -> &str {
        &self.name
    }

    fn role(&self) -> OutputRole {
        OutputRole::Log
    }

    fn apply(&mut self, t_s: f64, states: &[f32]) -> Result<(), SourceError> {
        let failing = self.error();
        let len = states.len().min(MAX_STATES);
        let mut copy = [0.0; MAX_STATES];
        copy[..len].copy_from_slice(&states[..len]);
        if !self.force && self.last.is_some_and(|(l, n)| n == len && l[..n] == copy[..n]) {
            return failing.map_or(Ok(()), |e| Err(e.into()));
        }
        let force = std::mem::take(&mut self.force);
        let sent = self.queue.send(SinkMessage::States {
            t_s,
            states: copy,
            len,
            force,
        });
        self.count_drop(sent);
        // A dropped change is queued again at the next call.
        self.last = sent.then_some((copy, len));
        // Failing until the writer says a write went through.
        failing.map_or(Ok(()), |e| Err(e.into()))
    }

    fn force_next(&mut self) {
        self.force = true;
    }

    fn reopen(&mut self) -> Result<(), SourceError> {
        let sent = self.queue.send(SinkMessage::Reopen);
        self.count_drop(sent);
        self.last = None;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Barrier};

    #[test]
    fn a_stalled_writer_costs_dropped_items_never_a_blocked_sender() {
        let gate = Arc::new(Barrier::new(2));
        let held = gate.clone();
        let mut q = Queue::spawn("test-writer", 4, Vec::new(), move |got: &mut Vec<u32>, k| {
            if k == 0 {
                held.wait(); // the disk stalls on the first item
            }
            got.push(k);
        })
        .unwrap();
        assert!(q.send(0));
        // The writer takes it and stalls.
        std::thread::sleep(Duration::from_millis(50));
        let start = std::time::Instant::now();
        let sent: Vec<bool> = std::iter::once(true).chain((1..100).map(|k| q.send(k))).collect();
        assert!(start.elapsed() < Duration::from_millis(50), "{:?}", start.elapsed());
        // The one being written, and four queued.
        assert_eq!(sent.iter().filter(|&&s| s).count(), 5, "{sent:?}");
        assert_eq!(q.dropped(), 95);
        assert!(q.finish(Duration::from_millis(50)).is_none(), "still stalled");
        gate.wait();
    }

    /// A log output that fails while `broken` is set, and records what it wrote.
    struct Flaky {
        broken: Arc<std::sync::atomic::AtomicBool>,
        wrote: Arc<Mutex<Vec<f32>>>,
    }

    impl NozzleSink for Flaky {
        fn name(&self) -> &str {
            "csv:flaky"
        }
        fn role(&self) -> OutputRole {
            OutputRole::Log
        }
        fn apply(&mut self, _t_s: f64, states: &[f32]) -> Result<(), SourceError> {
            if self.broken.load(Ordering::SeqCst) {
                return Err("broken pipe".into());
            }
            self.wrote.lock().unwrap().push(states[0]);
            Ok(())
        }
    }

    #[test]
    fn a_queued_log_output_is_failing_until_a_forced_write_goes_through() {
        let broken = Arc::new(std::sync::atomic::AtomicBool::new(true));
        let wrote = Arc::new(Mutex::new(Vec::new()));
        let flaky = Flaky {
            broken: broken.clone(),
            wrote: wrote.clone(),
        };
        let (mut q, done) = QueuedSink::new(Box::new(flaky), Arc::new(AtomicU64::new(0))).unwrap();
        let settle = || std::thread::sleep(Duration::from_millis(50));
        assert!(q.apply(0.0, &[1.0]).is_ok(), "queued: the failure is not known yet");
        settle();
        assert!(q.apply(0.1, &[1.0]).is_err(), "the writer's failure comes back");
        // A retry as the bank makes it: reopened and forced, still broken.
        q.reopen().unwrap();
        q.force_next();
        assert!(q.apply(0.2, &[1.0]).is_err());
        settle();
        q.force_next();
        assert!(q.apply(0.3, &[1.0]).is_err(), "a reopen that worked is no recovery");
        settle();
        broken.store(false, Ordering::SeqCst);
        q.force_next();
        let _ = q.apply(0.4, &[0.0]);
        settle();
        q.force_next();
        assert!(q.apply(0.5, &[0.0]).is_ok(), "a forced write went through");
        drop(q);
        assert!(done.recv_timeout(Duration::from_secs(5)).is_err(), "the writer ended");
        assert_eq!(wrote.lock().unwrap().as_slice(), &[0.0, 0.0]);
    }

    #[test]
    fn the_items_come_out_in_order_and_the_state_comes_back() {
        let mut q = Queue::spawn("test-writer", 16, Vec::new(), |got: &mut Vec<u32>, k| got.push(k)).unwrap();
        for k in 0..10 {
            assert!(q.send(k));
        }
        assert_eq!(q.finish(Duration::from_secs(5)), Some((0..10).collect()));
    }
}
