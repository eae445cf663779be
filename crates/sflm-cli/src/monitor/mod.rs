//! The live monitor of `sflm run --monitor ADDR:PORT`: one page for a phone or tablet in the
//! cab — the camera's picture with its overlay, the nozzles, speed and odometer, the saving so
//! far, the fail-safe, the last events — whose controls send the loop's commands (master off /
//! auto / all-on, a nozzle forced on / off / auto, the threshold, the canopy band, a mark), a
//! JSON status (`GET /api/status`) and a Server-Sent Events stream (`GET /api/events`) for
//! other programs. The page, its script and its style are embedded in the binary: nothing comes
//! from the internet (docs/MONITOR.md).
//!
//! **It never slows the nozzles.** The loop's side ([`Web`], a [`Monitor`]) only copies: at
//! each step a few numbers (the saving so far); at most every [`STATUS_MIN`] a small status;
//! at most [`PICTURE_FPS`] times a second — only while a viewer has asked for a picture or read
//! the event stream in the last few seconds, and only when the drawer has finished the last
//! one — the decided frame with its shift and canopy maps (one copy of the frame's bytes, into a
//! buffer the drawer handed back, so no fresh memory is mapped on the loop's thread: the overlay
//! is drawn at the frame's size, where the maps' cells are, and scaled down after).
//! Everything goes into one bounded channel whose full sends are dropped and counted (shown on
//! the page). Drawing the overlay ([`sflm_app::overlay::overlay_image`]), encoding the JPEG and
//! the JSON happen on the drawer's thread (`sflm-monitor`, 10 nicer than the process: the loop
//! and the frame reader win the CPU), the HTTP on the server's (`sflm-http`); the loop never waits for
//! either. Commands go the other way through the controller's bounded command queue
//! ([`sflm_control::command_queue`]), which the loop drains at every valve tick: the server's
//! thread keeps the normal priority, so that a press reaches the valves within 100 ms on a
//! busy machine too.
//!
//! **The HTTP stack: axum on a current-thread tokio runtime, on one dedicated thread.** The
//! page must survive a cab's worst clients — a phone that sleeps with its stream open, a
//! hundred tabs, a program that opens connections and never reads — without costing the loop a
//! core or a thread per client. An async server holds an idle connection as a few hundred
//! bytes of task state, so a thousand of them cost nothing, and a stream nobody reads only
//! stalls its own task: each client reads the latest status from a `watch` channel, which keeps
//! one value, so a slow client skips statuses instead of queueing them. One thread (no
//! work-stealing pool) keeps the monitor to one core at most, beside the loop. The synchronous
//! servers (tiny_http) take a thread per connection, which is what a thousand idle clients must
//! not cost; hyper alone would mean writing the routing axum gives.
//!
//! **Nobody else opens the valves.** A random token (128 bits from the operating system) is
//! made at every start and printed with the page's address and a QR code for the phone. The
//! page, the status and the stream are open to anyone who can reach the address (view only);
//! a command needs `POST /api/command`, the token (header `X-Sflm-Token`, `Authorization:
//! Bearer …` or `?token=`), and an `Origin` (or `Referer`) that names this monitor's own host,
//! or none (a program): a page from elsewhere cannot make the browser send one (no CSRF). A
//! command of more than [`http::MAX_BODY`] bytes gets 413, a malformed one 400, a missing token
//! 401, a wrong token or a foreign origin 403; none of them reaches the queue. Binding outside
//! loopback happens only on an address the user gives, with a warning.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use sflm_app::run::{Monitor, RunDescription, RunEnd};
use sflm_control::{CommandQueue, Step, StepKind};

mod draw;
mod http;

pub use draw::Status;

/// Updates the loop may be ahead of the drawer by before they are dropped.
const UPDATES: usize = 256;
/// Pictures per second at most.
pub const PICTURE_FPS: f64 = 5.0;
/// The status is sent at most this often…
pub const STATUS_MIN: Duration = Duration::from_millis(50);
/// …and at least this often while steps come.
const STATUS_MAX: Duration = Duration::from_millis(250);
/// Commands the page may be ahead of the loop by (the loop drains them at every valve tick).
const COMMANDS: usize = 64;

/// What the loop hands to the drawer.
pub(crate) enum Update {
    /// The run's description.
    Start(Box<RunDescription>),
    /// The status at a step.
    Status(Box<Status>),
    /// A frame to draw.
    Picture(Box<draw::Picture>),
    /// A line for the events list (a command applied or refused, a warning, a note).
    Event(String),
    /// The valves were sent all-closed at the end (`true`: every output took it).
    Closed(bool),
    /// The report is written.
    Finished,
}

/// What the loop's side shares with the drawer and the server.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    /// Updates dropped because the channel was full.
    pub dropped: AtomicU64,
    /// Pictures not taken because the drawer was still busy with the last one.
    pub pictures_skipped: AtomicU64,
    /// The drawer wants the next picture.
    pub picture_wanted: AtomicBool,
    /// The run's nozzles (0 before it started).
    pub nozzles: AtomicUsize,
    /// When a viewer last asked for a picture or read the event stream, milliseconds after
    /// [`Shared::epoch`] (0: never): with nobody watching, no picture is copied or drawn.
    pub watched_ms: AtomicU64,
    /// The origin of [`Shared::watched_ms`].
    pub epoch: Option<Instant>,
}

impl Shared {
    /// Milliseconds since the epoch, from 1.
    pub fn now_ms(&self) -> u64 {
        self.epoch.map_or(1, |e| e.elapsed().as_millis() as u64 + 1)
    }

    /// A viewer is here.
    pub fn watched(&self) {
        self.watched_ms.store(self.now_ms(), Ordering::Relaxed);
    }

    /// A viewer was here within [`WATCHED`].
    fn is_watched(&self) -> bool {
        let at = self.watched_ms.load(Ordering::Relaxed);
        at > 0 && self.now_ms().saturating_sub(at) <= WATCHED.as_millis() as u64
    }
}

/// How long a picture is still drawn after the last viewer asked for one or read the stream.
const WATCHED: Duration = Duration::from_secs(5);

/// How much nicer than the process the drawer's thread is: the loop and the frame reader win
/// the CPU.
const NICER: libc::c_int = 10;

/// Lowers the calling thread's priority by [`NICER`] (Linux: a thread's own nice value), to 19
/// at most; a refusal leaves it as it was.
pub(crate) fn yield_to_the_loop() {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid, getpriority and setpriority take no pointers; they read and change only
    // this thread's nice value.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        let now = libc::getpriority(libc::PRIO_PROCESS, tid);
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid, (now + NICER).min(19));
    }
}

/// A monitor being served: its address, its token, and the loop's side ([`Web`]).
pub struct Served {
    /// Where it listens (the port the system chose for port 0).
    pub addr: SocketAddr,
    /// The token that lets a request change a valve or a setting.
    pub token: String,
    /// The loop's side.
    pub web: Web,
}

impl Served {
    /// The page's address with the token, for the operator's phone.
    pub fn url(&self) -> String {
        format!("http://{}/?token={}", self.addr, self.token)
    }
}

/// Binds `addr`, makes the token and starts the drawer and the server threads.
pub fn serve(addr: SocketAddr) -> anyhow::Result<Served> {
    let token = http::new_token()?;
    raise_open_files();
    let listener = std::net::TcpListener::bind(addr).with_context(|| format!("--monitor {addr}: cannot listen"))?;
    listener
        .set_nonblocking(true)
        .with_context(|| format!("--monitor {addr}"))?;
    let local = listener.local_addr().with_context(|| format!("--monitor {addr}"))?;
    let (commands, queue) = sflm_control::command_queue(COMMANDS)?;
    let shared = Arc::new(Shared {
        epoch: Some(Instant::now()),
        ..Shared::default()
    });
    shared.picture_wanted.store(true, Ordering::Relaxed);
    let (tx, rx) = std::sync::mpsc::sync_channel(UPDATES);
    // The frame buffers come back from the drawer: the loop copies into memory already mapped.
    let (spare_tx, spares) = std::sync::mpsc::sync_channel(2);
    let published = draw::Published::new();
    draw::spawn(rx, shared.clone(), published.clone(), spare_tx)?;
    http::spawn(
        listener,
        http::App::new(token.clone(), commands, published, shared.clone()),
    )?;
    Ok(Served {
        addr: local,
        token,
        web: Web::new(tx, shared, queue, spares),
    })
}

/// Open files the monitor asks room for: a thousand clients and the run's own files.
const OPEN_FILES: u64 = 8192;

/// Raises the soft limit of open files towards [`OPEN_FILES`] (within the hard limit): a
/// system's default 1024 would refuse connections (the server waits and retries) long before a
/// thousand idle clients cost anything else. A refusal leaves it as it was.
fn raise_open_files() {
    #[cfg(unix)]
    // SAFETY: getrlimit and setrlimit only read and write the struct on this stack.
    unsafe {
        let mut r = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut r) == 0 {
            let want = r.rlim_max.min(OPEN_FILES as libc::rlim_t);
            if want > r.rlim_cur {
                r.rlim_cur = want;
                let _ = libc::setrlimit(libc::RLIMIT_NOFILE, &r);
            }
        }
    }
}

/// The loop's side of the monitor ([module doc](self)): copies, never waits.
pub struct Web {
    tx: SyncSender<Update>,
    /// Frame buffers the drawer is done with.
    spares: std::sync::mpsc::Receiver<Vec<u8>>,
    shared: Arc<Shared>,
    queue: Option<CommandQueue>,
    last_status: Option<Instant>,
    last_picture: Option<Instant>,
    last_sent: Vec<f32>,
    last_odometer_m: Option<f64>,
    /// Nozzle-metres sprayed (duty × distance, summed over the nozzles).
    sprayed_m: f64,
    /// Metres travelled with the valves running.
    travelled_m: f64,
    nozzles: usize,
}

impl Web {
    fn new(
        tx: SyncSender<Update>,
        shared: Arc<Shared>,
        queue: CommandQueue,
        spares: std::sync::mpsc::Receiver<Vec<u8>>,
    ) -> Self {
        Self {
            tx,
            spares,
            shared,
            queue: Some(queue),
            last_status: None,
            last_picture: None,
            last_sent: Vec::new(),
            last_odometer_m: None,
            sprayed_m: 0.0,
            travelled_m: 0.0,
            nozzles: 0,
        }
    }

    fn send(&self, update: Update) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(update) {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// The picture of this step, if one is due and the drawer is free.
    fn picture(&mut self, step: &Step<'_>, sent: &[f32]) {
        let Some(frame) = step.frame else { return };
        if !self.shared.is_watched() {
            return;
        }
        let period = Duration::from_secs_f64(1.0 / PICTURE_FPS);
        if self.last_picture.is_some_and(|t| t.elapsed() < period) {
            return;
        }
        if !self.shared.picture_wanted.swap(false, Ordering::AcqRel) {
            self.shared.pictures_skipped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.last_picture = Some(Instant::now());
        // The canopy belongs to the frame it was decided on (pictures.rs).
        let decided = step.decided_frame.filter(|_| step.gap_frames.is_some());
        let rgb = decided.map_or(frame.rgb, |d| d.rgb);
        let len = 3 * frame.width_px * frame.height_px;
        let mut copy = self.spares.try_recv().unwrap_or_default();
        copy.clear();
        copy.extend_from_slice(&rgb[..len.min(rgb.len())]);
        let picture = draw::Picture {
            rgb: copy,
            width_px: frame.width_px,
            height_px: frame.height_px,
            maps: step.baseline_m.map(|b| (step.shifts.clone(), step.canopy.clone(), b)),
            states: sent.to_vec(),
            fractions: step.leaf_fractions.to_vec(),
            caption: sflm_app::overlay::caption(step),
        };
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
            self.tx.try_send(Update::Picture(Box::new(picture)))
        {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            self.shared.picture_wanted.store(true, Ordering::Release);
        }
    }
}

impl Monitor for Web {
    fn start(&mut self, run: &RunDescription) {
        self.nozzles = run.nozzles;
        self.shared.nozzles.store(run.nozzles, Ordering::Relaxed);
        self.send(Update::Start(Box::new(run.clone())));
    }

    fn commands(&mut self) -> Option<CommandQueue> {
        self.queue.take()
    }

    fn step(&mut self, step: &Step<'_>, sent: &[f32]) {
        // The saving so far: what the valves were sent, over the distance.
        if let Some(last) = self.last_odometer_m {
            let d = step.odometer_m - last;
            if d > 0.0 && d.is_finite() {
                self.travelled_m += d;
                self.sprayed_m += d * sent.iter().map(|&s| f64::from(s.clamp(0.0, 1.0))).sum::<f64>();
            }
        }
        self.last_odometer_m = Some(step.odometer_m);
        for c in step.commands {
            self.send(Update::Event(c.clone()));
        }
        let changed = sent != self.last_sent.as_slice() || step.overrides.changed || step.fail_safe_changed;
        let due = match self.last_status {
            None => true,
            Some(t) => {
                let since = t.elapsed();
                since >= STATUS_MAX || (changed && since >= STATUS_MIN)
            }
        };
        if due {
            self.last_status = Some(Instant::now());
            self.last_sent.clear();
            self.last_sent.extend_from_slice(sent);
            let status = Status::of(step, sent, self.sprayed_m, self.travelled_m, self.nozzles);
            self.send(Update::Status(Box::new(status)));
        }
        if step.kind == StepKind::Frame {
            self.picture(step, sent);
        }
    }

    fn warning(&mut self, text: &str) {
        self.send(Update::Event(format!("warning: {text}")));
    }

    fn note(&mut self, text: &str) {
        self.send(Update::Event(format!("note: {text}")));
    }

    fn closed(&mut self, all_took_it: bool) {
        self.send(Update::Closed(all_took_it));
    }

    fn finished(&mut self, _end: &RunEnd<'_>) {
        self.send(Update::Finished);
    }
}

/// Two monitors as one: every call to both; the first one's commands (else the second's).
pub struct Tee<'a> {
    /// The first.
    pub a: &'a mut dyn Monitor,
    /// The second.
    pub b: &'a mut dyn Monitor,
}

impl Monitor for Tee<'_> {
    fn start(&mut self, run: &RunDescription) {
        self.a.start(run);
        self.b.start(run);
    }
    fn commands(&mut self) -> Option<CommandQueue> {
        self.a.commands().or_else(|| self.b.commands())
    }
    fn step(&mut self, step: &Step<'_>, sent: &[f32]) {
        self.a.step(step, sent);
        self.b.step(step, sent);
    }
    fn warning(&mut self, text: &str) {
        self.a.warning(text);
        self.b.warning(text);
    }
    fn note(&mut self, text: &str) {
        self.a.note(text);
        self.b.note(text);
    }
    fn closed(&mut self, all_took_it: bool) {
        self.a.closed(all_took_it);
        self.b.closed(all_took_it);
    }
    fn finished(&mut self, end: &RunEnd<'_>) {
        self.a.finished(end);
        self.b.finished(end);
    }
}

/// The lines the run prints at its start: the address with the token, the view-only address, a
/// warning for an address outside loopback, and (`qr`) the QR code of the address with the
/// token, for the phone's camera.
pub fn banner(served: &Served, qr: bool) -> Vec<String> {
    let mut lines = vec![
        format!("monitor: {} (with the token: it can drive the valves)", served.url()),
        format!("monitor: http://{}/ (view only)", served.addr),
    ];
    if !served.addr.ip().is_loopback() {
        lines.push(format!(
            "warning: the monitor listens on {}, outside this computer: anyone on that network can watch, and anyone with the token can drive the valves{}",
            served.addr,
            if served.addr.ip().is_unspecified() {
                " (open it with this computer's own address in place of the unspecified one)"
            } else {
                ""
            }
        ));
    }
    if qr && let Ok(code) = qrcode::QrCode::new(served.url().as_bytes()) {
        let text = code
            .render::<qrcode::render::unicode::Dense1x2>()
            .dark_color(qrcode::render::unicode::Dense1x2::Light)
            .light_color(qrcode::render::unicode::Dense1x2::Dark)
            .build();
        lines.extend(text.lines().map(str::to_owned));
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    fn served(addr: &str) -> Served {
        let (tx, _rx) = std::sync::mpsc::sync_channel(1);
        let (_spare, spares) = std::sync::mpsc::sync_channel(1);
        let (_commands, queue) = sflm_control::command_queue(1).unwrap();
        Served {
            addr: addr.parse().unwrap(),
            token: "0123456789abcdef0123456789abcdef".into(),
            web: Web::new(tx, Arc::new(Shared::default()), queue, spares),
        }
    }

    #[test]
    fn the_banner_gives_the_address_with_its_token_a_warning_off_loopback_and_a_qr_code() {
        let lines = banner(&served("127.0.0.1:8080"), false);
        assert_eq!(
            lines,
            [
                "monitor: http://127.0.0.1:8080/?token=0123456789abcdef0123456789abcdef (with the token: it can drive the valves)",
                "monitor: http://127.0.0.1:8080/ (view only)",
            ]
        );
        let lines = banner(&served("0.0.0.0:8080"), true);
        assert!(lines[2].starts_with("warning: the monitor listens on 0.0.0.0:8080, outside this computer"));
        // The QR code: a square of half-block characters, two modules a character high.
        let qr = &lines[3..];
        let width = qr[0].chars().count();
        assert!(qr.len() >= 12 && width >= 25, "{} lines of {width}", qr.len());
        assert!(qr.iter().all(|l| l.chars().count() == width));
        assert!(qr.iter().all(|l| l.chars().all(|c| " ▀▄█".contains(c))));
        assert!(qr.iter().any(|l| l.contains('█')) && qr.iter().any(|l| l.contains(' ')));
    }

    #[test]
    fn nothing_is_copied_for_the_picture_while_nobody_watches() {
        let shared = Shared {
            epoch: Some(Instant::now()),
            ..Shared::default()
        };
        assert!(!shared.is_watched());
        shared.watched();
        assert!(shared.is_watched());
        shared.watched_ms.store(1, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(5));
        let long_ago = Shared {
            epoch: Some(Instant::now() - WATCHED - Duration::from_secs(1)),
            watched_ms: AtomicU64::new(1),
            ..Shared::default()
        };
        assert!(!long_ago.is_watched());
    }
}
