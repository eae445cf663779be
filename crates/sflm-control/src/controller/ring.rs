//! The ring of the last frames, in luma, and the pairs the loop matches in it.
//!
//! Each frame is converted (Rec. 601, [`sflm_core::rgb_to_luma`]) into the next slot, only over
//! the columns a match reads; it is checked there (frozen, black, blown out) and pushed only if
//! it is usable, so that the next frame pairs with the frames before an unusable one. A pair is
//! frame A and the older frame B a gap before it; with [`SflmProfile::both_sides`] A is the frame
//! a gap before the newest, decided against B and the newest.
//!
//! [`SflmProfile::both_sides`]: sflm_core::SflmProfile::both_sides

use sflm_core::{Direction, LumaView, rgb_to_luma};

use crate::source::FrameRef;

/// A band pixel at or below this luma is dark: a covered lens or no light.
const EXPOSURE_DARK: u8 = 12;
/// A band pixel at or above this luma is saturated: the sun in the lens, a runaway exposure.
const EXPOSURE_BRIGHT: u8 = 243;

/// One frame of the ring.
#[derive(Debug, Clone, Default)]
pub(super) struct Slot {
    pub(super) luma: Vec<u8>,
    /// Frame number and time.
    pub(super) index: u64,
    pub(super) t_s: f64,
    /// The frame's colours, kept only when a frame is decided after newer ones arrived
    /// ([`SflmProfile::both_sides`](sflm_core::SflmProfile::both_sides)).
    pub(super) rgb: Vec<u8>,
    pub(super) odometer_m: f64,
}

/// Ring slots of one pair, and the odometer between its frames.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pair {
    /// The gap `n`, frames.
    pub(super) gap_frames: usize,
    /// Frame A: the newest, or with `both_sides` the frame a gap before it.
    pub(super) a: usize,
    /// Frame B, a gap before A.
    pub(super) b: usize,
    /// The newest frame.
    pub(super) newest: usize,
    /// Odometer at frame A, metres: the wall position decided.
    pub(super) position_m: f64,
    /// Distance travelled from B to A, metres.
    pub(super) baseline_m: f64,
    /// Distance travelled from A to the newest frame, metres (0 without `both_sides`).
    pub(super) newer_m: f64,
}

/// The last frames in luma (and, with `both_sides`, in colour).
#[derive(Debug)]
pub(super) struct Ring {
    slots: Vec<Slot>,
    /// Frames pushed so far.
    pushed: usize,
    width_px: usize,
    /// Columns `c0..c1` converted to luma.
    cols: (usize, usize),
}

/// The columns a match reads: the band `x0..x1`, and the room beside it on the side the older
/// frame is searched (on both sides with `both_sides`, where the newer frame is read on the
/// other), widened by the per-pixel decision's half box `pad_px`.
///
/// The older frame is read at x − d (leftward) or x + d (rightward), d <= `room_px`, where
/// `direction` is the image motion from frame A to the older frame.
pub(super) fn luma_columns(
    band: (usize, usize),
    room_px: usize,
    pad_px: usize,
    width_px: usize,
    direction: Direction,
    both_sides: bool,
) -> (usize, usize) {
    let (x0, x1) = band;
    if both_sides {
        (
            x0.saturating_sub(room_px + pad_px),
            (x1 + room_px + pad_px).min(width_px),
        )
    } else {
        match direction {
            Direction::Leftward => (x0 - room_px.min(x0), (x1 + pad_px).min(width_px)),
            Direction::Rightward => (x0.saturating_sub(pad_px), (x1 + room_px + pad_px).min(width_px)),
        }
    }
}

impl Ring {
    /// `slots` frames of `width_px × height_px`, with their colours when `keep_rgb`, converting
    /// columns `cols` only.
    pub(super) fn new(slots: usize, width_px: usize, height_px: usize, keep_rgb: bool, cols: (usize, usize)) -> Self {
        let (w, h) = (width_px, height_px);
        let slots = (0..slots)
            .map(|_| Slot {
                luma: vec![0; w * h],
                rgb: if keep_rgb { vec![0; 3 * w * h] } else { Vec::new() },
                index: 0,
                t_s: 0.0,
                odometer_m: 0.0,
            })
            .collect();
        Self {
            slots,
            pushed: 0,
            width_px,
            cols,
        }
    }

    /// Slot `i`.
    pub(super) fn slot(&self, i: usize) -> &Slot {
        &self.slots[i]
    }

    /// Slot `i`'s luma as an image.
    pub(super) fn view(&self, i: usize, height_px: usize) -> Result<LumaView<'_>, sflm_core::Error> {
        LumaView::new(&self.slots[i].luma, self.width_px, height_px)
    }

    /// The newest frame pushed, if any.
    pub(super) fn newest(&self) -> Option<&Slot> {
        self.back(0)
    }

    /// The frame `back` frames before the newest, if it was filled.
    fn back(&self, back: usize) -> Option<&Slot> {
        (back < self.pushed && back < self.slots.len()).then(|| {
            let cap = self.slots.len();
            &self.slots[(self.pushed - 1 - back) % cap]
        })
    }

    /// Converts packed RGB (at least `3 · width · height` bytes) to luma into the next slot,
    /// over the columns a match reads (the others stay 0 and are never read); returns the slot.
    /// The frame is not pushed yet.
    pub(super) fn convert(&mut self, rgb: &[u8]) -> usize {
        let w = self.width_px;
        let head = self.pushed % self.slots.len();
        let (c0, c1) = self.cols;
        for (row, rgb) in self.slots[head].luma.chunks_exact_mut(w).zip(rgb.chunks_exact(3 * w)) {
            rgb_to_luma(&rgb[3 * c0..3 * c1], &mut row[c0..c1]);
        }
        head
    }

    /// Pushes the frame just converted into slot `head`, at `odometer_m`.
    pub(super) fn push(&mut self, head: usize, frame: &FrameRef<'_>, odometer_m: f64) {
        let slot = &mut self.slots[head];
        slot.odometer_m = odometer_m;
        slot.index = frame.index;
        slot.t_s = frame.t_s;
        if !slot.rgb.is_empty() {
            let n = slot.rgb.len();
            slot.rgb.copy_from_slice(&frame.rgb[..n]);
        }
        self.pushed += 1;
    }

    /// The pair of gap `gap_frames` ending at the newest frame, slot `newest` at `newest_m`, if
    /// the ring holds it: frame A the newest, or with `both_sides` a gap before it.
    pub(super) fn pair(&self, newest: usize, newest_m: f64, gap_frames: usize, both_sides: bool) -> Option<Pair> {
        if gap_frames * (1 + usize::from(both_sides)) >= self.pushed {
            return None;
        }
        let cap = self.slots.len();
        let a = if both_sides {
            (newest + cap - gap_frames) % cap
        } else {
            newest
        };
        let b = (a + cap - gap_frames) % cap;
        let position_m = self.slots[a].odometer_m;
        Some(Pair {
            gap_frames,
            a,
            b,
            newest,
            position_m,
            baseline_m: position_m - self.slots[b].odometer_m,
            newer_m: newest_m - position_m,
        })
    }

    /// Why the frame just converted into slot `head` cannot be used, if it cannot: a frozen
    /// camera (the band identical to the previous frame's while moving: no parallax to measure,
    /// every leaf would read as far), or a frame black or blown out over the band (a covered lens,
    /// the sun in the lens: no texture, shifts of noise).
    pub(super) fn unusable(&self, head: usize, moving: bool) -> Option<&'static str> {
        let w = self.width_px;
        let (c0, c1) = self.cols;
        let rows = || self.slots[head].luma.chunks_exact(w).map(|r| &r[c0..c1]);
        if moving && self.pushed > 0 {
            let cap = self.slots.len();
            let previous = &self.slots[(self.pushed - 1) % cap].luma;
            if rows()
                .zip(previous.chunks_exact(w).map(|r| &r[c0..c1]))
                .all(|(a, b)| a == b)
            {
                return Some("frozen: identical to the previous frame while moving (the camera repeats a frame)");
            }
        }
        // Every 4th row is enough to tell a frame with no picture from one with a dark corner.
        let (mut dark, mut bright, mut all) = (0usize, 0usize, 0usize);
        for row in rows().step_by(4) {
            all += row.len();
            // Counted in bytes, 255 pixels at a time: sixteen lanes to a vector, not two.
            for chunk in row.chunks(255) {
                let (d, b) = chunk.iter().fold((0u8, 0u8), |(d, b), &y| {
                    (d + (y <= EXPOSURE_DARK) as u8, b + (y >= EXPOSURE_BRIGHT) as u8)
                });
                (dark, bright) = (dark + d as usize, bright + b as usize);
            }
        }
        let limit = all - all / 50;
        if all > 0 && dark >= limit {
            Some("black: 98 % of the band at luma 12 or less (lens covered, no light)")
        } else if all > 0 && bright >= limit {
            Some("blown out: 98 % of the band at luma 243 or more (sun in the lens, exposure)")
        } else {
            None
        }
    }
}
