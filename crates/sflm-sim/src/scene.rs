//! The seeded vineyard: leaves, trunks, cordons, shoots, posts and wires as planar
//! primitives, binned by their position along the row.
//!
//! World frame (as in `ARCHITECTURE.md`): x along the row in the direction of travel, y up from
//! the ground, z from the camera's path towards the canopy; metres. The camera travels along
//! the line `y = camera.height_m, z = 0`.

use crate::config::{Backdrop, FieldLayout, LabLayout, Layout, SimConfig};
use crate::error::SimError;
use crate::leaf::{Outlines, VARIANTS};
use crate::rng::Rng;
use crate::texture::LeafTexture;

/// Blade width in outline units (the terminal lobe's tip is at 1; the superior lobes reach
/// ±0.75 across): `leaf_min_m`/`leaf_max_m` are blade widths.
const BLADE_UNITS: f64 = 1.5;

/// A 3-vector of `f32`.
pub(crate) type V3 = [f32; 3];

#[inline]
pub(crate) fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
pub(crate) fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn normalize(a: V3) -> V3 {
    let n = dot(a, a).sqrt();
    if n > 0.0 { scale(a, 1.0 / n) } else { [0.0, 0.0, -1.0] }
}

/// What a primitive is made of (drives the shading and the ground truth).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// A vine leaf (or a plastic one on the bench).
    Leaf,
    /// Trunk and cordon bark.
    Bark,
    /// A green shoot.
    Shoot,
    /// A trellis post.
    Post,
    /// A trellis wire.
    Wire,
}

/// A planar primitive: `centre + a·e1 + b·e2` over the leaf outline or the square
/// `[-1, 1]²`.
#[derive(Debug, Clone)]
pub(crate) struct Surface {
    pub material: Material,
    /// Leaf outline variant, or `None` for a quad.
    pub leaf_variant: Option<u8>,
    /// True for the near row (the ground truth's leaves).
    pub near_row: bool,
    pub centre: [f64; 3],
    pub e1: V3,
    pub e2: V3,
    /// `e1 / |e1|²`, `e2 / |e2|²`: local coordinates from a point.
    pub g1: V3,
    pub g2: V3,
    pub normal: V3,
    pub colour: V3,
    /// Ambient occlusion inside the wall, 0..1 multiplier.
    pub shade: f32,
    /// Specular patch: centre (a, b) in local units and strength.
    pub spec: [f32; 3],
    pub salt: u32,
    /// Colour seen from the side the normal points to, and from the other side.
    pub front: V3,
    pub back: V3,
}

/// Primitives of one depth layer sorted by x, so a frame visits only those it sees.
#[derive(Debug, Clone, Default)]
pub(crate) struct Layer {
    /// Largest z of any vertex in the layer: the frustum's width is taken there.
    pub z_max: f32,
    /// x of each primitive's centre, ascending.
    pub keys: Vec<f64>,
    /// Index into `surfaces`, in the order of `keys`.
    pub items: Vec<u32>,
    /// Largest |x − centre x| of any vertex.
    pub half_extent: f64,
}

/// What fills the pixels no primitive covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Background {
    /// Field: textured ground `y = 0`, sky above the horizon.
    Field {
        /// z of the near row's mid-plane (the weeded strip under the vines).
        wall_z: f32,
        /// z of the next row, if any.
        back_z: Option<f32>,
    },
    /// Lab: grey floor and, at `backdrop_z`, the magenta cloth or the grey wall.
    Lab { backdrop_z: f32, magenta: bool },
}

/// A seeded vineyard (or the lab bench), ready to render.
#[derive(Debug, Clone)]
pub struct Scene {
    pub(crate) surfaces: Vec<Surface>,
    pub(crate) layers: Vec<Layer>,
    pub(crate) background: Background,
    pub(crate) outlines: Outlines,
    pub(crate) texture: LeafTexture,
    /// Nearest and farthest z of the near row's leaves (any vertex).
    canopy_z: (f64, f64),
    leaves: usize,
}

impl Scene {
    /// The scene `config` describes, for a pass from `x = 0` to `x = length_m` (the row
    /// extends beyond both ends so the first and last frames see canopy).
    pub fn generate(config: &SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        let mut scene = Self::empty(config)?;
        let k = config.camera.intrinsics()?;
        let s = &config.scene;
        let wall_z = s.wall_distance_m;
        match &s.layout {
            Layout::Field(f) => {
                let back = f.row_spacing_m > 0.0;
                let far_z = if back {
                    wall_z + f.row_spacing_m + s.wall_thickness_m
                } else {
                    wall_z + s.wall_thickness_m
                };
                // Half the frame's width at the farthest row, plus a vine.
                let margin = k.width_px.max(k.height_px) as f64 * far_z / k.focal_px + 1.0;
                let span = (-margin, config.length_m + margin);
                let mut builder = Gen {
                    scene: &mut scene,
                    config,
                    focal_px: k.focal_px,
                };
                builder.field_row(f, span, wall_z, 0, true, Rng::new(config.seed, 1));
                if back {
                    builder.field_row(f, span, wall_z + f.row_spacing_m, 1, false, Rng::new(config.seed, 2));
                }
            }
            Layout::Lab(l) => {
                let mut builder = Gen {
                    scene: &mut scene,
                    config,
                    focal_px: k.focal_px,
                };
                builder.lab_wall(l, Rng::new(config.seed, 3));
            }
        }
        scene.finish();
        Ok(scene)
    }

    /// The background of `config` (ground, sky, backdrop) with no vines: a stage for tests
    /// that place leaves with [`Scene::add_leaf`].
    pub fn empty(config: &SimConfig) -> Result<Self, SimError> {
        let s = &config.scene;
        let background = match &s.layout {
            Layout::Field(f) => Background::Field {
                wall_z: s.wall_distance_m as f32,
                back_z: (f.row_spacing_m > 0.0).then_some((s.wall_distance_m + f.row_spacing_m) as f32),
            },
            Layout::Lab(l) => Background::Lab {
                backdrop_z: (s.wall_distance_m + l.backdrop_gap_m) as f32,
                magenta: l.backdrop == Backdrop::Magenta,
            },
        };
        Ok(Self {
            surfaces: Vec::new(),
            layers: vec![Layer::default(), Layer::default()],
            background,
            outlines: Outlines::new(),
            texture: LeafTexture::new(),
            canopy_z: (f64::INFINITY, f64::NEG_INFINITY),
            leaves: 0,
        })
    }

    /// Adds a leaf facing the camera (normal −z) with its petiole junction at `centre_m`,
    /// `size_m` from the junction to the tip of the middle lobe, the tip pointing at
    /// `tip_angle_rad` from +x towards +y; `near_row` marks it as ground-truth canopy.
    pub fn add_leaf(&mut self, centre_m: [f64; 3], size_m: f64, tip_angle_rad: f64, near_row: bool) {
        let tip = [tip_angle_rad.cos() as f32, tip_angle_rad.sin() as f32, 0.0];
        let colour = [0.22, 0.44, 0.13];
        self.push_leaf(
            centre_m,
            size_m as f32,
            tip,
            [0.0, 0.0, -1.0],
            0,
            near_row,
            colour,
            1.0,
            [0.0, 0.0, 0.0],
            1,
        );
        self.finish();
    }

    /// Adds a rectangle of `material` facing the camera to the near row, `half_m` (half its
    /// width, half its height) about `centre_m`: wood or a wire beside [`Scene::add_leaf`]'s
    /// leaves, for tests.
    #[cfg(test)]
    pub(crate) fn add_quad(&mut self, material: Material, centre_m: [f64; 3], half_m: (f32, f32)) {
        let (e1, e2) = ([half_m.0, 0.0, 0.0], [0.0, half_m.1, 0.0]);
        self.push_quad(material, centre_m, e1, e2, [0.40, 0.36, 0.30], 0, 0);
        self.finish();
    }

    /// Number of leaves in the scene (both rows).
    pub fn leaf_count(&self) -> usize {
        self.leaves
    }

    /// Nearest and farthest distance (z, metres) reached by the near row's leaves; `None`
    /// when the scene has none.
    pub fn canopy_band_m(&self) -> Option<(f64, f64)> {
        (self.canopy_z.0 <= self.canopy_z.1).then_some(self.canopy_z)
    }

    #[allow(clippy::too_many_arguments)]
    fn push_leaf(
        &mut self,
        centre: [f64; 3],
        size: f32,
        tip: V3,
        normal: V3,
        variant: u8,
        near_row: bool,
        colour: V3,
        shade: f32,
        spec: [f32; 3],
        salt: u32,
    ) {
        let n = normalize(normal);
        let e1 = scale(normalize(tip), size);
        // Vine blades are about as wide as long; the outline already holds the proportions.
        let e2 = scale(normalize(cross(n, e1)), size);
        let s = Surface {
            material: Material::Leaf,
            leaf_variant: Some(variant % VARIANTS as u8),
            near_row,
            centre,
            e1,
            e2,
            g1: scale(e1, 1.0 / dot(e1, e1)),
            g2: scale(e2, 1.0 / dot(e2, e2)),
            normal: n,
            colour,
            shade,
            spec,
            salt,
            front: [0.0; 3],
            back: [0.0; 3],
        };
        if near_row {
            // The blade lies within |a|, |b| <= 1 of the junction.
            let dz = (e1[2].abs() + e2[2].abs()) as f64;
            self.canopy_z = (self.canopy_z.0.min(centre[2] - dz), self.canopy_z.1.max(centre[2] + dz));
        }
        self.leaves += 1;
        self.push(s, if near_row { 0 } else { 1 });
    }

    #[allow(clippy::too_many_arguments)]
    fn push_quad(&mut self, material: Material, centre: [f64; 3], e1: V3, e2: V3, colour: V3, layer: usize, salt: u32) {
        let normal = normalize(cross(e1, e2));
        let s = Surface {
            material,
            leaf_variant: None,
            near_row: layer == 0,
            centre,
            e1,
            e2,
            g1: scale(e1, 1.0 / dot(e1, e1).max(1e-12)),
            g2: scale(e2, 1.0 / dot(e2, e2).max(1e-12)),
            normal,
            colour,
            shade: 1.0,
            spec: [0.0; 3],
            salt,
            front: [0.0; 3],
            back: [0.0; 3],
        };
        self.push(s, layer);
    }

    fn push(&mut self, mut s: Surface, layer: usize) {
        (s.front, s.back) = lighting(s.material, s.colour, s.normal, s.shade);
        let l = &mut self.layers[layer];
        let hx = (s.e1[0].abs() + s.e2[0].abs()) as f64;
        let hz = s.e1[2].abs() + s.e2[2].abs();
        l.half_extent = l.half_extent.max(hx);
        l.z_max = l.z_max.max(s.centre[2] as f32 + hz);
        l.keys.push(s.centre[0]);
        l.items.push(self.surfaces.len() as u32);
        self.surfaces.push(s);
    }

    /// Sorts every layer by x (stable, so equal keys keep their generation order).
    fn finish(&mut self) {
        for l in &mut self.layers {
            let mut order: Vec<usize> = (0..l.keys.len()).collect();
            order.sort_by(|&a, &b| l.keys[a].total_cmp(&l.keys[b]));
            l.keys = order.iter().map(|&i| l.keys[i]).collect();
            l.items = order.iter().map(|&i| l.items[i]).collect();
        }
    }
}

/// Scene generation state.
struct Gen<'a> {
    scene: &'a mut Scene,
    config: &'a SimConfig,
    focal_px: f64,
}

/// Rotates `v` about the x axis by `a` then about the y axis by `b` (radians).
fn tilt(v: V3, a: f32, b: f32) -> V3 {
    let (sa, ca) = a.sin_cos();
    let v = [v[0], v[1] * ca - v[2] * sa, v[1] * sa + v[2] * ca];
    let (sb, cb) = b.sin_cos();
    [v[0] * cb + v[2] * sb, v[1], -v[0] * sb + v[2] * cb]
}

impl Gen<'_> {
    /// Wires thinner than a pixel would vanish between pixel centres; draw them one pixel
    /// wide at their distance (documented in RECORDING.md).
    fn wire_half_width(&self, z: f64) -> f32 {
        (0.0015f64).max(0.55 * z / self.focal_px) as f32
    }

    /// A leaf with the wall's orientation statistics: facing the aisle, tilted, tip down.
    #[allow(clippy::too_many_arguments)]
    fn leaf(&mut self, rng: &mut Rng, at: [f64; 3], size: f64, side: f64, wall_z: f64, near: bool, young: f64) {
        let s = &self.config.scene;
        let tilt_sd = s.leaf_tilt_deg.to_radians();
        // Blades turn towards the light: pitched up a little on average, yawed either way.
        let pitch = (0.25 + tilt_sd * rng.normal()) as f32;
        let yaw = (tilt_sd * rng.normal()) as f32;
        // Tip hangs down and outwards from the shoot (angle from straight down).
        let swing = (0.35 * side + 0.6 * rng.normal()) as f32;
        let tip0: V3 = [swing.sin(), -swing.cos(), 0.0];
        let tip = tilt(tip0, pitch, yaw);
        let normal = tilt([0.0, 0.0, -1.0], pitch, yaw);
        // Colour: mid green, per-leaf brightness and yellowness; young leaves lighter and
        // yellower, lab leaves (plastic) more uniform.
        let lab = matches!(s.layout, Layout::Lab(_));
        let spread = if lab { 0.4 } else { 1.0 };
        let bright = 1.0 + spread * 0.16 * rng.normal();
        let yellow = spread * (0.05 * rng.normal()) + 0.10 * young;
        let colour = [
            ((0.20 + yellow) * bright) as f32,
            ((0.43 + 0.6 * yellow) * bright) as f32,
            ((0.12 - 0.2 * yellow).max(0.03) * bright) as f32,
        ];
        // Leaves inside the wall get less light.
        let depth = ((at[2] - (wall_z - s.wall_thickness_m / 2.0)) / s.wall_thickness_m.max(1e-3)).clamp(0.0, 1.0);
        let shade = (1.0 - 0.45 * depth - 0.1 * rng.unit()) as f32;
        let spec = [
            rng.range(0.1, 0.6) as f32,
            rng.range(-0.4, 0.4) as f32,
            rng.range(0.0, 0.25) as f32,
        ];
        let variant = (rng.next_u64() % VARIANTS as u64) as u8;
        let salt = rng.next_u64() as u32;
        self.scene
            .push_leaf(at, size as f32, tip, normal, variant, near, colour, shade, spec, salt);
    }

    /// One trellised row with its mid-plane at `wall_z`, over `span` in x.
    fn field_row(&mut self, f: &FieldLayout, span: (f64, f64), wall_z: f64, layer: usize, near: bool, mut rng: Rng) {
        let s = &self.config.scene;
        let half_t = s.wall_thickness_m / 2.0;
        let bark = |rng: &mut Rng| {
            let b = rng.range(0.85, 1.15) as f32;
            [0.30 * b, 0.22 * b, 0.15 * b]
        };
        // Trunks, one per vine, with the cordon arms either side.
        let mut x = span.0 + rng.range(0.0, f.plant_spacing_m);
        while x < span.1 {
            let h = f.cordon_height_m;
            let lean = rng.range(-0.06, 0.06) as f32;
            let w = rng.range(0.03, 0.045) as f32;
            let z = wall_z + 0.3 * half_t * rng.normal() * 0.3;
            let c = bark(&mut rng);
            let salt = rng.next_u64() as u32;
            self.scene.push_quad(
                Material::Bark,
                [x + lean as f64 / 2.0, h / 2.0, z],
                [lean / 2.0, h as f32 / 2.0, 0.0],
                [w, 0.0, 0.0],
                c,
                layer,
                salt,
            );
            // Cordon arms, in 0.25 m pieces that wander a little in height.
            let arm = f.plant_spacing_m / 2.0;
            let pieces = (arm / 0.25).ceil() as usize;
            for side in [-1.0, 1.0] {
                let mut y = h;
                for i in 0..pieces {
                    let x0 = x + side * arm * i as f64 / pieces as f64;
                    let x1 = x + side * arm * (i + 1) as f64 / pieces as f64;
                    let y1 = h + 0.01 * rng.normal();
                    let half = ((x1 - x0) / 2.0) as f32;
                    let salt = rng.next_u64() as u32;
                    self.scene.push_quad(
                        Material::Bark,
                        [(x0 + x1) / 2.0, (y + y1) / 2.0, z],
                        [half.abs() * 1.05, ((y1 - y) / 2.0) as f32 * half.signum(), 0.0],
                        [0.0, 0.022, 0.0],
                        c,
                        layer,
                        salt,
                    );
                    y = y1;
                }
            }
            x += f.plant_spacing_m * rng.range(0.9, 1.1);
        }
        // Posts, with the wires running between them.
        let top = f.wire_heights_m.iter().copied().fold(f.cordon_height_m, f64::max) + 0.1;
        let mut x = span.0 + rng.range(0.0, f.post_spacing_m);
        while x < span.1 {
            let g = rng.range(0.85, 1.1) as f32;
            let salt = rng.next_u64() as u32;
            self.scene.push_quad(
                Material::Post,
                [x, top / 2.0, wall_z + 0.02],
                [0.0, top as f32 / 2.0, 0.0],
                [0.045, 0.0, 0.0],
                [0.40 * g, 0.36 * g, 0.30 * g],
                layer,
                salt,
            );
            x += f.post_spacing_m;
        }
        for (i, &h) in f.wire_heights_m.iter().enumerate() {
            // The cordon wire in the mid-plane, catch wires on the camera side.
            let z = if i == 0 { wall_z } else { wall_z - half_t * 0.5 };
            let hw = self.wire_half_width(z);
            let mut x = span.0;
            while x < span.1 {
                let salt = rng.next_u64() as u32;
                self.scene.push_quad(
                    Material::Wire,
                    [x + 0.5, h, z],
                    [0.5, 0.0, 0.0],
                    [0.0, hw, 0.0],
                    [0.55, 0.56, 0.58],
                    layer,
                    salt,
                );
                x += 1.0;
            }
        }
        // Shoots rising from the cordon, leaves at their nodes.
        let mut x = span.0;
        while x < span.1 {
            x += f.shoot_spacing_m * rng.range(0.6, 1.4);
            if rng.chance(f.missing_shoot_fraction) {
                continue;
            }
            let len = rng.range(f.shoot_min_m, f.shoot_max_m);
            let base = [x, f.cordon_height_m + 0.02, wall_z + half_t * 0.25 * rng.normal()];
            let lean_x = 0.25 * rng.normal();
            let lean_z = half_t * 0.4 * rng.normal() / len.max(0.1);
            let dir = |u: f64| {
                [
                    base[0] + lean_x * u * len,
                    base[1] + u * len,
                    base[2] + lean_z * u * len,
                ]
            };
            // The stem, in 0.15 m pieces.
            let pieces = ((len / 0.15).ceil() as usize).max(1);
            for i in 0..pieces {
                let (p0, p1) = (dir(i as f64 / pieces as f64), dir((i + 1) as f64 / pieces as f64));
                let c = [(p0[0] + p1[0]) / 2.0, (p0[1] + p1[1]) / 2.0, (p0[2] + p1[2]) / 2.0];
                let e1 = [
                    ((p1[0] - p0[0]) / 2.0) as f32,
                    ((p1[1] - p0[1]) / 2.0) as f32,
                    ((p1[2] - p0[2]) / 2.0) as f32,
                ];
                let salt = rng.next_u64() as u32;
                self.scene.push_quad(
                    Material::Shoot,
                    c,
                    e1,
                    [0.005, 0.0, 0.0],
                    [0.33, 0.38, 0.17],
                    layer,
                    salt,
                );
            }
            let nodes = (len / f.node_spacing_m).floor() as usize;
            let mut side = if rng.chance(0.5) { 1.0 } else { -1.0 };
            for n in 0..nodes.max(1) {
                let u = ((n as f64 + 0.5) * f.node_spacing_m / len).min(1.0);
                let node = dir(u);
                // Leaves shrink towards the growing tip.
                let young = u.powi(3);
                let grow = 1.0 - 0.55 * young;
                let count = 1 + poisson(&mut rng, f.laterals_per_node);
                for j in 0..count {
                    let lateral = j > 0;
                    let size =
                        rng.range(s.leaf_min_m, s.leaf_max_m) * grow * if lateral { rng.range(0.5, 0.8) } else { 1.0 };
                    // The petiole holds the blade out from the node, alternating sides.
                    let reach = rng.range(0.5, 1.0) * size;
                    let sd = if lateral {
                        if rng.chance(0.5) { 1.0 } else { -1.0 }
                    } else {
                        side
                    };
                    let at = [
                        node[0] + sd * reach * 0.7 + 0.02 * rng.normal(),
                        node[1] + reach * rng.range(-0.1, 0.4),
                        (node[2] + half_t * 0.5 * rng.normal()).clamp(wall_z - half_t, wall_z + half_t),
                    ];
                    let young = if lateral { young.max(0.5) } else { young };
                    self.leaf(&mut rng, at, size / BLADE_UNITS, sd, wall_z, near, young);
                }
                side = -side;
            }
        }
    }

    /// The lab wall: leaf patches on a flat net, a frame around it.
    fn lab_wall(&mut self, l: &LabLayout, mut rng: Rng) {
        let s = &self.config.scene;
        let wall_z = s.wall_distance_m;
        let half_t = s.wall_thickness_m / 2.0;
        let x0 = (self.config.length_m - l.wall_length_m) / 2.0;
        let area = l.wall_length_m * l.wall_height_m;
        let patches = (l.patches_per_m2 * area).round() as usize;
        for _ in 0..patches {
            let c = [
                x0 + rng.range(0.0, l.wall_length_m),
                l.wall_bottom_m + rng.range(0.0, l.wall_height_m),
            ];
            let n = poisson(&mut rng, l.leaves_per_patch);
            for _ in 0..n {
                let at = [
                    (c[0] + l.patch_size_m / 3.0 * rng.normal()).clamp(x0, x0 + l.wall_length_m),
                    (c[1] + l.patch_size_m / 3.0 * rng.normal())
                        .clamp(l.wall_bottom_m, l.wall_bottom_m + l.wall_height_m),
                    wall_z + rng.range(-half_t, half_t),
                ];
                let size = rng.range(s.leaf_min_m, s.leaf_max_m);
                let side = if rng.chance(0.5) { 1.0 } else { -1.0 };
                self.leaf(&mut rng, at, size / BLADE_UNITS, side, wall_z, true, 0.0);
            }
        }
        // The frame: two uprights and a rail along the top and bottom, behind the leaves.
        let top = l.wall_bottom_m + l.wall_height_m;
        for x in [x0 - 0.03, x0 + l.wall_length_m + 0.03] {
            self.scene.push_quad(
                Material::Post,
                [x, (top + 0.1) / 2.0, wall_z + half_t + 0.01],
                [0.0, (top + 0.1) as f32 / 2.0, 0.0],
                [0.025, 0.0, 0.0],
                [0.5, 0.5, 0.52],
                0,
                7,
            );
        }
        for h in [l.wall_bottom_m, top] {
            let mut x = x0;
            while x < x0 + l.wall_length_m {
                self.scene.push_quad(
                    Material::Post,
                    [x + 0.5, h, wall_z + half_t + 0.01],
                    [0.5, 0.0, 0.0],
                    [0.0, 0.012, 0.0],
                    [0.5, 0.5, 0.52],
                    0,
                    9,
                );
                x += 1.0;
            }
        }
    }
}

/// Poisson draw by inversion (small means only).
fn poisson(rng: &mut Rng, mean: f64) -> usize {
    if mean <= 0.0 {
        return 0;
    }
    let (mut k, mut p, l) = (0usize, 1.0, (-mean).exp());
    loop {
        p *= rng.unit();
        if p <= l || k >= 1000 {
            return k;
        }
        k += 1;
    }
}
/// Direction of the light (towards the sun): high, behind the camera, from ahead.
const SUN: V3 = [0.30, 0.78, -0.55];

/// Front- and back-lit colour of a surface (the light is fixed, so per surface).
fn lighting(material: Material, colour: V3, normal: V3, shade: f32) -> (V3, V3) {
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
