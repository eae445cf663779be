//! The parts of the `sflm` command that read text from outside, as a library so that they can
//! be tested and fuzzed on their own (`fuzz/`): the sprayer configuration file and the
//! `--speed-source` URIs, and the run's records (which the configuration names). Everything
//! else of the command lives in the binary.
//!
//! # Brief overview
//!
//! * [`sprayer::SprayerFile`] — `sflm run --config sprayer.toml`: parsed, then every value
//!   checked against its range ([`sprayer::SprayerFile::parse`]).
//! * [`speed::parse_speed_source`] — one `--speed-source` URI into a [`speed::SpeedUri`];
//!   [`speed::build`] turns them into the run's speed source.
//! * [`records::Record`] — the nozzle and events logs, line by line, degrading on a full disk
//!   as [`records::RecordFailure`] says.
//!
//! # Example
//!
//! ```
//! use std::path::Path;
//! use sflm_cli::speed::{SpeedUri, parse_speed_source};
//! use sflm_cli::sprayer::SprayerFile;
//!
//! let file = SprayerFile::parse("[nozzles]\ncount = 6\n", Path::new("sprayer.toml"))?;
//! assert_eq!(file.nozzles.count, Some(6));
//! assert_eq!(parse_speed_source("const:1.5")?, SpeedUri::Const(1.5));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod records;
pub mod speed;
pub mod sprayer;
