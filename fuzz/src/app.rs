//! Harnesses of the parsers in `sflm-app`: the sprayer configuration file and the
//! `--speed-source` URIs.
//!
//! Also compiled into `crates/sflm-app/tests/fuzz_corpus.rs` beside `io.rs` (as the module
//! `crate::io`), which replays the corpus and the regressions through the same functions.

use std::path::Path;

use sflm_app::speed::{SpeedUri, parse_speed_source};
use sflm_app::sprayer::SprayerFile;

/// `SprayerFile::parse` on the input as text (the product reads the file as UTF-8 and refuses
/// anything else before parsing); an accepted file must pass its own validator again, and
/// every speed source it lists must parse.
pub fn sprayer(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.toml");
    if let Ok(file) = SprayerFile::parse(text, path) {
        file.validate(path).expect("an accepted file is valid");
        for uri in file.speed.sources.iter().flatten() {
            parse_speed_source(uri).expect("an accepted file's speed sources parse");
        }
    }
}

/// Every URI parser on the input as text: those of `sflm-io` ([`crate::io::uris`]) and
/// `parse_speed_source`, whose device URIs must agree with the device parsers they defer to.
pub fn uris(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    crate::io::uris(text);
    match parse_speed_source(text) {
        Ok(SpeedUri::Const(v)) => assert!(v.is_finite() && (0.0..=10.0).contains(&v), "{v}"),
        Ok(SpeedUri::Gps(g)) => assert_eq!(sflm_io::parse_gps_uri(text.trim()).ok(), Some(g)),
        Ok(SpeedUri::Encoder(c)) => assert_eq!(sflm_io::EncoderConfig::parse(text.trim()).ok(), Some(c)),
        Ok(u) => {
            let _ = u.name();
        }
        Err(_) => {}
    }
}
