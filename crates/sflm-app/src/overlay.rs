//! Pictures of one frame for `sflm run`: the canopy mask (`--mask-out`) and the overlay
//! (`--overlay`), the paper's Figs. 15–16.
//!
//! **Which cell a pixel belongs to.** The projection matcher's cells overlap: 16-px strips and
//! windows every 4 px (paper §3.5), so each pixel lies in up to 16 footprints. A pixel is
//! *analysed* when it lies inside the union of the footprints (along x that is exactly the
//! band, along y the rows from the first strip's top to the last strip's bottom); an analysed
//! pixel takes the state of the cell whose **centre is nearest**, along each axis separately.
//! Inside the grid that is the cell's pitch tile (centre ± pitch / 2, the tiling `render.rs`
//! draws); the outermost cells also take the footprint's overhang beyond their tile (6 px at
//! each end of the band with the paper's sizes), so the mask covers every pixel the matcher
//! read and no pixel it did not.
//!
//! The zone's leaf fraction (`sflm_control::Zones::leaf_fractions`) is taken over the cells whose
//! centre row lies in the zone; this picture shows those cells' tiles, so what is drawn inside a
//! zone is what its percentage was computed from, to within half a pitch at the zone's edges.
//! With the default profile a zone averages its cells' covers (the share of each cell's pixels
//! decided canopy), which a tile drawn whole or not at all shows only to within that share.

use crate::{Context, Result, bail, ensure};
use image::{GrayImage, Luma, Rgb, RgbImage};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use sflm_control::{RowSpan, Step};
use sflm_core::{CanopyMap, CanopyState, CellStatus, GridGeometry, ShiftMap};

use sflm_plot::colour::turbo_measured;

/// Mask value of a canopy pixel.
pub const MASK_CANOPY: u8 = 255;
/// Mask value of an analysed pixel without canopy.
pub const MASK_CLEAR: u8 = 0;
/// Mask value of a pixel not analysed: outside the band or the grid, or a cell whose state is
/// [`CanopyState::Unknown`].
pub const MASK_UNKNOWN: u8 = 128;

/// Colour of an open nozzle's indicator (and of the duty fill): a spray blue, far from the
/// canopy green and from the depth colours' warm end.
pub const OPEN_COLOUR: [u8; 3] = [0, 170, 255];
/// Colour of the canopy's outline over the depth map.
pub const CANOPY_OUTLINE: [u8; 3] = [90, 255, 60];

/// Brightness kept of the frame under the picture.
const FRAME_GAIN: f32 = 0.55;
/// Weight of the depth colour over the dimmed frame in a measured cell.
const DEPTH_ALPHA: f32 = 0.6;
/// Brightness kept in a cell without a measurement (hatched).
const INVALID_GAIN: f32 = 0.3;
/// Period of the hatching of cells without a measurement, pixels.
const HATCH_PERIOD_PX: usize = 6;
/// Width of the canopy outline, pixels.
const OUTLINE_PX: usize = 2;

/// Cell index of every pixel along one axis of a grid: `None` outside the footprints' union.
fn axis_cells(len: usize, first_px: f32, pitch_px: f32, count: usize, footprint_px: f32) -> Vec<Option<usize>> {
    if count == 0 {
        return vec![None; len];
    }
    let lo = first_px - footprint_px / 2.0;
    let hi = first_px + (count - 1) as f32 * pitch_px + footprint_px / 2.0;
    (0..len)
        .map(|p| {
            let c = p as f32 + 0.5;
            if c < lo || c >= hi {
                return None;
            }
            let i = if pitch_px > 0.0 {
                ((c - first_px) / pitch_px + 0.5).floor().clamp(0.0, (count - 1) as f32) as usize
            } else {
                0
            };
            Some(i)
        })
        .collect()
}

/// The cell of every pixel of a `width × height` frame, by the nearest-centre rule (module docs).
struct CellLookup {
    cols: usize,
    x: Vec<Option<usize>>,
    y: Vec<Option<usize>>,
}

impl CellLookup {
    fn new(g: &GridGeometry, width: usize, height: usize) -> Self {
        Self {
            cols: g.cols,
            x: axis_cells(width, g.first_x_px, g.pitch_x_px, g.cols, g.footprint_w_px),
            y: axis_cells(height, g.first_y_px, g.pitch_y_px, g.rows, g.footprint_h_px),
        }
    }

    /// Row-major cell index of pixel `(x, y)`, if analysed.
    fn at(&self, x: usize, y: usize) -> Option<usize> {
        let (c, r) = (self.x.get(x).copied().flatten()?, self.y.get(y).copied().flatten()?);
        Some(r * self.cols + c)
    }

    /// The analysed columns `x0..x1` (empty when none).
    fn columns(&self) -> (usize, usize) {
        extent(&self.x)
    }

    /// The analysed rows `y0..y1`.
    fn rows(&self) -> (usize, usize) {
        extent(&self.y)
    }
}

fn extent(v: &[Option<usize>]) -> (usize, usize) {
    let first = v.iter().position(Option::is_some);
    let last = v.iter().rposition(Option::is_some);
    match (first, last) {
        (Some(a), Some(b)) => (a, b + 1),
        _ => (0, 0),
    }
}

/// The per-frame canopy mask, `width × height`: [`MASK_CANOPY`] (255) canopy, [`MASK_CLEAR`] (0)
/// no canopy, [`MASK_UNKNOWN`] (128) not analysed. Each analysed pixel takes the state of the cell
/// with the nearest centre (module docs); an empty map gives an all-128 mask.
pub fn mask_image(canopy: &CanopyMap, width: usize, height: usize) -> GrayImage {
    let lookup = CellLookup::new(canopy.geometry(), width, height);
    let states = canopy.states();
    let mut out = GrayImage::from_pixel(width as u32, height as u32, Luma([MASK_UNKNOWN]));
    for y in 0..height {
        for x in 0..width {
            let v = match lookup.at(x, y).and_then(|i| states.get(i)) {
                Some(CanopyState::Canopy) => MASK_CANOPY,
                Some(CanopyState::Clear) => MASK_CLEAR,
                Some(CanopyState::Unknown) | None => MASK_UNKNOWN,
            };
            out.put_pixel(x as u32, y as u32, Luma([v]));
        }
    }
    out
}

/// The depth maps of the frame: the shift map, its canopy map, and what turns shifts into metres.
#[derive(Debug, Clone, Copy)]
pub struct Depth<'a> {
    /// The shift map measured on this frame (`Controller::shifts`).
    pub shifts: &'a ShiftMap,
    /// Its canopy map (`Controller::canopy`), same grid.
    pub canopy: &'a CanopyMap,
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Distance travelled between the two frames of the pair, metres (`Step::baseline_m`).
    pub baseline_m: f64,
    /// Distances of the colour scale, metres: `near` is red, `far` blue (see [`depth_range_m`]).
    pub range_m: (f64, f64),
}

/// The colour scale for a canopy band `near_m ..= far_m`: from half the near edge to twice the
/// far edge, so the canopy lies in the scale's warm half and the row behind in its cold end.
pub fn depth_range_m(near_m: f64, far_m: f64) -> (f64, f64) {
    (0.5 * near_m, 2.0 * far_m)
}

/// What the overlay draws; the nozzle slices hold one value per nozzle, index 0 for nozzle 1.
#[derive(Debug, Clone, Copy)]
pub struct OverlayInput<'a> {
    /// The frame, packed RGB, `width_px × height_px`.
    pub rgb: &'a [u8],
    /// Frame width, pixels.
    pub width_px: usize,
    /// Frame height, pixels.
    pub height_px: usize,
    /// The maps of this frame, `None` when the frame was not matched (nothing drawn in the band).
    pub depth: Option<Depth<'a>>,
    /// Each nozzle's rows (`Zones::spans`).
    pub zones: &'a [RowSpan],
    /// What each nozzle applies now (`Step::states`: after the delay line, so it sprays the wall
    /// the camera saw `offset_m` ago): 0 closed, 1 open, in between a duty.
    pub states: &'a [f32],
    /// Each zone's leaf fraction `0..=1` on this frame (`Step::leaf_fractions`).
    pub fractions: &'a [f64],
    /// The opening threshold, percent, marked on each zone's leaf bar; `None` for no mark.
    pub threshold_pct: Option<f64>,
    /// The line along the top (see [`caption`]).
    pub caption: &'a str,
}

/// The caption of a step: frame, time, odometer, speed, and whether the frame was matched.
pub fn caption(step: &Step<'_>) -> String {
    let matched = match (step.gap_frames, step.decided_frame) {
        (Some(n), Some(d)) if d.index != step.index => format!("frame {} decided, pairs ±{n}", d.index),
        (Some(n), _) => format!("pair k−{n}"),
        (None, _) => "not matched".into(),
    };
    format!(
        "frame {}   t {:.2} s   {:.2} m   {:.2} m/s   {matched}",
        step.index, step.t_s, step.odometer_m, step.speed_mps
    )
}

fn scale(c: u8, g: f32) -> u8 {
    (c as f32 * g).round() as u8
}

fn blend(under: [u8; 3], over: [u8; 3], alpha: f32) -> [u8; 3] {
    std::array::from_fn(|k| (alpha * over[k] as f32 + (1.0 - alpha) * under[k] as f32).round() as u8)
}

/// Fills `x0..x1 × y0..y1` (clipped) blending `colour` at `alpha`.
fn fill(img: &mut RgbImage, (x0, x1): (usize, usize), (y0, y1): (usize, usize), colour: [u8; 3], alpha: f32) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    for y in y0.min(h)..y1.min(h) {
        for x in x0.min(w)..x1.min(w) {
            let p = img.get_pixel_mut(x as u32, y as u32);
            p.0 = blend(p.0, colour, alpha);
        }
    }
}

/// An unfilled rectangle `x0..x1 × y0..y1`, one pixel wide.
fn frame_rect(img: &mut RgbImage, (x0, x1): (usize, usize), (y0, y1): (usize, usize), colour: [u8; 3]) {
    if x1 <= x0 || y1 <= y0 {
        return;
    }
    fill(img, (x0, x1), (y0, y0 + 1), colour, 1.0);
    fill(img, (x0, x1), (y1 - 1, y1), colour, 1.0);
    fill(img, (x0, x0 + 1), (y0, y1), colour, 1.0);
    fill(img, (x1 - 1, x1), (y0, y1), colour, 1.0);
}

/// Where the nozzle panel goes: beside the band on the side with more room.
fn panel_columns(width: usize, band: (usize, usize)) -> (usize, usize) {
    let want = ((width as f32 * 0.22) as usize).clamp(84, 170).min(width);
    let (left_room, right_room) = (band.0, width.saturating_sub(band.1));
    if right_room >= left_room {
        let w = want.min(right_room.saturating_sub(6)).max(want.min(84));
        (width - w, width)
    } else {
        let w = want.min(left_room.saturating_sub(6)).max(want.min(84));
        (0, w)
    }
}

/// Paints the depth colours, the invalid hatching and the canopy outline over the band.
fn paint_depth(img: &mut RgbImage, depth: &Depth<'_>, lookup: &CellLookup) -> Result<()> {
    let g = depth.shifts.geometry();
    ensure!(
        depth.canopy.geometry() == g && depth.canopy.states().len() == depth.shifts.len(),
        "the canopy map's grid ({}×{} cells) is not the shift map's ({}×{})",
        depth.canopy.geometry().cols,
        depth.canopy.geometry().rows,
        g.cols,
        g.rows
    );
    let (near, far) = depth.range_m;
    ensure!(
        near.is_finite() && far.is_finite() && 0.0 < near && near < far,
        "invalid depth colour range {near}..{far} m (expected 0 < near < far)"
    );
    let fb = depth.focal_px * depth.baseline_m;
    // One colour per cell: red near, blue far, linear in distance.
    let colours: Vec<Option<[u8; 3]>> = depth
        .shifts
        .shifts()
        .iter()
        .zip(depth.shifts.statuses())
        .map(|(&s, &status)| {
            (status == CellStatus::Valid).then(|| {
                let d = if s > 0.0 { fb / s as f64 } else { f64::INFINITY };
                let t = ((far - d) / (far - near)).clamp(0.0, 1.0);
                turbo_measured(t as f32)
            })
        })
        .collect();
    let states = depth.canopy.states();
    let canopy_at = |x: isize, y: isize| -> bool {
        x >= 0
            && y >= 0
            && lookup
                .at(x as usize, y as usize)
                .is_some_and(|i| states[i] == CanopyState::Canopy)
    };
    let (x0, x1) = lookup.columns();
    let (y0, y1) = lookup.rows();
    for y in y0..y1 {
        for x in x0..x1 {
            let Some(i) = lookup.at(x, y) else { continue };
            let p = img.get_pixel_mut(x as u32, y as u32);
            p.0 = match colours[i] {
                Some(c) => blend(p.0, c, DEPTH_ALPHA),
                None if (x + y) % HATCH_PERIOD_PX == 0 => [0; 3],
                None => p.0.map(|c| scale(c, INVALID_GAIN / FRAME_GAIN)),
            };
            if states[i] == CanopyState::Canopy {
                let (xi, yi) = (x as isize, y as isize);
                let edge = (1..=OUTLINE_PX as isize).any(|d| {
                    !canopy_at(xi - d, yi) || !canopy_at(xi + d, yi) || !canopy_at(xi, yi - d) || !canopy_at(xi, yi + d)
                });
                if edge {
                    p.0 = CANOPY_OUTLINE;
                }
            }
        }
    }
    Ok(())
}

/// The overlay of one frame (the paper's Figs. 15–16), the frame's size: the frame dimmed; over
/// the band the depth map (Turbo, red near to blue far over `Depth::range_m`), cells without a
/// measurement dark and hatched, the canopy outlined in green; a line across the band at every
/// zone edge; beside the band a panel with each nozzle's number, its zone's leaf percentage and
/// a leaf bar (white tick at the threshold), and a square filled blue as far as the nozzle's
/// duty (filled open, hollow closed); along the top the caption; along the bottom of the band
/// the colour scale with its distances.
///
/// Errors when the buffer is smaller than the size, the nozzle slices differ in length, or the
/// maps disagree.
pub fn overlay_image(input: &OverlayInput<'_>) -> Result<RgbImage> {
    let (w, h) = (input.width_px, input.height_px);
    ensure!(w > 0 && h > 0, "empty frame ({w}×{h} px)");
    ensure!(
        input.rgb.len() >= 3 * w * h,
        "frame buffer of {} bytes, expected at least {} for {w}×{h} px RGB",
        input.rgb.len(),
        3 * w * h
    );
    let n = input.zones.len();
    if input.states.len() != n || input.fractions.len() != n {
        bail!(
            "{n} zones but {} states and {} leaf fractions (expected one of each per nozzle)",
            input.states.len(),
            input.fractions.len()
        );
    }
    sflm_plot::ensure_font().context("the shipped font")?;
    let mut img = RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let i = 3 * (y as usize * w + x as usize);
        Rgb(std::array::from_fn(|k| scale(input.rgb[i + k], FRAME_GAIN)))
    });

    let lookup = input.depth.map(|d| CellLookup::new(d.shifts.geometry(), w, h));
    if let (Some(depth), Some(lookup)) = (&input.depth, &lookup) {
        paint_depth(&mut img, depth, lookup)?;
    }
    let band = lookup
        .as_ref()
        .map(CellLookup::columns)
        .filter(|b| b.1 > b.0)
        .unwrap_or(((w as f32 * 0.35) as usize, (w as f32 * 0.65) as usize));

    // Text sizes follow the shorter side, so portrait and landscape read alike.
    let unit = (w.min(h) as f64 / 480.0).clamp(0.5, 4.0);
    let caption_h = (22.0 * unit).round() as usize;
    let panel = panel_columns(w, band);
    // Zone edges across the band, so each zone's rows are seen against the depth map.
    for span in input.zones {
        for edge in [span.top_px, span.bottom_px] {
            let y = edge.round() as usize;
            if y < h {
                let (a, b) = (band.0.min(panel.0), band.1.max(panel.1));
                for x in (a..b).filter(|x| (x / 3) % 2 == 0) {
                    img.put_pixel(x as u32, y as u32, Rgb([235; 3]));
                }
            }
        }
    }
    // The caption runs beside the panel, which keeps the full height for the zones.
    let caption_x = if panel.0 > 0 { (0, panel.0) } else { (panel.1, w) };
    fill(&mut img, caption_x, (0, caption_h.min(h)), [0; 3], 0.75);

    // Nozzle panel: one block per zone.
    let mut texts: Vec<(String, (i32, i32), f64, Pos)> = Vec::new();
    for (i, span) in input.zones.iter().enumerate() {
        let top = span.top_px.max(0.0).round() as usize;
        let bottom = (span.bottom_px.min(h as f64).round() as usize).min(h);
        if bottom <= top + 2 {
            continue;
        }
        let zone_h = bottom - top;
        let shade = if i % 2 == 0 { 20 } else { 45 };
        fill(&mut img, panel, (top + 1, bottom), [shade; 3], 0.8);
        let pad = (3.0 * unit).round().max(2.0) as usize;
        let side = (zone_h.saturating_sub(2 * pad)).clamp(4, (22.0 * unit) as usize);
        let cy = top + zone_h / 2;
        let sq_x = (panel.0 + pad, panel.0 + pad + side);
        let sq_y = (cy - side / 2, cy - side / 2 + side);
        // Duty as the filled height of the square, from the bottom; 1 filled, 0 hollow.
        let duty = input.states[i].clamp(0.0, 1.0);
        let filled = (duty * side as f32).round() as usize;
        fill(&mut img, sq_x, (sq_y.1 - filled, sq_y.1), OPEN_COLOUR, 1.0);
        frame_rect(&mut img, sq_x, sq_y, if duty > 0.0 { OPEN_COLOUR } else { [200; 3] });
        // Leaf bar under the text: the zone's leaf fraction, a tick at the threshold.
        let text_x = sq_x.1 + pad;
        let bar_w = panel.1.saturating_sub(text_x + pad);
        let font_px = (zone_h as f64 * 0.5).min(15.0 * unit);
        let bar_h = (3.0 * unit).round().max(2.0) as usize;
        let bar_y = if font_px >= 8.0 {
            (cy + (font_px * 0.55) as usize).min(bottom.saturating_sub(bar_h + 1))
        } else {
            cy.saturating_sub(bar_h / 2)
        };
        let frac = input.fractions[i].clamp(0.0, 1.0);
        fill(&mut img, (text_x, text_x + bar_w), (bar_y, bar_y + bar_h), [90; 3], 1.0);
        let leaf = (frac * bar_w as f64).round() as usize;
        fill(
            &mut img,
            (text_x, text_x + leaf),
            (bar_y, bar_y + bar_h),
            CANOPY_OUTLINE,
            1.0,
        );
        if let Some(t) = input.threshold_pct {
            let tx = text_x + ((t / 100.0).clamp(0.0, 1.0) * bar_w as f64).round() as usize;
            fill(
                &mut img,
                (tx, tx + 2),
                (bar_y.saturating_sub(3), bar_y + bar_h + 3),
                [255; 3],
                1.0,
            );
        }
        if font_px >= 8.0 {
            let label = format!("{}  {:.0}%", i + 1, 100.0 * frac);
            let y = bar_y as i32 - 1;
            texts.push((label, (text_x as i32, y), font_px, Pos::new(HPos::Left, VPos::Bottom)));
        }
    }

    // Colour scale along the bottom of the band.
    if let Some(depth) = &input.depth {
        let bar_h = (8.0 * unit).round() as usize;
        let label_px = 12.0 * unit;
        let y1 = h.saturating_sub((label_px * 1.3) as usize);
        let y0 = y1.saturating_sub(bar_h);
        if y0 > caption_h {
            let bw = (band.1 - band.0).max(1);
            for x in band.0..band.1 {
                // Left = near (red), right = far (blue), as the labels say.
                let t = 1.0 - (x - band.0) as f32 / bw as f32;
                fill(&mut img, (x, x + 1), (y0, y1), turbo_measured(t), 1.0);
            }
            let (near, far) = depth.range_m;
            let pos = |hp| Pos::new(hp, VPos::Top);
            texts.push((
                format!("{near:.1} m"),
                (band.0 as i32, y1 as i32 + 1),
                label_px,
                pos(HPos::Left),
            ));
            texts.push((
                format!("{far:.1} m"),
                (band.1 as i32, y1 as i32 + 1),
                label_px,
                pos(HPos::Right),
            ));
        }
    }

    let (buf_w, buf_h) = (w as u32, h as u32);
    let mut buf = img.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (buf_w, buf_h)).into_drawing_area();
        let err = |e: &dyn std::fmt::Display| crate::err!("drawing the overlay's text: {e}");
        // The caption shrinks until it fits the width.
        let mut size = 15.0 * unit;
        let style = |size: f64| ("sans-serif", size).into_font().color(&WHITE);
        while size > 7.0
            && root
                .estimate_text_size(input.caption, &style(size))
                .map_err(|e| err(&e))?
                .0
                > (caption_x.1 - caption_x.0).saturating_sub(10) as u32
        {
            size -= 1.0;
        }
        let anchor = Pos::new(HPos::Left, VPos::Center);
        root.draw(&Text::new(
            input.caption,
            (caption_x.0 as i32 + 6, caption_h as i32 / 2),
            style(size).pos(anchor),
        ))
        .map_err(|e| err(&e))?;
        for (text, at, size, pos) in &texts {
            root.draw(&Text::new(text.as_str(), *at, style(*size).pos(*pos)))
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    RgbImage::from_raw(buf_w, buf_h, buf).ok_or_else(|| crate::err!("overlay buffer of the wrong size"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_core::{CanopyThreshold, InvalidPolicy};

    /// Three windows × two strips of the paper's sizes (16-px footprints every 4 px), the band
    /// starting at x = 10: centres x = 18, 22, 26 and y = 8, 12.
    fn grid() -> GridGeometry {
        GridGeometry {
            cols: 3,
            rows: 2,
            first_x_px: 18.0,
            first_y_px: 8.0,
            pitch_x_px: 4.0,
            pitch_y_px: 4.0,
            footprint_w_px: 16.0,
            footprint_h_px: 16.0,
        }
    }

    /// f·b = 500 px × 0.2 m = 100 px·m, canopy 1..2 m = shifts 50..100 px; invalid cells stay
    /// unknown. Row 0: canopy, clear, unknown; row 1: clear, canopy, canopy.
    fn maps() -> (ShiftMap, CanopyMap) {
        use CellStatus::{LowTexture, Valid};
        let shifts = ShiftMap::from_parts(
            grid(),
            vec![75.0, 10.0, 75.0, 10.0, 60.0, 90.0],
            vec![0.0; 6],
            vec![Valid, Valid, LowTexture, Valid, Valid, Valid],
        )
        .unwrap();
        let mut canopy = CanopyMap::new();
        let threshold = CanopyThreshold::new(1.0, 2.0).unwrap();
        canopy.update(&shifts, 500.0, 0.2, threshold, InvalidPolicy::Unknown);
        (shifts, canopy)
    }

    #[test]
    fn mask_takes_the_nearest_cell_inside_the_footprints_and_128_elsewhere() {
        let (_, canopy) = maps();
        let mask = mask_image(&canopy, 40, 30);
        assert_eq!(mask.dimensions(), (40, 30));
        // Footprints' union: x 10 ..< 34 (first centre − 8 … last centre + 8), y 0 ..< 20.
        // Nearest centre: columns 10..20 → cell 0, 20..24 → 1, 24..34 → 2; rows 0..10 → 0,
        // 10..20 → 1.
        let want = |x: u32, y: u32| -> u8 {
            let col = match x {
                10..=19 => 0,
                20..=23 => 1,
                24..=33 => 2,
                _ => return MASK_UNKNOWN,
            };
            let row = match y {
                0..=9 => 0,
                10..=19 => 1,
                _ => return MASK_UNKNOWN,
            };
            [[255, 0, 128], [0, 255, 255]][row][col]
        };
        for y in 0..30 {
            for x in 0..40 {
                assert_eq!(mask.get_pixel(x, y).0[0], want(x, y), "pixel ({x}, {y})");
            }
        }
        // Only the three values occur, and an empty map is all "not analysed".
        assert!(mask.pixels().all(|p| [0, 128, 255].contains(&p.0[0])));
        assert!(
            mask_image(&CanopyMap::new(), 8, 4)
                .pixels()
                .all(|p| p.0[0] == MASK_UNKNOWN)
        );
    }

    fn grey_frame(w: usize, h: usize) -> Vec<u8> {
        (0..w * h * 3).map(|i| (100 + (i / 3) % 50) as u8).collect()
    }

    fn open_pixels(img: &RgbImage, rows: std::ops::Range<u32>) -> usize {
        rows.flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == OPEN_COLOUR)
            .count()
    }

    #[test]
    fn overlay_has_the_frame_size_and_shows_each_nozzle_state_in_its_zone() {
        let (w, h) = (640, 480);
        let rgb = grey_frame(w, h);
        let zones = [
            RowSpan {
                top_px: 240.0,
                bottom_px: 480.0,
            },
            RowSpan {
                top_px: 40.0,
                bottom_px: 240.0,
            },
        ];
        let draw = |states: &[f32]| {
            overlay_image(&OverlayInput {
                rgb: &rgb,
                width_px: w,
                height_px: h,
                depth: None,
                zones: &zones,
                states,
                fractions: &[0.3, 0.6],
                threshold_pct: Some(15.0),
                caption: "frame 1",
            })
            .unwrap()
        };
        let lower_open = draw(&[1.0, 0.0]);
        assert_eq!(lower_open.dimensions(), (640, 480));
        assert!(open_pixels(&lower_open, 240..480) > 100);
        assert_eq!(open_pixels(&lower_open, 40..240), 0);
        let upper_open = draw(&[0.0, 1.0]);
        assert_eq!(open_pixels(&upper_open, 240..480), 0);
        assert!(open_pixels(&upper_open, 40..240) > 100);
        // A half duty fills about half as much as open; closed keeps only the hollow square.
        let half = draw(&[0.5, 0.0]);
        let (full_n, half_n) = (open_pixels(&lower_open, 240..480), open_pixels(&half, 240..480));
        assert!(half_n < full_n && half_n > full_n / 3, "{half_n} of {full_n}");
        // Wrong lengths and short buffers are refused.
        let bad = OverlayInput {
            rgb: &rgb,
            width_px: w,
            height_px: h,
            depth: None,
            zones: &zones,
            states: &[1.0],
            fractions: &[0.3, 0.6],
            threshold_pct: None,
            caption: "",
        };
        assert!(overlay_image(&bad).is_err());
        assert!(overlay_image(&OverlayInput { rgb: &rgb[..10], ..bad }).is_err());
    }

    #[test]
    fn overlay_colours_the_band_by_distance_and_outlines_the_canopy() {
        let (shifts, canopy) = maps();
        let (w, h) = (200, 200);
        let rgb = grey_frame(w, h);
        let zones = [RowSpan {
            top_px: 0.0,
            bottom_px: 20.0,
        }];
        let depth = Depth {
            shifts: &shifts,
            canopy: &canopy,
            focal_px: 500.0,
            baseline_m: 0.2,
            range_m: depth_range_m(1.0, 2.0),
        };
        let input = OverlayInput {
            rgb: &rgb,
            width_px: w,
            height_px: h,
            depth: Some(depth),
            zones: &zones,
            states: &[0.0],
            fractions: &[0.5],
            threshold_pct: None,
            caption: "",
        };
        let with = overlay_image(&input).unwrap();
        let without = overlay_image(&OverlayInput { depth: None, ..input }).unwrap();
        // Cell (0, 1) (x 10..20, y 10..20) is clear at 10 px = 10 m: beyond the far end, blue.
        let p = with.get_pixel(14, 16).0;
        assert!(p[2] > p[0] + 30, "far cell is blue: {p:?}");
        assert_ne!(p, without.get_pixel(14, 16).0);
        // Cell (1, 1) is canopy at 100/60 m: its tile (x 20..24) is narrower than the outline's
        // reach, so it is all outline; the unknown cell (2, 0) is hatched dark.
        assert_eq!(with.get_pixel(21, 16).0, CANOPY_OUTLINE);
        let q = with.get_pixel(28, 5).0;
        assert!(q.iter().all(|&c| c < 60), "unknown cell is dark: {q:?}");
        // Outside the band both pictures are the dimmed frame.
        assert_eq!(with.get_pixel(120, 100), without.get_pixel(120, 100));
        // Maps of different grids are refused.
        let other = CanopyMap::new();
        let bad = Depth {
            canopy: &other,
            ..depth
        };
        assert!(
            overlay_image(&OverlayInput {
                depth: Some(bad),
                ..input
            })
            .is_err()
        );
    }
}
