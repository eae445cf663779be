//! The camera-based systems mapped into the wall: RGB-D (§3.4, [`rgbd_map`]) and SfLM (§3.5,
//! [`sflm_map`]), each frame owning the wall strip between the midpoints to its neighbours, its
//! pixels or cells projected through the pinhole to the wall mid-plane.

use std::collections::BTreeMap;

use image::RgbImage;
use sflm_core::{CanopyEstimator, CanopyState, CanopyThreshold, LumaView};

use super::votes::Votes;
use super::wall::band_of;
use super::{SystemError, SystemMap};
use crate::WallGeometry;
use crate::metrics::Confusion;
use crate::recording::Recording;

/// The pinhole from frame pixels (centres at integers) to the wall mid-plane.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pinhole {
    /// Focal length, pixels.
    pub(super) f: f64,
    /// Principal point x, pixels.
    pub(super) cx: f64,
    /// Principal point y, pixels.
    pub(super) cy: f64,
    /// World x of image +x (±1).
    pub(super) sx: f64,
    /// World y of image +y (±1).
    pub(super) sy: f64,
    /// Camera height, metres.
    pub(super) cam_y: f64,
    /// Camera to the wall mid-plane, metres.
    pub(super) d: f64,
}

impl Pinhole {
    pub(super) fn of(rec: &Recording) -> Self {
        let m = rec.meta();
        Self {
            f: m.camera.focal_px,
            cx: m.camera.cx_px,
            cy: m.camera.cy_px,
            sx: m.camera.image_x_sign,
            sy: m.camera.image_y_sign,
            cam_y: m.camera.position_m[1],
            d: m.scene.wall_distance_m,
        }
    }

    /// World x on the wall plane of image column `u` from camera position `x_cam`.
    fn x(&self, x_cam: f64, u: f64) -> f64 {
        x_cam + self.sx * (u - self.cx) * self.d / self.f
    }

    /// Height on the wall plane of image row `v`.
    fn y(&self, v: f64) -> f64 {
        self.cam_y + self.sy * (v - self.cy) * self.d / self.f
    }

    /// Image column seeing world x on the wall plane.
    fn u(&self, x_cam: f64, x: f64) -> f64 {
        self.cx + (x - x_cam) * self.f / (self.d * self.sx)
    }

    /// The wall rectangle of the image rectangle `[u0, u1] × [v0, v1]`, x clipped to `strip`.
    fn rect(&self, x_cam: f64, (u0, u1): (f64, f64), (v0, v1): (f64, f64), strip: (f64, f64)) -> [f64; 4] {
        let (xa, xb) = (self.x(x_cam, u0), self.x(x_cam, u1));
        let (ya, yb) = (self.y(v0), self.y(v1));
        [xa.min(xb).max(strip.0), xa.max(xb).min(strip.1), ya.min(yb), ya.max(yb)]
    }
}

/// The wall strip frame `k` owns: between the midpoints of its position and its neighbours'.
pub(super) fn strip(rec: &Recording, k: usize, last: usize) -> (f64, f64) {
    let t = rec.trajectory();
    let lo = if k == 0 {
        f64::NEG_INFINITY
    } else {
        (t[k - 1].x_m + t[k].x_m) / 2.0
    };
    let hi = if k >= last {
        f64::INFINITY
    } else {
        (t[k].x_m + t[k + 1].x_m) / 2.0
    };
    (lo, hi)
}

/// The RGB-D camera's map (footprint model in the module docs); `progress(1)` after each frame.
pub fn rgbd_map(
    rec: &Recording,
    geometry: WallGeometry,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<SystemMap, SystemError> {
    let meta = rec.meta();
    let pin = Pinhole::of(rec);
    let (w, h) = (meta.camera.width_px, meta.camera.height_px);
    let (near_mm, far_mm) = (meta.scene.canopy_min_m * 1000.0, meta.scene.canopy_max_m * 1000.0);
    let mut votes = Votes::new(geometry);
    let n = rec.frames();
    for k in 0..n {
        let depth = rec.rgbd_depth(k)?;
        let x_cam = rec.trajectory()[k].x_m;
        let s = strip(rec, k, n - 1);
        let (ua, ub) = (pin.u(x_cam, s.0.max(x_cam - 1e3)), pin.u(x_cam, s.1.min(x_cam + 1e3)));
        let u_lo = (ua.min(ub) - 0.5).ceil().max(0.0) as usize;
        let u_hi = ((ua.max(ub) + 0.5).floor().max(0.0) as usize).min(w - 1);
        for u in u_lo..=u_hi {
            for v in 0..h {
                let z = depth.get_pixel(u as u32, v as u32).0[0] as f64;
                let leaf = z > 0.0 && (near_mm..=far_mm).contains(&z);
                let [x0, x1, y0, y1] = pin.rect(
                    x_cam,
                    (u as f64 - 0.5, u as f64 + 0.5),
                    (v as f64 - 0.5, v as f64 + 0.5),
                    s,
                );
                votes.add_rect(x0, x1, y0, y1, leaf);
            }
        }
        progress(1);
    }
    let (lo, hi) = band_of(&geometry);
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: (hi - lo) * pin.f / pin.d,
        horizontal_res_per_m: pin.f / pin.d,
        scored: None,
    })
}

/// How SfLM is run on a recording: the core's [`sflm_core::SflmProfile`] (the paper's profile
/// by default; the bench scores invalid cells as no leaf).
pub type SflmOptions = sflm_core::SflmProfile;

/// Counters of an SfLM run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SflmStats {
    /// Pairs matched.
    pub pairs: usize,
    /// Frames left unmeasured: standing still, no later frame to pair with, or a plan the band
    /// cannot hold (the frames no longer overlap enough).
    pub skipped: usize,
    /// Largest frame gap used.
    pub max_gap: usize,
    /// The per-pixel canopy (depth, colour and opening) of each matched frame A over the band,
    /// against the frame's leaf truth (`gt/`), when the profile decides pixels.
    pub pixels: Option<Confusion>,
}

/// SfLM's map (footprint model in the module docs): the profile's [`CanopyEstimator`] on frame
/// `k` and frame `k + gap` (luma; with [`sflm_core::SflmProfile::both_sides`] frame `k − gap`
/// too), the band centred, search and gap from [`sflm_core::SearchPlanner`] at the frame's
/// speed, baseline from the trajectory, canopy threshold `scene.canopy_min_m ..=
/// canopy_max_m`; `progress(1)` after each frame.
pub fn sflm_map(
    rec: &Recording,
    geometry: WallGeometry,
    options: &SflmOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(SystemMap, SflmStats), SystemError> {
    let meta = rec.meta();
    let pin = Pinhole::of(rec);
    let (w, h) = (meta.camera.width_px, meta.camera.height_px);
    let direction = meta.scene.direction;
    let core = |frame_a, frame_b| {
        move |source| SystemError::Core {
            frame_a,
            frame_b,
            source,
        }
    };
    let mut estimator = CanopyEstimator::new(*options, direction).map_err(core(0, 0))?;
    let grid = estimator.grid(w, h).map_err(core(0, 0))?;
    let threshold = CanopyThreshold::new(meta.scene.canopy_min_m, meta.scene.canopy_max_m).map_err(core(0, 0))?;
    let planner = estimator
        .planner(meta.camera.focal_px, threshold, w)
        .map_err(core(0, 0))?;
    let interval_s = 1.0 / meta.camera.fps;
    let traj = rec.trajectory();
    let n = rec.frames();
    // Each frame is decoded once: its luma, and its colours too when the profile reads them.
    type Decoded = (Vec<u8>, Option<RgbImage>);
    let mut cache: BTreeMap<usize, Decoded> = BTreeMap::new();
    let load = |k: usize, cache: &mut BTreeMap<usize, Decoded>| -> Result<(), SystemError> {
        if let std::collections::btree_map::Entry::Vacant(slot) = cache.entry(k) {
            let rgb = rec.frame(k)?;
            let mut buf = vec![0; rgb.as_raw().len() / 3];
            sflm_core::rgb_to_luma(rgb.as_raw(), &mut buf);
            slot.insert((buf, options.reads_colour().then_some(rgb)));
        }
        Ok(())
    };
    let mut votes = Votes::new(geometry);
    let mut stats = SflmStats::default();
    let mut last_paired = 0;
    let mut owners: Vec<(usize, usize)> = Vec::new();
    // First pass: which frames pair with which (the last paired frame owns the end of the pass).
    for (k, pose) in traj.iter().enumerate() {
        if pose.speed_mps <= 1e-6 {
            continue;
        }
        let Ok(plan) = planner.plan(pose.speed_mps, interval_s) else {
            continue;
        };
        if k + plan.gap_frames < n {
            owners.push((k, plan.gap_frames));
            last_paired = k;
        }
    }
    stats.skipped = n - owners.len();
    for &(k, gap) in &owners {
        let plan = planner.plan(traj[k].speed_mps, interval_s).map_err(core(k, k + gap))?;
        // With `both_sides`, frame k − gap too (when the pass has it).
        let before = (options.both_sides && k >= gap).then(|| k - gap);
        cache.retain(|&i, _| i >= before.unwrap_or(k));
        load(k, &mut cache)?;
        load(k + gap, &mut cache)?;
        if let Some(i) = before {
            load(i, &mut cache)?;
        }
        let (Some((a, rgb)), Some((b, _))) = (cache.get(&k), cache.get(&(k + gap))) else {
            continue;
        };
        let other = match before.and_then(|i| cache.get(&i)) {
            Some((o, _)) => Some(LumaView::new(o, w, h).map_err(core(k, k - gap))?),
            None => None,
        };
        let a = LumaView::new(a, w, h).map_err(core(k, k + gap))?;
        let b = LumaView::new(b, w, h).map_err(core(k, k + gap))?;
        estimator.match_pair(&a, &b, plan.search).map_err(core(k, k + gap))?;
        let baseline = traj[k + gap].x_m - traj[k].x_m;
        let rgb = rgb.as_ref().map(|r| r.as_raw().as_slice());
        estimator
            .classify(
                &a,
                &b,
                meta.camera.focal_px,
                baseline,
                threshold,
                rgb,
                other.as_ref().map(|o| (o, traj[k].x_m - traj[k - gap].x_m)),
            )
            .map_err(core(k, k + gap))?;
        if let (Some(px), Some((_, x0, bw, _))) = (estimator.canopy_pixels(), estimator.labels()) {
            let truth = rec.leaf_mask(k)?;
            let c = stats.pixels.get_or_insert_with(Confusion::default);
            for (y, row) in px.chunks_exact(bw).enumerate() {
                for (i, &p) in row.iter().enumerate() {
                    c.count(p != 0, truth.get_pixel((x0 + i) as u32, y as u32).0[0] >= 128);
                }
            }
        }
        let canopy = estimator.canopy();
        stats.pairs += 1;
        stats.max_gap = stats.max_gap.max(gap);
        // Frames that are not paired leave their strip to the paired neighbours.
        let mut s = strip(rec, k, last_paired);
        if k == owners[0].0 {
            s.0 = f64::NEG_INFINITY;
        }
        let x_cam = traj[k].x_m;
        let g = canopy.geometry();
        let (hx, hy) = (grid.pitch_x_px as f64 / 2.0, grid.pitch_y_px as f64 / 2.0);
        for col in 0..g.cols {
            // Matcher coordinates: pixel i covers [i, i + 1); the recording's centres are at i.
            let uc = (g.first_x_px + col as f32 * g.pitch_x_px) as f64 - 0.5;
            let (xa, xb) = (pin.x(x_cam, uc - hx), pin.x(x_cam, uc + hx));
            if xa.max(xb) <= s.0 || xa.min(xb) >= s.1 {
                continue;
            }
            for row in 0..g.rows {
                let vc = (g.first_y_px + row as f32 * g.pitch_y_px) as f64 - 0.5;
                let leaf = canopy.state(col, row) == CanopyState::Canopy;
                let [x0, x1, y0, y1] = pin.rect(x_cam, (uc - hx, uc + hx), (vc - hy, vc + hy), s);
                votes.add_rect(x0, x1, y0, y1, leaf);
            }
        }
        progress(1);
    }
    progress(stats.skipped);
    let (lo, hi) = band_of(&geometry);
    let strips_in_band = (0..grid.rows)
        .filter(|&row| {
            let v = (grid.first_y_px + row as f32 * grid.pitch_y_px) as f64 - 0.5;
            (lo..=hi).contains(&pin.y(v))
        })
        .count();
    Ok((
        SystemMap {
            map: votes.to_map(),
            vertical_res: strips_in_band as f64,
            horizontal_res_per_m: pin.f / (pin.d * grid.pitch_x_px as f64),
            scored: None,
        },
        stats,
    ))
}
