//! The z-buffer rasteriser: each frame projects only the primitives its frustum reaches,
//! scanline-fills each outline as one polygon (1/z from the primitive's plane, affine in the
//! image and exact), then shades each pixel once from the surface it sees, reading the leaf
//! textures from tables (`texture.rs`) and the ground's noise along each row.
//!
//! Pinhole model, pixel centres at integer coordinates: a point `(X, Y, Z)` relative to the
//! optical centre lands at `u = cx − f·X/Z`, `v = cy − f·Y/Z`. The camera looks along +z with
//! image y down; world x (the direction of travel) therefore runs to the image's left, and
//! the scene moves rightward in the image as the camera travels (see [`image_direction`]).

use sflm_core::{Direction, Intrinsics};

use crate::pose::{Band, Pose};
use crate::rng::{LineNoise, floor_i32, hash2, value_noise};
use crate::scene::{Background, Material, Scene, V3, dot, scale};
use crate::texture::LeafTexture;

/// Nearest z rendered, metres: primitives closer than this are dropped.
const NEAR_Z_M: f32 = 0.02;

const ID_SKY: u32 = u32::MAX;
const ID_GROUND: u32 = u32::MAX - 1;
const ID_BACKDROP: u32 = u32::MAX - 2;

/// One rendered frame: colour, true depth and the ground-truth leaf mask.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// RGB, 8 bits per channel, row-major, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis (z), metres; `f32::INFINITY` for sky.
    pub depth_m: Vec<f32>,
    /// 255 where the pixel sees a leaf of the near row, 0 elsewhere.
    pub leaf_mask: Vec<u8>,
}

impl Frame {
    /// Fraction of pixels that see a near-row leaf.
    pub fn leaf_fraction(&self) -> f64 {
        let n = self.leaf_mask.iter().filter(|&&m| m != 0).count();
        n as f64 / self.leaf_mask.len().max(1) as f64
    }

    fn resize(&mut self, w: usize, h: usize) {
        self.width = w;
        self.height = h;
        self.rgb.resize(w * h * 3, 0);
        self.depth_m.resize(w * h, 0.0);
        self.leaf_mask.resize(w * h, 0);
    }
}

/// The image motion direction of a static scene for a camera that looks along +z and
/// travels along +x: derived by projecting one point from two camera positions.
pub fn image_direction(k: &Intrinsics) -> Direction {
    let u = |camera_x: f64| k.cx_px - k.focal_px * (1.0 - camera_x) / 2.0;
    if u(0.1) > u(0.0) {
        Direction::Rightward
    } else {
        Direction::Leftward
    }
}

/// The renderer and its per-frame buffers (reused from frame to frame).
#[derive(Debug, Clone)]
pub struct Renderer {
    k: Intrinsics,
    camera_height_m: f64,
    inv_z: Vec<f32>,
    ids: Vec<u32>,
    /// The projected outline of the primitive being drawn.
    ring: Vec<[f32; 2]>,
    poly: PolygonScratch,
    /// The primitives drawn this frame, indexed by the ids in `ids`.
    drawn: Vec<Drawn>,
}

/// What the resolve pass needs of one primitive drawn this frame, camera-relative and
/// compact (the scene's surfaces are larger and scattered).
#[derive(Debug, Clone, Copy)]
struct Drawn {
    /// Local coordinates of the pixel ray `q = (rx, ry, 1)` at depth `z`:
    /// `a = z·(q·g1) − a0`, `b = z·(q·g2) − b0`.
    g1: V3,
    g2: V3,
    a0: f32,
    b0: f32,
    normal: V3,
    front: V3,
    back: V3,
    spec: [f32; 3],
    salt: u32,
    material: Material,
    /// A leaf of the near row: ground truth.
    leaf: bool,
}

/// One band's camera, as the rasteriser and the resolve pass need it.
#[derive(Debug, Clone, Copy)]
struct View {
    camera_x_m: f64,
    /// Height of the optical centre above the ground (mounting height + bounce), metres.
    camera_height_m: f64,
    /// `cos` and `sin` of the pitch; `pitched` false when the pitch is exactly 0, so an
    /// unvibrated camera takes the same arithmetic as before vibration existed.
    cos: f32,
    sin: f32,
    pitched: bool,
    /// The band's pixels: columns `x0..=x1`, rows `y0..=y1`.
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl View {
    /// A world vector in camera coordinates (the camera pitched by θ about x).
    #[inline]
    fn rotate(&self, v: V3) -> V3 {
        if self.pitched {
            [
                v[0],
                self.cos * v[1] - self.sin * v[2],
                self.sin * v[1] + self.cos * v[2],
            ]
        } else {
            v
        }
    }

    /// World y and z of the camera ray `(·, ry, 1)` of an image row.
    #[inline]
    fn world_yz(&self, ry: f32) -> (f32, f32) {
        if self.pitched {
            (self.cos * ry + self.sin, -self.sin * ry + self.cos)
        } else {
            (ry, 1.0)
        }
    }
}

impl Renderer {
    /// A renderer for a camera with intrinsics `k` whose optical centre is `camera_height_m`
    /// above the ground.
    pub fn new(k: Intrinsics, camera_height_m: f64) -> Self {
        Self {
            k,
            camera_height_m,
            inv_z: Vec::new(),
            ids: Vec::new(),
            ring: Vec::new(),
            poly: PolygonScratch::default(),
            drawn: Vec::new(),
        }
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.k
    }

    fn full_band(&self, camera_x_m: f64) -> Band {
        Band {
            rows: 0..self.k.height_px,
            cols: 0..self.k.width_px,
            pose: Pose::at(camera_x_m),
        }
    }

    /// Renders `scene` from the camera at `x = camera_x_m` (no vibration, every pixel at
    /// once) into `out` (resized as needed).
    pub fn render(&mut self, scene: &Scene, camera_x_m: f64, out: &mut Frame) {
        let band = self.full_band(camera_x_m);
        self.render_bands(scene, std::slice::from_ref(&band), out);
    }

    /// Renders `scene` into `out` (resized as needed), each band of pixels from its own
    /// camera pose: the rolling shutter and the vibration (`CameraPath::bands`). Colour,
    /// depth and mask of a pixel all come from its band's pose. Bands are clipped to the
    /// image; pixels no band covers keep their previous values.
    pub fn render_bands(&mut self, scene: &Scene, bands: &[Band], out: &mut Frame) {
        let (w, h) = (self.k.width_px, self.k.height_px);
        out.resize(w, h);
        for band in bands {
            if let Some(view) = self.view(band) {
                self.rasterise(scene, &view);
                self.resolve(scene, &view, out);
            }
        }
    }

    /// The band's camera, or `None` when it covers no pixel of the image.
    fn view(&self, band: &Band) -> Option<View> {
        let (w, h) = (self.k.width_px, self.k.height_px);
        let (x0, x1) = (band.cols.start, band.cols.end.min(w));
        let (y0, y1) = (band.rows.start, band.rows.end.min(h));
        if x0 >= x1 || y0 >= y1 {
            return None;
        }
        let p = band.pose;
        Some(View {
            camera_x_m: p.x_m,
            camera_height_m: self.camera_height_m + p.bounce_m,
            cos: p.pitch_rad.cos() as f32,
            sin: p.pitch_rad.sin() as f32,
            pitched: p.pitch_rad != 0.0,
            x0,
            x1: x1 - 1,
            y0,
            y1: y1 - 1,
        })
    }

    /// Fills the band's depth and id buffers: background, then every primitive in its
    /// frustum.
    fn rasterise(&mut self, scene: &Scene, view: &View) {
        let (w, h) = (self.k.width_px, self.k.height_px);
        self.inv_z.resize(w * h, 0.0);
        self.ids.resize(w * h, ID_SKY);
        self.drawn.clear();
        self.background(scene, view);
        let (f, cx) = (self.k.focal_px, self.k.cx_px);
        // A pitched camera's depth of a point reaches |sin θ| · its height difference beyond
        // the world z (heights within 5 m: `validate`).
        let margin = if view.pitched { view.sin.abs() as f64 * 5.0 } else { 0.0 };
        let camera_x_m = view.camera_x_m;
        for layer in &scene.layers {
            if layer.items.is_empty() {
                continue;
            }
            let zf = layer.z_max.max(0.0) as f64 + margin;
            let lo = camera_x_m - (view.x1 as f64 - cx) * zf / f - layer.half_extent;
            let hi = camera_x_m + (cx - view.x0 as f64) * zf / f + layer.half_extent;
            let start = layer.keys.partition_point(|&x| x < lo);
            let end = layer.keys.partition_point(|&x| x <= hi);
            for &id in &layer.items[start..end] {
                self.raster_surface(scene, id, view);
            }
        }
    }

    /// Renders only the depth (z, metres; `f32::INFINITY` for sky) of `scene` from the camera
    /// at `x = camera_x_m` into `depth_m`: the second imager of a stereo pair.
    pub fn render_depth(&mut self, scene: &Scene, camera_x_m: f64, depth_m: &mut Vec<f32>) {
        let band = self.full_band(camera_x_m);
        self.render_depth_bands(scene, std::slice::from_ref(&band), depth_m);
    }

    /// [`Renderer::render_depth`] with each band from its own pose (as
    /// [`Renderer::render_bands`]); pixels no band covers are `f32::INFINITY`.
    pub fn render_depth_bands(&mut self, scene: &Scene, bands: &[Band], depth_m: &mut Vec<f32>) {
        let (w, h) = (self.k.width_px, self.k.height_px);
        depth_m.clear();
        depth_m.resize(w * h, f32::INFINITY);
        for band in bands {
            let Some(view) = self.view(band) else { continue };
            self.rasterise(scene, &view);
            for y in view.y0..=view.y1 {
                let r = y * w + view.x0..=y * w + view.x1;
                for (d, &iz) in depth_m[r.clone()].iter_mut().zip(&self.inv_z[r]) {
                    *d = if iz > 0.0 { 1.0 / iz } else { f32::INFINITY };
                }
            }
        }
    }

    /// Depth and id of ground, sky and backdrop, which need no search: their depth depends
    /// only on the image row.
    fn background(&mut self, scene: &Scene, view: &View) {
        let w = self.k.width_px;
        let (f, cy) = (self.k.focal_px as f32, self.k.cy_px as f32);
        let cam_h = view.camera_height_m as f32;
        let backdrop = match scene.background {
            Background::Lab { backdrop_z, .. } => Some(1.0 / backdrop_z),
            Background::Field { .. } => None,
        };
        for y in view.y0..=view.y1 {
            let (ground, b) = if view.pitched {
                // The ray (·, ry, 1) rises by its world y per unit of depth.
                let (wy, wz) = view.world_yz(-(y as f32 - cy) / f);
                (-wy / cam_h, backdrop.map(|b| b * wz))
            } else {
                ((y as f32 - cy) / (cam_h * f), backdrop)
            };
            let (mut iz, mut id) = if ground > 0.0 {
                (ground, ID_GROUND)
            } else {
                (0.0, ID_SKY)
            };
            if let Some(b) = b
                && b > iz
            {
                (iz, id) = (b, ID_BACKDROP);
            }
            self.inv_z[y * w + view.x0..=y * w + view.x1].fill(iz);
            self.ids[y * w + view.x0..=y * w + view.x1].fill(id);
        }
    }

    fn raster_surface(&mut self, scene: &Scene, id: u32, view: &View) {
        let s = &scene.surfaces[id as usize];
        let d = [
            s.centre[0] - view.camera_x_m,
            s.centre[1] - view.camera_height_m,
            s.centre[2],
        ];
        let c = if view.pitched {
            let (cs, sn) = (view.cos as f64, view.sin as f64);
            [
                d[0] as f32,
                (cs * d[1] - sn * d[2]) as f32,
                (sn * d[1] + cs * d[2]) as f32,
            ]
        } else {
            [d[0] as f32, d[1] as f32, d[2] as f32]
        };
        let (e1, e2, n) = (view.rotate(s.e1), view.rotate(s.e2), view.rotate(s.normal));
        let (f, cx, cy) = (self.k.focal_px as f32, self.k.cx_px as f32, self.k.cy_px as f32);
        let (bx0, bx1, by0, by1) = (view.x0 as f32, view.x1 as f32, view.y0 as f32, view.y1 as f32);
        // Every point of the primitive lies within |e1| + |e2| of its centre: when that ball
        // is in front of the camera and projects outside the band, skip the outline (a band
        // of a rolling shutter sees a few rows of the frame).
        let r = dot(e1, e1).sqrt() + dot(e2, e2).sqrt();
        if c[2] - r > NEAR_Z_M {
            let (z_lo, z_hi) = (c[2] - r, c[2] + r);
            let span = |a: f32| {
                let (p, q) = ((a - r) / z_lo, (a - r) / z_hi);
                let (s, t) = ((a + r) / z_lo, (a + r) / z_hi);
                (p.min(q).min(s).min(t), p.max(q).max(s).max(t))
            };
            let ((xl, xh), (yl, yh)) = (span(c[0]), span(c[1]));
            // u = cx − f·X/Z and v = cy − f·Y/Z decrease with X/Z and Y/Z.
            if cx - f * xl < bx0 || cx - f * xh > bx1 || cy - f * yl < by0 || cy - f * yh > by1 {
                return;
            }
        }
        // The primitive's plane n·p = n·c, met by the ray of pixel (u, v) at
        // 1/z = (n₀(cx − u)/f + n₁(cy − v)/f + n₂) / (n·c): affine in the image, exact.
        let nc = dot(n, c);
        if nc.is_nan() || nc.abs() <= 1e-9 {
            // The plane passes through the optical centre: seen edge-on, it covers no pixel.
            return;
        }
        let plane = [
            -n[0] / (f * nc),
            -n[1] / (f * nc),
            (n[0] * cx / f + n[1] * cy / f + n[2]) / nc,
        ];
        let mut behind = false;
        let mut project = |a: f32, b: f32| {
            let p = [
                c[0] + a * e1[0] + b * e2[0],
                c[1] + a * e1[1] + b * e2[1],
                c[2] + a * e1[2] + b * e2[2],
            ];
            // NaN counts as behind.
            behind |= p[2].is_nan() || p[2] <= NEAR_Z_M;
            let iz = 1.0 / p[2];
            [cx - f * p[0] * iz, cy - f * p[1] * iz]
        };
        self.ring.clear();
        match s.leaf_variant {
            Some(v) => {
                let size_px = f * dot(e1, e1).sqrt() / c[2].max(NEAR_Z_M);
                for p in scene.outlines.ring(v as usize, size_px) {
                    self.ring.push(project(p[0], p[1]));
                }
            }
            None => {
                for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    self.ring.push(project(a, b));
                }
            }
        }
        if behind {
            return;
        }
        // Whole primitive outside the band?
        let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for p in &self.ring {
            x0 = x0.min(p[0]);
            x1 = x1.max(p[0]);
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
        if x1 < bx0 || y1 < by0 || x0 > bx1 || y0 > by1 {
            return;
        }
        let (g1, g2) = (view.rotate(s.g1), view.rotate(s.g2));
        let local = self.drawn.len() as u32;
        self.drawn.push(Drawn {
            g1,
            g2,
            a0: dot(c, g1),
            b0: dot(c, g2),
            normal: n,
            front: s.front,
            back: s.back,
            spec: s.spec,
            salt: s.salt,
            material: s.material,
            leaf: s.material == Material::Leaf && s.near_row,
        });
        let target = Target {
            inv_z: &mut self.inv_z,
            ids: &mut self.ids,
            width: self.k.width_px,
            height: self.k.height_px,
            clip: [view.x0 as i32, view.x1 as i32, view.y0 as i32, view.y1 as i32],
        };
        fill_polygon(target, &self.ring, plane, local, &mut self.poly);
    }

    /// Depth, mask and colour of every pixel of the band from the surface it sees.
    fn resolve(&self, scene: &Scene, view: &View, out: &mut Frame) {
        debug_assert!(self.drawn.len() < ID_BACKDROP as usize);
        let w = self.k.width_px;
        let (f, cx, cy) = (self.k.focal_px as f32, self.k.cx_px as f32, self.k.cy_px as f32);
        let cam_h = view.camera_height_m as f32;
        // Textures repeat every 4096 m; wrapping the camera once keeps f32 precision.
        let cam_wrap = view.camera_x_m.rem_euclid(4096.0) as f32;
        for y in view.y0..=view.y1 {
            let ry = -(y as f32 - cy) / f;
            // The row's ray in the world: its rise and its depth across the row per unit of
            // camera depth (ry and 1 for an unpitched camera).
            let (wy, wz) = view.world_yz(ry);
            let sky_rgb = to_rgb8(sky(if view.pitched { wy / wz } else { ry }));
            // Ground and backdrop lie at one depth per row: their noise is read along a line.
            let row = y * w;
            let mut ground_row = None;
            let mut backdrop_row = None;
            for x in view.x0..=view.x1 {
                let i = row + x;
                let iz = self.inv_z[i];
                let id = self.ids[i];
                let z = if iz > 0.0 { 1.0 / iz } else { f32::INFINITY };
                out.depth_m[i] = z;
                let rx = -(x as f32 - cx) / f;
                let (rgb, leaf) = match id {
                    ID_SKY => (sky_rgb, false),
                    ID_GROUND => {
                        let g = ground_row.get_or_insert_with(|| GroundRow::new(scene.background, z * wz));
                        (to_rgb8(g.colour(cam_wrap + rx * z)), false)
                    }
                    ID_BACKDROP => {
                        let b = backdrop_row.get_or_insert_with(|| BackdropRow::new(scene.background, cam_h + wy * z));
                        (to_rgb8(b.colour(cam_wrap + rx * z)), false)
                    }
                    _ => {
                        let d = &self.drawn[id as usize];
                        (to_rgb8(shade(d, &scene.texture, [rx, ry, 1.0], z)), d.leaf)
                    }
                };
                out.leaf_mask[i] = if leaf { 255 } else { 0 };
                out.rgb[i * 3..i * 3 + 3].copy_from_slice(&rgb);
            }
        }
    }
}

#[inline]
fn to_rgb8(colour: V3) -> [u8; 3] {
    // Round to nearest by the float format itself: adding 2²³ to a value in [0, 255] leaves
    // its rounded integer in the low mantissa bits (no saturating float-to-int conversion).
    // NaN fails `v > 0` and becomes 0.
    // Plain comparisons (`maxss`/`minss`), not `f32::max`'s NaN handling.
    colour.map(|c| {
        let v = c * 255.0;
        let v = if v > 0.0 { v } else { 0.0 };
        let v = if v < 255.0 { v } else { 255.0 };
        (v + 8_388_608.0).to_bits() as u8
    })
}

/// `ceil(x)` as an integer (see [`floor_i32`]).
#[inline]
fn ceil_i32(x: f32) -> i32 {
    -floor_i32(-x)
}

/// Even–odd point-in-polygon test of `(x, y)` against the closed `ring`, with the
/// half-open conventions of [`fill_polygon`]: the ray casters and the rasteriser agree.
pub(crate) fn point_in_ring(ring: &[[f32; 2]], x: f32, y: f32) -> bool {
    let mut odd = false;
    let closing = ring.last().copied().zip(ring.first().copied());
    for (a, b) in ring.windows(2).map(|p| (p[0], p[1])).chain(closing) {
        let (top, bottom) = if a[1] < b[1] { (a, b) } else { (b, a) };
        if top[1] <= y && y < bottom[1] {
            let xc = top[0] + (y - top[1]) * (bottom[0] - top[0]) / (bottom[1] - top[1]);
            if xc <= x {
                odd = !odd;
            }
        }
    }
    odd
}

/// The depth and id buffers a primitive is drawn into.
pub(crate) struct Target<'a> {
    pub(crate) inv_z: &'a mut [f32],
    pub(crate) ids: &'a mut [u32],
    pub(crate) width: usize,
    pub(crate) height: usize,
    /// The pixels that may be written: columns `clip[0]..=clip[1]`, rows `clip[2]..=clip[3]`.
    pub(crate) clip: [i32; 4],
}

/// A polygon edge, oriented downwards: it crosses the rows `y_top <= y < y_bottom`.
#[derive(Debug, Clone, Copy)]
struct Edge {
    y_top: f32,
    y_bottom: f32,
    x_top: f32,
    dx_dy: f32,
}

/// Scratch of [`fill_polygon`], reused from primitive to primitive.
#[derive(Debug, Clone, Default)]
pub(crate) struct PolygonScratch {
    edges: Vec<Edge>,
    active: Vec<Edge>,
    crossings: Vec<f32>,
}

/// Scanline-fills the closed polygon `ring` (pixel coordinates; the last vertex joins the
/// first) with a depth test against the plane `1/z = plane·(u, v, 1)`, keeping the nearest.
///
/// Pixel centres at integer coordinates; even–odd rule; half-open on both axes: a row `y`
/// meets an edge when `y_top <= y < y_bottom`, and a span between crossings `xa < xb` covers
/// the centres `xa <= x < xb`. Two polygons that share an edge therefore never both cover a
/// pixel on it, and none is dropped.
pub(crate) fn fill_polygon(t: Target<'_>, ring: &[[f32; 2]], plane: [f32; 3], id: u32, sc: &mut PolygonScratch) {
    let [x_min, x_max, y_min, y_max] = t.clip;
    debug_assert!(x_min >= 0 && y_min >= 0 && x_max < t.width as i32 && y_max < t.height as i32);
    sc.edges.clear();
    let (mut y_lo, mut y_hi) = (f32::MAX, f32::MIN);
    let closing = ring.last().copied().zip(ring.first().copied());
    for (a, b) in ring.windows(2).map(|p| (p[0], p[1])).chain(closing) {
        if a[1] == b[1] || a[1].is_nan() || b[1].is_nan() {
            continue;
        }
        let (top, bottom) = if a[1] < b[1] { (a, b) } else { (b, a) };
        sc.edges.push(Edge {
            y_top: top[1],
            y_bottom: bottom[1],
            x_top: top[0],
            dx_dy: (bottom[0] - top[0]) / (bottom[1] - top[1]),
        });
        y_lo = y_lo.min(top[1]);
        y_hi = y_hi.max(bottom[1]);
    }
    if sc.edges.is_empty() {
        return;
    }
    sc.edges.sort_unstable_by(|a, b| a.y_top.total_cmp(&b.y_top));
    sc.active.clear();
    let (y_first, y_last) = (ceil_i32(y_lo).max(y_min), (ceil_i32(y_hi) - 1).min(y_max));
    let mut next = 0;
    for y in y_first..=y_last {
        let yf = y as f32;
        while next < sc.edges.len() && sc.edges[next].y_top <= yf {
            if sc.edges[next].y_bottom > yf {
                sc.active.push(sc.edges[next]);
            }
            next += 1;
        }
        sc.active.retain(|e| e.y_bottom > yf);
        sc.crossings.clear();
        for e in &sc.active {
            let x = e.x_top + (yf - e.y_top) * e.dx_dy;
            // Insertion sort: a handful of crossings per row.
            let mut j = sc.crossings.len();
            sc.crossings.push(x);
            while j > 0 && sc.crossings[j - 1] > x {
                sc.crossings[j] = sc.crossings[j - 1];
                j -= 1;
            }
            sc.crossings[j] = x;
        }
        let row = y as usize * t.width;
        let z_row = plane[1] * yf + plane[2];
        for span in sc.crossings.chunks_exact(2) {
            let lo = ceil_i32(span[0]).max(x_min);
            let hi = (ceil_i32(span[1]) - 1).min(x_max);
            if lo > hi {
                continue;
            }
            let (lo, hi) = (lo as usize, hi as usize);
            let inv_z = &mut t.inv_z[row + lo..=row + hi];
            let ids = &mut t.ids[row + lo..=row + hi];
            // Branch-free, stepping 1/z along the span (spans are at most a frame wide: the
            // accumulated rounding stays far below the depth resolution).
            let mut z = plane[0] * lo as f32 + z_row;
            for (iz, pid) in inv_z.iter_mut().zip(ids.iter_mut()) {
                let nearer = z > *iz;
                *iz = if nearer { z } else { *iz };
                *pid = if nearer { id } else { *pid };
                z += plane[0];
            }
        }
    }
}

/// Colour of the drawn primitive `s` where the pixel ray `q = (rx, ry, 1)` meets it at depth
/// `z`.
#[inline]
fn shade(s: &Drawn, tex: &LeafTexture, q: V3, z: f32) -> V3 {
    let (a, b) = (z * dot(q, s.g1) - s.a0, z * dot(q, s.g2) - s.b0);
    let front = s.front;
    match s.material {
        Material::Leaf => {
            let seen_front = dot(s.normal, q) <= 0.0;
            let base = if seen_front { front } else { s.back };
            // Mottle and the five main veins, tabulated (`texture.rs`).
            let light = tex.light(a, b, s.salt);
            // A glossy patch where the blade catches the sun.
            let (sa, sb) = (a - s.spec[0], b - s.spec[1]);
            let spot = (1.0 - (sa * sa + sb * sb) * 8.0).max(0.0);
            let gloss = if seen_front { s.spec[2] * spot * spot } else { 0.0 };
            [
                base[0] * light + gloss,
                base[1] * light + gloss,
                base[2] * light + gloss * 0.9,
            ]
        }
        Material::Bark | Material::Shoot => {
            let cyl = (1.0 - b * b).max(0.0).sqrt();
            let streak = if s.material == Material::Bark {
                0.7 + 0.6 * value_noise(b * 3.0, a * 18.0, s.salt)
            } else {
                1.0
            };
            scale(front, (0.45 + 0.55 * cyl) * streak)
        }
        Material::Post => {
            let grain = 0.8 + 0.4 * value_noise(b * 4.0, a * 40.0, s.salt);
            let edge = 1.0 - 0.3 * b.abs().powi(4);
            scale(front, grain * edge)
        }
        Material::Wire => scale(front, 0.8 + 0.4 * (1.0 - b.abs())),
    }
}

fn sky(ray_y: f32) -> V3 {
    let t = (ray_y / 1.2).clamp(0.0, 1.0);
    [0.82 - 0.40 * t, 0.87 - 0.27 * t, 0.93 - 0.08 * t]
}

/// The ground along one image row (one depth `z`): weeded soil under each row, grass in the
/// aisles, value noise at 1.3 and 9 cycles per metre and a 1/60 m grain.
struct GroundRow {
    bg: Background,
    /// How far the row lies from the weeded strips, 0 (on one) to 1 (in the grass).
    strip: f32,
    coarse: LineNoise,
    fine: LineNoise,
    grain_cell: i32,
    grain: f32,
    z_cell: i32,
}

impl GroundRow {
    fn new(bg: Background, z: f32) -> Self {
        let strip = match bg {
            Background::Field { wall_z, back_z } => {
                let strip = |rz: f32| ((z - rz).abs() - 0.3).max(0.0) / 0.25;
                strip(wall_z).min(back_z.map_or(f32::MAX, strip)).min(1.0)
            }
            Background::Lab { .. } => 0.0,
        };
        Self {
            bg,
            strip,
            coarse: LineNoise::new(z * 1.3, 11),
            fine: LineNoise::new(z * 9.0, 12),
            grain_cell: i32::MIN,
            grain: 0.0,
            z_cell: (z * 60.0) as i32,
        }
    }

    #[inline]
    fn colour(&mut self, xf: f32) -> V3 {
        let coarse = self.coarse.at(xf * 1.3);
        let cell = (xf * 60.0) as i32;
        if cell != self.grain_cell {
            self.grain_cell = cell;
            self.grain = (hash2(cell, self.z_cell, 13) >> 24) as f32 / 255.0;
        }
        let grain = self.grain;
        match self.bg {
            Background::Field { .. } => {
                let fine = self.fine.at(xf * 9.0);
                let grassy = (self.strip * (0.6 + 0.8 * coarse) - 0.3 * fine).clamp(0.0, 1.0);
                let soil = [0.42, 0.34, 0.25];
                let grass = [0.24, 0.36, 0.13];
                let t = 0.75 + 0.25 * fine + 0.2 * grain;
                [
                    (soil[0] + (grass[0] - soil[0]) * grassy) * t,
                    (soil[1] + (grass[1] - soil[1]) * grassy) * t,
                    (soil[2] + (grass[2] - soil[2]) * grassy) * t,
                ]
            }
            Background::Lab { .. } => scale([0.55, 0.54, 0.52], 0.85 + 0.15 * coarse + 0.1 * grain),
        }
    }
}

/// The backdrop along one image row (one height `y` on the cloth): folds are slow brightness
/// waves along x.
struct BackdropRow {
    bg: Background,
    fold: LineNoise,
}

impl BackdropRow {
    fn new(bg: Background, y: f32) -> Self {
        Self {
            bg,
            fold: LineNoise::new(y * 0.5, 21),
        }
    }

    #[inline]
    fn colour(&mut self, xf: f32) -> V3 {
        let fold = 0.8 + 0.2 * self.fold.at(xf * 4.0);
        match self.bg {
            Background::Lab { magenta: true, .. } => scale([0.80, 0.12, 0.62], fold),
            _ => scale([0.72, 0.71, 0.68], 0.9 + 0.1 * fold),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn fill(ring: &[[f32; 2]], plane: [f32; 3], id: u32, iz: &mut [f32], ids: &mut [u32], w: usize, h: usize) {
        let t = Target {
            inv_z: iz,
            ids,
            width: w,
            height: h,
            clip: [0, w as i32 - 1, 0, h as i32 - 1],
        };
        fill_polygon(t, ring, plane, id, &mut PolygonScratch::default());
    }

    /// The reference is [`point_in_ring`], the ray casters' even–odd test (as simple as
    /// possible, one edge at a time): the rasteriser must agree with it on every pixel centre.
    #[test]
    fn polygon_fill_matches_a_point_in_polygon_reference() {
        let (w, h) = (37, 29);
        let mut rng = Rng::new(3, 0);
        for case in 0..300 {
            // Random star-shaped and random self-intersecting rings, partly off screen.
            let n = 3 + case % 17;
            let c = [rng.range(-5.0, 42.0) as f32, rng.range(-5.0, 34.0) as f32];
            let ring: Vec<[f32; 2]> = (0..n)
                .map(|i| {
                    if case % 3 == 0 {
                        [rng.range(-8.0, 45.0) as f32, rng.range(-8.0, 37.0) as f32]
                    } else {
                        let t = std::f64::consts::TAU * i as f64 / n as f64;
                        let r = rng.range(2.0, 20.0);
                        [c[0] + (r * t.cos()) as f32, c[1] + (r * t.sin()) as f32]
                    }
                })
                .collect();
            let mut iz = vec![0.0; w * h];
            let mut ids = vec![ID_SKY; w * h];
            fill(&ring, [0.0, 0.0, 1.0], 1, &mut iz, &mut ids, w, h);
            for y in 0..h {
                for x in 0..w {
                    assert_eq!(
                        ids[y * w + x] == 1,
                        point_in_ring(&ring, x as f32, y as f32),
                        "case {case}, pixel ({x}, {y}), ring {ring:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn polygons_sharing_an_edge_cover_each_pixel_once_and_the_nearest_wins() {
        let (w, h) = (16, 16);
        let mut iz = vec![0.0; w * h];
        let mut ids = vec![ID_SKY; w * h];
        // A square cut along its diagonal through pixel centres, both windings.
        let (a, b, c, d) = ([1.0, 1.0], [13.0, 1.0], [13.0, 13.0], [1.0, 13.0]);
        fill(&[a, b, c], [0.0, 0.0, 0.5], 1, &mut iz, &mut ids, w, h);
        let mut once = vec![0u8; w * h];
        once.iter_mut().zip(&ids).for_each(|(o, &i)| *o += (i == 1) as u8);
        let mut iz2 = vec![0.0; w * h];
        let mut ids2 = vec![ID_SKY; w * h];
        fill(&[a, d, c], [0.0, 0.0, 0.5], 2, &mut iz2, &mut ids2, w, h);
        once.iter_mut().zip(&ids2).for_each(|(o, &i)| *o += (i == 2) as u8);
        for y in 0..h {
            for x in 0..w {
                let expected = (1..13).contains(&x) && (1..13).contains(&y);
                assert_eq!(once[y * w + x], expected as u8, "({x}, {y})");
            }
        }
        // Depth test: a nearer (larger 1/z) square replaces, a farther one does not.
        fill(&[a, b, c, d], [0.0, 0.0, 1.0], 3, &mut iz, &mut ids, w, h);
        fill(&[a, b, c, d], [0.0, 0.0, 0.2], 4, &mut iz, &mut ids, w, h);
        assert_eq!(ids[5 * w + 5], 3);
        assert_eq!(iz[5 * w + 5], 1.0);
        // 1/z follows the plane.
        fill(&[a, b, c, d], [0.5, 0.25, 2.0], 5, &mut iz, &mut ids, w, h);
        assert_eq!(iz[3 * w + 7], 0.5 * 7.0 + 0.25 * 3.0 + 2.0);
    }
}
