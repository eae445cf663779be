//! The recording directory (`ARCHITECTURE.md`, documented field by field in
//! `docs/RECORDING.md`, format version 1): written by the simulator, read by everything else.
//!
//! * `meta.rs` — [`Meta`] and its sections: what `meta.json` says about the camera, the
//!   scene, the sensors and the truth.
//! * `trajectory.rs` — [`TrajectorySample`], the one trajectory type: what the motion profile
//!   samples, `trajectory.csv` holds and the controller's speed source reads.
//! * `reader.rs` — [`Recording::open`] and the on-demand readers of frames, depth, sensor files
//!   and the wall truth.
//! * `writer.rs` — [`write_recording`], returning a [`Summary`].
//! * `error.rs` — [`RecordingError`]: every error names the file and what is wrong with it.

mod csv;
mod error;
mod meta;
mod reader;
mod trajectory;
mod writer;

pub use error::RecordingError;
pub use meta::{
    CameraMeta, EncoderMeta, Extrinsics, FORMAT, GainMeta, GpsMeta, IrMeta, LidarMeta, Meta, RgbdMeta, SceneMeta,
    SensorsMeta, TruthMeta, Units, VibrationMeta,
};
pub use reader::{IrSample, LidarSample, Recording};
pub use trajectory::{TRAJECTORY_HEADER, TrajectorySample, read_trajectory, trajectory_points};
pub use writer::{FORMAT_VERSION, Summary, write_recording};
