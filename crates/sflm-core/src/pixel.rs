//! Per-pixel canopy decisions: which pixels the canopy's shifts explain better than any other,
//! and which of those are leaves rather than wood.
//!
//! The cell matchers decide a 16 × 16 px window at a time, so a window that touches a leaf takes
//! the leaf's shift and the canopy is smeared outwards at every leaf edge ("fattening"). Here
//! each pixel of the band is decided on its own, where that can change the answer:
//!
//! 1. **Tiles.** The band is cut into tiles of 8 rows × 16 columns. A tile where every cell
//!    whose window reaches it says the same (all canopy, or none) keeps the cells' decision:
//!    the interior of a leaf or of a gap. Only the others, along the canopy's edges (about a
//!    third to a half of the band on the simulated passes), are decided pixel by pixel.
//! 2. **Candidates.** In such a tile the residual `|A(x, y) − B(x ∓ d, y)|` is box-filtered over
//!    `(2·radius_x + 1) × (2·radius_y + 1)` pixels (integer sums: every CPU level gives the same)
//!    for a few candidate shifts `d` only: the shifts of the cells within `candidate_reach_px`
//!    (4 px) of the tile (one of them is the pixel's own layer), every `coarse_step_px`-th (16th)
//!    shift of the search (the row and ground behind), and the middle of the canopy band — about
//!    ten to fifteen instead of the search's 64–108. On the simulated passes every 8th shift, or
//!    the cells half a window further, change the accuracy by 0.1–0.3 points.
//! 3. **Decision.** `r_c` is the least box residual among the candidates in the canopy band,
//!    `r_o` the least among the others. The pixel is **canopy** when `r_c + margin < r_o`,
//!    **clear** when `r_o + margin < r_c` or when no hypothesis explains it (`min(r_c, r_o)`
//!    above `occluded` grey levels per pixel: the canopy is the nearest layer, so what frame B
//!    cannot show is background hidden by a leaf); otherwise, or with too little texture to
//!    tell (`min_texture`), it is canopy only where the 13 × 13 closing of the decided canopy
//!    covers it (`flat_close_px`: a smooth patch inside a leaf, not the flat sky beside it).
//! 4. **The other side** of frame A (the frame as far after it as B is before, when the caller
//!    has it) is read only for the tiles where B leaves a pixel unexplained or against the
//!    canopy while its colour says leaf: a leaf that a nearer leaf hides in B is seen in the
//!    other frame. Each hypothesis then keeps the better of the two pairs.
//! 5. **Colour** ([`VegetationIndex`]): a pixel is canopy only if its normalised excess green
//!    reaches the frame's threshold (Otsu's method on the pixels of the canopy cells).
//! 6. A square **opening** (`open_px`) removes what is thinner than `2·open_px + 1` pixels:
//!    shoots, wires, tendrils, stray pixels. Each cell of the canopy map then becomes canopy when
//!    at least `cell_fraction` (a quarter) of the pixels of its pitch (`pitch_x × pitch_y` around
//!    its centre) are canopy: at half, the small leaves at the top of the simulated April wall
//!    fell below the nozzles' threshold and 8 % of its leaf area went unsprayed (3.8 % at a
//!    quarter).
//!
//! Pixels in the rows the box cannot reach keep their cell's state. The per-pixel labels and the
//! final canopy pixels are kept ([`PixelRefiner::labels`], [`PixelRefiner::canopy_pixels`]).

use crate::canopy::{CanopyMap, CanopyState};
use crate::check_range;
use crate::error::Error;
use crate::green::GreenMask;
use crate::image::LumaView;
use crate::params::{Direction, SearchRange};
use crate::shiftmap::{CellStatus, ShiftMap};
use crate::simd::CpuLevel;
use crate::vegetation::{BINS, VegetationIndex, VegetationStats};

/// Rows of a tile.
pub const TILE_ROWS: usize = 8;
/// Columns of a tile (one vector of 16 × `u16`).
pub const TILE_COLS: usize = 16;
/// Largest box radius (the box sums of 8-bit residuals then fit 16 bits: 15 · 15 · 255).
const MAX_RADIUS: usize = 7;
/// Columns of residuals one tile row reads: the tile and the box's reach on both sides, rounded
/// up to 32 (two vectors of 16, one of 32).
const SPAN: usize = 32;

/// Sizes and margins of the per-pixel decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelParams {
    /// Half width of the residual's box, pixels.
    pub radius_x: usize,
    /// Half height of the residual's box, pixels.
    pub radius_y: usize,
    /// How much better one hypothesis must explain a pixel than the other, mean grey levels per
    /// pixel of the box.
    pub margin: f32,
    /// Mean residual per pixel above which neither hypothesis explains the pixel (occluded
    /// background), grey levels.
    pub occluded: f32,
    /// Radius of the square opening of the canopy pixels (erosion then dilation): canopy
    /// thinner than `2·open_px + 1` pixels (shoots, wires, stray pixels) is removed; 0: none.
    pub open_px: usize,
    /// Least texture (mean `|A(x + 1) − A(x)|` over the box, grey levels) of a pixel decided by
    /// its residuals; below it the pixel takes its cell's state (a smooth leaf, a flat sky).
    pub min_texture: f32,
    /// A pixel of a decided tile that its residuals cannot tell (too little texture, or a tie)
    /// is canopy only where the square closing of radius `flat_close_px` of the decided canopy
    /// covers it; 0: it takes its cell's state.
    pub flat_close_px: usize,
    /// Least fraction of a cell's pitch that must be canopy for the cell to be canopy.
    pub cell_fraction: f32,
    /// Besides the cells' own shifts, every `coarse_step_px`-th shift of the search is a
    /// candidate of the tiles decided pixel by pixel.
    pub coarse_step_px: usize,
    /// The cells whose centres lie within this many pixels of a tile offer their shifts as its
    /// candidates (the cells that decide whether the tile is decided pixel by pixel reach half a
    /// window further).
    pub candidate_reach_px: f32,
    /// The colour test; `None`: depth alone (a monochrome or near-infrared camera).
    pub vegetation: Option<VegetationIndex>,
}

impl Default for PixelParams {
    /// 5 × 5 boxes, no margin (the better hypothesis wins), occlusion above 24 grey levels,
    /// texture at least 3 grey levels (above what sensor noise of σ = 2 gives a flat sky), a
    /// 5 × 5 opening (the simulated shoots are 2–4 px wide at 1.5 m), a cell canopy when a quarter of
    /// its pitch is, the shifts of the cells within 4 px and every 16th shift candidates, the
    /// colour test on.
    fn default() -> Self {
        Self {
            radius_x: 2,
            radius_y: 2,
            margin: 0.0,
            occluded: 24.0,
            open_px: 2,
            min_texture: 3.0,
            flat_close_px: 6,
            cell_fraction: 0.25,
            coarse_step_px: 16,
            candidate_reach_px: 4.0,
            vegetation: Some(VegetationIndex::default()),
        }
    }
}

impl PixelParams {
    /// Checks the ranges: radii `0 ..= 7` (the box sums fit 16 bits), margin, occlusion and
    /// texture `0 ..= 255`, opening `0 ..= 32`, cell fraction `(0, 1]`, coarse step `1 ..= 255`.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("pixel.radius_x", self.radius_x as f64, 0.0, MAX_RADIUS as f64)?;
        check_range("pixel.radius_y", self.radius_y as f64, 0.0, MAX_RADIUS as f64)?;
        check_range("pixel.margin", self.margin as f64, 0.0, 255.0)?;
        check_range("pixel.open_px", self.open_px as f64, 0.0, 32.0)?;
        check_range("pixel.flat_close_px", self.flat_close_px as f64, 0.0, 32.0)?;
        check_range("pixel.min_texture", self.min_texture as f64, 0.0, 255.0)?;
        check_range("pixel.cell_fraction", self.cell_fraction as f64, f64::MIN_POSITIVE, 1.0)?;
        check_range("pixel.coarse_step_px", self.coarse_step_px as f64, 1.0, 255.0)?;
        check_range("pixel.candidate_reach_px", self.candidate_reach_px as f64, 0.0, 64.0)?;
        if let Some(v) = &self.vegetation {
            v.validate()?;
        }
        Ok(check_range("pixel.occluded", self.occluded as f64, 0.0, 255.0)?)
    }

    fn area(&self) -> u32 {
        ((2 * self.radius_x + 1) * (2 * self.radius_y + 1)) as u32
    }
}

/// What decided a pixel's depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum PixelLabel {
    /// The canopy's shifts explain it best.
    Canopy = 255,
    /// Another shift explains it best, or none does.
    Clear = 0,
    /// Its tile's cells agree, or the box does not fit: it took its cell's state.
    FromCell = 128,
    /// Its residuals could not tell (too little texture, or within the margin): it took its
    /// cell's state.
    Flat = 64,
}

/// Counters of the last refinement.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PixelStats {
    /// Tiles of the band.
    pub tiles: usize,
    /// Tiles decided pixel by pixel.
    pub active_tiles: usize,
    /// Of those, the tiles that read the frame on A's other side too.
    pub other_side_tiles: usize,
    /// Box residuals computed, in tile passes (one candidate over one tile).
    pub tile_passes: usize,
    /// The colour test.
    pub vegetation: VegetationStats,
}

/// The per-pixel decision with its buffers (reused from pair to pair).
#[derive(Debug, Clone, Default)]
pub struct PixelRefiner {
    params: PixelParams,
    /// The kernels' level (`None`: [`CpuLevel::detect`]).
    cpu: Option<CpuLevel>,
    /// The cells' states before the refinement.
    cells: Vec<CanopyState>,
    /// Canopy pixels per cell.
    counts: Vec<u16>,
    /// Pixels per cell.
    totals: Vec<u16>,
    /// Labels over the band, row-major, `band_width × height`.
    labels: Vec<PixelLabel>,
    /// The depth's verdict per pixel (0 or 1), then the canopy pixels after the colour test
    /// and the opening.
    bitmap: Vec<u8>,
    /// The opening's intermediate bitmap.
    morph: Vec<u8>,
    /// The closing of the decided canopy, for the flat pixels.
    closed: Vec<u8>,
    /// The vegetation bin of each pixel of the band.
    veg: Vec<u16>,
    /// The histogram of the bins of the canopy cells' pixels.
    hist: Vec<u32>,
    /// Each band column's cell column, and whether it lies in that cell's pitch.
    col_of: Vec<(u32, bool)>,
    /// Each row's cell row, and whether it lies in that cell's pitch.
    row_of: Vec<(u32, bool)>,
    /// Each cell's shift rounded to a whole pixel (`u32::MAX`: no measurement).
    cell_shift: Vec<u32>,
    /// The candidate shifts of a tile, and of the other side.
    cands: Vec<usize>,
    cands_other: Vec<usize>,
    /// Per shift of the search, the last tile that took it (deduplication without clearing).
    stamp: Vec<u32>,
    band: (usize, usize),
    height: usize,
    stats: PixelStats,
}

/// The two least box residuals of a tile's pixels: among the canopy's candidates, and the others.
type TileBest = [[u16; TILE_COLS]; TILE_ROWS];

/// One side of frame A: the frame, the direction its content moved from A, the canopy band's
/// shifts and the search.
#[derive(Clone, Copy)]
struct Side<'a, 'v> {
    view: &'a LumaView<'v>,
    direction: Direction,
    canopy_px: (f64, f64),
    search: (usize, usize),
}

impl Side<'_, '_> {
    fn in_canopy(&self, d: usize) -> bool {
        self.canopy_px.0 <= d as f64 && d as f64 <= self.canopy_px.1
    }

    /// Column offset of B's pixel for A's at shift `d`.
    fn offset(&self, d: usize) -> isize {
        match self.direction {
            Direction::Leftward => -(d as isize),
            Direction::Rightward => d as isize,
        }
    }
}

impl PixelRefiner {
    /// A refiner for `params` (checked).
    pub fn new(params: PixelParams) -> Result<Self, Error> {
        params.validate()?;
        Ok(Self {
            params,
            hist: vec![0; BINS],
            ..Self::default()
        })
    }

    /// Runs the residuals with the kernels of `cpu` (the result does not depend on it).
    pub fn set_cpu(&mut self, cpu: CpuLevel) {
        self.cpu = Some(cpu);
    }

    /// The parameters.
    pub fn params(&self) -> &PixelParams {
        &self.params
    }

    /// The labels of the last refinement over the band: `(labels, first column, band width,
    /// height)`, row-major.
    pub fn labels(&self) -> (&[PixelLabel], usize, usize, usize) {
        (&self.labels, self.band.0, self.band.1 - self.band.0, self.height)
    }

    /// The canopy pixels of the last refinement over the band (1 canopy, 0 not), row-major, as
    /// [`PixelRefiner::labels`] lays them out: depth, colour and opening together.
    pub fn canopy_pixels(&self) -> &[u8] {
        &self.bitmap
    }

    /// The counters of the last refinement.
    pub fn stats(&self) -> &PixelStats {
        &self.stats
    }

    /// Refines `canopy` (the cells of `shifts`, the pair `a`, `b` matched over `search` in
    /// `direction` on the band `x0..x1`) pixel by pixel; `canopy_px` is the canopy band's shift
    /// range. `other` is the frame on A's other side with its canopy band's shifts, `rgb` frame
    /// A's packed RGB (the colour test reads it), `green` a fixed green mask on top.
    #[allow(clippy::too_many_arguments)]
    pub fn refine(
        &mut self,
        a: &LumaView<'_>,
        b: &LumaView<'_>,
        direction: Direction,
        (x0, x1): (usize, usize),
        search: SearchRange,
        canopy_px: (f64, f64),
        other: Option<(&LumaView<'_>, (f64, f64))>,
        rgb: Option<&[u8]>,
        green: Option<&GreenMask>,
        shifts: &ShiftMap,
        canopy: &mut CanopyMap,
    ) -> Result<(), Error> {
        crate::image::check_same_size(a, b)?;
        if let Some((o, _)) = other {
            crate::image::check_same_size(a, o)?;
        }
        if let Some(mask) = green {
            mask.validate()?;
        }
        if let Some(rgb) = rgb {
            let needed = a.width() * a.height() * 3;
            if rgb.len() < needed {
                return Err(Error::BufferTooSmall {
                    len: rgb.len(),
                    needed,
                    width: a.width(),
                    height: a.height(),
                    stride: a.width() * 3,
                });
            }
        }
        let (w, h) = (a.width(), a.height());
        if !(x0 < x1 && x1 <= w) {
            return Err(Error::Parameter(crate::OutOfRange {
                name: "band",
                value: x1 as f64,
                min: (x0 + 1) as f64,
                max: w as f64,
            }));
        }
        let g = *canopy.geometry();
        if shifts.geometry() != &g {
            return Err(Error::Parameter(crate::OutOfRange {
                name: "shift map cells",
                value: shifts.len() as f64,
                min: g.len() as f64,
                max: g.len() as f64,
            }));
        }
        let bw = x1 - x0;
        self.band = (x0, x1);
        self.height = h;
        self.stats = PixelStats::default();
        self.cells.clear();
        self.cells.extend_from_slice(canopy.states());
        self.labels.clear();
        self.labels.resize(bw * h, PixelLabel::FromCell);
        self.bitmap.clear();
        self.bitmap.resize(bw * h, 0);
        if g.is_empty() {
            return Ok(());
        }
        self.cell_lookup(x0, bw, h, &g);
        self.cell_shift.clear();
        self.cell_shift
            .extend(shifts.shifts().iter().zip(shifts.statuses()).map(|(&s, &st)| {
                if st == CellStatus::Valid && s.is_finite() && s >= 0.0 {
                    s.round().min(u32::MAX as f32 - 1.0) as u32
                } else {
                    u32::MAX
                }
            }));
        let threshold = self.colour(rgb, x0, bw, h, w, g.cols);
        let cpu = self.cpu.unwrap_or_else(CpuLevel::detect).clamp_to_supported();
        let main = Side {
            view: b,
            direction,
            canopy_px,
            search: (search.min_px(), search.max_px()),
        };
        // The other side's shifts are B's scaled by the ratio of the baselines (the canopy
        // band's shifts give it), its search the same scaled.
        let other = other.map(|(o, c)| {
            let ratio = (c.0 + c.1) / (canopy_px.0 + canopy_px.1).max(f64::MIN_POSITIVE);
            let scale = |d: usize| (d as f64 * ratio).round() as usize;
            (
                Side {
                    view: o,
                    direction: direction.reversed(),
                    canopy_px: c,
                    search: (scale(search.min_px()), scale(search.max_px())),
                },
                ratio,
            )
        });
        let ntiles = (bw.div_ceil(TILE_COLS), h.div_ceil(TILE_ROWS));
        self.stats.tiles = ntiles.0 * ntiles.1;
        let span = main.search.1.max(other.map_or(0, |(s, _)| s.search.1)) + 1;
        self.stamp.clear();
        self.stamp.resize(span, u32::MAX);
        for ty in 0..ntiles.1 {
            for tx in 0..ntiles.0 {
                let tile = Tile {
                    y0: ty * TILE_ROWS,
                    rows: TILE_ROWS.min(h - ty * TILE_ROWS),
                    i0: tx * TILE_COLS,
                    cols: TILE_COLS.min(bw - tx * TILE_COLS),
                };
                let id = (ty * ntiles.0 + tx) as u32;
                self.tile(cpu, a, main, other, &tile, id, threshold, &g);
            }
        }
        // Flat pixels of the decided tiles: canopy only where the decided canopy closes over
        // them (a smooth patch inside a leaf, not the flat sky beside it).
        let r = self.params.flat_close_px;
        if r > 0 && self.labels.contains(&PixelLabel::Flat) {
            self.closed.clear();
            let labelled = self.bitmap.iter().zip(&self.labels);
            self.closed
                .extend(labelled.map(|(&v, &l)| if l == PixelLabel::Flat { 0 } else { v }));
            morph(&mut self.closed, &mut self.morph, bw, h, r, true);
            for (k, &l) in self.labels.iter().enumerate() {
                if l == PixelLabel::Flat {
                    self.bitmap[k] = self.closed[k];
                }
            }
        }
        // Colour: the frame's vegetation threshold, and the fixed green mask on top.
        for y in 0..h {
            for i in 0..bw {
                let k = y * bw + i;
                if self.bitmap[k] == 0 {
                    continue;
                }
                let mut keep = threshold.is_none_or(|t| self.veg[k] >= t);
                if let (Some(mask), Some(rgb)) = (green, rgb) {
                    let at = 3 * (y * w + x0 + i);
                    keep &= mask.is_green(rgb[at], rgb[at + 1], rgb[at + 2]);
                }
                self.bitmap[k] = u8::from(keep);
            }
        }
        if self.params.open_px > 0 {
            morph(&mut self.bitmap, &mut self.morph, bw, h, self.params.open_px, false);
        }
        self.set_cells(canopy, bw, h);
        Ok(())
    }

    /// Each band column's and row's cell, and whether it lies in that cell's pitch.
    fn cell_lookup(&mut self, x0: usize, bw: usize, h: usize, g: &crate::GridGeometry) {
        let cell_of = |v: f32, first: f32, pitch: f32, n: usize| -> (u32, bool) {
            let i = ((v - first) / pitch).round();
            let i = if i <= 0.0 { 0 } else { (i as usize).min(n - 1) };
            let inside = (v - (first + i as f32 * pitch)).abs() <= pitch / 2.0;
            (i as u32, inside)
        };
        self.col_of.clear();
        self.col_of
            .extend((0..bw).map(|i| cell_of((x0 + i) as f32 + 0.5, g.first_x_px, g.pitch_x_px, g.cols)));
        self.row_of.clear();
        self.row_of
            .extend((0..h).map(|y| cell_of(y as f32 + 0.5, g.first_y_px, g.pitch_y_px, g.rows)));
    }

    /// Whether the cell of band pixel `(i, y)` is canopy.
    fn cell_canopy(&self, i: usize, y: usize, cols: usize) -> bool {
        let c = self.row_of[y].0 as usize * cols + self.col_of[i].0 as usize;
        self.cells[c] == CanopyState::Canopy
    }

    /// The vegetation bin of every band pixel and the frame's threshold bin (`None`: no colour
    /// test, by the parameters, for want of colours, or on a frame without chroma).
    fn colour(&mut self, rgb: Option<&[u8]>, x0: usize, bw: usize, h: usize, w: usize, cols: usize) -> Option<u16> {
        let (Some(v), Some(rgb)) = (self.params.vegetation, rgb) else {
            return None;
        };
        self.veg.clear();
        self.veg.resize(bw * h, 0);
        self.hist.clear();
        self.hist.resize(BINS, 0);
        for y in 0..h {
            let row = &rgb[3 * (y * w + x0)..3 * (y * w + x0 + bw)];
            let out = &mut self.veg[y * bw..(y + 1) * bw];
            bins(row, out);
            for i in 0..bw {
                if self.cell_canopy(i, y, cols) {
                    self.hist[self.veg[y * bw + i] as usize] += 1;
                }
            }
        }
        let hist: &[u32; BINS] = self.hist.as_slice().try_into().expect("BINS bins");
        let (bin, stats) = v.threshold_bin(hist);
        self.stats.vegetation = stats;
        bin
    }

    /// Decides the pixels of one tile into `labels` and the depth bitmap.
    #[allow(clippy::too_many_arguments)]
    fn tile(
        &mut self,
        cpu: CpuLevel,
        a: &LumaView<'_>,
        main: Side<'_, '_>,
        other: Option<(Side<'_, '_>, f64)>,
        t: &Tile,
        id: u32,
        threshold: Option<u16>,
        g: &crate::GridGeometry,
    ) {
        let p = self.params;
        let (x0, x1) = self.band;
        let bw = x1 - x0;
        let h = self.height;
        // The cells whose windows reach the tile: centres within half a footprint of it.
        let span = |lo: f32, hi: f32, first: f32, pitch: f32, n: usize| -> Option<(usize, usize)> {
            let a = ((lo - first) / pitch).ceil().max(0.0) as usize;
            let b = ((hi - first) / pitch).floor();
            if b < 0.0 || a >= n {
                return None;
            }
            Some((a, (b as usize).min(n - 1)))
        };
        let tx = (x0 + t.i0) as f32;
        let ty = t.y0 as f32;
        let (reach_x, reach_y) = (g.footprint_w_px / 2.0, g.footprint_h_px / 2.0);
        let creach = p.candidate_reach_px;
        let cols = span(
            tx - reach_x,
            tx + t.cols as f32 + reach_x,
            g.first_x_px,
            g.pitch_x_px,
            g.cols,
        );
        let rows = span(
            ty - reach_y,
            ty + t.rows as f32 + reach_y,
            g.first_y_px,
            g.pitch_y_px,
            g.rows,
        );
        let (mut any_canopy, mut any_clear) = (false, false);
        self.cands.clear();
        let (smin, smax) = main.search;
        if let (Some((c0, c1)), Some((r0, r1))) = (cols, rows) {
            for r in r0..=r1 {
                for c in c0..=c1 {
                    let k = r * g.cols + c;
                    let canopy = self.cells[k] == CanopyState::Canopy;
                    any_canopy |= canopy;
                    any_clear |= !canopy;
                    let d = self.cell_shift[k];
                    let (cx, cy) = (
                        g.first_x_px + c as f32 * g.pitch_x_px,
                        g.first_y_px + r as f32 * g.pitch_y_px,
                    );
                    let near = cx >= tx - creach
                        && cx <= tx + t.cols as f32 + creach
                        && cy >= ty - creach
                        && cy <= ty + t.rows as f32 + creach;
                    if d != u32::MAX && near {
                        push(&mut self.cands, &mut self.stamp, d as usize, (smin, smax), id);
                    }
                }
            }
        }
        // Rows whose box fits in the frame.
        let (ry, rx) = (p.radius_y, p.radius_x);
        let y_lo = t.y0.max(ry);
        let y_hi = (t.y0 + t.rows).min(h.saturating_sub(ry));
        for y in t.y0..t.y0 + t.rows {
            for i in t.i0..t.i0 + t.cols {
                self.bitmap[y * bw + i] = u8::from(self.cell_canopy(i, y, g.cols));
            }
        }
        if !(any_canopy && any_clear) || y_lo >= y_hi {
            return;
        }
        let area = p.area();
        let region = TileRegion {
            x: x0 + t.i0,
            y0: y_lo,
            rows: y_hi - y_lo,
            rx,
            ry,
        };
        self.stats.active_tiles += 1;
        // The band's middle and every coarse step of the search.
        let mid = ((main.canopy_px.0 + main.canopy_px.1) / 2.0).round().max(0.0) as usize;
        push(&mut self.cands, &mut self.stamp, mid, (smin, smax), id);
        for d in (smin..=smax).step_by(p.coarse_step_px) {
            push(&mut self.cands, &mut self.stamp, d, (smin, smax), id);
        }
        let limits = Limits {
            margin: (p.margin * area as f32).round() as u32,
            occluded: (p.occluded * area as f32).round() as u32,
            min_texture: (p.min_texture * area as f32).round() as u16,
        };
        // Texture: the box sum of |A(x) − A(x + 1)|, the same kernel against A itself.
        let mut texture = [[u16::MAX; TILE_COLS]; TILE_ROWS];
        tile_box(cpu, a, a, 1, &region, &mut texture);
        let mut best_c = [[u16::MAX; TILE_COLS]; TILE_ROWS];
        let mut best_o = [[u16::MAX; TILE_COLS]; TILE_ROWS];
        let passes = |side: &Side<'_, '_>, cands: &[usize], best_c: &mut TileBest, best_o: &mut TileBest| {
            for &d in cands {
                let best = if side.in_canopy(d) { &mut *best_c } else { &mut *best_o };
                tile_box(cpu, a, side.view, side.offset(d), &region, best);
            }
            cands.len()
        };
        self.stats.tile_passes += 1 + passes(&main, &self.cands, &mut best_c, &mut best_o);
        let need_other = self.decide_tile(t, &region, [&best_c, &best_o, &texture], &limits, threshold);
        let Some((side, ratio)) = other.filter(|_| need_other) else {
            return;
        };
        self.stats.other_side_tiles += 1;
        // B's candidates scaled to the other side's baseline, and its own coarse steps.
        self.cands_other.clear();
        let (omin, omax) = side.search;
        let id = id | 0x8000_0000;
        for j in 0..self.cands.len() {
            let d = (self.cands[j] as f64 * ratio).round() as usize;
            push(&mut self.cands_other, &mut self.stamp, d, (omin, omax), id);
        }
        for d in (omin..=omax).step_by(p.coarse_step_px) {
            push(&mut self.cands_other, &mut self.stamp, d, (omin, omax), id);
        }
        self.stats.tile_passes += passes(&side, &self.cands_other, &mut best_c, &mut best_o);
        self.decide_tile(t, &region, [&best_c, &best_o, &texture], &limits, threshold);
    }

    /// Labels the pixels of `region` (in tile `t`) from their least canopy and other residuals
    /// and their texture; returns whether one the residuals put outside the canopy passes the
    /// colour test (`threshold`): the other side of frame A may show it is a hidden leaf.
    fn decide_tile(
        &mut self,
        t: &Tile,
        region: &TileRegion,
        [best_c, best_o, texture]: [&TileBest; 3],
        limits: &Limits,
        threshold: Option<u16>,
    ) -> bool {
        let bw = self.band.1 - self.band.0;
        let mut green_clear = false;
        for r in 0..region.rows {
            for c in 0..t.cols {
                let k = (region.y0 + r) * bw + t.i0 + c;
                let (label, canopy) = decide(best_c[r][c], best_o[r][c], texture[r][c], limits);
                self.labels[k] = label;
                if let Some(canopy) = canopy {
                    self.bitmap[k] = u8::from(canopy);
                    green_clear |= !canopy && threshold.is_none_or(|th| self.veg[k] >= th);
                }
            }
        }
        green_clear
    }

    /// Each cell of `canopy` from the canopy pixels of its pitch.
    fn set_cells(&mut self, canopy: &mut CanopyMap, bw: usize, h: usize) {
        let g = *canopy.geometry();
        let cells = g.len();
        self.counts.clear();
        self.counts.resize(cells, 0);
        self.totals.clear();
        self.totals.resize(cells, 0);
        for y in 0..h {
            let (row, inside) = self.row_of[y];
            if !inside {
                continue;
            }
            let base = row as usize * g.cols;
            for (i, &(col, inside)) in self.col_of.iter().enumerate() {
                if inside {
                    let c = base + col as usize;
                    self.counts[c] += u16::from(self.bitmap[y * bw + i]);
                    self.totals[c] += 1;
                }
            }
        }
        let (counts, totals) = (&self.counts, &self.totals);
        let fraction = self.params.cell_fraction;
        let need = |total: u16| (fraction * total as f32).ceil().max(1.0) as u16;
        canopy.set_states(|c, old| {
            if totals[c] == 0 {
                old
            } else if counts[c] >= need(totals[c]) {
                CanopyState::Canopy
            } else if old == CanopyState::Unknown && counts[c] == 0 {
                CanopyState::Unknown
            } else {
                CanopyState::Clear
            }
        });
    }
}

/// A tile of the band: rows `y0 .. y0 + rows`, band columns `i0 .. i0 + cols`.
struct Tile {
    y0: usize,
    rows: usize,
    i0: usize,
    cols: usize,
}

/// Adds shift `d` to `cands` once per tile `id`, if it lies in the search `lo ..= hi`.
fn push(cands: &mut Vec<usize>, stamp: &mut [u32], d: usize, (lo, hi): (usize, usize), id: u32) {
    if (lo..=hi).contains(&d) && d < stamp.len() && stamp[d] != id {
        stamp[d] = id;
        cands.push(d);
    }
}

/// The decision's thresholds as box sums of one tile's boxes.
struct Limits {
    margin: u32,
    occluded: u32,
    min_texture: u16,
}

/// A pixel's depth from its two least residuals and its texture (box sums): the label, and
/// `Some(canopy)` when the residuals decide it (`None`: it keeps its cell's state).
#[inline]
fn decide(c: u16, o: u16, texture: u16, l: &Limits) -> (PixelLabel, Option<bool>) {
    let Limits {
        margin,
        occluded,
        min_texture,
    } = *l;
    let (c, o) = (c as u32, o as u32);
    if texture < min_texture {
        (PixelLabel::Flat, None)
    } else if c.min(o) > occluded || o + margin < c {
        (PixelLabel::Clear, Some(false))
    } else if c + margin < o {
        (PixelLabel::Canopy, Some(true))
    } else {
        (PixelLabel::Flat, None)
    }
}

/// The vegetation bins of a row of packed RGB.
fn bins(rgb: &[u8], out: &mut [u16]) {
    for (o, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        *o = VegetationIndex::bin(p[0], p[1], p[2]);
    }
}

/// The pixels of a tile whose box residuals are computed: frame columns `x .. x + 16`, rows
/// `y0 .. y0 + rows` (all with the box inside the frame's rows), boxes `(2·rx + 1) × (2·ry + 1)`.
struct TileRegion {
    x: usize,
    y0: usize,
    rows: usize,
    rx: usize,
    ry: usize,
}

/// Box residuals `Σ |A(x, y) − B(x + off, y)|` of a tile's pixels (columns clamped to the
/// frame), folded into `best` by minimum.
fn tile_box(cpu: CpuLevel, a: &LumaView<'_>, b: &LumaView<'_>, off: isize, t: &TileRegion, best: &mut TileBest) {
    #[cfg(target_arch = "x86_64")]
    {
        if cpu == CpuLevel::Avx512 {
            // SAFETY: the level is clamped to what the CPU supports: AVX-512 BW is present.
            unsafe { tile_box_avx512(a, b, off, t, best) };
            return;
        }
        if cpu.has_avx2() {
            // SAFETY: AVX2 is present (the level is clamped to what the CPU supports).
            unsafe { tile_box_avx2(a, b, off, t, best) };
            return;
        }
    }
    let _ = cpu;
    tile_box_generic(a, b, off, t, best);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn tile_box_avx2(a: &LumaView<'_>, b: &LumaView<'_>, off: isize, t: &TileRegion, best: &mut TileBest) {
    tile_box_generic(a, b, off, t, best)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw")]
unsafe fn tile_box_avx512(a: &LumaView<'_>, b: &LumaView<'_>, off: isize, t: &TileRegion, best: &mut TileBest) {
    tile_box_generic(a, b, off, t, best)
}

/// The specification, and compiled with AVX2 or AVX-512 enabled (NEON on aarch64, where it is
/// the baseline) its vector versions: integer arithmetic on fixed-size rows of 32 residuals, so
/// every level gives the same sums.
#[inline(always)]
fn tile_box_generic(a: &LumaView<'_>, b: &LumaView<'_>, off: isize, t: &TileRegion, best: &mut TileBest) {
    // The box's width a constant: the horizontal sums unrolled over whole vectors.
    match t.rx {
        0 => tile_box_rx::<0>(a, b, off, t, best),
        1 => tile_box_rx::<1>(a, b, off, t, best),
        2 => tile_box_rx::<2>(a, b, off, t, best),
        3 => tile_box_rx::<3>(a, b, off, t, best),
        4 => tile_box_rx::<4>(a, b, off, t, best),
        5 => tile_box_rx::<5>(a, b, off, t, best),
        6 => tile_box_rx::<6>(a, b, off, t, best),
        _ => tile_box_rx::<MAX_RADIUS>(a, b, off, t, best),
    }
}

#[inline(always)]
fn tile_box_rx<const RX: usize>(a: &LumaView<'_>, b: &LumaView<'_>, off: isize, t: &TileRegion, best: &mut TileBest) {
    let w = a.width() as isize;
    let (rx, ry) = (RX, t.ry);
    let xa0 = t.x as isize - rx as isize;
    let xb0 = xa0 + off;
    // Both rows' 32 columns inside the frame: straight loads; else each column clamped.
    let fast = xa0 >= 0 && xa0 + SPAN as isize <= w && xb0 >= 0 && xb0 + SPAN as isize <= w;
    let taps = 2 * ry + 1;
    let mut ring = [[0u16; SPAN]; 2 * MAX_RADIUS + 1];
    let mut colsum = [0u16; SPAN];
    let mut slot = 0;
    for k in 0..t.rows + 2 * ry {
        let y = t.y0 + k - ry;
        let (ra, rb) = (a.row(y), b.row(y));
        // The new row in, the one leaving the box out (the ring starts at zero).
        let old = &mut ring[slot];
        if fast {
            let sa: &[u8; SPAN] = ra[xa0 as usize..xa0 as usize + SPAN].try_into().expect("32 columns");
            let sb: &[u8; SPAN] = rb[xb0 as usize..xb0 as usize + SPAN].try_into().expect("32 columns");
            for j in 0..SPAN {
                let d = sa[j].abs_diff(sb[j]) as u16;
                colsum[j] = colsum[j].wrapping_add(d).wrapping_sub(old[j]);
                old[j] = d;
            }
        } else {
            let clamp = |x: isize| x.clamp(0, w - 1) as usize;
            for j in 0..SPAN {
                let xa = xa0 + j as isize;
                let d = ra[clamp(xa)].abs_diff(rb[clamp(xa + off)]) as u16;
                colsum[j] = colsum[j].wrapping_add(d).wrapping_sub(old[j]);
                old[j] = d;
            }
        }
        slot = if slot + 1 == taps { 0 } else { slot + 1 };
        if k + 1 < taps {
            continue;
        }
        let out = &mut best[k + 1 - taps];
        let mut sum: [u16; TILE_COLS] = colsum[..TILE_COLS].try_into().expect("16 columns");
        for tap in 1..=2 * rx {
            let s: &[u16; TILE_COLS] = colsum[tap..tap + TILE_COLS].try_into().expect("16 columns");
            for c in 0..TILE_COLS {
                sum[c] = sum[c].wrapping_add(s[c]);
            }
        }
        for c in 0..TILE_COLS {
            out[c] = out[c].min(sum[c]);
        }
    }
}

/// Morphological opening (`closing` false: erosion, then dilation) or closing (dilation, then
/// erosion) of a 0/1 bitmap `w × h` by a `(2r + 1)²` square (separable; at the borders over the
/// pixels that exist, so the edges of the band are not eroded).
fn morph(bitmap: &mut [u8], tmp: &mut Vec<u8>, w: usize, h: usize, r: usize, closing: bool) {
    tmp.clear();
    tmp.resize(w * h, 0);
    // Each pass: min (or max) along rows into tmp, then along columns back into bitmap, whole
    // rows at a time (byte vectors).
    for dilate in [closing, !closing] {
        let f = |x: &mut u8, y: u8| *x = if dilate { (*x).max(y) } else { (*x).min(y) };
        for (src, dst) in bitmap.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
            dst.copy_from_slice(src);
            for k in 1..=r.min(w - 1) {
                // dst[x] with src[x + k] and src[x - k], where they exist.
                for (d, &v) in dst[..w - k].iter_mut().zip(&src[k..]) {
                    f(d, v);
                }
                for (d, &v) in dst[k..].iter_mut().zip(&src[..w - k]) {
                    f(d, v);
                }
            }
        }
        for y in 0..h {
            let (lo, hi) = (y.saturating_sub(r), (y + r + 1).min(h));
            let (dst, rest) = (y * w, &tmp[..]);
            bitmap[dst..dst + w].copy_from_slice(&rest[y * w..(y + 1) * w]);
            for yy in lo..hi {
                let row = &tmp[yy * w..(yy + 1) * w];
                for (d, &v) in bitmap[dst..dst + w].iter_mut().zip(row) {
                    f(d, v);
                }
            }
        }
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopy::{CanopyThreshold, InvalidPolicy};
    use crate::shiftmap::{CellStatus, GridGeometry, ShiftMap};

    fn texture(x: i64, y: i64, salt: u64) -> u8 {
        let mut z =
            (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ salt;
        z ^= z >> 29;
        z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        (z >> 56) as u8
    }

    /// A near square (shift 20) over a far background (shift 6), leftward: A(x) = B(x − d).
    fn pair(w: usize, h: usize, square: (usize, usize, usize, usize)) -> (Vec<u8>, Vec<u8>) {
        let (sx0, sx1, sy0, sy1) = square;
        let mut a = vec![0; w * h];
        let mut b = vec![0; w * h];
        for y in 0..h {
            for x in 0..w {
                let near_a = (sx0..sx1).contains(&x) && (sy0..sy1).contains(&y);
                a[y * w + x] = if near_a {
                    texture(x as i64, y as i64, 1)
                } else {
                    texture(x as i64, y as i64, 2)
                };
                // B at x shows what A shows at x + d.
                let xn = x as i64 + 20;
                let near_b = (sx0 as i64..sx1 as i64).contains(&xn) && (sy0..sy1).contains(&y);
                b[y * w + x] = if near_b {
                    texture(xn, y as i64, 1)
                } else {
                    texture(x as i64 + 6, y as i64, 2)
                };
            }
        }
        (a, b)
    }

    /// The cells of the paper's grid from column `x0`: shift 20 (canopy) where the cell's
    /// window touches `square` (the cells' fattening), 6 elsewhere.
    fn fattened(w: usize, h: usize, x0: usize, square: (usize, usize, usize, usize)) -> (ShiftMap, CanopyMap) {
        let g = GridGeometry::regular((w - x0 - 16) / 4 + 1, (h - 16) / 4 + 1, x0, (16, 16), (4, 4));
        let (sx0, sx1, sy0, sy1) = square;
        let mut shifts = Vec::new();
        for row in 0..g.rows {
            for col in 0..g.cols {
                let (cx, cy) = g.centre(col, row);
                let touches =
                    cx + 8.0 > sx0 as f32 && cx - 8.0 < sx1 as f32 && cy + 8.0 > sy0 as f32 && cy - 8.0 < sy1 as f32;
                shifts.push(if touches { 20.0 } else { 6.0 });
            }
        }
        let n = g.len();
        let shifts = ShiftMap::from_parts(g, shifts, vec![0.0; n], vec![CellStatus::Valid; n]).unwrap();
        let mut map = CanopyMap::new();
        map.update(
            &shifts,
            1.0,
            1.0,
            CanopyThreshold::new(1.0 / 25.0, 1.0 / 15.0).unwrap(),
            InvalidPolicy::Clear,
        );
        (shifts, map)
    }

    fn wrong_cells(map: &CanopyMap, square: (usize, usize, usize, usize)) -> usize {
        let g = *map.geometry();
        let (sx0, sx1, sy0, sy1) = square;
        let mut wrong = 0;
        for row in 0..g.rows {
            for col in 0..g.cols {
                let (cx, cy) = g.centre(col, row);
                let inside = (sx0 as f32..sx1 as f32).contains(&cx) && (sy0 as f32..sy1 as f32).contains(&cy);
                wrong += usize::from((map.state(col, row) == CanopyState::Canopy) != inside);
            }
        }
        wrong
    }

    #[test]
    fn pixels_undo_the_cells_fattening_at_a_textured_background() {
        let (w, h) = (120, 64);
        let square = (60, 90, 20, 44);
        let (a, b) = pair(w, h, square);
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        let (shifts, mut map) = fattened(w, h, 30, square);
        let before = wrong_cells(&map, square);
        // Cells canopy when half their pitch is: a cell then reads what its centre sees.
        let params = PixelParams {
            cell_fraction: 0.5,
            ..PixelParams::default()
        };
        let mut r = PixelRefiner::new(params).unwrap();
        let search = SearchRange::new(0, 28).unwrap();
        r.refine(
            &va,
            &vb,
            Direction::Leftward,
            (30, w),
            search,
            (15.0, 25.0),
            None,
            None,
            None,
            &shifts,
            &mut map,
        )
        .unwrap();
        let after = wrong_cells(&map, square);
        let g = *map.geometry();
        // Only cells at the square's edges may go either way.
        assert!(
            after <= (g.cols / 3 + g.rows / 2),
            "{after} cells wrong of {} ({before} before)",
            g.len()
        );
        assert!(after * 4 < before, "{after} wrong after, {before} before");
        let (labels, lx0, lw, _) = r.labels();
        assert_eq!((lx0, lw), (30, 90));
        // Just outside the square's left edge (fattened cells): decided clear; inside its edge:
        // canopy (decided, or kept from cells that all agree).
        assert_eq!(labels[30 * lw + (56 - 30)], PixelLabel::Clear);
        assert_ne!(labels[30 * lw + (63 - 30)], PixelLabel::Clear);
        assert_eq!(r.canopy_pixels()[30 * lw + (63 - 30)], 1);
        assert_eq!(r.canopy_pixels()[30 * lw + (56 - 30)], 0);
        assert!(r.stats().active_tiles > 0 && r.stats().active_tiles < r.stats().tiles);
    }

    /// `r` on the band from column 30, search 0..28, canopy shifts 15..25, frame B alone, frame
    /// A's colours `rgb`.
    fn refine_leftward(
        r: &mut PixelRefiner,
        (va, vb): (&LumaView<'_>, &LumaView<'_>),
        w: usize,
        rgb: &[u8],
        shifts: &ShiftMap,
        map: &mut CanopyMap,
    ) {
        let search = SearchRange::new(0, 28).unwrap();
        r.refine(
            va,
            vb,
            Direction::Leftward,
            (30, w),
            search,
            (15.0, 25.0),
            None,
            Some(rgb),
            None,
            shifts,
            map,
        )
        .unwrap();
    }

    #[test]
    fn colour_keeps_the_leaf_and_drops_the_wood_at_the_same_depth() {
        // Two near squares at canopy depth: a green one (a leaf) and a brown one (a trunk).
        let (w, h) = (160, 64);
        let leaf = (50, 80, 16, 48);
        let (a, b) = pair(w, h, leaf);
        // The same scene's colours: the leaf green, everything else brown-grey; the right half of
        // the square set apart as wood.
        let mut rgb = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                let v = a[y * w + x];
                let green = (50..65).contains(&x) && (16..48).contains(&y);
                let px = if green {
                    [v / 3, v, v / 3]
                } else {
                    [v, (v as u32 * 3 / 4) as u8, v / 2]
                };
                rgb[3 * (y * w + x)..3 * (y * w + x) + 3].copy_from_slice(&px);
            }
        }
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        let (shifts, mut map) = fattened(w, h, 30, leaf);
        let mut r = PixelRefiner::new(PixelParams::default()).unwrap();
        refine_leftward(&mut r, (&va, &vb), w, &rgb, &shifts, &mut map);
        let t = r.stats().vegetation.threshold.expect("a colour frame");
        assert!((0.05..=0.25).contains(&t), "{t}");
        let px = r.canopy_pixels();
        let bw = w - 30;
        let at = |x: usize, y: usize| px[y * bw + x - 30];
        assert_eq!(at(57, 32), 1, "the green leaf stays");
        assert_eq!(at(72, 32), 0, "the brown wood at the same depth goes");
        // A grey frame has no colour: the test is skipped, the depth alone decides.
        let grey: Vec<u8> = a.iter().flat_map(|&v| [v, v, v]).collect();
        let (shifts, mut map) = fattened(w, h, 30, leaf);
        refine_leftward(&mut r, (&va, &vb), w, &grey, &shifts, &mut map);
        assert_eq!(r.stats().vegetation.threshold, None);
        assert_eq!(r.canopy_pixels()[32 * bw + 72 - 30], 1);
    }

    /// The box residual of pixel `(x, y)` at offset `off`, as simply as it can be written.
    fn naive_box(a: &LumaView<'_>, b: &LumaView<'_>, off: isize, x: usize, y: usize, rx: usize, ry: usize) -> u16 {
        let w = a.width() as isize;
        let mut s = 0u32;
        for yy in y - ry..=y + ry {
            for xx in x as isize - rx as isize..=x as isize + rx as isize {
                let pa = a.row(yy)[xx.clamp(0, w - 1) as usize];
                let pb = b.row(yy)[(xx + off).clamp(0, w - 1) as usize];
                s += pa.abs_diff(pb) as u32;
            }
        }
        s as u16
    }

    #[test]
    fn every_cpu_level_gives_the_naive_box_residuals() {
        let (w, h) = (77, 40);
        let (a, b) = pair(w, h, (30, 60, 10, 30));
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        for cpu in CpuLevel::all_supported() {
            for (rx, ry) in [(2, 2), (0, 0), (1, 3), (7, 7)] {
                // Tiles at the left edge, inside, at the right edge (clamped columns), and
                // offsets both ways.
                for x in [0usize, 5, 30, 61] {
                    for off in [-29isize, -6, 0, 1, 13] {
                        let y0 = ry + 1;
                        let rows = TILE_ROWS.min(h - ry - y0);
                        let t = TileRegion { x, y0, rows, rx, ry };
                        let mut best = [[u16::MAX; TILE_COLS]; TILE_ROWS];
                        tile_box(cpu, &va, &vb, off, &t, &mut best);
                        for (r, row) in best.iter().enumerate().take(rows) {
                            for (c, &got) in row.iter().enumerate() {
                                if x + c >= w {
                                    continue;
                                }
                                let want = naive_box(&va, &vb, off, x + c, y0 + r, rx, ry);
                                assert_eq!(got, want, "{cpu:?} r {rx},{ry} x {x} off {off} at {r},{c}");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_maps_do_not_depend_on_the_cpu_level() {
        let (w, h) = (150, 70);
        let square = (60, 95, 14, 50);
        let (a, b) = pair(w, h, square);
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        let run = |cpu| {
            let (shifts, mut map) = fattened(w, h, 30, square);
            let mut r = PixelRefiner::new(PixelParams::default()).unwrap();
            r.set_cpu(cpu);
            let other = (&vb, (15.0, 25.0));
            r.refine(
                &va,
                &vb,
                Direction::Leftward,
                (30, w),
                SearchRange::new(0, 28).unwrap(),
                (15.0, 25.0),
                Some(other),
                None,
                None,
                &shifts,
                &mut map,
            )
            .unwrap();
            (map, r.canopy_pixels().to_vec(), r.labels().0.to_vec())
        };
        let reference = run(CpuLevel::Scalar);
        for cpu in CpuLevel::all_supported() {
            assert!(run(cpu) == reference, "{cpu:?}");
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let e = PixelRefiner::new(PixelParams {
            radius_x: 9,
            ..PixelParams::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("pixel.radius_x"), "{e}");
        let e = PixelParams {
            margin: f32::NAN,
            ..PixelParams::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("pixel.margin"), "{e}");
        let e = PixelParams {
            coarse_step_px: 0,
            ..PixelParams::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("pixel.coarse_step_px"), "{e}");
    }
}
