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
//!    its centre) are canopy, and keeps that share as its cover ([`CanopyMap::covers`]), which
//!    the nozzle zones average: a cell a quarter covered counts a quarter, not a whole cell.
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
    /// Boxes 3 wide and 5 tall, no margin (the better hypothesis wins), occlusion above 24 grey levels,
    /// texture at least 3 grey levels (above what sensor noise of σ = 2 gives a flat sky), a
    /// 5 × 5 opening (the simulated shoots are 2–4 px wide at 1.5 m), a cell canopy when a quarter of
    /// its pitch is, the shifts of the cells within 4 px and every 16th shift candidates, the
    /// colour test on.
    fn default() -> Self {
        Self {
            radius_x: 1,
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
    /// The morphology's rows, packed 64 pixels to a word.
    words: Vec<u64>,
    /// Whether a pixel of the last refinement was labelled flat (its residuals could not tell).
    any_flat: bool,
    /// The closing of the decided canopy, for the flat pixels.
    closed: Vec<u8>,
    /// The vegetation bin of each pixel of the band.
    veg: Vec<u16>,
    /// The histogram of the bins of the canopy cells' pixels.
    hist: Vec<u32>,
    /// Canopy pixels per band column over the rows of one cell row.
    colsum: Vec<u16>,
    /// Each band column's cell column, and whether it lies in that cell's pitch.
    col_of: Vec<(u32, bool)>,
    /// Each row's cell row, and whether it lies in that cell's pitch.
    row_of: Vec<(u32, bool)>,
    /// The band columns in each cell column's pitch: `(cell column, first, end)`, runs in order.
    col_runs: Vec<(u32, u32, u32)>,
    /// The table of sums of the canopy cells: `sat[r·(cols + 1) + c]` counts those of rows
    /// `..r` and columns `..c`.
    sat: Vec<u32>,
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
        self.any_flat = false;
        if g.is_empty() {
            return Ok(());
        }
        self.cell_lookup(x0, bw, h, &g);
        self.sat.clear();
        self.sat.resize((g.rows + 1) * (g.cols + 1), 0);
        for r in 0..g.rows {
            let mut run = 0;
            for c in 0..g.cols {
                run += u32::from(self.cells[r * g.cols + c] == CanopyState::Canopy);
                self.sat[(r + 1) * (g.cols + 1) + c + 1] = self.sat[r * (g.cols + 1) + c + 1] + run;
            }
        }
        self.cell_shift.clear();
        self.cell_shift
            .extend(shifts.shifts().iter().zip(shifts.statuses()).map(|(&s, &st)| {
                if st == CellStatus::Valid && s.is_finite() && s >= 0.0 {
                    s.round().min(u32::MAX as f32 - 1.0) as u32
                } else {
                    u32::MAX
                }
            }));
        self.fill_from_cells(bw, h, g.cols);
        let threshold = self.colour(rgb, x0, bw, h, w);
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
        if r > 0 && self.any_flat {
            self.closed.clear();
            self.closed.resize(bw * h, 0);
            for ((d, &v), &l) in self.closed.iter_mut().zip(&self.bitmap).zip(&self.labels) {
                *d = v & 0u8.wrapping_sub(u8::from(l as u8 != PixelLabel::Flat as u8));
            }
            morph(&mut self.closed, &mut self.words, bw, h, r, true);
            for ((v, &c), &l) in self.bitmap.iter_mut().zip(&self.closed).zip(&self.labels) {
                let flat = 0u8.wrapping_sub(u8::from(l as u8 == PixelLabel::Flat as u8));
                *v = (*v & !flat) | (c & flat);
            }
        }
        // Colour: the frame's vegetation threshold, and the fixed green mask on top.
        if let Some(t) = threshold {
            for (v, &bin) in self.bitmap.iter_mut().zip(&self.veg) {
                *v &= u8::from(bin >= t);
            }
        }
        if let (Some(mask), Some(rgb)) = (green, rgb) {
            for y in 0..h {
                let row = &rgb[3 * (y * w + x0)..3 * (y * w + x0 + bw)];
                for (v, p) in self.bitmap[y * bw..(y + 1) * bw].iter_mut().zip(row.chunks_exact(3)) {
                    if *v != 0 && !mask.is_green(p[0], p[1], p[2]) {
                        *v = 0;
                    }
                }
            }
        }
        if self.params.open_px > 0 {
            morph(&mut self.bitmap, &mut self.words, bw, h, self.params.open_px, false);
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
        self.col_runs.clear();
        for (i, &(col, inside)) in self.col_of.iter().enumerate() {
            match self.col_runs.last_mut() {
                Some((c, _, end)) if inside && *c == col && *end == i as u32 => *end += 1,
                _ if inside => self.col_runs.push((col, i as u32, i as u32 + 1)),
                _ => {}
            }
        }
    }

    /// Each band pixel's depth bitmap from its cell's state (1 canopy): what the pixels keep
    /// where the tiles' residuals do not decide them. Rows of one cell row are copies.
    fn fill_from_cells(&mut self, bw: usize, h: usize, cols: usize) {
        for y in 0..h {
            let row = self.row_of[y].0;
            if y > 0 && self.row_of[y - 1].0 == row {
                self.bitmap.copy_within((y - 1) * bw..y * bw, y * bw);
                continue;
            }
            let cells = &self.cells[row as usize * cols..(row as usize + 1) * cols];
            for (v, &(col, _)) in self.bitmap[y * bw..(y + 1) * bw].iter_mut().zip(&self.col_of) {
                *v = u8::from(cells[col as usize] == CanopyState::Canopy);
            }
        }
    }

    /// The vegetation bin of every band pixel and the frame's threshold bin (`None`: no colour
    /// test, by the parameters, for want of colours, or on a frame without chroma).
    fn colour(&mut self, rgb: Option<&[u8]>, x0: usize, bw: usize, h: usize, w: usize) -> Option<u16> {
        let (Some(v), Some(rgb)) = (self.params.vegetation, rgb) else {
            return None;
        };
        self.veg.clear();
        self.veg.resize(bw * h, 0);
        self.hist.clear();
        self.hist.resize(BINS, 0);
        let cpu = self.cpu.unwrap_or_else(CpuLevel::detect).clamp_to_supported();
        for y in 0..h {
            let row = &rgb[3 * (y * w + x0)..3 * (y * w + x0 + bw)];
            let out = &mut self.veg[y * bw..(y + 1) * bw];
            crate::kernels::vegetation_bins(cpu, row, out);
            // The pixels of canopy cells: the depth bitmap still holds the cells' states.
            let hist: &mut [u32; BINS] = (&mut self.hist[..]).try_into().expect("BINS bins");
            for (&bin, &cell) in out.iter().zip(&self.bitmap[y * bw..(y + 1) * bw]) {
                if cell != 0 {
                    hist[(bin as usize).min(BINS - 1)] += 1;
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
        let x0 = self.band.0;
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
        // Rows whose box fits in the frame.
        let (ry, rx) = (p.radius_y, p.radius_x);
        let y_lo = t.y0.max(ry);
        let y_hi = (t.y0 + t.rows).min(h.saturating_sub(ry));
        let (Some((c0, c1)), Some((r0, r1))) = (cols, rows) else {
            return;
        };
        // Canopy cells among those reaching the tile, from the table of sums.
        let sat = |r: usize, c: usize| self.sat[r * (g.cols + 1) + c];
        let canopy_cells = sat(r1 + 1, c1 + 1) + sat(r0, c0) - sat(r0, c1 + 1) - sat(r1 + 1, c0);
        let reaching = ((r1 - r0 + 1) * (c1 - c0 + 1)) as u32;
        if canopy_cells == 0 || canopy_cells == reaching || y_lo >= y_hi {
            return;
        }
        // The candidates: the shifts of the cells near the tile.
        self.cands.clear();
        let (smin, smax) = main.search;
        let near_x = |c: usize| {
            let cx = g.first_x_px + c as f32 * g.pitch_x_px;
            cx >= tx - creach && cx <= tx + t.cols as f32 + creach
        };
        let near_y = |r: usize| {
            let cy = g.first_y_px + r as f32 * g.pitch_y_px;
            cy >= ty - creach && cy <= ty + t.rows as f32 + creach
        };
        for r in (r0..=r1).filter(|&r| near_y(r)) {
            for c in (c0..=c1).filter(|&c| near_x(c)) {
                let d = self.cell_shift[r * g.cols + c];
                if d != u32::MAX {
                    push(&mut self.cands, &mut self.stamp, d as usize, (smin, smax), id);
                }
            }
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
            margin: (p.margin * area as f32).round() as u16,
            occluded: (p.occluded * area as f32).round() as u16,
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
        let (n, th) = (t.cols, threshold.unwrap_or(0));
        let mut green_clear = false;
        let mut flat = false;
        for r in 0..region.rows {
            let k = (region.y0 + r) * bw + t.i0;
            // Per column: 1 canopy, 0 clear, kept otherwise; the label's byte.
            let (mut canopy, mut clear) = ([0u8; TILE_COLS], [0u8; TILE_COLS]);
            for c in 0..TILE_COLS {
                let (can, clr) = decide(best_c[r][c], best_o[r][c], texture[r][c], limits);
                (canopy[c], clear[c]) = (u8::from(can), u8::from(clr));
            }
            for ((b, &can), &clr) in self.bitmap[k..k + n].iter_mut().zip(&canopy).zip(&clear) {
                *b = (*b | can) & (clr ^ 1);
            }
            for ((l, &can), &clr) in self.labels[k..k + n].iter_mut().zip(&canopy).zip(&clear) {
                *l = match (can, clr) {
                    (0, 0) => PixelLabel::Flat,
                    (0, _) => PixelLabel::Clear,
                    _ => PixelLabel::Canopy,
                };
            }
            flat |= (0..n).any(|c| canopy[c] | clear[c] == 0);
            green_clear |= match self.veg.get(k..k + n) {
                Some(veg) if threshold.is_some() => (0..n).any(|c| clear[c] != 0 && veg[c] >= th),
                _ => clear[..n].contains(&1),
            };
        }
        // Set by a first decision that the other side may revise: at worst a closing that
        // changes nothing.
        self.any_flat |= flat;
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
        // The rows in one cell's pitch follow each other: their columns are summed first, then
        // each cell takes the sum over the columns of its pitch.
        let mut y = 0;
        while y < h {
            let (row, inside) = self.row_of[y];
            if !inside {
                y += 1;
                continue;
            }
            self.colsum.clear();
            self.colsum.resize(bw, 0);
            let mut rows = 0;
            while y < h && self.row_of[y] == (row, true) {
                for (s, &v) in self.colsum.iter_mut().zip(&self.bitmap[y * bw..(y + 1) * bw]) {
                    *s += u16::from(v);
                }
                rows += 1;
                y += 1;
            }
            let base = row as usize * g.cols;
            for &(col, i0, i1) in &self.col_runs {
                let c = base + col as usize;
                self.counts[c] += self.colsum[i0 as usize..i1 as usize].iter().sum::<u16>();
                self.totals[c] += rows * (i1 - i0) as u16;
            }
        }
        canopy.set_from_counts(&self.counts, &self.totals, self.params.cell_fraction);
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
    margin: u16,
    occluded: u16,
    min_texture: u16,
}

/// A pixel's depth from its two least residuals and its texture (box sums): `(canopy, clear)`,
/// neither when the residuals cannot tell (too little texture, or a tie): it then keeps its
/// cell's state, or the closing's. Branch-free, so that a tile row is decided in vectors.
#[inline(always)]
fn decide(c: u16, o: u16, texture: u16, l: &Limits) -> (bool, bool) {
    // In 16 bits: a sum that saturates is above any residual, as the true sum is.
    let textured = texture >= l.min_texture;
    let clear = textured & ((c.min(o) > l.occluded) | (o.saturating_add(l.margin) < c));
    let canopy = textured & !clear & (c.saturating_add(l.margin) < o);
    (canopy, clear)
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
/// frame), folded into `best` by minimum: by the level's kernel (`kernels::tile_box`) when the
/// tile's 32 columns lie inside both frames, else by the generic code, which clamps them.
fn tile_box(cpu: CpuLevel, a: &LumaView<'_>, b: &LumaView<'_>, off: isize, t: &TileRegion, best: &mut TileBest) {
    if let Some((xa, xb)) = columns_inside(a.width(), t.x, t.rx, off).filter(|_| t.rows > 0) {
        let n = t.rows + 2 * t.ry;
        let (ra, rb) = (a.rows(t.y0 - t.ry, n), b.rows(t.y0 - t.ry, n));
        let (ra, rb) = ((&ra[xa..], a.stride()), (&rb[xb..], b.stride()));
        if crate::kernels::tile_box(cpu, ra, rb, t.rows, (t.rx, t.ry), best) {
            return;
        }
    }
    tile_box_clamped(cpu, a, b, off, t, best);
}

/// [`tile_box`] by the generic code, compiled for the level (out of line: the kernels' call
/// stays small enough to inline into the candidates' loop).
#[inline(never)]
fn tile_box_clamped(
    cpu: CpuLevel,
    a: &LumaView<'_>,
    b: &LumaView<'_>,
    off: isize,
    t: &TileRegion,
    best: &mut TileBest,
) {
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

/// The first columns of A's and B's 32 residual columns of a tile at column `x` (box half
/// width `rx`, B `off` columns from A), when both runs lie inside a frame `w` wide.
fn columns_inside(w: usize, x: usize, rx: usize, off: isize) -> Option<(usize, usize)> {
    let xa = x as isize - rx as isize;
    let xb = xa + off;
    let inside = |x: isize| x >= 0 && x + SPAN as isize <= w as isize;
    (inside(xa) && inside(xb)).then_some((xa as usize, xb as usize))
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
    let ry = t.ry;
    let xa0 = t.x as isize - RX as isize;
    let xb0 = xa0 + off;
    let taps = 2 * ry + 1;
    let n = t.rows + 2 * ry;
    // The residual rows, 8 bits each: the tile's rows and the box's reach above and below.
    let mut diff = [[0u8; SPAN]; TILE_ROWS + 2 * MAX_RADIUS];
    let diff = &mut diff[..n];
    // Both rows' 32 columns inside the frame: straight loads; else each column clamped into a
    // copy (one loop for both, so that it is vectorised).
    let fast = columns_inside(a.width(), t.x, RX, off).is_some();
    let clamp = |x: isize| x.clamp(0, w - 1) as usize;
    let (mut ca, mut cb) = ([0u8; SPAN], [0u8; SPAN]);
    // The rows as one slice each, so that a row is an offset rather than a look-up.
    let (block_a, block_b) = (a.rows(t.y0 - ry, n), b.rows(t.y0 - ry, n));
    let (stride_a, stride_b) = (a.stride(), b.stride());
    for (k, d) in diff.iter_mut().enumerate() {
        let (sa, sb): (&[u8; SPAN], &[u8; SPAN]) = if fast {
            let (xa, xb) = (k * stride_a + xa0 as usize, k * stride_b + xb0 as usize);
            (
                block_a[xa..xa + SPAN].try_into().expect("32 columns"),
                block_b[xb..xb + SPAN].try_into().expect("32 columns"),
            )
        } else {
            let y = t.y0 + k - ry;
            let (ra, rb) = (a.row(y), b.row(y));
            for j in 0..SPAN {
                let xa = xa0 + j as isize;
                (ca[j], cb[j]) = (ra[clamp(xa)], rb[clamp(xa + off)]);
            }
            (&ca, &cb)
        };
        for j in 0..SPAN {
            d[j] = sa[j].abs_diff(sb[j]);
        }
    }
    // The box's column sums slide down the rows: the new row in, the one leaving out.
    let mut colsum = [0u16; SPAN];
    for d in &diff[..taps] {
        for j in 0..SPAN {
            colsum[j] += d[j] as u16;
        }
    }
    for (r, out) in best[..t.rows].iter_mut().enumerate() {
        if r > 0 {
            let (gone, new) = (&diff[r - 1], &diff[r - 1 + taps]);
            for j in 0..SPAN {
                colsum[j] = colsum[j].wrapping_add(new[j] as u16).wrapping_sub(gone[j] as u16);
            }
        }
        let mut sum: [u16; TILE_COLS] = colsum[..TILE_COLS].try_into().expect("16 columns");
        for tap in 1..=2 * RX {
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
/// pixels that exist, so the edges of the band are not eroded). The bitmap is packed 64 pixels
/// to a word, column of words by column of words (`words[j·h + y]` holds pixels
/// `64j .. 64j + 64` of row `y`): a shift of a word moves 64 pixels, and every pass runs down
/// a column of words, in vectors.
fn morph(bitmap: &mut [u8], words: &mut Vec<u64>, w: usize, h: usize, r: usize, closing: bool) {
    let nw = w.div_ceil(64);
    words.clear();
    words.resize(2 * nw * h + h, 0);
    let (cur, rest) = words.split_at_mut(nw * h);
    let (tmp, fill) = rest.split_at_mut(nw * h);
    for (y, src) in bitmap.chunks_exact(w).enumerate() {
        for (j, chunk) in src.chunks(64).enumerate() {
            cur[j * h + y] = pack64(chunk);
        }
    }
    if closing {
        morph_pass::<true>(cur, tmp, fill, w, h, r);
        morph_pass::<false>(cur, tmp, fill, w, h, r);
    } else {
        morph_pass::<false>(cur, tmp, fill, w, h, r);
        morph_pass::<true>(cur, tmp, fill, w, h, r);
    }
    for (y, dst) in bitmap.chunks_exact_mut(w).enumerate() {
        for (j, chunk) in dst.chunks_mut(64).enumerate() {
            unpack64(cur[j * h + y], chunk);
        }
    }
}

/// One dilation (`DILATE`) or erosion of [`morph`]'s packed bitmap `cur`, through `tmp`; `fill`
/// is a column of scratch words.
fn morph_pass<const DILATE: bool>(cur: &mut [u64], tmp: &mut [u64], fill: &mut [u64], w: usize, h: usize, r: usize) {
    let op = |x: u64, y: u64| if DILATE { x | y } else { x & y };
    let nw = w.div_ceil(64);
    // Beyond the band: what changes nothing (0 for a dilation, 1 for an erosion).
    fill.fill(if DILATE { 0 } else { u64::MAX });
    if !w.is_multiple_of(64) {
        let pad = u64::MAX << (w % 64);
        for v in &mut cur[(nw - 1) * h..] {
            *v = if DILATE { *v & !pad } else { *v | pad };
        }
    }
    // Along the rows: pixel x with x ± k, k = 1 ..= r, carried across the words.
    tmp.copy_from_slice(cur);
    for k in 1..=r.min(63) {
        for j in 0..nw {
            let col = &cur[j * h..(j + 1) * h];
            let next = if j + 1 < nw {
                &cur[(j + 1) * h..(j + 2) * h]
            } else {
                &*fill
            };
            let prev = if j > 0 { &cur[(j - 1) * h..j * h] } else { &*fill };
            let out = &mut tmp[j * h..(j + 1) * h];
            for y in 0..h {
                let ahead = (col[y] >> k) | (next[y] << (64 - k));
                let behind = (col[y] << k) | (prev[y] >> (64 - k));
                out[y] = op(out[y], op(ahead, behind));
            }
        }
    }
    // Down the columns: row y with the rows y − r ..= y + r that exist.
    for j in 0..nw {
        let col = &tmp[j * h..(j + 1) * h];
        let out = &mut cur[j * h..(j + 1) * h];
        out.copy_from_slice(col);
        for dy in 1..=r.min(h.saturating_sub(1)) {
            for (o, &v) in out[..h - dy].iter_mut().zip(&col[dy..]) {
                *o = op(*o, v);
            }
            for (o, &v) in out[dy..].iter_mut().zip(&col[..h - dy]) {
                *o = op(*o, v);
            }
        }
    }
}

/// Packs up to 64 bytes of 0 or 1 into a word, byte `i` at bit `i`.
#[inline]
fn pack64(chunk: &[u8]) -> u64 {
    let mut v = 0u64;
    let mut eights = chunk.chunks_exact(8);
    for (n, e) in eights.by_ref().enumerate() {
        // Eight bytes of 0 or 1 to eight bits: byte i lands on bit 56 + i, and no two
        // products meet above bit 55.
        let x = u64::from_le_bytes(e.try_into().expect("8 bytes"));
        v |= (x.wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * n);
    }
    let done = chunk.len() - eights.remainder().len();
    for (i, &b) in eights.remainder().iter().enumerate() {
        v |= u64::from(b) << (done + i);
    }
    v
}

/// Eight bits to eight bytes of 0 or 1 (byte i is bit i).
const SPREAD: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut v = 0;
    while v < 256 {
        let mut i = 0;
        while i < 8 {
            t[v] |= (((v >> i) & 1) as u64) << (8 * i);
            i += 1;
        }
        v += 1;
    }
    t
};

/// Unpacks a word into up to 64 bytes of 0 or 1 ([`pack64`]'s layout).
#[inline]
fn unpack64(word: u64, chunk: &mut [u8]) {
    let done = chunk.len() / 8 * 8;
    let mut eights = chunk.chunks_exact_mut(8);
    for (n, e) in eights.by_ref().enumerate() {
        e.copy_from_slice(&SPREAD[((word >> (8 * n)) & 0xFF) as usize].to_le_bytes());
    }
    for (i, b) in eights.into_remainder().iter_mut().enumerate() {
        *b = ((word >> (done + i)) & 1) as u8;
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
        // Each cell's canopy share: a cell is canopy exactly when its share reaches the
        // fraction; the square's edges cover parts of cells, its inside whole ones.
        let covers = map.covers().expect("the covers of a map decided pixel by pixel");
        assert_eq!(covers.len(), g.len());
        for (i, (&c, &s)) in covers.iter().zip(map.states()).enumerate() {
            assert_eq!(s == CanopyState::Canopy, c >= 0.5, "cell {i}: {s:?} at a cover of {c}");
        }
        assert!(covers.contains(&1.0) && covers.contains(&0.0));
        assert!(covers.iter().any(|&c| c > 0.0 && c < 1.0), "{covers:?}");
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

    /// Where the tile's 32 columns leave a frame the generic code clamps them, inside both the
    /// level's kernel runs: at every level, radius and row count, on an even frame with padded
    /// rows and an odd one without, with tiles and offsets one column either side of that
    /// boundary, the residuals are the naive box's.
    #[test]
    fn tile_residuals_at_the_frame_edges_are_the_naive_box_at_every_level() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(808);
        let (mut inside, mut clamped) = (0, 0);
        for ((w, h, stride), cpu) in [(90, 30, 97), (77, 27, 77)]
            .into_iter()
            .flat_map(|size| CpuLevel::all_supported().into_iter().map(move |cpu| (size, cpu)))
        {
            let frame = |rng: &mut rand_pcg::Pcg64| -> Vec<u8> { (0..stride * h).map(|_| rng.r#gen()).collect() };
            let (a, b) = (frame(&mut rng), frame(&mut rng));
            let va = LumaView::with_stride(&a, w, h, stride).unwrap();
            let vb = LumaView::with_stride(&b, w, h, stride).unwrap();
            for rx in 0..=MAX_RADIUS {
                for ry in [0, 1, 2, 5, 7] {
                    for rows in 1..=TILE_ROWS {
                        let y0 = rng.gen_range(ry..=h - ry - rows);
                        // The first residual column xa = x − rx at 0 and at w − 32, one
                        // either side; B's first column xa + off likewise.
                        let edge = w - SPAN + rx;
                        for x in [rx.saturating_sub(1), rx, rx + 1, edge - 1, edge, edge + 1] {
                            let xa = x as isize - rx as isize;
                            let last = (w - SPAN) as isize;
                            for off in [-xa - 1, -xa, -xa + 1, last - xa - 1, last - xa, last - xa + 1, 0, 1] {
                                match columns_inside(w, x, rx, off) {
                                    Some(_) => inside += 1,
                                    None => clamped += 1,
                                }
                                let t = TileRegion { x, y0, rows, rx, ry };
                                let start: TileBest = std::array::from_fn(|_| std::array::from_fn(|_| rng.r#gen()));
                                let mut best = start;
                                tile_box(cpu, &va, &vb, off, &t, &mut best);
                                for (r, row) in best.iter().enumerate() {
                                    for (c, &got) in row.iter().enumerate() {
                                        let want = if r < rows && x + c < w {
                                            start[r][c].min(naive_box(&va, &vb, off, x + c, y0 + r, rx, ry))
                                        } else if r < rows {
                                            continue;
                                        } else {
                                            start[r][c]
                                        };
                                        assert_eq!(
                                            got, want,
                                            "{cpu:?} w {w} r {rx},{ry} rows {rows} x {x} off {off} at {r},{c}"
                                        );
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        assert!(inside > 1000 && clamped > 1000, "{inside} inside, {clamped} clamped");
    }

    #[test]
    fn the_maps_do_not_depend_on_the_cpu_level() {
        // The default box (3 wide) and a 5 wide one, on an even and an odd frame width.
        for (w, radius_x) in [(150, 1), (150, 2), (151, 1), (143, 2)] {
            maps_do_not_depend_on_the_cpu_level(w, radius_x);
        }
    }

    fn maps_do_not_depend_on_the_cpu_level(w: usize, radius_x: usize) {
        let h = 70;
        let square = (60, 95, 14, 50);
        let (a, b) = pair(w, h, square);
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        let run = |cpu| {
            let (shifts, mut map) = fattened(w, h, 30, square);
            let params = PixelParams {
                radius_x,
                ..PixelParams::default()
            };
            let mut r = PixelRefiner::new(params).unwrap();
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
            assert!(run(cpu) == reference, "{cpu:?} width {w} radius_x {radius_x}");
        }
    }

    /// The specification of [`morph`]: each pixel the minimum (erosion) or maximum (dilation)
    /// of the pixels of its square that exist.
    fn naive_morph(bitmap: &[u8], w: usize, h: usize, r: usize, closing: bool) -> Vec<u8> {
        let mut cur = bitmap.to_vec();
        for dilate in [closing, !closing] {
            let prev = cur.clone();
            for y in 0..h {
                for x in 0..w {
                    let mut v = prev[y * w + x];
                    for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                        for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                            let p = prev[yy * w + xx];
                            v = if dilate { v.max(p) } else { v.min(p) };
                        }
                    }
                    cur[y * w + x] = v;
                }
            }
        }
        cur
    }

    #[test]
    fn packed_morphology_is_the_naive_square_at_every_width() {
        let mut words = Vec::new();
        for w in [1, 7, 8, 63, 64, 65, 130, 200] {
            for r in [0, 1, 2, 6, 9] {
                for closing in [false, true] {
                    let h = 23;
                    let bitmap: Vec<u8> = (0..w * h)
                        .map(|k| u8::from(texture((k % w) as i64, (k / w) as i64, 7 + r as u64) < 150))
                        .collect();
                    let mut got = bitmap.clone();
                    morph(&mut got, &mut words, w, h, r, closing);
                    assert_eq!(
                        got,
                        naive_morph(&bitmap, w, h, r, closing),
                        "w {w} r {r} closing {closing}"
                    );
                }
            }
        }
    }

    #[test]
    fn packing_keeps_every_pattern_of_eight_pixels() {
        for v in 0..256u32 {
            let row: Vec<u8> = (0..72)
                .map(|i| ((v >> (i % 8)) & 1) as u8 ^ u8::from(i >= 64))
                .collect();
            let words = [pack64(&row[..64]), pack64(&row[64..])];
            let mut back = vec![9u8; 72];
            unpack64(words[0], &mut back[..64]);
            unpack64(words[1], &mut back[64..]);
            assert_eq!(back, row, "pattern {v:08b}");
        }
    }

    #[test]
    fn row_bins_are_the_vegetation_index_bins() {
        // Every colour at every level; the rows start at pixel 0 or 5 (vectors then a tail).
        let mut out = [0u16; 256];
        for cpu in CpuLevel::all_supported() {
            for r in 0..=255u8 {
                for g in 0..=255u8 {
                    let row: Vec<u8> = (0..=255u8).flat_map(|b| [r, g, b]).collect();
                    let first = if g % 2 == 0 { 0 } else { 5 };
                    out.fill(u16::MAX);
                    crate::kernels::vegetation_bins(cpu, &row[3 * first..], &mut out[first..]);
                    for (b, &got) in out.iter().enumerate().skip(first) {
                        let want = VegetationIndex::bin(r, g, b as u8);
                        assert_eq!(got, want, "{cpu:?} rgb {r} {g} {b}");
                    }
                    assert!(out[..first].iter().all(|&v| v == u16::MAX));
                }
            }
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
