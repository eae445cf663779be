//! The z-buffer rasteriser: each frame projects only the primitives its frustum reaches,
//! rasterises them as triangles (1/z interpolated, exact for planar primitives), then shades
//! each pixel once from the surface it sees.
//!
//! Pinhole model, pixel centres at integer coordinates: a point `(X, Y, Z)` relative to the
//! optical centre lands at `u = cx − f·X/Z`, `v = cy − f·Y/Z`. The camera looks along +z with
//! image y down; world x (the direction of travel) therefore runs to the image's left, and
//! the scene moves rightward in the image as the camera travels (see [`image_direction`]).

use sflm_core::{Direction, Intrinsics};

use crate::leaf::VEINS;
use crate::rng::{hash2, value_noise};
use crate::scene::{Background, Material, Scene, Surface, V3, dot, normalize, scale};

/// Direction of the light (towards the sun): high, behind the camera, from ahead.
const SUN: V3 = [0.30, 0.78, -0.55];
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
    verts: Vec<[f32; 3]>,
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
            verts: Vec::new(),
        }
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.k
    }

    /// Renders `scene` from the camera at `x = camera_x_m` into `out` (resized as needed).
    pub fn render(&mut self, scene: &Scene, camera_x_m: f64, out: &mut Frame) {
        let (w, h) = (self.k.width_px, self.k.height_px);
        out.resize(w, h);
        self.inv_z.resize(w * h, 0.0);
        self.ids.resize(w * h, ID_SKY);
        self.background(scene);
        let (f, cx) = (self.k.focal_px, self.k.cx_px);
        for layer in &scene.layers {
            if layer.items.is_empty() {
                continue;
            }
            let zf = layer.z_max.max(0.0) as f64;
            let lo = camera_x_m - (w as f64 - 1.0 - cx) * zf / f - layer.half_extent;
            let hi = camera_x_m + cx * zf / f + layer.half_extent;
            let start = layer.keys.partition_point(|&x| x < lo);
            let end = layer.keys.partition_point(|&x| x <= hi);
            for &id in &layer.items[start..end] {
                self.raster_surface(scene, id, camera_x_m);
            }
        }
        self.resolve(scene, camera_x_m, out);
    }

    /// Depth and id of ground, sky and backdrop, which need no search: the ground's depth
    /// depends only on the image row.
    fn background(&mut self, scene: &Scene) {
        let (w, h) = (self.k.width_px, self.k.height_px);
        let (f, cy) = (self.k.focal_px as f32, self.k.cy_px as f32);
        let cam_h = self.camera_height_m as f32;
        let backdrop = match scene.background {
            Background::Lab { backdrop_z, .. } => Some(1.0 / backdrop_z),
            Background::Field { .. } => None,
        };
        for y in 0..h {
            let ground = (y as f32 - cy) / (cam_h * f);
            let (mut iz, mut id) = if ground > 0.0 {
                (ground, ID_GROUND)
            } else {
                (0.0, ID_SKY)
            };
            if let Some(b) = backdrop
                && b > iz
            {
                (iz, id) = (b, ID_BACKDROP);
            }
            self.inv_z[y * w..(y + 1) * w].fill(iz);
            self.ids[y * w..(y + 1) * w].fill(id);
        }
    }

    fn raster_surface(&mut self, scene: &Scene, id: u32, camera_x_m: f64) {
        let s = &scene.surfaces[id as usize];
        let c = [
            (s.centre[0] - camera_x_m) as f32,
            (s.centre[1] - self.camera_height_m) as f32,
            s.centre[2] as f32,
        ];
        let (f, cx, cy) = (self.k.focal_px as f32, self.k.cx_px as f32, self.k.cy_px as f32);
        let project = |a: f32, b: f32| {
            let p = [
                c[0] + a * s.e1[0] + b * s.e2[0],
                c[1] + a * s.e1[1] + b * s.e2[1],
                c[2] + a * s.e1[2] + b * s.e2[2],
            ];
            let iz = 1.0 / p[2];
            [
                cx - f * p[0] * iz,
                cy - f * p[1] * iz,
                if p[2] > NEAR_Z_M { iz } else { -1.0 },
            ]
        };
        self.verts.clear();
        match s.leaf_variant {
            Some(v) => {
                let size_px = f * dot(s.e1, s.e1).sqrt() / c[2].max(NEAR_Z_M);
                let ring = scene.outlines.ring(v as usize, size_px);
                self.verts.push(project(0.0, 0.0));
                for p in ring {
                    self.verts.push(project(p[0], p[1]));
                }
            }
            None => {
                for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    self.verts.push(project(a, b));
                }
            }
        }
        if self.verts.iter().any(|p| p[2].is_nan() || p[2] <= 0.0) {
            return;
        }
        // Whole primitive off screen?
        let (w, h) = (self.k.width_px as f32, self.k.height_px as f32);
        let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for p in &self.verts {
            x0 = x0.min(p[0]);
            x1 = x1.max(p[0]);
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
        if x1 < 0.0 || y1 < 0.0 || x0 > w - 1.0 || y0 > h - 1.0 {
            return;
        }
        let (w, h) = (self.k.width_px, self.k.height_px);
        let apex = self.verts[0];
        for i in 1..self.verts.len() - 1 {
            triangle(
                &mut self.inv_z,
                &mut self.ids,
                w,
                h,
                apex,
                self.verts[i],
                self.verts[i + 1],
                id,
            );
        }
    }

    /// Depth, mask and colour of every pixel from the surface it sees.
    fn resolve(&self, scene: &Scene, camera_x_m: f64, out: &mut Frame) {
        let (w, h) = (self.k.width_px, self.k.height_px);
        let (f, cx, cy) = (self.k.focal_px as f32, self.k.cx_px as f32, self.k.cy_px as f32);
        let cam_h = self.camera_height_m as f32;
        // Textures repeat every 4096 m; wrapping the camera once keeps f32 precision.
        let cam_wrap = camera_x_m.rem_euclid(4096.0) as f32;
        for y in 0..h {
            let ry = -(y as f32 - cy) / f;
            for x in 0..w {
                let i = y * w + x;
                let iz = self.inv_z[i];
                let id = self.ids[i];
                let z = if iz > 0.0 { 1.0 / iz } else { f32::INFINITY };
                out.depth_m[i] = z;
                let rx = -(x as f32 - cx) / f;
                let colour = match id {
                    ID_SKY => sky(ry),
                    ID_GROUND => ground(scene.background, cam_wrap + rx * z, z),
                    ID_BACKDROP => backdrop(scene.background, cam_wrap + rx * z, cam_h + ry * z),
                    _ => {
                        let s = &scene.surfaces[id as usize];
                        let p = [rx * z, ry * z, z];
                        shade(s, p, camera_x_m, self.camera_height_m)
                    }
                };
                out.leaf_mask[i] = if id < ID_BACKDROP && {
                    let s = &scene.surfaces[id as usize];
                    s.material == Material::Leaf && s.near_row
                } {
                    255
                } else {
                    0
                };
                let o = &mut out.rgb[i * 3..i * 3 + 3];
                for c in 0..3 {
                    o[c] = (colour[c] * 255.0).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

/// Rasterises one triangle of `(u, v, 1/z)` vertices with a depth test: pixel centres at
/// integer coordinates, both windings, each row's span solved from the three edge functions.
#[allow(clippy::too_many_arguments)]
#[inline]
fn triangle(inv_z: &mut [f32], ids: &mut [u32], w: usize, h: usize, p0: [f32; 3], p1: [f32; 3], p2: [f32; 3], id: u32) {
    let area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0]);
    if area.is_nan() || area.abs() <= 1e-8 {
        return;
    }
    let (p1, p2) = if area < 0.0 { (p2, p1) } else { (p1, p2) };
    let area = area.abs();
    let y_min = p0[1].min(p1[1]).min(p2[1]).ceil().max(0.0);
    let y_max = p0[1].max(p1[1]).max(p2[1]).floor().min(h as f32 - 1.0);
    let x_min = p0[0].min(p1[0]).min(p2[0]).ceil().max(0.0);
    let x_max = p0[0].max(p1[0]).max(p2[0]).floor().min(w as f32 - 1.0);
    if y_min > y_max || x_min > x_max {
        return;
    }
    // Edge i→j: E(x, y) = A x + B y + C, >= 0 inside (counter-clockwise in image axes).
    let edge = |a: [f32; 3], b: [f32; 3]| {
        let (ea, eb) = (-(b[1] - a[1]), b[0] - a[0]);
        (ea, eb, -(ea * a[0] + eb * a[1]), if ea != 0.0 { 1.0 / ea } else { 0.0 })
    };
    let e01 = edge(p0, p1);
    let e12 = edge(p1, p2);
    let e20 = edge(p2, p0);
    // 1/z is affine in the image for a planar triangle: its gradient from the barycentric
    // weights E12, E20, E01 of p0, p1, p2.
    let inv = 1.0 / area;
    let za = (e12.0 * p0[2] + e20.0 * p1[2] + e01.0 * p2[2]) * inv;
    let zb = (e12.1 * p0[2] + e20.1 * p1[2] + e01.1 * p2[2]) * inv;
    for y in y_min as usize..=y_max as usize {
        let yf = y as f32;
        let (mut lo, mut hi) = (x_min, x_max);
        for e in [e01, e12, e20] {
            let r = e.1 * yf + e.2;
            if e.0 > 0.0 {
                lo = lo.max((-r * e.3).ceil());
            } else if e.0 < 0.0 {
                hi = hi.min((-r * e.3).floor());
            } else if r < 0.0 {
                hi = -1.0;
            }
        }
        if lo > hi {
            continue;
        }
        let row = y * w;
        // Relative to p0, so the plane keeps f32 precision far from the image origin.
        let base = p0[2] + zb * (yf - p0[1]) - za * p0[0];
        for x in lo as usize..=hi as usize {
            let z = za * x as f32 + base;
            let i = row + x;
            if z > inv_z[i] {
                inv_z[i] = z;
                ids[i] = id;
            }
        }
    }
}

/// Front- and back-lit colour of a surface (the light is fixed, so per surface).
pub(crate) fn lighting(material: Material, colour: V3, normal: V3, shade: f32) -> (V3, V3) {
    let sun = normalize(SUN);
    let d = dot(normal, sun);
    match material {
        Material::Leaf => {
            // Seen from the side the normal points to; the sun on the same side lights it,
            // from the other side it shines through (yellower, dimmer).
            let lit = |d: f32| {
                if d >= 0.0 {
                    scale(colour, shade * (0.45 + 0.75 * d))
                } else {
                    let t = 0.45 + 0.35 * -d;
                    [
                        colour[0] * 1.25 * shade * t,
                        colour[1] * 1.15 * shade * t,
                        colour[2] * 0.7 * shade * t,
                    ]
                }
            };
            let front = lit(d);
            // The underside is paler and greyer.
            let b = lit(-d);
            let back = [b[0] * 0.8 + 0.05, b[1] * 0.8 + 0.07, b[2] * 0.8 + 0.05];
            (front, back)
        }
        _ => {
            let l = 0.55 + 0.45 * d.abs();
            (scale(colour, l), scale(colour, l))
        }
    }
}

/// Colour of surface `s` at `p` (camera-relative).
fn shade(s: &Surface, p: V3, camera_x_m: f64, camera_height_m: f64) -> V3 {
    let d = [
        p[0] - (s.centre[0] - camera_x_m) as f32,
        p[1] - (s.centre[1] - camera_height_m) as f32,
        p[2] - s.centre[2] as f32,
    ];
    let (a, b) = (dot(d, s.g1), dot(d, s.g2));
    let (front, back) = (s.front, s.back);
    match s.material {
        Material::Leaf => {
            let seen_front = dot(s.normal, p) <= 0.0;
            let base = if seen_front { front } else { back };
            let mottle = 0.86 + 0.28 * value_noise(a * 3.0 + 17.0, b * 3.0, s.salt);
            // Five main veins from the petiole junction, tapering towards the lobe tips.
            let mut vein: f32 = 0.0;
            for v in VEINS {
                let along = a * v[0] + b * v[1];
                if along > 0.0 && along < 1.0 {
                    let across = (b * v[0] - a * v[1]).abs();
                    let wv = 0.035 * (1.0 - 0.7 * along);
                    if across < wv {
                        vein = vein.max(1.0 - across / wv);
                    }
                }
            }
            let light = mottle * (1.0 + 0.35 * vein);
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

fn ground(bg: Background, xf: f32, z: f32) -> V3 {
    let coarse = value_noise(xf * 1.3, z * 1.3, 11);
    let fine = value_noise(xf * 9.0, z * 9.0, 12);
    let grain = (hash2((xf * 60.0) as i32, (z * 60.0) as i32, 13) >> 24) as f32 / 255.0;
    match bg {
        Background::Field { wall_z, back_z } => {
            // Weeded soil under each row, grass in the aisles.
            let strip = |rz: f32| ((z - rz).abs() - 0.3).max(0.0) / 0.25;
            let near = strip(wall_z);
            let far = back_z.map_or(f32::MAX, strip);
            let grassy = (near.min(far).min(1.0) * (0.6 + 0.8 * coarse) - 0.3 * fine).clamp(0.0, 1.0);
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

fn backdrop(bg: Background, xf: f32, y: f32) -> V3 {
    // Folds in the cloth: slow brightness waves along x.
    let fold = 0.8 + 0.2 * value_noise(xf * 4.0, y * 0.5, 21);
    match bg {
        Background::Lab { magenta: true, .. } => scale([0.80, 0.12, 0.62], fold),
        _ => scale([0.72, 0.71, 0.68], 0.9 + 0.1 * fold),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_covers_pixel_centres_inside_and_keeps_the_nearest() {
        let (w, h) = (8, 8);
        let mut iz = vec![0.0; w * h];
        let mut ids = vec![ID_SKY; w * h];
        // Both windings, overlapping; the nearer (larger 1/z) wins.
        triangle(
            &mut iz,
            &mut ids,
            w,
            h,
            [0.0, 0.0, 0.5],
            [7.0, 0.0, 0.5],
            [0.0, 7.0, 0.5],
            1,
        );
        triangle(
            &mut iz,
            &mut ids,
            w,
            h,
            [0.0, 0.0, 1.0],
            [0.0, 3.0, 1.0],
            [3.0, 0.0, 1.0],
            2,
        );
        assert_eq!(ids[0], 2);
        assert_eq!(ids[2 * w + 2], 1, "outside the small one (2+2 > 3)");
        assert_eq!(ids[7 * w + 7], ID_SKY);
        let covered = ids.iter().filter(|&&i| i != ID_SKY).count();
        // Pixel centres with x + y <= 7: 36.
        assert_eq!(covered, 36);
    }
}
