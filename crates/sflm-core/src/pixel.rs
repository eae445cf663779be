//! Per-pixel canopy decisions: which pixels the canopy's shifts explain better than any other.
//!
//! The cell matchers decide a 16 × 16 px window at a time, so a window that touches a leaf takes
//! the leaf's shift and the canopy is smeared outwards at every leaf edge ("fattening"); the 3×3
//! median spreads it by one more cell. Here each pixel of the band is decided on its own:
//!
//! 1. For every candidate shift `d` of the search, the residual `|A(x, y) − B(x ∓ d, y)|` is
//!    box-filtered over `(2·radius_x + 1) × (2·radius_y + 1)` pixels (integer sums: the result
//!    is the same on every CPU level).
//! 2. `r_c` is the least box residual among the canopy band's shifts, `r_o` the least among the
//!    search's other shifts (nearer, or the row and ground behind: the search always holds
//!    them, see [`crate::SearchPlanner::background_factor`]).
//! 3. The pixel is **canopy** when `r_c + margin < r_o`, **clear** when `r_o + margin < r_c` or
//!    when no hypothesis explains it (`min(r_c, r_o)` above `occluded` grey levels per pixel: the
//!    canopy is the nearest layer, so what frame B cannot show is background hidden by a leaf),
//!    and otherwise **ambiguous**: it takes the state of the cell whose pitch it lies in (the
//!    cells only say what to do where the pixels cannot tell, such as flat leaf interiors).
//! 4. Each cell of the canopy map becomes canopy when at least `cell_fraction` (a quarter) of
//!    the pixels of its pitch (`pitch_x × pitch_y` around its centre) are canopy, after the
//!    colour test (with a green mask) and a small opening that removes shoots and wires.
//!
//! Pixels outside the rows the box reaches keep their cell's state. The per-pixel labels are
//! kept ([`PixelRefiner::labels`]) for `sflm pair --mask`.

use crate::canopy::{CanopyMap, CanopyState};
use crate::check_range;
use crate::error::Error;
use crate::green::GreenMask;
use crate::image::LumaView;
use crate::params::{Direction, SearchRange};
use crate::simd::CpuLevel;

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
    /// Least texture (mean `|A(x + 1) − A(x)|` over the box, grey levels) of a pixel that takes
    /// its cell's state when its residuals cannot tell; below it the pixel is clear, as an
    /// unmeasured cell is (a flat backdrop, the sky; the cells' windows smear leaves over them).
    pub min_texture: f32,
    /// Radius of the square closing that lets a flat pixel be canopy (see
    /// [`PixelLabel::Flat`]); 0: flat pixels are clear.
    pub close_px: usize,
    /// Least fraction of a cell's pitch that must be canopy for the cell to be canopy.
    pub cell_fraction: f32,
}

impl Default for PixelParams {
    /// 5 × 5 boxes, a margin of 1 grey level, occlusion above 24 grey levels, a 5 × 5 opening,
    /// texture at least 3 grey levels (above what sensor noise of σ = 2 gives a flat sky),
    /// flat pixels closed over by 13 × 13, a cell canopy when a quarter of its pitch is (the
    /// decision's thresholds were set on the cells' wider maps: at half, the April pass missed
    /// 5 % of its canopy at a 15 % threshold, at a quarter 2.1 %).
    fn default() -> Self {
        Self {
            radius_x: 2,
            radius_y: 2,
            margin: 1.0,
            occluded: 24.0,
            open_px: 2,
            min_texture: 3.0,
            close_px: 6,
            cell_fraction: 0.25,
        }
    }
}

impl PixelParams {
    /// Checks the ranges: radii `0 ..= 7` (the box sums fit 16 bits), margin and occlusion
    /// finite and `0 ..= 255`.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("pixel.radius_x", self.radius_x as f64, 0.0, 7.0)?;
        check_range("pixel.radius_y", self.radius_y as f64, 0.0, 7.0)?;
        check_range("pixel.margin", self.margin as f64, 0.0, 255.0)?;
        check_range("pixel.open_px", self.open_px as f64, 0.0, 32.0)?;
        check_range("pixel.min_texture", self.min_texture as f64, 0.0, 255.0)?;
        check_range("pixel.close_px", self.close_px as f64, 0.0, 32.0)?;
        check_range("pixel.cell_fraction", self.cell_fraction as f64, f64::MIN_POSITIVE, 1.0)?;
        Ok(check_range("pixel.occluded", self.occluded as f64, 0.0, 255.0)?)
    }

    fn area(&self) -> u32 {
        ((2 * self.radius_x + 1) * (2 * self.radius_y + 1)) as u32
    }
}

/// What a pixel says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum PixelLabel {
    /// The canopy's shifts explain it best.
    Canopy = 255,
    /// Another shift explains it best, or none does.
    Clear = 0,
    /// Not decided by its own residuals: it took its cell's state.
    FromCell = 128,
    /// Too little texture to be decided: canopy only where its cell is and the canopy closes
    /// over it (a smooth leaf's interior, not a flat backdrop beside a leaf).
    Flat = 64,
}

/// The per-pixel decision with its buffers (reused from pair to pair).
#[derive(Debug, Clone, Default)]
pub struct PixelRefiner {
    params: PixelParams,
    /// The kernels' level (`None`: [`CpuLevel::detect`]).
    cpu: Option<CpuLevel>,
    /// Least box residual among the canopy's shifts, per pixel of the band.
    best_c: Vec<u16>,
    /// Least box residual among the other shifts.
    best_o: Vec<u16>,
    /// `2·radius_y + 1` rows of residuals, extended by `radius_x` on each side.
    ring: Vec<u16>,
    /// Column sums of the ring.
    colsum: Vec<u16>,
    /// One row of box sums over the band.
    boxed: Vec<u16>,
    /// The cells' states before the refinement.
    cells: Vec<CanopyState>,
    /// Canopy pixels per cell.
    counts: Vec<u16>,
    /// Pixels per cell.
    totals: Vec<u16>,
    /// Labels over the band, row-major, `band_width × height`.
    labels: Vec<PixelLabel>,
    /// The canopy pixels over the band (0 or 1), after the colour test and the opening.
    bitmap: Vec<u8>,
    /// The opening's intermediate bitmap.
    morph: Vec<u8>,
    /// The closing of the canopy pixels.
    closed: Vec<u8>,
    /// Each band column's cell column and whether it lies in that cell's pitch.
    col_of: Vec<(u32, bool)>,
    /// Integral image of frame A's horizontal gradient over the band.
    integral: Vec<u32>,
    band: (usize, usize),
    height: usize,
}

impl PixelRefiner {
    /// A refiner for `params` (checked).
    pub fn new(params: PixelParams) -> Result<Self, Error> {
        params.validate()?;
        Ok(Self {
            params,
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

    /// Refines `canopy` (the cells of the pair `a`, `b`, matched over `search` in `direction`
    /// on the band `x0..x1`) pixel by pixel; `canopy_px` is the canopy band's shift range.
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
        green: Option<(&GreenMask, &[u8])>,
        canopy: &mut CanopyMap,
    ) -> Result<(), Error> {
        crate::image::check_same_size(a, b)?;
        if let Some((o, _)) = other {
            crate::image::check_same_size(a, o)?;
        }
        if let Some((mask, rgb)) = green {
            mask.validate()?;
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
        let p = self.params;
        let bw = x1 - x0;
        self.band = (x0, x1);
        self.height = h;
        // Rows padded to whole vectors of 16 lanes (the columns past the band are computed and
        // never read), so that no loop has a scalar tail.
        let bwp = padded(bw);
        self.best_c.clear();
        self.best_c.resize(bwp * h, u16::MAX);
        self.best_o.clear();
        self.best_o.resize(bwp * h, u16::MAX);
        let (rx, ry) = (p.radius_x, p.radius_y);
        let ext = padded(bwp + 2 * rx);
        let rows = 2 * ry + 1;
        self.ring.resize(rows * ext, 0);
        self.colsum.resize(ext, 0);
        self.boxed.resize(bwp, 0);
        if h >= rows {
            let cpu = self.cpu.unwrap_or_else(CpuLevel::detect).clamp_to_supported();
            // Frame B, then the frame on A's other side (content moving the other way): each
            // hypothesis keeps the better of the two, so what one hides the other shows.
            let reverse = direction.reversed();
            let sides = std::iter::once((b, direction, canopy_px)).chain(other.map(|(o, c)| (o, reverse, c)));
            for (view, dir, (lo, hi)) in sides {
                for d in search.min_px()..=search.max_px() {
                    let in_canopy = lo <= d as f64 && d as f64 <= hi;
                    let best = if in_canopy { &mut self.best_c } else { &mut self.best_o };
                    let bufs = Bufs {
                        ring: &mut self.ring,
                        colsum: &mut self.colsum,
                        boxed: &mut self.boxed,
                        best,
                    };
                    let pass = Pass {
                        a,
                        b: view,
                        direction: dir,
                        x0,
                        bw: bwp,
                        d,
                        rx,
                        ry,
                    };
                    residuals(cpu, pass, bufs);
                }
            }
        }
        self.texture(a, x0, bw);
        self.decide(canopy, h, green, a.width());
        Ok(())
    }

    /// The integral image of `|A(x + 1, y) − A(x, y)|` over the band (one column and row of
    /// zeros in front), for each box's texture.
    fn texture(&mut self, a: &LumaView<'_>, x0: usize, bw: usize) {
        let (w, h) = (a.width(), a.height());
        let stride = bw + 1;
        self.integral.clear();
        self.integral.resize(stride * (h + 1), 0);
        for y in 0..h {
            let row = a.row(y);
            let mut run = 0u32;
            for i in 0..bw {
                let x = x0 + i;
                run += if x + 1 < w {
                    row[x].abs_diff(row[x + 1]) as u32
                } else {
                    0
                };
                self.integral[(y + 1) * stride + i + 1] = self.integral[y * stride + i + 1] + run;
            }
        }
    }

    /// Labels every pixel from the two least residuals (and its colour, with a green mask) and
    /// sets each cell from its pitch.
    fn decide(&mut self, canopy: &mut CanopyMap, h: usize, green: Option<(&GreenMask, &[u8])>, w: usize) {
        let p = self.params;
        let area = p.area();
        let margin = (p.margin * area as f32).round() as u32;
        let occluded = (p.occluded * area as f32).round() as u32;
        let (x0, x1) = self.band;
        let bw = x1 - x0;
        let g = *canopy.geometry();
        self.cells.clear();
        self.cells.extend_from_slice(canopy.states());
        self.labels.clear();
        self.labels.resize(bw * h, PixelLabel::FromCell);
        if g.is_empty() {
            return;
        }
        let cell_of = |v: f32, first: f32, pitch: f32, n: usize| -> usize {
            let i = ((v - first) / pitch).round();
            if i <= 0.0 { 0 } else { (i as usize).min(n - 1) }
        };
        let (rx, ry) = (p.radius_x, p.radius_y);
        let min_texture = (p.min_texture * area as f32).round() as u32;
        let stride = bw + 1;
        let integral = &self.integral;
        let textured = |i: usize, y: usize| {
            let (i0, i1) = (i.saturating_sub(rx), (i + rx + 1).min(bw));
            let (y0, y1) = (y.saturating_sub(ry), (y + ry + 1).min(h));
            let at = |yy: usize, ii: usize| integral[yy * stride + ii];
            at(y1, i1) + at(y0, i0) - at(y0, i1) - at(y1, i0) >= min_texture
        };
        for y in 0..h {
            let decided = y >= ry && y + ry < h;
            for i in 0..bw {
                let k = y * bw + i;
                let label = if decided {
                    let kp = y * padded(bw) + i;
                    let (c, o) = (self.best_c[kp] as u32, self.best_o[kp] as u32);
                    if c.min(o) > occluded || o + margin < c {
                        PixelLabel::Clear
                    } else if c + margin < o {
                        PixelLabel::Canopy
                    } else if textured(i, y) {
                        PixelLabel::FromCell
                    } else {
                        PixelLabel::Flat
                    }
                } else {
                    PixelLabel::FromCell
                };
                self.labels[k] = label;
            }
        }
        // Each band column's cell column, and whether the column lies in that cell's pitch.
        let hx = g.pitch_x_px / 2.0;
        self.col_of.clear();
        self.col_of.extend((0..bw).map(|i| {
            let xc = (x0 + i) as f32 + 0.5;
            let col = cell_of(xc, g.first_x_px, g.pitch_x_px, g.cols);
            let inside = (xc - (g.first_x_px + col as f32 * g.pitch_x_px)).abs() <= hx;
            (col as u32, inside)
        }));
        // The canopy bitmap: the label, an undecided pixel taking its cell's state, green.
        self.bitmap.clear();
        self.bitmap.resize(bw * h, 0);
        for y in 0..h {
            let row = cell_of(y as f32 + 0.5, g.first_y_px, g.pitch_y_px, g.rows);
            for i in 0..bw {
                let col = self.col_of[i].0 as usize;
                let cell = self.cells[row * g.cols + col] == CanopyState::Canopy;
                let canopy_px = match self.labels[y * bw + i] {
                    PixelLabel::Canopy => true,
                    PixelLabel::Clear | PixelLabel::Flat => false,
                    PixelLabel::FromCell => cell,
                };
                // Bit 1: the pixel's cell is canopy (for the flat pixels below).
                self.bitmap[y * bw + i] = u8::from(canopy_px) | (u8::from(cell) << 1);
            }
        }
        // Flat pixels: canopy where the closing of the canopy covers them and their cell is.
        if p.close_px > 0 {
            self.closed.clear();
            self.closed.extend(self.bitmap.iter().map(|&v| v & 1));
            morph(&mut self.closed, &mut self.morph, bw, h, p.close_px, true);
            for ((v, &c), &l) in self.bitmap.iter_mut().zip(&self.closed).zip(&self.labels) {
                if l == PixelLabel::Flat && *v & 2 != 0 && c != 0 {
                    *v |= 1;
                }
            }
        }
        for y in 0..h {
            for i in 0..bw {
                let v = &mut self.bitmap[y * bw + i];
                *v &= 1;
                if let Some((mask, rgb)) = green
                    && *v != 0
                {
                    let at = 3 * (y * w + x0 + i);
                    *v = u8::from(mask.is_green(rgb[at], rgb[at + 1], rgb[at + 2]));
                }
            }
        }
        if p.open_px > 0 {
            morph(&mut self.bitmap, &mut self.morph, bw, h, p.open_px, false);
        }
        // Each cell from the pixels of its pitch.
        let cells = g.len();
        self.counts.clear();
        self.counts.resize(cells, 0);
        self.totals.clear();
        self.totals.resize(cells, 0);
        let hy = g.pitch_y_px / 2.0;
        for y in 0..h {
            let yc = y as f32 + 0.5;
            let row = cell_of(yc, g.first_y_px, g.pitch_y_px, g.rows);
            let cy = g.first_y_px + row as f32 * g.pitch_y_px;
            if (yc - cy).abs() > hy {
                continue;
            }
            for i in 0..bw {
                let (col, inside) = self.col_of[i];
                if !inside {
                    continue;
                }
                let c = row * g.cols + col as usize;
                self.counts[c] += u16::from(self.bitmap[y * bw + i]);
                self.totals[c] += 1;
            }
        }
        let (counts, totals) = (&self.counts, &self.totals);
        let need = |total: u16| (p.cell_fraction * total as f32).ceil().max(1.0) as u16;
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

/// `n` rounded up to a multiple of 16.
fn padded(n: usize) -> usize {
    n.div_ceil(16) * 16
}

/// The buffers of one shift's pass.
struct Bufs<'a> {
    ring: &'a mut [u16],
    colsum: &'a mut [u16],
    boxed: &'a mut [u16],
    best: &'a mut [u16],
}

/// One shift's pass: frame A against frame B shifted by `d` in `direction`, over the `bw`
/// (padded) columns of the band from `x0`, boxes of `(2·rx + 1) × (2·ry + 1)`.
#[derive(Clone, Copy)]
struct Pass<'a, 'v> {
    a: &'a LumaView<'v>,
    b: &'a LumaView<'v>,
    direction: Direction,
    x0: usize,
    bw: usize,
    d: usize,
    rx: usize,
    ry: usize,
}

/// One shift `d`: box residuals of every pixel of the band, folded into `best` by minimum.
fn residuals(cpu: CpuLevel, pass: Pass<'_, '_>, bufs: Bufs<'_>) {
    #[cfg(target_arch = "x86_64")]
    if cpu.has_avx2() {
        // SAFETY: AVX2 is present (the level is clamped to what the CPU supports).
        unsafe { residuals_avx2(pass, bufs) };
        return;
    }
    let _ = cpu;
    residuals_generic(pass, bufs);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn residuals_avx2(pass: Pass<'_, '_>, bufs: Bufs<'_>) {
    residuals_generic(pass, bufs)
}

/// The specification (and, compiled with AVX2 enabled, the AVX2 version: integer arithmetic
/// only, so every level gives the same sums).
#[inline(always)]
fn residuals_generic(pass: Pass<'_, '_>, bufs: Bufs<'_>) {
    let Pass {
        a,
        b,
        direction,
        x0,
        bw,
        d,
        rx,
        ry,
    } = pass;
    let (w, h) = (a.width() as isize, a.height());
    let rows = 2 * ry + 1;
    let ext = bufs.colsum.len();
    debug_assert!(ext >= bw + 2 * rx && bufs.ring.len() == rows * ext);
    let Bufs {
        ring,
        colsum,
        boxed,
        best,
    } = bufs;
    colsum.fill(0);
    // The ring starts at zero, so the first rows need no special case: every row subtracts the
    // one that leaves the box.
    ring.fill(0);
    // Column of A read by slot j: x0 − rx + j (clamped); of B: that minus (leftward) or plus d.
    let xa0 = x0 as isize - rx as isize;
    let off = match direction {
        Direction::Leftward => -(d as isize),
        Direction::Rightward => d as isize,
    };
    // The slots whose A and B columns are both inside the frame (the fast, contiguous part).
    let j_lo = (0isize.max(-xa0).max(-xa0 - off)).min(ext as isize) as usize;
    let j_hi = ((w - xa0).min(w - xa0 - off).max(j_lo as isize) as usize).min(ext);
    let clamp = |x: isize| x.clamp(0, w - 1) as usize;
    for y in 0..h {
        let slot = y % rows;
        let (ra, rb) = (a.row(y), b.row(y));
        let r = &mut ring[slot * ext..(slot + 1) * ext];
        // One pass: the new residual in, the one of the row leaving the box out.
        let mut update = |j: usize, v: u16| {
            colsum[j] = colsum[j] + v - r[j];
            r[j] = v;
        };
        for j in (0..j_lo).chain(j_hi..ext) {
            let xa = xa0 + j as isize;
            update(j, ra[clamp(xa)].abs_diff(rb[clamp(xa + off)]) as u16);
        }
        let (sa, sb) = ((xa0 + j_lo as isize) as usize, (xa0 + off + j_lo as isize) as usize);
        let n = j_hi - j_lo;
        for (((s, o), &pa), &pb) in colsum[j_lo..j_hi]
            .iter_mut()
            .zip(r[j_lo..j_hi].iter_mut())
            .zip(&ra[sa..sa + n])
            .zip(&rb[sb..sb + n])
        {
            let v = pa.abs_diff(pb) as u16;
            *s = *s + v - *o;
            *o = v;
        }
        if y + 1 < rows {
            continue;
        }
        // Box centred on row y − ry: the horizontal sums over 2·rx + 1 column sums, folded into
        // the least so far.
        let yc = y - ry;
        let out = &mut best[yc * bw..(yc + 1) * bw];
        if rx == 2 {
            let (c0, c1, c2, c3, c4) = (
                &colsum[..bw],
                &colsum[1..1 + bw],
                &colsum[2..2 + bw],
                &colsum[3..3 + bw],
                &colsum[4..4 + bw],
            );
            for x in 0..bw {
                let v = c0[x] + c1[x] + c2[x] + c3[x] + c4[x];
                out[x] = out[x].min(v);
            }
        } else {
            boxed.copy_from_slice(&colsum[..bw]);
            for k in 1..=2 * rx {
                for (o, &s) in boxed.iter_mut().zip(&colsum[k..k + bw]) {
                    *o += s;
                }
            }
            for (o, &s) in out.iter_mut().zip(boxed.iter()) {
                *o = (*o).min(s);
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

    fn coarse_map(w: usize, h: usize, x0: usize, state: CanopyState) -> CanopyMap {
        let g = GridGeometry::regular((w - x0 - 16) / 4 + 1, (h - 16) / 4 + 1, x0, (16, 16), (4, 4));
        let shift = if state == CanopyState::Canopy { 20.0 } else { 6.0 };
        let n = g.len();
        let shifts = ShiftMap::from_parts(g, vec![shift; n], vec![0.0; n], vec![CellStatus::Valid; n]).unwrap();
        let mut map = CanopyMap::new();
        map.update(
            &shifts,
            1.0,
            1.0,
            CanopyThreshold::new(1.0 / 25.0, 1.0 / 15.0).unwrap(),
            InvalidPolicy::Clear,
        );
        map
    }

    #[test]
    fn pixels_undo_the_cells_fattening_at_a_textured_background() {
        let (w, h) = (120, 64);
        let (a, b) = pair(w, h, (60, 90, 20, 44));
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        // Every cell claims canopy (the worst fattening); the pixels must cut it to the square.
        let mut map = coarse_map(w, h, 30, CanopyState::Canopy);
        assert_eq!(map.canopy_fraction(), 1.0);
        let mut r = PixelRefiner::new(PixelParams::default()).unwrap();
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
            &mut map,
        )
        .unwrap();
        let g = *map.geometry();
        let mut wrong = 0;
        for row in 0..g.rows {
            for col in 0..g.cols {
                let (cx, cy) = g.centre(col, row);
                let inside = (60.0..90.0).contains(&cx) && (20.0..44.0).contains(&cy);
                wrong += usize::from((map.state(col, row) == CanopyState::Canopy) != inside);
            }
        }
        // Only cells at the square's edges may go either way.
        assert!(
            wrong <= 2 * (g.cols / 3 + g.rows / 2),
            "{wrong} cells wrong of {}",
            g.len()
        );
        let (labels, lx0, lw, _) = r.labels();
        assert_eq!((lx0, lw), (30, 90));
        assert_eq!(labels[30 * lw + (75 - 30)], PixelLabel::Canopy);
        assert_eq!(labels[30 * lw + (40 - 30)], PixelLabel::Clear);
    }

    #[test]
    fn every_cpu_level_gives_the_same_residuals() {
        let (w, h) = (100, 40);
        let (a, b) = pair(w, h, (50, 80, 10, 30));
        let (va, vb) = (LumaView::new(&a, w, h).unwrap(), LumaView::new(&b, w, h).unwrap());
        let run = |cpu| {
            let (bw, rx, ry) = (70, 2, 1);
            let mut ring = vec![0; (2 * ry + 1) * (bw + 2 * rx)];
            let mut colsum = vec![0; bw + 2 * rx];
            let mut boxed = vec![0; bw];
            let mut best = vec![u16::MAX; bw * h];
            for d in [0, 5, 20, 29] {
                for dir in [Direction::Leftward, Direction::Rightward] {
                    let bufs = Bufs {
                        ring: &mut ring,
                        colsum: &mut colsum,
                        boxed: &mut boxed,
                        best: &mut best,
                    };
                    let pass = Pass {
                        a: &va,
                        b: &vb,
                        direction: dir,
                        x0: 30,
                        bw,
                        d,
                        rx,
                        ry,
                    };
                    residuals(cpu, pass, bufs);
                }
            }
            best
        };
        let reference = run(CpuLevel::Scalar);
        for cpu in CpuLevel::all_supported() {
            assert_eq!(run(cpu), reference, "{cpu:?}");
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
    }
}
