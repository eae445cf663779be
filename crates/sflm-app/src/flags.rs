//! The flags of `sflm run`, as a person types them: every one optional, grouped as a
//! technician looks for them (input, camera, canopy, speed, nozzles, outputs, records, safety:
//! the spray switch among them).
//! [`crate::config::RunConfig::resolve`] merges them with the `--config` file and checks them;
//! the numeric ones parse through [`crate::settings`], the one table of ranges.

use std::path::PathBuf;

use clap::Args;
use sflm_control::FailSafe;
use sflm_core::Direction;
use sflm_io::switch::{SwitchUri, parse_switch_uri};
use sflm_io::{OutputUri, parse_output_uri};

use crate::records::RecordFailure;
use crate::settings;
use crate::speed::{SpeedUri, parse_speed_source};
use crate::sprayer::{CanopyBand, Rotation, parse_canopy};

/// Worked examples, shown after the options of `sflm run --help`.
pub const EXAMPLES: &str = "\
Examples:
  # The built-in default: a simulated June pass, 20 m at 2 m/s, scored against its truth.
  sflm run

  # Every parameter from one file (flags override it; examples/sprayer.toml documents each key),
  # as the service does (examples/sflm.service).
  sflm run --config /etc/sflm/sprayer.toml

  # Footage from any video through ffmpeg: the camera's field of view, the speed, the band found.
  ffmpeg -i field.mp4 -f yuv4mpegpipe - | sflm run --input - --hfov-deg 70 --speed 2.2 --canopy auto

  # A directory of frames from a camera on its side, at 15 fps, 2 m/s, a fixed canopy band.
  sflm run --input frames/ --fps 15 --focal-px 457 --speed 2 --canopy 1.1..1.9 --portrait cw

  # On the tractor: a camera, a relay board, GPS fused with the wheel encoder, the spray switch,
  # the records.
  sflm run --input v4l2:/dev/video0 --output serial:/dev/ttyUSB0?baud=115200 \\
      --speed-source gpsd:127.0.0.1:2947 --speed-source encoder:gpiochip0:17?ticks_per_m=120 \\
      --work-switch gpio:gpiochip0:27?active=low \\
      --nozzles-out nozzles.csv --report report --applied applied.geojson

  # What it did, frame by frame: masks and overlays (the paper's Figs. 15-16).
  sflm run --mask-out masks --overlay overlay.y4m --report report
";

/// Arguments of `sflm run`.
#[derive(Debug, Clone, Default, Args)]
pub struct RunArgs {
    /// What to play: `sim` (the default: a simulated `june` pass, 20 m at 2 m/s, 15 fps,
    /// rendered in memory), a recording directory (`sflm simulate --out DIR`), a directory of
    /// PNG/JPEG frames (in natural name order, needs --fps), a `.y4m` file, `-` for Y4M on
    /// standard input (`ffmpeg -i field.mp4 -f yuv4mpegpipe - | sflm run --input - …`), or a
    /// camera, `v4l2:/dev/video0?width=640&height=480&fps=15[&format=yuyv|mjpg]` (a build with
    /// `--features v4l2`).
    #[arg(help_heading = "Input", long, value_name = "SOURCE")]
    pub input: Option<String>,
    /// Every parameter in one TOML file (see `examples/sprayer.toml`); flags override it.
    #[arg(help_heading = "Input", long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Frames per second (0.1 ..= 1000): of the simulated pass, or of footage.
    #[arg(help_heading = "Input", long, value_parser = |s: &str| settings::FPS.parse(s))]
    pub fps: Option<f64>,
    /// Play files at their frame rate, as a camera delivers them (to drive real valves from a
    /// recording); without it they are processed as fast as the machine allows.
    #[arg(help_heading = "Input", long)]
    pub realtime: bool,
    /// Focal length of the camera's sensor, pixels (1 ..= 1000000), for footage.
    #[arg(help_heading = "Camera", long, value_parser = |s: &str| settings::FOCAL_PX.parse(s), value_name = "PX", conflicts_with = "hfov_deg")]
    pub focal_px: Option<f64>,
    /// Horizontal field of view of the camera's sensor, degrees (1 ..= 179), for footage.
    #[arg(help_heading = "Camera", long, value_parser = |s: &str| settings::HFOV_DEG.parse(s), value_name = "DEG")]
    pub hfov_deg: Option<f64>,
    /// How the scene moves across the image driving forwards, for footage: leftward or
    /// rightward [default: rightward].
    #[arg(help_heading = "Camera", long)]
    pub direction: Option<Direction>,
    /// The camera lies on its side: turn each frame a quarter turn, cw or ccw, so that the
    /// canopy's height runs down the image.
    #[arg(help_heading = "Camera", long, value_name = "cw|ccw")]
    pub portrait: Option<Rotation>,
    /// Height of the camera above the ground, metres (0 ..= 20): with --wall-distance, maps the
    /// nozzles' heights to image rows.
    #[arg(help_heading = "Camera", long, value_parser = |s: &str| settings::CAMERA_HEIGHT_M.parse(s), value_name = "M")]
    pub camera_height: Option<f64>,
    /// Canopy distance band, `MIN..MAX` metres from the camera, or `auto`: found from the
    /// distribution of measured shifts (the nearest strong mode) and followed along the row,
    /// starting from 0.6 ..= 1.6 × the wall distance (default: the recording's or the scene's
    /// band).
    #[arg(help_heading = "Canopy", long, value_parser = parse_canopy, value_name = "MIN..MAX|auto")]
    pub canopy: Option<CanopyBand>,
    /// Distance from the camera to the canopy wall, metres (0.05 ..= 100).
    #[arg(help_heading = "Canopy", long, value_parser = |s: &str| settings::WALL_DISTANCE_M.parse(s), value_name = "M")]
    pub wall_distance: Option<f64>,
    /// AND the canopy map with a green mask (excess green `2G − R − B >= 20` on at least half of
    /// each cell, paper §4.1).
    #[arg(help_heading = "Canopy", long)]
    pub green_mask: bool,
    /// Decide the canopy on depth alone, without the per-pixel vegetation index (a monochrome
    /// or near-infrared camera, or leaves that are not green: autumn colours, red varieties).
    #[arg(help_heading = "Canopy", long, visible_alias = "no-color")]
    pub no_colour: bool,
    /// Match with the paper's profile (§3.5: integer shifts, every cell kept, the cells alone)
    /// instead of the default: the same sizes, frame B aligned on A, a search that always holds
    /// the background's shifts, and the canopy decided pixel by pixel.
    #[arg(help_heading = "Canopy", long)]
    pub paper: bool,
    /// Decide each nozzle on the whole band's 0.5–1 m of wall at once, instead of each few
    /// centimetres of wall on the cell column that looks at it (the default): more canopy
    /// missed, less product saved (docs/RESULTS.md).
    #[arg(help_heading = "Canopy", long)]
    pub whole_band: bool,
    /// Constant speed, m/s (0 ..= 10): the simulated pass's speed, or for other inputs the
    /// shorthand for `--speed-source const:V`.
    #[arg(help_heading = "Speed", long, allow_negative_numbers = true, value_parser = |s: &str| settings::SPEED_MPS.parse(s), value_name = "M/S")]
    pub speed: Option<f64>,
    /// Where speed and odometer come from (repeatable; several are fused): `const:V`,
    /// `csv:trajectory.csv`, `sim` (the input's trajectory), `encoder:gpiochip0:17?ticks_per_m=…`
    /// (a build with `--features gpio`), `nmea-serial:/dev/ttyUSB0?baud=4800`,
    /// `nmea-udp:127.0.0.1:10110`, `gpsd:127.0.0.1:2947`, `optical` (the camera's own measure, a
    /// cross-check). Default: the input's trajectory.
    #[arg(help_heading = "Speed", long = "speed-source", value_name = "URI", value_parser = parse_speed_source)]
    pub speed_sources: Vec<SpeedUri>,
    /// A GPS silent for this long drops out of the speed fusion (with no other sensor, the
    /// no-speed fail-safe engages), seconds (0.2 ..= 10) [default: 1.5].
    #[arg(help_heading = "Speed", long, value_parser = |s: &str| settings::GPS_TIMEOUT_S.parse(s), value_name = "S")]
    pub gps_timeout: Option<f64>,
    /// Number of nozzles, equally spaced over the canopy's height (1 ..= 64) [default: 10].
    #[arg(help_heading = "Nozzles", long, value_parser = |s: &str| settings::NOZZLES.parse_count::<usize>(s))]
    pub nozzles: Option<usize>,
    /// A closed nozzle opens when its zone's leaf percentage exceeds this (0 ..= 100); it closes
    /// 5 points below, at most half the threshold below (hysteresis) [default: 15].
    #[arg(help_heading = "Nozzles", long, value_parser = |s: &str| settings::THRESHOLD_PCT.parse(s), value_name = "PCT")]
    pub threshold: Option<f64>,
    /// Distance from the camera's line of sight back to the nozzles, metres (0 ..= 100)
    /// [default: 0.5].
    #[arg(help_heading = "Nozzles", long, value_parser = |s: &str| settings::NOZZLE_OFFSET_M.parse(s), value_name = "M")]
    pub nozzle_offset: Option<f64>,
    /// Proportional mode for PWM valves: an open nozzle's duty follows its leaf percentage
    /// (0 at 0 %, 1 from 60 %, or `[proportional]` in the config).
    #[arg(help_heading = "Nozzles", long)]
    pub proportional: bool,
    /// Send the nozzle states to a valve output (repeatable): `serial:/dev/ttyUSB0?baud=115200`
    /// (a relay board: the valve frame of docs/VALVES.md on change and as a heartbeat),
    /// `udp:127.0.0.1:8888` (the same frame as a datagram), `gpio:gpiochip0:5,6,13,…` (one
    /// line per nozzle, a build with `--features gpio`), `csv:FILE`, `terminal`.
    #[arg(help_heading = "Outputs", long = "output", value_name = "URI", value_parser = parse_output)]
    pub outputs: Vec<OutputUri>,
    /// A work switch (a tractor's spray switch): while it is off, not heard from yet, or
    /// silent, every nozzle is closed, whatever the plan and the operator's commands say.
    /// `gpio:gpiochip0:17[?active=low]` (one input line, a build with `--features gpio`) or
    /// `udp:0.0.0.0:7001[?from=IP[:PORT]][&timeout_s=1]` (datagrams `on` / `off`, repeated as
    /// a heartbeat, from one sender: the first heard, or `from=`).
    #[arg(help_heading = "Safety", long, value_name = "URI", value_parser = parse_switch)]
    pub work_switch: Option<SwitchUri>,

    /// Serve the live monitor on this address (`127.0.0.1:8080`): a page for a phone or tablet
    /// in the cab (the picture, the nozzles, speed, saving, events; master, per-nozzle
    /// overrides, threshold, canopy band, marks with the token the run prints), a JSON status
    /// and an event stream (docs/MONITOR.md). An address outside loopback (`0.0.0.0:8080`)
    /// opens it to the network.
    #[arg(help_heading = "Outputs", long, value_name = "ADDR:PORT")]
    pub monitor: Option<std::net::SocketAddr>,
    /// Write the nozzle log: CSV `t_s,frame,odometer_m,speed_mps,n1,…,nN`, states as applied:
    /// a row per frame, and per valve tick between frames where a state changed.
    #[arg(help_heading = "Records", long, value_name = "FILE")]
    pub nozzles_out: Option<PathBuf>,
    /// Write `summary.json` (per-nozzle and overall savings, counters, latency), `events.log`
    /// and the nozzle timelines `nozzles.png` (by distance) and `nozzles_time.png` (paper Figs.
    /// 17–18) into this directory.
    #[arg(help_heading = "Records", long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// Put this run's report into a new directory under --report named by the run's start in
    /// UTC (`2026-12-25T13-05-00Z`; `-2`, `-3`… when it exists), for a service that runs every
    /// pass into the same place.
    #[arg(help_heading = "Records", long)]
    pub dated_report: bool,
    /// Write each frame's canopy mask into this directory: an 8-bit PNG of the frame's size
    /// and name, 255 canopy, 0 no canopy, 128 not analysed.
    #[arg(help_heading = "Records", long, value_name = "DIR")]
    pub mask_out: Option<PathBuf>,
    /// Draw each frame with its depth map, canopy map, nozzle zones and states (paper Figs.
    /// 15–16): a directory of PNGs, or a `.y4m` file (4:2:0).
    #[arg(help_heading = "Records", long, value_name = "DIR|FILE.y4m")]
    pub overlay: Option<PathBuf>,
    /// Write the as-applied map: GeoJSON, one LineString per nozzle-on segment with a GPS
    /// source (positions along the row in metres without one).
    #[arg(help_heading = "Records", long, value_name = "FILE.geojson")]
    pub applied: Option<PathBuf>,
    /// What the run does when a record (nozzle log, events log, pictures, report) cannot be
    /// written, e.g. a full disk: continue (spraying goes on, the records are incomplete and
    /// say so) or stop (the valves are closed and the run ends) [default: continue].
    #[arg(help_heading = "Records", long, value_name = "continue|stop")]
    pub record_failure: Option<RecordFailure>,
    /// Print no live line and no end table, only warnings and errors.
    #[arg(help_heading = "Records", long, short)]
    pub quiet: bool,
    /// What the nozzles do under the fail-safe: closed, open or hold [default: closed].
    #[arg(help_heading = "Safety", long, value_name = "ACTION")]
    pub fail_safe: Option<FailSafe>,
    /// More unusable frames in a row than this (0 ..= 1000) engage the fail-safe [default: 3].
    #[arg(help_heading = "Safety", long, value_parser = |s: &str| settings::MAX_BAD_FRAMES.parse_count::<u32>(s), value_name = "N")]
    pub max_bad_frames: Option<u32>,
    /// What the nozzles do while no speed is usable: closed, open or hold [default: closed].
    #[arg(help_heading = "Safety", long, value_name = "ACTION")]
    pub no_speed_fail_safe: Option<FailSafe>,
    /// What the other outputs do while an output fails to write: closed, open or hold
    /// [default: closed].
    #[arg(help_heading = "Safety", long, value_name = "ACTION")]
    pub output_fail_safe: Option<FailSafe>,
    /// A live input (a camera, `-`, `--realtime`) that delivers no frame for this long engages
    /// the fail-safe at once, seconds (0.05 ..= 10) [default: 0.5].
    #[arg(help_heading = "Safety", long, value_parser = |s: &str| settings::FRAME_TIMEOUT_S.parse(s), value_name = "S")]
    pub frame_timeout: Option<f64>,
}

fn parse_switch(s: &str) -> Result<SwitchUri, String> {
    parse_switch_uri(s).map_err(|e| e.to_string())
}

fn parse_output(s: &str) -> Result<OutputUri, String> {
    parse_output_uri(s).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use clap::Args as _;

    use super::*;

    #[test]
    fn every_flag_of_the_table_states_the_tables_range_in_its_help() {
        let cmd = RunArgs::augment_args(clap::Command::new("run"));
        for s in settings::SETTINGS {
            let Some(flag) = s.flag else {
                continue;
            };
            let arg = cmd
                .get_arguments()
                .find(|a| a.get_long() == flag.strip_prefix("--"))
                .unwrap_or_else(|| panic!("{flag} is in the table but not a flag of sflm run"));
            let help = arg.get_help().map(|h| h.to_string()).unwrap_or_default();
            let range = sflm_core::range_text(s.min, s.max);
            assert!(help.contains(&range), "{flag}: the help {help:?} does not say {range}");
        }
    }

    #[test]
    fn the_worked_examples_parse() {
        // Continuation lines joined; the part after `| ` is the command.
        let text = EXAMPLES.replace("\\\n", " ");
        let mut seen = 0;
        for line in text.lines().map(str::trim).filter(|l| l.contains("sflm run")) {
            let command = &line[line.find("sflm run").unwrap()..];
            let words: Vec<&str> = command.split_whitespace().skip(2).collect();
            let cmd = RunArgs::augment_args(clap::Command::new("run").no_binary_name(true));
            cmd.try_get_matches_from(&words)
                .unwrap_or_else(|e| panic!("{command}: {e}"));
            seen += 1;
        }
        assert_eq!(seen, 6);
    }

    #[test]
    fn every_option_has_a_heading() {
        let cmd = RunArgs::augment_args(clap::Command::new("run"));
        for a in cmd.get_arguments() {
            assert!(a.get_help_heading().is_some(), "--{:?} has no heading", a.get_long());
        }
    }
}
