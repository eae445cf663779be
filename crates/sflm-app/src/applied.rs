//! The as-applied map (`sflm run --applied FILE.geojson`): where each nozzle sprayed.
//!
//! One GeoJSON (RFC 7946) Feature per nozzle-on segment: a LineString along the travel, in
//! WGS 84 longitude/latitude, with the nozzle's number, its height band on the wall, the mean
//! duty, the times and the positions along the row as properties. QGIS and farm management
//! software open it as it is.
//!
//! **Where a segment lies.** A nozzle at odometer `o` sprays the wall the camera saw at
//! `o − offset_m` (the delay line's convention), and the GPS antenna is taken to be at the
//! camera: so a segment's points are the GPS track interpolated, by odometer, at the nozzle's
//! odometer range minus the offset. Odometer and fixes come from the same run (the fused speed
//! source); a segment outside the track's odometer range is clamped to its ends.
//!
//! **Without a GPS** there are no coordinates: each Feature has a `null` geometry (valid
//! GeoJSON) and the positions along the row in metres (`from_m`, `to_m`), and the collection
//! says so in its `sflm` member.
//!
//! **Marks.** Each `mark TEXT` the operator dropped (from the live monitor) is a Feature too: a
//! Point where the camera (the antenna) was when the mark was applied, with `mark` (the text),
//! `at_m` (the odometer) and `time_s`; `null` geometry without a GPS.

use std::path::Path;

use crate::{Context, Result};
use sflm_control::GeoFix;

/// One nozzle-on segment.
#[derive(Debug, Clone, PartialEq)]
struct Segment {
    nozzle: usize,
    t0_s: f64,
    t1_s: f64,
    from_m: f64,
    to_m: f64,
    /// Duty × distance, for the mean duty.
    duty_m: f64,
}

/// A mark the operator dropped: its text, when and where along the row.
#[derive(Debug, Clone, PartialEq)]
struct Mark {
    t_s: f64,
    odometer_m: f64,
    text: String,
}

/// The segments of a run and the GPS track to place them.
#[derive(Debug, Clone)]
pub struct AppliedMap {
    offset_m: f64,
    heights_m: Vec<Option<(f64, f64)>>,
    /// Per nozzle, the open segment: `(t0, odometer0, duty × distance so far)`.
    open: Vec<Option<(f64, f64, f64)>>,
    last: Option<(f64, f64, Vec<f32>)>,
    segments: Vec<Segment>,
    marks: Vec<Mark>,
    /// `(odometer, lon, lat)`, odometer non-decreasing.
    track: Vec<(f64, f64, f64)>,
}

impl AppliedMap {
    /// A map for nozzles `offset_m` behind the camera; `heights_m[i]` is nozzle `i + 1`'s height
    /// band on the wall, if known.
    pub fn new(offset_m: f64, heights_m: Vec<Option<(f64, f64)>>) -> Self {
        let n = heights_m.len();
        Self {
            offset_m,
            heights_m,
            open: vec![None; n],
            last: None,
            segments: Vec::new(),
            marks: Vec::new(),
            track: Vec::new(),
        }
    }

    /// A GPS fix at odometer `odometer_m`.
    pub fn push_fix(&mut self, odometer_m: f64, fix: GeoFix) {
        if !(odometer_m.is_finite() && fix.lat_deg.is_finite() && fix.lon_deg.is_finite()) {
            return;
        }
        if self.track.last().is_some_and(|&(o, _, _)| odometer_m < o) {
            return;
        }
        self.track.push((odometer_m, fix.lon_deg, fix.lat_deg));
    }

    /// From `t_s` and `odometer_m` on, the nozzles apply `states`.
    pub fn push(&mut self, t_s: f64, odometer_m: f64, states: &[f32]) {
        if let Some((t0, o0, held)) = &self.last {
            let dx = (odometer_m - o0).max(0.0);
            for (i, &s) in held.iter().enumerate().take(self.open.len()) {
                if let Some(seg) = self.open[i].as_mut() {
                    seg.2 += s as f64 * dx;
                }
                let now_on = states.get(i).is_some_and(|&v| v > 0.0);
                match (self.open[i], s > 0.0, now_on) {
                    (None, _, true) => self.open[i] = Some((t_s, odometer_m, 0.0)),
                    (Some((ts, os, duty_m)), _, false) => {
                        self.segments.push(Segment {
                            nozzle: i,
                            t0_s: ts,
                            t1_s: t_s,
                            from_m: os - self.offset_m,
                            to_m: odometer_m - self.offset_m,
                            duty_m,
                        });
                        self.open[i] = None;
                    }
                    _ => {}
                }
            }
            let _ = t0;
        } else {
            for (i, &s) in states.iter().enumerate().take(self.open.len()) {
                if s > 0.0 {
                    self.open[i] = Some((t_s, odometer_m, 0.0));
                }
            }
        }
        self.last = Some((t_s, odometer_m, states.to_vec()));
    }

    /// The operator's mark `text`, applied at `t_s` with the odometer at `odometer_m`.
    pub fn push_mark(&mut self, t_s: f64, odometer_m: f64, text: &str) {
        self.marks.push(Mark {
            t_s,
            odometer_m,
            text: text.to_string(),
        });
    }

    /// Closes the segments still open at the end of the run.
    pub fn finish(&mut self) {
        if let Some((t, o, _)) = self.last.clone() {
            let closed = vec![0.0; self.open.len()];
            self.push(t, o, &closed);
        }
    }

    /// Nozzle-on segments so far.
    pub fn segments(&self) -> usize {
        self.segments.len()
    }

    /// True when positions come from a GPS.
    pub fn has_gps(&self) -> bool {
        !self.track.is_empty()
    }

    /// `(lon, lat)` at odometer `o`, interpolated in the track (clamped to its ends).
    fn position(&self, o: f64) -> Option<(f64, f64)> {
        let t = &self.track;
        let first = t.first()?;
        if o <= first.0 {
            return Some((first.1, first.2));
        }
        let i = t.partition_point(|p| p.0 <= o);
        if i >= t.len() {
            let l = t[t.len() - 1];
            return Some((l.1, l.2));
        }
        let (a, b) = (t[i - 1], t[i]);
        let f = if b.0 > a.0 { (o - a.0) / (b.0 - a.0) } else { 0.0 };
        Some((a.1 + f * (b.1 - a.1), a.2 + f * (b.2 - a.2)))
    }

    /// The FeatureCollection.
    pub fn to_geojson(&self) -> serde_json::Value {
        let mut features: Vec<serde_json::Value> = self
            .segments
            .iter()
            .map(|s| {
                let geometry = if self.has_gps() {
                    // The camera (antenna) was at `from_m` when it saw what the nozzle sprayed.
                    let mut coords: Vec<[f64; 2]> = Vec::new();
                    let mut push = |o: f64| {
                        if let Some((lon, lat)) = self.position(o) {
                            coords.push([lon, lat]);
                        }
                    };
                    push(s.from_m);
                    for &(o, _, _) in self.track.iter().filter(|p| p.0 > s.from_m && p.0 < s.to_m) {
                        push(o);
                    }
                    push(s.to_m);
                    serde_json::json!({ "type": "LineString", "coordinates": coords })
                } else {
                    serde_json::Value::Null
                };
                let length = (s.to_m - s.from_m).max(0.0);
                let (bottom, top) = self.heights_m[s.nozzle].map_or((None, None), |(b, t)| (Some(b), Some(t)));
                serde_json::json!({
                    "type": "Feature",
                    "geometry": geometry,
                    "properties": {
                        "nozzle": s.nozzle + 1,
                        "height_bottom_m": bottom,
                        "height_top_m": top,
                        "duty": if length > 0.0 { s.duty_m / length } else { 1.0 },
                        "from_m": s.from_m,
                        "to_m": s.to_m,
                        "length_m": length,
                        "start_s": s.t0_s,
                        "end_s": s.t1_s,
                    }
                })
            })
            .collect();
        features.extend(self.marks.iter().map(|m| {
            let geometry = match self.position(m.odometer_m) {
                Some((lon, lat)) => serde_json::json!({ "type": "Point", "coordinates": [lon, lat] }),
                None => serde_json::Value::Null,
            };
            serde_json::json!({
                "type": "Feature",
                "geometry": geometry,
                "properties": { "mark": m.text, "at_m": m.odometer_m, "time_s": m.t_s }
            })
        }));
        serde_json::json!({
            "type": "FeatureCollection",
            "sflm": {
                "positions": if self.has_gps() {
                    "WGS 84 longitude, latitude from the GPS track, at the wall each nozzle sprayed"
                } else {
                    "no GPS: no coordinates; from_m and to_m are positions along the row in metres"
                },
                "nozzle_offset_m": self.offset_m,
            },
            "features": features,
        })
    }

    /// Writes the FeatureCollection to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(&self.to_geojson()).context("the as-applied map")?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fix(lon: f64, lat: f64) -> GeoFix {
        GeoFix {
            lat_deg: lat,
            lon_deg: lon,
            course_deg: None,
        }
    }

    #[test]
    fn segments_follow_the_states_at_the_wall_the_nozzle_sprayed() {
        let mut m = AppliedMap::new(0.5, vec![Some((0.8, 1.0)), None]);
        // 1 m/s; nozzle 1 open from odometer 1.0 to 2.0, nozzle 2 half duty from 1.5 to the end.
        for k in 0..=40 {
            let o = k as f64 * 0.1;
            let n1 = if (1.0..2.0).contains(&(o + 1e-9)) { 1.0 } else { 0.0 };
            let n2 = if o >= 1.5 - 1e-9 { 0.5 } else { 0.0 };
            m.push(o, o, &[n1, n2]);
        }
        m.finish();
        assert_eq!(m.segments(), 2);
        let g = m.to_geojson();
        let f = g["features"].as_array().unwrap();
        let p0 = &f[0]["properties"];
        assert_eq!(p0["nozzle"], 1);
        assert!((p0["from_m"].as_f64().unwrap() - 0.5).abs() < 1e-9);
        assert!((p0["to_m"].as_f64().unwrap() - 1.5).abs() < 1e-9);
        assert!((p0["duty"].as_f64().unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(p0["height_bottom_m"], 0.8);
        let p1 = &f[1]["properties"];
        assert_eq!(p1["nozzle"], 2);
        assert!((p1["duty"].as_f64().unwrap() - 0.5).abs() < 1e-9);
        assert!(p1["height_top_m"].is_null());
        // No GPS: null geometries, and the collection says so.
        assert!(f[0]["geometry"].is_null());
        assert!(g["sflm"]["positions"].as_str().unwrap().starts_with("no GPS"));
    }

    #[test]
    fn with_a_track_each_segment_is_a_line_string_along_it() {
        let mut m = AppliedMap::new(0.5, vec![None]);
        // Due east along a row: 1e-5 degrees of longitude per metre.
        for k in 0..=10 {
            m.push_fix(k as f64, fix(3.0 + k as f64 * 1e-5, 43.0));
        }
        m.push(0.0, 2.5, &[1.0]);
        m.push(1.0, 5.5, &[0.0]);
        m.finish();
        let g = m.to_geojson();
        let geom = &g["features"][0]["geometry"];
        assert_eq!(geom["type"], "LineString");
        let c = geom["coordinates"].as_array().unwrap();
        // From wall 2.0 m to 5.0 m: the ends and the fixes at 3 and 4 m between.
        assert_eq!(c.len(), 4);
        let lon = |i: usize| c[i][0].as_f64().unwrap();
        assert!((lon(0) - 3.000_02).abs() < 1e-12 && (lon(3) - 3.000_05).abs() < 1e-12);
        assert!(c.iter().all(|p| p[1].as_f64() == Some(43.0)));
        assert!(g["sflm"]["positions"].as_str().unwrap().starts_with("WGS 84"));
        // A mark: a Point where the camera was (no nozzle offset), after the segments.
        m.push_mark(0.5, 3.5, "row 12: missing vines");
        let g = m.to_geojson();
        let mark = &g["features"][1];
        assert_eq!(mark["geometry"]["type"], "Point");
        let c = mark["geometry"]["coordinates"].as_array().unwrap();
        assert!((c[0].as_f64().unwrap() - 3.000_035).abs() < 1e-12 && c[1].as_f64() == Some(43.0));
        assert_eq!(mark["properties"]["mark"], "row 12: missing vines");
        assert_eq!(mark["properties"]["at_m"], 3.5);
        assert_eq!(mark["properties"]["time_s"], 0.5);
        // Without a GPS, a mark has no geometry but its place along the row.
        let mut bare = AppliedMap::new(0.5, vec![None]);
        bare.push_mark(1.0, 2.0, "stone");
        let f = &bare.to_geojson()["features"][0];
        assert!(f["geometry"].is_null());
        assert_eq!(f["properties"]["at_m"], 2.0);
        // Fixes going backwards or not finite are ignored.
        m.push_fix(1.0, fix(0.0, 0.0));
        m.push_fix(20.0, fix(f64::NAN, 0.0));
        assert_eq!(m.track.len(), 11);
    }
}
