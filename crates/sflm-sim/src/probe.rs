//! Ray casting into the scene, for the sensors that do not look through the camera (IR
//! barrier, LIDAR): the first primitive a ray meets, with the leaf outline tested exactly
//! against the fine ring the renderer draws.

use crate::render::point_in_ring;
use crate::scene::{Background, Material, Scene};

/// What a ray met.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Hit {
    /// Distance along the (unit) ray, metres.
    pub t_m: f64,
    /// A primitive's material, or `None` for the ground or the lab backdrop.
    pub material: Option<Material>,
    /// True for a leaf of the near row.
    pub near_leaf: bool,
}

impl Scene {
    /// The first surface the ray `origin + t·dir` (`dir` a unit vector) meets for
    /// `0 < t <= max_t_m`: a primitive, the ground (`y = 0`) or the lab backdrop.
    pub(crate) fn cast(&self, origin: [f64; 3], dir: [f64; 3], max_t_m: f64) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut limit = max_t_m;
        // Ground and backdrop first (in that order): they bound the search.
        let ground_t = (dir[1] < 0.0 && origin[1] > 0.0).then(|| -origin[1] / dir[1]);
        let backdrop_t = match self.background {
            Background::Lab { backdrop_z, .. } if dir[2] > 0.0 => Some((backdrop_z as f64 - origin[2]) / dir[2]),
            _ => None,
        };
        for t in [ground_t, backdrop_t].into_iter().flatten() {
            if t > 0.0 && t <= limit {
                limit = t;
                best = Some(Hit {
                    t_m: t,
                    material: None,
                    near_leaf: false,
                });
            }
        }
        let x_end = origin[0] + dir[0] * limit;
        let (x_lo, x_hi) = (origin[0].min(x_end), origin[0].max(x_end));
        for layer in &self.layers {
            let start = layer.keys.partition_point(|&x| x < x_lo - layer.half_extent);
            let end = layer.keys.partition_point(|&x| x <= x_hi + layer.half_extent);
            for &id in &layer.items[start..end] {
                let s = &self.surfaces[id as usize];
                let n = [s.normal[0] as f64, s.normal[1] as f64, s.normal[2] as f64];
                let nd = n[0] * dir[0] + n[1] * dir[1] + n[2] * dir[2];
                if nd.abs() < 1e-12 {
                    continue;
                }
                let oc = [
                    s.centre[0] - origin[0],
                    s.centre[1] - origin[1],
                    s.centre[2] - origin[2],
                ];
                let t = (n[0] * oc[0] + n[1] * oc[1] + n[2] * oc[2]) / nd;
                if !(t > 0.0 && t < limit) {
                    continue;
                }
                let d = [
                    (origin[0] + t * dir[0] - s.centre[0]) as f32,
                    (origin[1] + t * dir[1] - s.centre[1]) as f32,
                    (origin[2] + t * dir[2] - s.centre[2]) as f32,
                ];
                let a = d[0] * s.g1[0] + d[1] * s.g1[1] + d[2] * s.g1[2];
                let b = d[0] * s.g2[0] + d[1] * s.g2[1] + d[2] * s.g2[2];
                if a.abs() > 1.0 || b.abs() > 1.0 {
                    continue;
                }
                let inside = match s.leaf_variant {
                    Some(v) => point_in_ring(self.outlines.ring(v as usize, f32::INFINITY), a, b),
                    None => true,
                };
                if inside {
                    limit = t;
                    best = Some(Hit {
                        t_m: t,
                        material: Some(s.material),
                        near_leaf: s.material == Material::Leaf && s.near_row,
                    });
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use crate::config::SimConfig;
    use crate::scene::{Material, Scene};

    #[test]
    fn a_ray_meets_a_placed_leaf_at_its_plane_and_misses_beside_it() {
        let c = SimConfig::preset("june").unwrap();
        let mut scene = Scene::empty(&c).unwrap();
        // Tip pointing up (+y), junction at (2, 1.3, 1.5), 0.1 m to the tip.
        scene.add_leaf([2.0, 1.3, 1.5], 0.1, std::f64::consts::FRAC_PI_2, true);
        let hit = scene.cast([2.0, 1.35, 0.0], [0.0, 0.0, 1.0], 10.0).unwrap();
        assert!((hit.t_m - 1.5).abs() < 1e-9);
        assert_eq!(hit.material, Some(Material::Leaf));
        assert!(hit.near_leaf);
        // Beyond the tip: nothing but sky along +z.
        assert_eq!(scene.cast([2.0, 1.42, 0.0], [0.0, 0.0, 1.0], 10.0), None);
        // Downwards: the ground at the camera's height.
        let g = scene.cast([0.0, 1.25, 0.0], [0.0, -1.0, 0.0], 10.0).unwrap();
        assert!((g.t_m - 1.25).abs() < 1e-9 && g.material.is_none());
    }
}
