//! One sflm run as a library: frames and speed in, nozzle commands out, with the records and
//! the report. `sflm run` is a thin shell over it; a cab monitor, a two-camera boom or Python
//! bindings are clients of the same types.
//!
//! # Brief overview
//!
//! * [`flags::RunArgs`] — the raw settings of a run, as flags give them (every field optional).
//! * [`config::RunConfig`] — the settings resolved: flags over the `--config` file over the
//!   defaults, each checked against [`settings::SETTINGS`], the one table of ranges.
//! * [`run::run`] / [`run::run_with`] — open the input, the speed sources and the valve
//!   outputs, run the controller, write the records; a [`run::Monitor`] sees every step.
//! * [`sprayer::SprayerFile`] — the sprayer configuration file, every value checked.
//! * [`speed`] — the `--speed-source` URIs and the speed wiring (one trajectory, or the
//!   fusion of devices).
//! * [`records::Record`] — the nozzle and events logs, line by line, degrading on a full disk.
//! * [`Error`] — what ended a run or refused its configuration, with its cause.
//!
//! # Example
//!
//! ```
//! use std::path::Path;
//! use sflm_app::speed::{SpeedUri, parse_speed_source};
//! use sflm_app::sprayer::SprayerFile;
//!
//! let file = SprayerFile::parse("[nozzles]\ncount = 6\n", Path::new("sprayer.toml"))?;
//! assert_eq!(file.nozzles.count, Some(6));
//! assert_eq!(parse_speed_source("const:1.5")?, SpeedUri::Const(1.5));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod error;

pub mod applied;
pub mod config;
pub mod flags;
pub mod input;
pub mod nozzle_plot;
mod optical;
mod outputs;
pub mod overlay;
mod pictures;
pub mod queue;
pub mod records;
pub mod report;
pub mod run;
pub mod settings;
pub mod setup;
pub mod signals;
pub mod sources;
pub mod speed;
pub mod sprayer;
mod truth;

pub use error::{Context, Error, Exit, Result};
