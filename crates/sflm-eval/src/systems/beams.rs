//! The beam sensors mapped into the wall: the IR barrier (§3.2, [`ir_map`]) and the 2-D LIDAR
//! (§3.3, [`lidar_map`]), each sample covering its cell of the sensor's grid or its footprint
//! ([`Protocol`]).

use super::votes::Votes;
use super::wall::{band_of, travel_cells, travel_m};
use super::{Protocol, SystemError, SystemMap};
use crate::WallGeometry;
use crate::recording::{Recording, RecordingError};

/// The IR receivers' vertical cells under [`Protocol::Paper`], in the order of `heights_m`:
/// from the midpoint to the receiver below to the midpoint to the one above, the lowest from
/// the band's bottom `lo` and the highest to its top `hi` (or from and to the receiver itself
/// if it lies outside the band).
pub(super) fn receiver_cells(heights_m: &[f64], (lo, hi): (f64, f64)) -> Vec<(f64, f64)> {
    let mut sorted: Vec<f64> = heights_m.to_vec();
    sorted.sort_by(f64::total_cmp);
    heights_m
        .iter()
        .map(|&h| {
            let i = sorted.partition_point(|&v| v < h);
            let below = sorted[..i].last().map_or(lo.min(h), |&b| 0.5 * (b + h));
            let above = sorted
                .get(i + 1..)
                .and_then(|s| s.first())
                .map_or(hi.max(h), |&a| 0.5 * (h + a));
            (below, above)
        })
        .collect()
}

/// The IR barrier's map under `protocol` (see the module docs).
pub fn ir_map(rec: &Recording, geometry: WallGeometry, protocol: Protocol) -> Result<SystemMap, SystemError> {
    let Some(ir) = rec.meta().sensors.ir_barrier.clone() else {
        return Err(RecordingError::Absent {
            path: rec.dir().join("meta.json"),
            key: "sensors.ir_barrier",
        }
        .into());
    };
    let samples = rec.ir_samples()?;
    let (lo, hi) = band_of(&geometry);
    let travel = travel_m(rec);
    let mut votes = Votes::new(geometry);
    match protocol {
        Protocol::Footprint => {
            let side = ir.spot_m * std::f64::consts::PI.sqrt() / 2.0;
            for s in &samples {
                for (&h, &blocked) in ir.heights_m.iter().zip(&s.blocked) {
                    votes.add_rect(
                        s.x_m - side / 2.0,
                        s.x_m + side / 2.0,
                        h - side / 2.0,
                        h + side / 2.0,
                        blocked,
                    );
                }
            }
        }
        Protocol::Paper => {
            let rows = receiver_cells(&ir.heights_m, (lo, hi));
            let xs: Vec<f64> = samples.iter().map(|s| s.x_m).collect();
            let columns = travel_cells(&xs, travel.max(0.0) / samples.len().max(1) as f64);
            for (s, &(x0, x1)) in samples.iter().zip(&columns) {
                for (&(y0, y1), &blocked) in rows.iter().zip(&s.blocked) {
                    votes.add_rect(x0, x1, y0, y1, blocked);
                }
            }
        }
    }
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: ir.heights_m.iter().filter(|&&h| (lo..=hi).contains(&h)).count() as f64,
        horizontal_res_per_m: if travel > 0.0 {
            samples.len() as f64 / travel
        } else {
            0.0
        },
    })
}

/// The LIDAR's map under `protocol` (see the module docs).
pub fn lidar_map(rec: &Recording, geometry: WallGeometry, protocol: Protocol) -> Result<SystemMap, SystemError> {
    let Some(lidar) = rec.meta().sensors.lidar.clone() else {
        return Err(RecordingError::Absent {
            path: rec.dir().join("meta.json"),
            key: "sensors.lidar",
        }
        .into());
    };
    let meta = rec.meta();
    let samples = rec.lidar_samples()?;
    let [px, py, pz] = lidar.position_m;
    let cam_z = meta.camera.position_m[2];
    let plane_z = cam_z + meta.scene.wall_distance_m - pz;
    let (near, far) = (
        cam_z + meta.scene.canopy_min_m - pz,
        cam_z + meta.scene.canopy_max_m - pz,
    );
    // Paper §3.3: "a cone with an aperture equal to the scanning resolution".
    let aperture = (360.0 / lidar.samples_per_rev as f64).to_radians();
    let mut votes = Votes::new(geometry);
    match protocol {
        Protocol::Footprint => {
            for s in &samples {
                let (sin, cos) = s.angle_deg.to_radians().sin_cos();
                if cos <= 0.05 {
                    continue;
                }
                let x = s.x_m + px;
                let z = s.range_m * cos;
                let (r, h, leaf) = if s.range_m > 0.0 && (near..=far).contains(&z) {
                    (s.range_m, py + s.range_m * sin, true)
                } else {
                    let r = plane_z / cos;
                    (r, py + r * sin, false)
                };
                let (w, hh) = (r * aperture, r * aperture / cos);
                votes.add_rect(x - w / 2.0, x + w / 2.0, h - hh / 2.0, h + hh / 2.0, leaf);
            }
        }
        Protocol::Paper => {
            let spr = lidar.samples_per_rev;
            // Each sample's beam on the scan's grid, and each beam's samples in time order.
            let mut beams: Vec<Vec<usize>> = vec![Vec::new(); spr];
            for (i, s) in samples.iter().enumerate() {
                let b = (s.angle_deg.rem_euclid(360.0) / 360.0 * spr as f64).round() as usize % spr;
                beams[b].push(i);
            }
            // Where beam `b` crosses the wall mid-plane, if it looks at the wall.
            let crossing = |b: i64| {
                let (sin, cos) = (aperture * b as f64).sin_cos();
                (cos > 0.05).then(|| py + plane_z * sin / cos)
            };
            let travel = travel_m(rec);
            let revolutions = samples.len().div_ceil(spr).max(1);
            for (b, members) in beams.iter().enumerate() {
                let Some(h) = crossing(b as i64) else {
                    continue;
                };
                // The wall height between the midpoints to the neighbour beams' crossings; a
                // neighbour that looks away from the wall mirrors the other one.
                let (below, above) = (crossing(b as i64 - 1), crossing(b as i64 + 1));
                let (y0, y1) = match (below, above) {
                    (Some(d), Some(u)) => (0.5 * (d + h), 0.5 * (h + u)),
                    (Some(d), None) => (0.5 * (d + h), h + 0.5 * (h - d)),
                    (None, Some(u)) => (h - 0.5 * (u - h), 0.5 * (h + u)),
                    (None, None) => continue,
                };
                let cos = (aperture * b as f64).cos();
                let xs: Vec<f64> = members.iter().map(|&i| samples[i].x_m + px).collect();
                let columns = travel_cells(&xs, travel.max(0.0) / revolutions as f64);
                for (&i, &(x0, x1)) in members.iter().zip(&columns) {
                    let s = &samples[i];
                    let leaf = s.range_m > 0.0 && (near..=far).contains(&(s.range_m * cos));
                    votes.add_rect(x0, x1, y0.min(y1), y0.max(y1), leaf);
                }
            }
        }
    }
    let (lo, hi) = band_of(&geometry);
    let vertical = (0..lidar.samples_per_rev)
        .filter(|&i| {
            let (sin, cos) = (360.0 * i as f64 / lidar.samples_per_rev as f64).to_radians().sin_cos();
            cos > 0.05 && (lo..=hi).contains(&(py + plane_z / cos * sin))
        })
        .count();
    let travel = travel_m(rec);
    let duration = match (rec.trajectory().first(), rec.trajectory().last()) {
        (Some(a), Some(b)) => b.t_s - a.t_s,
        _ => 0.0,
    };
    Ok(SystemMap {
        map: votes.to_map(),
        vertical_res: vertical as f64,
        horizontal_res_per_m: if travel > 0.0 {
            lidar.rate_hz * duration / travel
        } else {
            0.0
        },
    })
}
