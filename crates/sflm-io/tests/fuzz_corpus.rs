//! The fuzz corpus and every input the fuzzer ever crashed or hung on (`fuzz/corpus/TARGET/`,
//! `fuzz/regressions/TARGET/`), replayed through the very harnesses AFL++ runs
//! (`fuzz/src/io.rs`), with their properties: no panic, a valve frame that decodes re-encodes to
//! its bytes, a stream decodes the same in one piece or two, and so on. `scripts/fuzz` refreshes
//! the corpus; a missing corpus fails here rather than replaying nothing.

#[path = "../../../fuzz/src/io.rs"]
mod io;
#[path = "../../../fuzz/replay/mod.rs"]
mod replay;

use replay::replay;

#[test]
fn nmea_sentences_and_streams_replay() {
    replay("nmea", io::nmea);
}

#[test]
fn gpsd_reports_replay() {
    replay("gpsd", io::gpsd);
}

#[test]
fn y4m_streams_replay() {
    replay("y4m", io::y4m);
}

#[test]
fn valve_frames_and_streams_replay() {
    replay("valves", io::valves);
}

#[test]
fn images_of_image_directories_replay() {
    replay("image", io::image);
}

#[test]
fn io_uris_replay() {
    // The sflm-cli replay adds the speed sources; these are the parsers of this crate alone.
    replay("uris", |b| {
        if let Ok(text) = std::str::from_utf8(b) {
            io::uris(text);
        }
    });
}
