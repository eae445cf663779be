//! Coverage-guided fuzzing of every sflm parser that reads from outside, with AFL++ through
//! `cargo afl` on the stable compiler (`scripts/fuzz` runs it; `docs/TRACTOR.md`, "Fuzzing: what ran", says what ran).
//!
//! One binary per target in `src/bin/`, each a `afl::fuzz!` loop around one harness here. The
//! harnesses live in [`io`] and [`app`], files that the crates' own `tests/fuzz_corpus.rs`
//! compile too, so the ordinary test suite replays `fuzz/corpus/` and `fuzz/regressions/`
//! through exactly the calls the fuzzer made.

#![deny(missing_docs)]

pub mod app;
pub mod io;

/// A harness: the fuzzer's bytes in, a panic when the product breaks a promise.
pub type Harness = fn(&[u8]);

/// The targets, in the order `scripts/fuzz` runs them: name and harness.
pub const TARGETS: [(&str, Harness); 7] = [
    ("valves", io::valves),
    ("nmea", io::nmea),
    ("gpsd", io::gpsd),
    ("uris", app::uris),
    ("y4m", io::y4m),
    ("sprayer", app::sprayer),
    ("image", io::image),
];
