//! The monitor's drawer (thread `sflm-monitor`): takes the loop's updates, keeps the run's
//! state (its description, the last status, the last events, the threshold in force), draws
//! the overlay of each picture and encodes it as JPEG, and publishes the status JSON and the
//! latest JPEG in `watch` channels, which hold one value each: the server's clients read the
//! latest, whatever they missed.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;

use serde::Serialize;
use sflm_app::overlay::{Depth, OverlayInput, overlay_image};
use sflm_app::run::RunDescription;
use sflm_control::{Step, StepKind};
use sflm_core::{CanopyMap, ShiftMap};
use tokio::sync::watch;

use super::{Shared, Update};

/// Events kept for the page.
const EVENTS: usize = 40;
/// Widest picture served, pixels (wider frames are scaled down after drawing).
const MAX_WIDTH_PX: u32 = 640;
/// JPEG quality of the picture.
const JPEG_QUALITY: u8 = 75;

/// The status of a step, as the page and `GET /api/status` show it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Status {
    /// `frame`, `tick`, `skipped`, `no speed`, `stalled`.
    pub kind: &'static str,
    /// The last frame.
    pub frame: u64,
    /// Stream time, seconds.
    pub t_s: f64,
    /// Odometer, metres.
    pub odometer_m: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// What the valve outputs were sent, index 0 for nozzle 1: 0 closed, 1 open.
    pub sent: Vec<f32>,
    /// Each zone's leaf percentage at the last matched frame.
    pub leaf_pct: Vec<f64>,
    /// The master switch: `auto`, `off`, `all-on`.
    pub master: &'static str,
    /// Each nozzle's forcing: `auto`, `force-on`, `force-off`.
    pub forced: Vec<&'static str>,
    /// An opening override is held back by the minimum-speed rule or a fail-safe.
    pub held_back: bool,
    /// The fail-safe in force (`closed`, `open`, `hold`), if engaged.
    pub fail_safe: Option<&'static str>,
    /// The canopy band in force, metres from the camera.
    pub canopy_band_m: [f64; 2],
    /// Product saved so far against spraying every nozzle all the way, fraction (`None` before
    /// the sprayer moved).
    pub saving: Option<f64>,
}

impl Status {
    /// The status at `step`, with the saving of `sprayed_m` nozzle-metres over `travelled_m`.
    pub fn of(step: &Step<'_>, sent: &[f32], sprayed_m: f64, travelled_m: f64, nozzles: usize) -> Self {
        let full = travelled_m * nozzles.max(1) as f64;
        Self {
            kind: match step.kind {
                StepKind::Frame => "frame",
                StepKind::Tick => "tick",
                StepKind::Skipped => "skipped",
                StepKind::NoSpeed => "no speed",
                StepKind::Stalled => "stalled",
            },
            frame: step.index,
            t_s: step.t_s,
            odometer_m: step.odometer_m,
            speed_mps: step.speed_mps,
            sent: sent.to_vec(),
            leaf_pct: step
                .leaf_fractions
                .iter()
                .map(|f| (1000.0 * f).round() / 10.0)
                .collect(),
            master: step.overrides.master.as_str(),
            forced: step.overrides.nozzles.iter().map(|m| m.as_str()).collect(),
            held_back: step.overrides.held_back,
            fail_safe: step.fail_safe.map(|f| match f {
                sflm_control::FailSafe::Closed => "closed",
                sflm_control::FailSafe::Open => "open",
                sflm_control::FailSafe::Hold => "hold",
            }),
            canopy_band_m: [step.canopy_band.near_m, step.canopy_band.far_m],
            saving: (full > 0.0).then(|| 1.0 - sprayed_m / full),
        }
    }
}

/// A frame to draw: the decided frame's pixels, its maps, the states and fractions.
#[derive(Debug)]
pub struct Picture {
    /// Packed RGB.
    pub rgb: Vec<u8>,
    /// Width, pixels.
    pub width_px: usize,
    /// Height, pixels.
    pub height_px: usize,
    /// The shift map, its canopy map and the pair's baseline (metres), when it was matched.
    pub maps: Option<(ShiftMap, CanopyMap, f64)>,
    /// What the valves were sent.
    pub states: Vec<f32>,
    /// Each zone's leaf fraction.
    pub fractions: Vec<f64>,
    /// The overlay's caption.
    pub caption: String,
}

/// The latest JPEG and its number (from 1).
#[derive(Debug, Clone, Default)]
pub struct Jpeg {
    /// Pictures drawn so far.
    pub seq: u64,
    /// The JPEG (shared by every answer that sends it).
    pub bytes: axum::body::Bytes,
}

/// What the drawer publishes for the server.
#[derive(Debug, Clone)]
pub struct Published {
    /// The status JSON.
    pub status: watch::Sender<Arc<String>>,
    /// The latest picture.
    pub picture: watch::Sender<Jpeg>,
}

impl Published {
    /// Nothing yet.
    pub fn new() -> Self {
        Self {
            status: watch::Sender::new(Arc::new(String::from("{\"state\":\"starting\"}"))),
            picture: watch::Sender::new(Jpeg::default()),
        }
    }
}

/// The run's description, as the status shows it.
#[derive(Debug, Clone, Serialize, Default)]
struct Run {
    input: String,
    speed_source: String,
    nozzles: usize,
    outputs: Vec<String>,
    live: bool,
    tick_s: f64,
}

/// An event and its number (from 1).
#[derive(Debug, Clone, Serialize)]
struct Event {
    seq: u64,
    text: String,
}

/// The whole status JSON.
#[derive(Debug, Serialize)]
struct Whole<'a> {
    /// `starting`, `running`, `closed` (the valves were sent all-closed), `finished`.
    state: &'a str,
    run: &'a Run,
    status: Option<&'a Status>,
    threshold_pct: f64,
    picture: u64,
    events: &'a VecDeque<Event>,
    dropped_updates: u64,
    pictures_skipped: u64,
}

/// The drawer's state.
struct Drawer {
    shared: Arc<Shared>,
    /// Where the frame buffers go back to the loop.
    spare: std::sync::mpsc::SyncSender<Vec<u8>>,
    published: Published,
    state: &'static str,
    run: Run,
    description: Option<RunDescription>,
    status: Option<Status>,
    threshold_pct: f64,
    events: VecDeque<Event>,
    event_seq: u64,
    picture_seq: u64,
}

impl Drawer {
    fn take(&mut self, update: Update) {
        match update {
            Update::Start(d) => {
                self.run = Run {
                    input: d.input.clone(),
                    speed_source: d.speed.clone(),
                    nozzles: d.nozzles,
                    outputs: d.outputs.clone(),
                    live: d.live,
                    tick_s: d.tick_s,
                };
                self.threshold_pct = d.threshold_pct;
                self.description = Some(*d);
                self.state = "running";
            }
            Update::Status(s) => self.status = Some(*s),
            Update::Event(text) => {
                if let Some(t) = threshold_set(&text) {
                    self.threshold_pct = t;
                }
                self.event(text);
            }
            Update::Picture(mut p) => {
                self.draw(&p);
                let _ = self.spare.try_send(std::mem::take(&mut p.rgb));
                self.shared.picture_wanted.store(true, Ordering::Release);
                return;
            }
            Update::Closed(all) => {
                self.state = "closed";
                self.event(match all {
                    true => "the run ended: every valve output was sent all-closed".into(),
                    false => "the run ended: a valve output did not take the all-closed state".into(),
                });
            }
            Update::Finished => self.state = "finished",
        }
        self.publish();
    }

    fn event(&mut self, text: String) {
        self.event_seq += 1;
        if self.events.len() == EVENTS {
            self.events.pop_front();
        }
        self.events.push_back(Event {
            seq: self.event_seq,
            text,
        });
    }

    fn publish(&self) {
        let whole = Whole {
            state: self.state,
            run: &self.run,
            status: self.status.as_ref(),
            threshold_pct: self.threshold_pct,
            picture: self.picture_seq,
            events: &self.events,
            dropped_updates: self.shared.dropped.load(Ordering::Relaxed),
            pictures_skipped: self.shared.pictures_skipped.load(Ordering::Relaxed),
        };
        if let Ok(json) = serde_json::to_string(&whole) {
            self.published.status.send_replace(Arc::new(json));
        }
    }

    /// Draws `p` and publishes its JPEG; a picture that cannot be drawn is an event.
    fn draw(&mut self, p: &Picture) {
        let Some(d) = &self.description else { return };
        match jpeg(p, d, self.threshold_pct) {
            Ok(bytes) => {
                self.picture_seq += 1;
                self.published.picture.send_replace(Jpeg {
                    seq: self.picture_seq,
                    bytes: axum::body::Bytes::from(bytes),
                });
                self.publish();
            }
            Err(e) => {
                self.event(format!("monitor: the picture could not be drawn: {e:#}"));
                self.publish();
            }
        }
    }
}

/// The overlay of `p` as JPEG, at most [`MAX_WIDTH_PX`] wide.
fn jpeg(p: &Picture, d: &RunDescription, threshold_pct: f64) -> anyhow::Result<Vec<u8>> {
    let depth = p.maps.as_ref().map(|(shifts, canopy, baseline_m)| Depth {
        shifts,
        canopy,
        focal_px: d.focal_px,
        baseline_m: *baseline_m,
        range_m: d.depth_range_m,
    });
    let n = d.zones.len();
    let (states, fractions) = (
        &p.states[..n.min(p.states.len())],
        &p.fractions[..n.min(p.fractions.len())],
    );
    let img = overlay_image(&OverlayInput {
        rgb: &p.rgb,
        width_px: p.width_px,
        height_px: p.height_px,
        depth,
        zones: &d.zones,
        states,
        fractions,
        threshold_pct: Some(threshold_pct),
        caption: &p.caption,
    })?;
    let img = if img.width() > MAX_WIDTH_PX {
        let h = (img.height() as u64 * MAX_WIDTH_PX as u64 / img.width() as u64).max(1) as u32;
        image::imageops::resize(&img, MAX_WIDTH_PX, h, image::imageops::FilterType::Triangle)
    } else {
        img
    };
    let mut out = Vec::with_capacity(64 * 1024);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, JPEG_QUALITY).encode_image(&img)?;
    Ok(out)
}

/// The threshold an applied command set, from its events-log line (`12.3 s, 4.5 m: threshold
/// 20 % (closes below 15 %) (was …)`); `None` for any other line or a refusal.
fn threshold_set(line: &str) -> Option<f64> {
    if line.starts_with("command refused") {
        return None;
    }
    let (_, command) = line.split_once(" m: ")?;
    let (value, _) = command.strip_prefix("threshold ")?.split_once(" %")?;
    value.trim().parse().ok().filter(|v: &f64| v.is_finite())
}

/// Starts the drawer on `rx`.
pub fn spawn(
    rx: Receiver<Update>,
    shared: Arc<Shared>,
    published: Published,
    spare: std::sync::mpsc::SyncSender<Vec<u8>>,
) -> anyhow::Result<()> {
    let mut drawer = Drawer {
        shared,
        spare,
        published,
        state: "starting",
        run: Run::default(),
        description: None,
        status: None,
        threshold_pct: f64::NAN,
        events: VecDeque::new(),
        event_seq: 0,
        picture_seq: 0,
    };
    std::thread::Builder::new().name("sflm-monitor".into()).spawn(move || {
        // A panic here ends the drawer alone: the loop's sends find it gone and drop.
        crate::signals::beside_the_loop();
        super::yield_to_the_loop();
        for update in rx {
            drawer.take(update);
        }
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_threshold_in_force_is_read_from_an_applied_command_only() {
        assert_eq!(
            threshold_set(
                "command 12.345 s, 24.69 m: threshold 20 % (closes below 15 %) (was 15 % (closes below 10 %))"
            ),
            Some(20.0)
        );
        assert_eq!(
            threshold_set("1.000 s, 2.00 m: threshold 7.5 % (hysteresis kept)"),
            Some(7.5)
        );
        assert_eq!(
            threshold_set("command refused: threshold refused: 120 (expected 0 ..= 100)"),
            None
        );
        assert_eq!(threshold_set("1.0 s, 2.0 m: mark \"threshold 30 %\""), None);
        assert_eq!(threshold_set("1.0 s, 2.0 m: mark \"a m: threshold 30 %\""), None);
        assert_eq!(threshold_set("1.0 s, 2.0 m: master off (was auto)"), None);
    }
}
