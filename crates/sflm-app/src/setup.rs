//! The run's set-up once its input is open: what the flags and the config file say
//! ([`RunConfig`]) merged with what only the input knows — its camera, its canopy band, where the
//! camera is mounted, its own trajectory — into the controller's configuration, the nozzle
//! zones and the speed source.
//!
//! It sits above both [`crate::config`] and [`crate::input`] so that neither needs the other's
//! internals: the configuration opens the input, this module joins the two.

use sflm_control::{AutoCanopyConfig, Clock, ControllerConfig, Mount, RowSpan, SpeedSource, ZoneLayout, Zones};
use sflm_core::{CanopyThreshold, GreenMask};

use crate::config::RunConfig;
use crate::input::Input;
use crate::speed::{SpeedSetup, build};
use crate::sprayer::CanopyBand;
use crate::{Context, Result, bail};

/// The wall distance `--canopy auto` starts from when nothing gives it, metres.
const DEFAULT_WALL_M: f64 = 1.2;

impl RunConfig {
    /// The canopy band the run starts from: the flag's or the config's, else the input's.
    pub fn canopy_band(&self, input: &Input) -> Result<CanopyBand> {
        match (self.canopy, input.canopy) {
            (Some(band), _) => Ok(band),
            (None, Some((a, b))) => Ok(CanopyBand::Fixed(a, b)),
            (None, None) => {
                bail!("no canopy band: give --canopy MIN..MAX (metres) or --canopy auto (or row.canopy in --config)")
            }
        }
    }

    /// The distance band the canopy is looked for in, metres: a fixed band, or for `auto` 0.6
    /// ..= 1.6 × the wall distance (the search range must hold the canopy's shifts for the
    /// tracker to see them), which the tracker then follows.
    pub fn canopy_m(&self, input: &Input) -> Result<(f64, f64)> {
        let wall_m = self
            .wall_distance_m
            .or(input.mount.map(|m| m.wall_distance_m))
            .unwrap_or(DEFAULT_WALL_M);
        Ok(match self.canopy_band(input)? {
            CanopyBand::Fixed(a, b) => (a, b),
            CanopyBand::Auto => (0.6 * wall_m, 1.6 * wall_m),
        })
    }

    /// The camera's mounting: the flags over the config's keys over the input's own.
    pub fn mount(&self, input: &Input) -> Option<Mount> {
        match (self.camera_height_m, self.wall_distance_m, input.mount) {
            (Some(camera_height_m), Some(wall_distance_m), _) => Some(Mount {
                camera_height_m,
                wall_distance_m,
            }),
            (c, w, Some(m)) => Some(Mount {
                camera_height_m: c.unwrap_or(m.camera_height_m),
                wall_distance_m: w.unwrap_or(m.wall_distance_m),
            }),
            _ => None,
        }
    }

    /// The height the nozzles cover, metres: the config's keys over the input's own.
    pub fn heights_m(&self, input: &Input) -> Option<(f64, f64)> {
        match (self.canopy_bottom_m, self.canopy_top_m, input.heights_m) {
            (Some(b), Some(t), _) => Some((b, t)),
            (b, t, Some((sb, st))) => Some((b.unwrap_or(sb), t.unwrap_or(st))),
            _ => None,
        }
    }

    /// The nozzles' zones as heights on the wall, when they come from the geometry (not from
    /// explicit image rows).
    pub fn zone_layout(&self, input: &Input) -> Option<ZoneLayout> {
        match (self.heights_m(input), self.rows.is_none()) {
            (Some((bottom_m, top_m)), true) => Some(ZoneLayout {
                nozzles: self.nozzles,
                bottom_m,
                top_m,
            }),
            _ => None,
        }
    }

    /// Each nozzle's height band on the wall, metres, when the zones come from the geometry.
    pub fn zone_heights(&self, input: &Input) -> Vec<Option<(f64, f64)>> {
        match self.zone_layout(input) {
            Some(l) => sflm_core::height_bands(l.bottom_m, l.top_m, l.nozzles)
                .map(Some)
                .collect(),
            None => vec![None; self.nozzles],
        }
    }

    /// The nozzle zones: explicit rows from the config, else from the camera geometry, else the
    /// image height split evenly.
    fn zones(&self, input: &Input) -> Result<Zones> {
        let (h, nozzles) = (input.intrinsics.height_px, self.nozzles);
        if let Some(rows) = &self.rows {
            if rows.len() != nozzles {
                bail!(
                    "nozzles.rows lists {} nozzles but {nozzles} are configured (--nozzles or nozzles.count)",
                    rows.len()
                );
            }
            let spans: Vec<RowSpan> = rows
                .iter()
                .map(|&[top_px, bottom_px]| RowSpan { top_px, bottom_px })
                .collect();
            return Zones::from_rows(&spans, h).context("nozzles.rows");
        }
        match (self.mount(input), self.zone_layout(input)) {
            (Some(mount), Some(layout)) => Zones::from_geometry(&input.intrinsics, &mount, &layout)
                .context("nozzle zones from the camera height, wall distance and canopy heights"),
            _ => {
                let step = h as f64 / nozzles as f64;
                let spans: Vec<RowSpan> = (0..nozzles)
                    .map(|i| RowSpan {
                        top_px: h as f64 - (i + 1) as f64 * step,
                        bottom_px: h as f64 - i as f64 * step,
                    })
                    .collect();
                Zones::from_rows(&spans, h).context("nozzle zones (--nozzles)")
            }
        }
    }

    /// The controller's configuration for `input`.
    pub fn controller_config(&self, input: &Input) -> Result<ControllerConfig> {
        let canopy_m = self.canopy_m(input)?;
        let canopy = CanopyThreshold::new(canopy_m.0, canopy_m.1)
            .with_context(|| format!("invalid canopy band {}..{} m (--canopy)", canopy_m.0, canopy_m.1))?;
        let zones = self.zones(input)?;
        let mut config = ControllerConfig::new(input.intrinsics, input.direction, canopy, zones);
        if self.canopy_band(input)? == CanopyBand::Auto {
            config.auto_canopy = Some(AutoCanopyConfig::default());
        }
        let d = &mut config.decision;
        d.on_pct = self.threshold_pct;
        d.off_pct = self.threshold_pct - self.hysteresis_pct;
        d.min_on_m = self.min_on_m.unwrap_or(d.min_on_m);
        d.min_off_m = self.min_off_m.unwrap_or(d.min_off_m);
        d.margin_before_m = self.margin_before_m.unwrap_or(d.margin_before_m);
        d.margin_after_m = self.margin_after_m.unwrap_or(d.margin_after_m);
        let l = &mut config.delay;
        l.offset_m = self.nozzle_offset_m.unwrap_or(l.offset_m);
        l.open_latency_s = self.open_latency_s.unwrap_or(l.open_latency_s);
        l.close_latency_s = self.close_latency_s.unwrap_or(l.close_latency_s);
        config.sflm = self.profile.sflm();
        config.sflm.green = self.green_mask.then(GreenMask::default);
        if !self.colour {
            config.sflm = config.sflm.without_colour();
        }
        config.slice = self.slice;
        if let Some(w) = self.band_width_px {
            config.sflm.band_width_px = w;
        }
        config.min_speed_mps = self.min_speed_mps.unwrap_or(config.min_speed_mps);
        config.max_bad_frames = self.max_bad_frames.unwrap_or(config.max_bad_frames);
        config.fail_safe = self.fail_safe.unwrap_or(config.fail_safe);
        config.tick_s = self.tick_s.unwrap_or(config.tick_s);
        config.no_speed = self.no_speed_fail_safe.unwrap_or(config.no_speed);
        config.proportional = self.proportional;
        Ok(config)
    }
}

/// The run's speed: its sources ([`RunConfig::speed_sources`]), or when it names none the
/// input's own trajectory. Live devices need a live input (a camera or `--realtime`): files are
/// otherwise played faster than the devices' clock.
pub fn speed_source(
    config: &RunConfig,
    input: &mut Input,
    clock: Clock,
) -> Result<(Box<dyn SpeedSource>, Option<SpeedSetup>)> {
    if config.speed_sources.is_empty() {
        return match input.trajectory.take() {
            Some(t) => Ok((Box::new(t), None)),
            None => bail!(
                "--input {}: footage has no trajectory: give --speed M/S or --speed-source URI (or speed.speed_mps / speed.sources in --config)",
                config.input
            ),
        };
    }
    let (source, s) = build(
        &config.speed_sources,
        input.trajectory.take(),
        clock,
        config.gps_timeout_s,
    )?;
    if s.live && !config.realtime && !config.input.starts_with("v4l2:") {
        bail!(
            "live speed sensors ({}) need a live camera (--input v4l2:…) or --realtime: files are otherwise played faster than the sensors' clock",
            s.what
        );
    }
    Ok((source, Some(s)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::speed::{SpeedUri, parse_speed_source};

    #[test]
    fn a_run_takes_its_inputs_trajectory_unless_it_names_sources_and_devices_need_a_live_input() {
        use crate::flags::RunArgs;
        use crate::sprayer::SprayerFile;
        let clock = Clock::new();
        let config = |args: RunArgs| RunConfig::from_parts(&args, &SprayerFile::default()).unwrap();
        // The simulated pass at --speed 1.5: its own speed, from its trajectory.
        let c = config(RunArgs {
            speed: Some(1.5),
            ..RunArgs::default()
        });
        assert!(c.speed_sources.is_empty());
        let mut input = Input::open(&c, clock).unwrap();
        let (mut source, setup) = speed_source(&c, &mut input, clock).unwrap();
        assert!(setup.is_none() && input.trajectory.is_none());
        let s = source.at(1.0).unwrap();
        assert!(
            (s.speed_mps - 1.5).abs() < 1e-9 && (s.odometer_m - 1.5).abs() < 1e-6,
            "{s:?}"
        );
        // A GPS with files played as fast as possible: refused, it would run on another clock.
        let port = std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let gps = parse_speed_source(&format!("nmea-udp:127.0.0.1:{port}")).unwrap();
        let mut args = RunArgs {
            speed_sources: vec![gps, SpeedUri::Const(1.0)],
            ..RunArgs::default()
        };
        let c = config(RunArgs { ..args.clone() });
        let mut input = Input::open(&c, clock).unwrap();
        let e = speed_source(&c, &mut input, clock).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("need a live camera"), "{e}");
        // Played in real time it is fused, and the taps go to the outputs.
        args.realtime = true;
        let c = config(args);
        let mut input = Input::open(&c, clock).unwrap();
        let (_, setup) = speed_source(&c, &mut input, clock).unwrap();
        let setup = setup.unwrap();
        assert!(setup.live && setup.taps.is_some() && setup.what.starts_with("fusion of"));
    }
}
