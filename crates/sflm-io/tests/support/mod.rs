//! What the frame-source test binaries (`io.rs`, `y4m_resync.rs`) share: a source's calls as
//! comparable [`Event`]s, draining a source to its end, and a small deterministic generator.
//!
//! Each binary uses a part of it, so what one of them leaves unused is allowed here.
#![allow(dead_code)]

use sflm_control::{BadFrame, FrameRef, FrameSource, SourceError};

/// What a source delivered on one call.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A frame, its pixels cut to `3 × width × height` bytes.
    Frame {
        /// Its index.
        index: u64,
        /// Its time, seconds.
        t_s: f64,
        /// Width and height, pixels.
        size: (usize, usize),
        /// Its RGB pixels.
        rgb: Vec<u8>,
    },
    /// A frame the source skipped.
    Bad(BadFrame),
    /// An error that ends the stream, as text.
    Fatal(String),
}

/// One call's result as an [`Event`]; `None` at the end.
pub fn event(r: Result<Option<FrameRef<'_>>, SourceError>) -> Option<Event> {
    match r {
        Ok(Some(f)) => Some(Event::Frame {
            index: f.index,
            t_s: f.t_s,
            size: (f.width_px, f.height_px),
            rgb: f.rgb[..3 * f.width_px * f.height_px].to_vec(),
        }),
        Ok(None) => None,
        Err(e) => Some(match e.downcast::<BadFrame>() {
            Ok(b) => Event::Bad(*b),
            Err(e) => Event::Fatal(e.to_string()),
        }),
    }
}

/// Every event up to the end or a fatal error (at most `max`), then checks that the source
/// stays at its end.
pub fn drain(source: &mut impl FrameSource, max: usize) -> Vec<Event> {
    let mut events = Vec::new();
    for _ in 0..max {
        match event(source.next_frame()) {
            None => {
                assert_eq!(event(source.next_frame()), None, "a source at its end stays there");
                return events;
            }
            Some(e @ Event::Fatal(_)) => {
                events.push(e);
                return events;
            }
            Some(e) => events.push(e),
        }
    }
    panic!("no end after {max} calls: {events:?}");
}

/// A small deterministic generator, so that the tests that are not proptests are reproducible.
pub struct Lcg(pub u64);

impl Lcg {
    /// The next 31 bits.
    pub fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }

    /// The next byte: the state's top 8 bits.
    pub fn byte(&mut self) -> u8 {
        (self.next() >> 23) as u8
    }

    /// The next `n` bytes.
    pub fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.byte()).collect()
    }
}
