//! The fuzz corpus and every input the fuzzer ever crashed or hung on for the parsers of this
//! crate's library (`fuzz/corpus/TARGET/`, `fuzz/regressions/TARGET/`), replayed through the
//! very harnesses AFL++ runs (`fuzz/src/app.rs`): no panic, an accepted sprayer file passes its
//! own validator, a device speed source agrees with the device's parser. A missing corpus fails
//! here rather than replaying nothing.

#[path = "../../../fuzz/src/app.rs"]
mod app;
// `app::uris` calls `crate::io::uris`; sflm-io's own replay test runs the rest of this file.
#[allow(dead_code)]
#[path = "../../../fuzz/src/io.rs"]
mod io;
#[path = "../../../fuzz/replay/mod.rs"]
mod replay;

use replay::replay;

#[test]
fn sprayer_files_replay() {
    replay("sprayer", app::sprayer);
}

#[test]
fn output_gps_camera_encoder_and_speed_uris_replay() {
    replay("uris", app::uris);
}
