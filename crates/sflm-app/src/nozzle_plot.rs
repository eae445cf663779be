//! The nozzle timeline of `sflm run --report DIR` (`nozzles.png`), the paper's Figs. 17–18: one
//! lane per nozzle, filled where it was open, against time or distance, each lane labelled with
//! the product it saved against continuous spraying.
//!
//! [`Timeline`] keeps, per nozzle, only the changes of its state, so a pass of hours at constant
//! states holds one entry per nozzle, beside the run's [`SprayStats`] (open time and distance,
//! zero-order hold), which it records from the same samples: the savings the plot prints are
//! the report's.

use crate::{Context, Result, ensure};
use image::RgbImage;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use sflm_control::SprayStats;

/// Steps a duty is stored to in the lanes (a PWM valve's resolution is coarser): changes smaller
/// than `1 / DUTY_STEPS` are not stored, so a proportional duty that wavers by rounding noise does
/// not grow a lane every frame. Open totals are accumulated from the exact values.
pub const DUTY_STEPS: f32 = 256.0;

/// Colour of a fully open nozzle in the plot; a duty is drawn as that fraction of it over white.
pub const PLOT_OPEN: [u8; 3] = [0, 110, 210];
/// Colour of a lane where its nozzle is closed.
pub const PLOT_CLOSED: [u8; 3] = [236, 236, 236];

/// The x axis of [`timeline_plot`], and what a saving is measured by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Seconds since the first sample.
    Time,
    /// Metres of odometer (product per metre of row is what a grower pays for).
    Distance,
}

/// A nozzle's state from one sample on, until its next change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Change {
    /// Time of the sample, seconds.
    pub t_s: f64,
    /// Odometer at the sample, metres.
    pub odometer_m: f64,
    /// The state from then on: 0 closed, 1 open, a duty in between (to `1 / DUTY_STEPS`).
    pub value: f32,
}

/// Every nozzle's state changes over a pass, and its open time and distance.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    lanes: Vec<Vec<Change>>,
    first: Option<(f64, f64)>,
    last: Option<(f64, f64)>,
    stats: SprayStats,
}

fn quantise(v: f32) -> f32 {
    (v * DUTY_STEPS).round() / DUTY_STEPS
}

impl Timeline {
    /// A timeline of `nozzles` nozzles, nothing recorded yet.
    pub fn new(nozzles: usize) -> Self {
        Self {
            lanes: vec![Vec::new(); nozzles],
            first: None,
            last: None,
            stats: SprayStats::new(nozzles),
        }
    }

    /// Records that from `t_s` and `odometer_m` on the nozzles apply `states` (index 0 for
    /// nozzle 1), into the statistics ([`SprayStats::record`]: times or odometers that go
    /// backwards add nothing, states are clamped to `0..=1`, a slice of another length is read
    /// as far as both go) and the lanes, which grow only when a (quantised) state changes.
    pub fn push(&mut self, t_s: f64, odometer_m: f64, states: &[f32]) {
        self.stats.record(t_s, odometer_m, states);
        self.first.get_or_insert((t_s, odometer_m));
        self.last = Some((t_s, odometer_m));
        for (lane, &s) in self.lanes.iter_mut().zip(states) {
            let value = quantise(s.clamp(0.0, 1.0));
            if lane.last().is_none_or(|c| c.value != value) {
                lane.push(Change { t_s, odometer_m, value });
            }
        }
    }

    /// Open time and distance per nozzle and the savings, of everything pushed.
    pub fn stats(&self) -> &SprayStats {
        &self.stats
    }

    /// Number of nozzles.
    pub fn nozzles(&self) -> usize {
        self.lanes.len()
    }

    /// The changes of nozzle index `nozzle` (0 for nozzle 1), in order; empty for a nozzle that
    /// does not exist.
    pub fn lane(&self, nozzle: usize) -> &[Change] {
        self.lanes.get(nozzle).map_or(&[], Vec::as_slice)
    }

    /// `(t_s, odometer_m)` of the first and the last sample, if any.
    pub fn span(&self) -> Option<((f64, f64), (f64, f64))> {
        self.first.zip(self.last)
    }

    /// Saving of nozzle index `nozzle` against continuous spraying, `0..=1`, by `axis`.
    pub fn saving(&self, nozzle: usize, axis: Axis) -> f64 {
        match axis {
            Axis::Time => self.stats.saving_by_time(nozzle),
            Axis::Distance => self.stats.saving_by_distance(nozzle),
        }
    }

    /// Saving of the whole boom by `axis`.
    pub fn overall_saving(&self, axis: Axis) -> f64 {
        match axis {
            Axis::Time => self.stats.overall_by_time(),
            Axis::Distance => self.stats.overall_by_distance(),
        }
    }
}

use sflm_plot::draw_fitted;
pub use sflm_plot::{MAX_PLOT_PX, MIN_PLOT_PX};

/// Colour of a lane at `value` (0 closed … 1 open).
pub fn lane_colour(value: f32) -> [u8; 3] {
    let v = value.clamp(0.0, 1.0);
    if v == 0.0 {
        return PLOT_CLOSED;
    }
    std::array::from_fn(|k| (v * PLOT_OPEN[k] as f32 + (1.0 - v) * 255.0).round() as u8)
}

/// The timeline as a picture, `width × height` pixels: one lane per nozzle, nozzle 1 at the
/// bottom; filled [`PLOT_OPEN`] where open, a paler shade for a duty, [`PLOT_CLOSED`] where
/// closed; x the time (s) or the distance (m) since the first sample; each lane labelled on the
/// left with its number and on the right with its saving by `axis`. The title gives the boom's
/// saving; `subject`, on the line under it, what the pass was (input, preset, speed, profile, as
/// the caller words it); a legend under that shows the colours of the states the lanes hold.
pub fn timeline_plot(timeline: &Timeline, axis: Axis, subject: &str, width: u32, height: u32) -> Result<RgbImage> {
    for (name, v) in [("width", width), ("height", height)] {
        ensure!(
            (MIN_PLOT_PX..=MAX_PLOT_PX).contains(&v),
            "invalid plot {name} {v} px (expected {MIN_PLOT_PX} ..= {MAX_PLOT_PX})"
        );
    }
    sflm_plot::ensure_font().context("the shipped font")?;
    let err = |e: &dyn std::fmt::Display| crate::err!("drawing the nozzle timeline: {e}");
    let n = timeline.nozzles().max(1);
    let ((t0, x0), (t1, x1)) = timeline.span().unwrap_or(((0.0, 0.0), (0.0, 0.0)));
    let (start, end) = match axis {
        Axis::Time => (t0, t1),
        Axis::Distance => (x0, x1),
    };
    let x_of = |c: &Change| match axis {
        Axis::Time => c.t_s - start,
        Axis::Distance => c.odometer_m - start,
    };
    let x_max = if end > start { end - start } else { 1.0 };
    let (unit_name, by) = match axis {
        Axis::Time => ("time (s)", "time"),
        Axis::Distance => ("distance (m)", "distance"),
    };

    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let scale = (height.min(width) as f64 / 480.0).clamp(0.6, 4.0);
        let font = |size: f64| ("sans-serif", size).into_font();
        let title = format!(
            "Nozzles open along the pass by {by}: the boom saves {:.0} % against continuous spraying",
            100.0 * timeline.overall_saving(axis)
        );
        let line_px = |v: f64| (v * scale).round() as u32;
        let (head, body) = root.split_vertically(line_px(30.0) + 2 * line_px(22.0));
        let (title_area, rest) = head.split_vertically(line_px(30.0));
        let (subject_area, legend_area) = rest.split_vertically(line_px(22.0));
        let centre = (width / 2) as i32;
        draw_fitted(&title_area, &title, 17.0 * scale, centre).map_err(|e| err(&e))?;
        draw_fitted(&subject_area, subject, 13.0 * scale, centre).map_err(|e| err(&e))?;
        // The legend: only the states the lanes hold (closed is every lane's ground).
        let values = || (0..timeline.nozzles()).flat_map(|i| timeline.lane(i).iter().map(|c| c.value));
        // Each entry: its swatch's colours side by side, and what they mean.
        let mut entries: Vec<(Vec<[u8; 3]>, &str)> = Vec::new();
        if values().any(|v| v >= 1.0) {
            entries.push((vec![PLOT_OPEN], "open"));
        }
        if values().any(|v| v > 0.0 && v < 1.0) {
            let duties = [0.25, 0.5, 0.75].map(lane_colour).to_vec();
            entries.push((duties, "part open: duty ¼, ½, ¾ (the paler, the less)"));
        }
        entries.push((vec![PLOT_CLOSED], "closed"));
        let swatch = line_px(12.0) as i32;
        let style = font(12.0 * scale).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
        let swatch_w = |colours: &[[u8; 3]]| 2 * swatch * colours.len() as i32;
        let widths: Vec<i32> = entries
            .iter()
            .map(|(colours, text)| {
                let (w, _) = legend_area.estimate_text_size(text, &style).unwrap_or((0, 0));
                swatch_w(colours) + line_px(6.0) as i32 + w as i32 + line_px(18.0) as i32
            })
            .collect();
        let mut x = centre - widths.iter().sum::<i32>() / 2;
        let y = line_px(11.0) as i32;
        for ((colours, text), w) in entries.iter().zip(&widths) {
            for (k, &[r, g, b]) in colours.iter().enumerate() {
                let left = x + 2 * swatch * k as i32;
                let corners = [(left, y - swatch / 2), (left + 2 * swatch, y + swatch / 2)];
                legend_area
                    .draw(&Rectangle::new(corners, RGBColor(r, g, b).filled()))
                    .map_err(|e| err(&e))?;
            }
            let corners = [(x, y - swatch / 2), (x + swatch_w(colours), y + swatch / 2)];
            legend_area
                .draw(&Rectangle::new(corners, RGBColor(150, 150, 150).stroke_width(1)))
                .map_err(|e| err(&e))?;
            legend_area
                .draw(&Text::new(
                    *text,
                    (x + swatch_w(colours) + line_px(6.0) as i32, y),
                    style.clone(),
                ))
                .map_err(|e| err(&e))?;
            x += w;
        }
        let right_px = (96.0 * scale) as i32;
        let mut chart = ChartBuilder::on(&body)
            .margin((10.0 * scale) as u32)
            .margin_right(right_px as u32)
            .x_label_area_size((36.0 * scale) as u32)
            .y_label_area_size((70.0 * scale) as u32)
            .build_cartesian_2d(0.0..x_max, 0.0..n as f64)
            .map_err(|e| err(&e))?;
        // Lanes: a thin white gap between them.
        let gap = 0.08;
        for i in 0..timeline.nozzles() {
            let (lo, hi) = (i as f64 + gap, i as f64 + 1.0 - gap);
            let lane = timeline.lane(i);
            let rgb = |c: [u8; 3]| RGBColor(c[0], c[1], c[2]).filled();
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, lo), (x_max, hi)],
                    rgb(PLOT_CLOSED),
                )))
                .map_err(|e| err(&e))?;
            let bars = lane.iter().enumerate().filter(|(_, c)| c.value > 0.0).map(|(k, c)| {
                let until = lane.get(k + 1).map_or(end - start, x_of);
                Rectangle::new([(x_of(c), lo), (until, hi)], rgb(lane_colour(c.value)))
            });
            chart.draw_series(bars).map_err(|e| err(&e))?;
        }
        // The grid over the lanes, in white, so bars read against the distance ticks.
        chart
            .configure_mesh()
            .disable_y_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(WHITE.mix(0.7))
            .y_labels(0)
            .x_desc(unit_name)
            .x_label_formatter(&|v| {
                if x_max >= 10.0 {
                    format!("{v:.0}")
                } else {
                    format!("{v:.1}")
                }
            })
            .label_style(font(13.0 * scale))
            .axis_desc_style(font(14.0 * scale))
            .draw()
            .map_err(|e| err(&e))?;
        // Lane labels: the number on the left, the saving on the right.
        let lane_px = chart.backend_coord(&(0.0, 0.0)).1 - chart.backend_coord(&(0.0, 1.0)).1;
        let label_px = (13.0 * scale).min(lane_px as f64 * 0.8);
        if label_px >= 6.0 {
            let style = |hp| font(label_px).color(&BLACK).pos(Pos::new(hp, VPos::Center));
            for i in 0..timeline.nozzles() {
                let (xl, y) = chart.backend_coord(&(0.0, i as f64 + 0.5));
                let (xr, _) = chart.backend_coord(&(x_max, i as f64 + 0.5));
                root.draw(&Text::new(format!("nozzle {}", i + 1), (xl - 6, y), style(HPos::Right)))
                    .map_err(|e| err(&e))?;
                let saved = format!("{:.0} % saved", 100.0 * timeline.saving(i, axis));
                root.draw(&Text::new(saved, (xr + 6, y), style(HPos::Left)))
                    .map_err(|e| err(&e))?;
            }
        }
        root.present().map_err(|e| err(&e))?;
    }
    RgbImage::from_raw(width, height, buf).ok_or_else(|| crate::err!("plot buffer of the wrong size"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_control::NozzleStats;

    #[test]
    fn constant_states_keep_one_change_per_nozzle() {
        let mut t = Timeline::new(3);
        for k in 0..100_000 {
            t.push(k as f64 / 15.0, k as f64 * 0.1, &[1.0, 0.0, 0.5]);
        }
        for n in 0..3 {
            assert_eq!(t.lane(n).len(), 1, "nozzle {}", n + 1);
        }
        assert_eq!(t.lane(2)[0].value, 0.5);
        assert!(t.lane(7).is_empty());
        // A duty wavering below the stored resolution does not grow the lane.
        let mut t = Timeline::new(1);
        for k in 0..1000 {
            t.push(k as f64, k as f64, &[0.5 + 1e-4 * (k % 2) as f32]);
        }
        assert_eq!(t.lane(0).len(), 1);
    }

    /// Nozzle 1: open 0–2 m, closed 2–5 m, open 5–6 m; nozzle 2 open throughout at 0.25 duty,
    /// closed from 4 m; a stop of 2 s at 3 m.
    fn schedule() -> Vec<(f64, f64, [f32; 2])> {
        vec![
            (0.0, 0.0, [1.0, 0.25]),
            (1.0, 1.0, [1.0, 0.25]),
            (2.0, 2.0, [0.0, 0.25]),
            (3.0, 3.0, [0.0, 0.25]),
            (5.0, 3.0, [0.0, 0.25]),
            (6.0, 4.0, [0.0, 0.0]),
            (7.0, 5.0, [1.0, 0.0]),
            (8.0, 6.0, [1.0, 0.0]),
        ]
    }

    #[test]
    fn open_time_and_distance_match_a_hand_count() {
        let mut t = Timeline::new(2);
        for (t_s, x_m, states) in schedule() {
            t.push(t_s, x_m, &states);
        }
        let s = t.stats();
        // Nozzle 1: 0–2 m (0–2 s) and 5–6 m (7–8 s): 3 m, 3 s. Nozzle 2: a quarter of 0–4 m
        // (0–6 s): 1 m, 1.5 s.
        let want = [
            NozzleStats {
                open_s: 3.0,
                open_m: 3.0,
            },
            NozzleStats {
                open_s: 1.5,
                open_m: 1.0,
            },
        ];
        assert_eq!(s.nozzles(), &want);
        assert_eq!((s.total_s(), s.total_m()), (8.0, 6.0));
        assert_eq!(t.saving(0, Axis::Distance), 0.5);
        assert_eq!(t.saving(0, Axis::Distance), s.saving_by_distance(0));
        assert_eq!(t.saving(1, Axis::Time), s.saving_by_time(1));
        assert_eq!(t.overall_saving(Axis::Distance), s.overall_by_distance());
        assert_eq!(t.overall_saving(Axis::Time), s.overall_by_time());
        // Only the changes are stored: nozzle 1 opens, closes, opens; nozzle 2 at 0.25, then 0.
        let at: Vec<(f64, f32)> = t.lane(0).iter().map(|c| (c.odometer_m, c.value)).collect();
        assert_eq!(at, [(0.0, 1.0), (2.0, 0.0), (5.0, 1.0)]);
        let at: Vec<(f64, f32)> = t.lane(1).iter().map(|c| (c.t_s, c.value)).collect();
        assert_eq!(at, [(0.0, 0.25), (6.0, 0.0)]);
        assert_eq!(t.span(), Some(((0.0, 0.0), (8.0, 6.0))));
    }

    /// Rows of the plot holding lane colours, grouped into lanes from the top.
    fn lanes_of(img: &RgbImage) -> Vec<std::ops::Range<u32>> {
        // Most of a lane's row is lane colour (text antialiasing gives a few such pixels elsewhere).
        let lane_row = |y: u32| {
            let n = (0..img.width())
                .filter(|&x| {
                    let p = img.get_pixel(x, y).0;
                    p == PLOT_CLOSED || p == PLOT_OPEN
                })
                .count();
            n > img.width() as usize / 2
        };
        let mut lanes: Vec<std::ops::Range<u32>> = Vec::new();
        for y in 0..img.height() {
            if lane_row(y) {
                match lanes.last_mut() {
                    Some(r) if r.end == y => r.end = y + 1,
                    _ => lanes.push(y..y + 1),
                }
            }
        }
        lanes
    }

    /// Mean x of the pixels of `colour` in the rows `rows`, and their count.
    fn mean_x(img: &RgbImage, rows: &std::ops::Range<u32>, colour: [u8; 3]) -> (f64, usize) {
        let xs: Vec<u32> = rows
            .clone()
            .flat_map(|y| (0..img.width()).filter(move |&x| img.get_pixel(x, y).0 == colour))
            .collect();
        (
            xs.iter().map(|&x| x as f64).sum::<f64>() / xs.len().max(1) as f64,
            xs.len(),
        )
    }

    #[test]
    fn lanes_are_filled_where_their_nozzle_is_open() {
        // Nozzle 1 open over the first half of 10 m, nozzle 2 over the second half.
        let mut t = Timeline::new(2);
        for k in 0..=100 {
            let first_half = k < 50;
            let states = [first_half as u8 as f32, !first_half as u8 as f32];
            t.push(k as f64 * 0.05, k as f64 * 0.1, &states);
        }
        let img = timeline_plot(&t, Axis::Distance, "two nozzles, 10 m", 640, 400).unwrap();
        assert_eq!(img.dimensions(), (640, 400));
        let lanes = lanes_of(&img);
        assert_eq!(lanes.len(), 2, "{lanes:?}");
        // Nozzle 1 is the lower lane.
        let (upper, lower) = (&lanes[0], &lanes[1]);
        let (open1, n_open1) = mean_x(&img, lower, PLOT_OPEN);
        let (closed1, n_closed1) = mean_x(&img, lower, PLOT_CLOSED);
        let (open2, _) = mean_x(&img, upper, PLOT_OPEN);
        let (closed2, _) = mean_x(&img, upper, PLOT_CLOSED);
        assert!(n_open1 > 1000 && n_closed1 > 1000, "{n_open1} {n_closed1}");
        assert!(open1 < closed1, "nozzle 1 open on the left: {open1} vs {closed1}");
        assert!(open2 > closed2, "nozzle 2 open on the right: {open2} vs {closed2}");
        // Open and closed halves of a lane are about as wide.
        assert!((n_open1 as f64 / n_closed1 as f64 - 1.0).abs() < 0.1);
        // Against time the picture has the same lanes; a duty is a paler shade.
        let mut d = Timeline::new(1);
        d.push(0.0, 0.0, &[0.5]);
        d.push(1.0, 1.0, &[0.5]);
        let img = timeline_plot(&d, Axis::Time, "one nozzle at half duty", 400, 300).unwrap();
        let shade = lane_colour(0.5);
        assert!(shade != PLOT_OPEN && shade != PLOT_CLOSED);
        assert!(img.pixels().filter(|p| p.0 == shade).count() > 1000);
        assert!(img.pixels().all(|p| p.0 != PLOT_OPEN));
        assert!(timeline_plot(&d, Axis::Time, "too narrow", 100, 300).is_err());
        assert!(
            timeline_plot(&Timeline::new(3), Axis::Time, "nothing pushed", 400, 300).is_ok(),
            "nothing pushed"
        );
    }
}
