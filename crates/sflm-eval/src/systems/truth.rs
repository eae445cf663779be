//! The ground truths a system is scored against: the simulator's exact wall map
//! ([`exact_truth`]) and the paper's, segmented from a panorama of the frames ([`paper_truth`]).

use image::GrayImage;
use sflm_core::{Band, Confidence, MatchConfig, Refinements, SearchPlanner, SearchRange};

use super::SystemError;
use super::camera::Pinhole;
use super::wall::{crop, travel_m};
use crate::recording::Recording;
use crate::{PanoramaBuilder, PanoramaParams, SegmentParams, WallGeometry, WallMap, segment_leaves};

/// The exact ground truth (`gt_wall.png`) over the evaluation geometry.
pub fn exact_truth(rec: &Recording, geometry: WallGeometry) -> Result<WallMap, SystemError> {
    Ok(crop(&rec.gt_wall()?, geometry))
}

/// The paper's ground truth (§3.1) over the evaluation geometry: the panorama of the pass's
/// central bands, each placed by the displacement measured between the pair (sub-pixel
/// projection matcher with confidence tests, so that displacements of 1–2 px at low speed are
/// not rounded), blurred 11×11 and segmented by [`segment_leaves`]. The panorama is aligned with
/// the wall by the cart positions: its column `pp + D_k` (`pp` the principal point's column in
/// wall order, `D_k` frame `k`'s position) is `x_0 + D_k / s`, one scale `s = D_last / (x_last −
/// x_0)` pixels per metre for the whole pass; rows map to heights through the pinhole at the wall
/// mid-plane. Each wall cell takes the mask's pixel nearest its centre; outside the panorama,
/// no leaf. `progress(1)` after each frame. Returns the map and the panorama's mask.
pub fn paper_truth(
    rec: &Recording,
    geometry: WallGeometry,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(WallMap, GrayImage), SystemError> {
    let meta = rec.meta();
    let pin = Pinhole::of(rec);
    let traj = rec.trajectory();
    let (w, h) = (meta.camera.width_px, meta.camera.height_px);
    let band = Band::default();
    let room =
        SearchPlanner::room_px(&band, w, sflm_core::Direction::Leftward).map_err(|source| SystemError::Core {
            frame_a: 0,
            frame_b: 0,
            source,
        })?;
    // The largest image displacement of the pass between consecutive frames, at the canopy's
    // near edge, with 15 % to spare.
    let step_max = traj.windows(2).map(|p| p[1].x_m - p[0].x_m).fold(0.0, f64::max);
    let max_shift = ((meta.camera.focal_px * step_max / meta.scene.canopy_min_m) * 1.15).ceil() as usize + 2;
    let max_shift = max_shift.clamp(4, room.min(1023));
    let params = PanoramaParams {
        direction: meta.scene.direction,
        matching: MatchConfig {
            band,
            search: SearchRange::new(0, max_shift).map_err(|source| SystemError::Core {
                frame_a: 0,
                frame_b: 0,
                source,
            })?,
            refine: Refinements::full(Confidence::PROJECTION),
            ..MatchConfig::default()
        },
        ..PanoramaParams::default()
    };
    let mut builder = PanoramaBuilder::new(params)?;
    for k in 0..rec.frames() {
        builder.push(&rec.frame(k)?)?;
        progress(1);
    }
    let pano = builder.finish()?;
    let mask = segment_leaves(&pano.image, &SegmentParams::default())?;
    let travel = travel_m(rec);
    let d_last = pano.positions_px.last().copied().unwrap_or(0.0);
    if !(travel > 0.0 && d_last > 0.0) {
        return Err(SystemError::Unusable {
            what: format!("the panorama did not advance (measured {d_last} px over {travel} m)"),
        });
    }
    let scale = d_last / travel;
    let mirrored = meta.scene.direction == sflm_core::Direction::Rightward;
    let pp = if mirrored { w as f64 - 1.0 - pin.cx } else { pin.cx };
    let x0 = traj.first().map_or(0.0, |p| p.x_m);
    let mut out = WallMap::new(geometry);
    let (pw, ph) = (mask.width() as f64, mask.height() as f64);
    for row in 0..geometry.height_px {
        let (_, y) = geometry.centre_m(0, row);
        let v = (pin.cy + (y - pin.cam_y) * pin.f / (pin.d * pin.sy)).round();
        if !(v >= 0.0 && v < ph.min(h as f64)) {
            continue;
        }
        for col in 0..geometry.width_px {
            let (x, _) = geometry.centre_m(col, row);
            let u = (pp + (x - x0) * scale).round();
            if u >= 0.0 && u < pw && mask.get_pixel(u as u32, v as u32).0[0] >= 128 {
                out.set(col, row, true);
            }
        }
    }
    Ok((out, mask))
}
