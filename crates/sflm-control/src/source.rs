//! The loop's inputs: a [`FrameSource`] (camera, video, simulator) and a [`SpeedSource`]
//! (wheel encoder, GPS, trajectory, simulator).
//!
//! Both are traits so that every test of the loop runs on simulated time and the same loop runs
//! on a tractor. A source reports its own failures as a [`SourceError`] (boxed: each backend has
//! its own error type); the loop wraps them in [`crate::LoopError`] with the frame they concern.

use sflm_core::check_range;

use crate::error::Error;

/// A failure of a frame or speed source, in the backend's own error type.
pub type SourceError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// One frame as a source delivers it: packed 8-bit RGB, `width_px × height_px`, row-major.
///
/// The pixels are borrowed from the source, which reuses its buffer from frame to frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRef<'a> {
    /// Frame number in the stream, from 0.
    pub index: u64,
    /// Exposure time, seconds (any origin; must not decrease).
    pub t_s: f64,
    /// Packed RGB, `3 × width_px × height_px` bytes at least.
    pub rgb: &'a [u8],
    /// Width, pixels.
    pub width_px: usize,
    /// Height, pixels.
    pub height_px: usize,
}

/// A frame a source could not deliver while its stream goes on (a corrupt or missing file, a
/// frame cut off at the end of a stream): the source returns it boxed as its error, and the loop
/// skips the frame, counts and logs it, and after too many in a row applies its fail-safe.
/// Any other error from a source ends the loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("frame {index} skipped: {reason}")]
pub struct BadFrame {
    /// Frame number in the stream, from 0.
    pub index: u64,
    /// When the frame was due, seconds, if the source knows (its nominal time).
    pub t_s: Option<f64>,
    /// What was wrong, naming the file or stream.
    pub reason: String,
}

/// The error a frame source returns when no frame has arrived for longer than it was told to
/// wait (a camera that stalls, a pipe whose writer hangs): the loop engages its frame fail-safe
/// at once and asks again; the next frame releases it. Only sources that are waited on with a
/// timeout ([`crate::Prefetch`]) return it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("no frame for {waited_s:.2} s (the camera or the stream stalled)")]
pub struct Stalled {
    /// How long the source has waited, seconds.
    pub waited_s: f64,
}

/// The error a [`SpeedSource`] returns when no sensor gives a usable speed (all silent
/// beyond their timeout, or out-voted): the loop applies its fail-safe and goes on, as for a
/// [`BadFrame`]. Any other error from a speed source ends the loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("no usable speed at t = {t_s:.3} s: {reason}")]
pub struct NoSpeed {
    /// When the speed was asked.
    pub t_s: f64,
    /// Why none was usable.
    pub reason: String,
}

/// Where frames come from.
pub trait FrameSource {
    /// The next frame, `Ok(None)` at the end of the stream; a [`BadFrame`] error for a frame
    /// to skip, any other error to stop.
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError>;
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        (**self).next_frame()
    }
}

impl<S: FrameSource + ?Sized> FrameSource for &mut S {
    fn next_frame(&mut self) -> Result<Option<FrameRef<'_>>, SourceError> {
        (**self).next_frame()
    }
}

/// Speed and distance travelled at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedSample {
    /// Forward speed, m/s (`>= 0`).
    pub speed_mps: f64,
    /// Distance travelled since the start, metres (non-decreasing).
    pub odometer_m: f64,
}

/// Where speed and distance come from.
pub trait SpeedSource {
    /// Speed and odometer at time `t_s` (the frames' clock).
    fn at(&mut self, t_s: f64) -> Result<SpeedSample, SourceError>;
}

/// A constant speed from `start_s` on: odometer `speed · (t − start_s)`, 0 before it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantSpeed {
    speed_mps: f64,
    start_s: f64,
}

impl ConstantSpeed {
    /// `speed_mps` (`0 ..= 100`) from `start_s` on.
    pub fn new(speed_mps: f64, start_s: f64) -> Result<Self, Error> {
        check_range("speed_mps", speed_mps, 0.0, 100.0)?;
        check_range("start_s", start_s, f64::MIN, f64::MAX)?;
        Ok(Self { speed_mps, start_s })
    }
}

impl SpeedSource for ConstantSpeed {
    fn at(&mut self, t_s: f64) -> Result<SpeedSample, SourceError> {
        Ok(SpeedSample {
            speed_mps: self.speed_mps,
            odometer_m: self.speed_mps * (t_s - self.start_s).max(0.0),
        })
    }
}

/// One sample of a trajectory: time, position along the row, speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPoint {
    /// Time, seconds.
    pub t_s: f64,
    /// Position along the row, metres.
    pub x_m: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
}

/// Speed and odometer interpolated linearly in a recorded trajectory (a simulator's
/// `trajectory.csv`, a logged encoder); held constant outside it. The odometer is the
/// position minus the first sample's.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySpeed {
    points: Vec<TrajectoryPoint>,
    /// Index of the last segment used: lookups at increasing times are O(1).
    cursor: usize,
}

impl TrajectorySpeed {
    /// A trajectory of at least one point, times increasing, positions not decreasing.
    pub fn new(points: Vec<TrajectoryPoint>) -> Result<Self, Error> {
        check_range("trajectory_points", points.len() as f64, 1.0, f64::MAX)?;
        for (i, p) in points.iter().enumerate() {
            check_range("trajectory_speed_mps", p.speed_mps, 0.0, 100.0)?;
            check_range("trajectory_x_m", p.x_m, f64::MIN, f64::MAX)?;
            if i > 0 {
                let q = points[i - 1];
                check_range("trajectory_t_s", p.t_s, q.t_s + 1e-9, f64::MAX)?;
                if p.x_m < q.x_m {
                    return Err(Error::Reversing {
                        what: "trajectory_x_m",
                        from_m: q.x_m,
                        to_m: p.x_m,
                    });
                }
            } else {
                check_range("trajectory_t_s", p.t_s, f64::MIN, f64::MAX)?;
            }
        }
        Ok(Self { points, cursor: 0 })
    }
}

/// How far past its last point a trajectory still answers, seconds: frame times and trajectory
/// times written by the same program may differ in their last digit.
const END_SLACK_S: f64 = 1e-6;

impl SpeedSource for TrajectorySpeed {
    fn at(&mut self, t_s: f64) -> Result<SpeedSample, SourceError> {
        let p = &self.points;
        let x0 = p[0].x_m;
        let last = p.len() - 1;
        if t_s.is_nan() {
            return Err(Box::new(NoSpeed {
                t_s,
                reason: "the time asked is not a number".into(),
            }));
        }
        if t_s <= p[0].t_s {
            return Ok(SpeedSample {
                speed_mps: p[0].speed_mps,
                odometer_m: 0.0,
            });
        }
        if t_s >= p[last].t_s {
            // Past its last point a trajectory knows nothing: holding the last speed with the
            // odometer frozen would stop the delay line with the valves as they were.
            if t_s > p[last].t_s + END_SLACK_S {
                return Err(Box::new(NoSpeed {
                    t_s,
                    reason: format!("the trajectory ends at t = {:.3} s", p[last].t_s),
                }));
            }
            return Ok(SpeedSample {
                speed_mps: p[last].speed_mps,
                odometer_m: p[last].x_m - x0,
            });
        }
        if p[self.cursor].t_s > t_s {
            self.cursor = 0;
        }
        while p[self.cursor + 1].t_s < t_s {
            self.cursor += 1;
        }
        let (a, b) = (p[self.cursor], p[self.cursor + 1]);
        let w = (t_s - a.t_s) / (b.t_s - a.t_s);
        Ok(SpeedSample {
            speed_mps: a.speed_mps + w * (b.speed_mps - a.speed_mps),
            odometer_m: a.x_m + w * (b.x_m - a.x_m) - x0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_speed_integrates_from_its_start() {
        let mut s = ConstantSpeed::new(2.0, 1.0).unwrap();
        assert_eq!(s.at(0.5).unwrap().odometer_m, 0.0);
        assert_eq!(s.at(3.0).unwrap().odometer_m, 4.0);
        assert_eq!(s.at(3.0).unwrap().speed_mps, 2.0);
        assert!(ConstantSpeed::new(-1.0, 0.0).is_err());
    }

    #[test]
    fn trajectory_interpolates_holds_before_and_ends_after() {
        let pt = |t_s, x_m, speed_mps| TrajectoryPoint { t_s, x_m, speed_mps };
        let mut s = TrajectorySpeed::new(vec![pt(0.0, 5.0, 0.0), pt(1.0, 6.0, 2.0), pt(2.0, 8.0, 2.0)]).unwrap();
        let at = |s: &mut TrajectorySpeed, t| {
            let v = s.at(t).unwrap();
            (v.odometer_m, v.speed_mps)
        };
        assert_eq!(at(&mut s, -1.0), (0.0, 0.0));
        assert_eq!(at(&mut s, 0.5), (0.5, 1.0));
        assert_eq!(at(&mut s, 1.5), (2.0, 2.0));
        // Going back in time is answered too (the cursor restarts).
        assert_eq!(at(&mut s, 0.5), (0.5, 1.0));
        assert_eq!(at(&mut s, 2.0), (3.0, 2.0));
        // Past the last point: no speed (the loop's no-speed fail-safe), never the last speed
        // with a frozen odometer.
        let e = s.at(9.0).unwrap_err();
        let no = e.downcast_ref::<NoSpeed>().expect("NoSpeed");
        assert_eq!(no.reason, "the trajectory ends at t = 2.000 s");
        assert!(s.at(f64::NAN).is_err());
        assert!(TrajectorySpeed::new(vec![]).is_err());
        assert!(TrajectorySpeed::new(vec![pt(0.0, 1.0, 0.0), pt(1.0, 0.5, 0.0)]).is_err());
        assert!(TrajectorySpeed::new(vec![pt(0.0, 1.0, 0.0), pt(0.0, 1.5, 0.0)]).is_err());
    }
}
