//! Synthetic frame pairs with a known answer, made deterministically (the demo pair among them).
//!
//! A scene is two layers seen by a camera moving sideways: a far background and a near layer of
//! leaf-shaped patches, each with its own smooth random texture, plus an optional textureless
//! "sky" band across the top rows. Between frame A and frame B the background moves by
//! `background_shift_px` and the leaves by `leaf_shift_px`, in `direction`.
//!
//! Only integer arithmetic and correctly rounded `f64` operations (`+ - * /`, `floor`; no `sin`
//! or `exp`) are used, so the pixels are the same on every platform and every compiler version.

/// A tiny deterministic generator (splitmix64, Steele et al. 2014): no crate, fixed output.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.0)
    }

    /// Uniform in `lo..hi` (integers; `hi > lo`).
    pub fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next_u64() % (hi - lo) as u64) as i64
    }
}

/// splitmix64's output function: a stateless hash of one word.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A hash of a lattice point, in `-1.0..1.0`.
fn lattice(seed: u64, i: i64, j: i64) -> f64 {
    let h = mix(seed ^ mix((i as u64).wrapping_mul(0x9E37_79B9) ^ mix(j as u64)));
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn smoothstep(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// Smooth value noise: three octaves of interpolated lattice values (periods 16, 8, 4 px), on a
/// lattice turned by about 37° (a 3-4-5 rotation) so that no streak runs along the rows or
/// columns; roughly in `-1..1`.
fn texture(seed: u64, u: i64, v: i64) -> f64 {
    let (ru, rv) = ((4 * u - 3 * v) as f64 / 5.0, (3 * u + 4 * v) as f64 / 5.0);
    let mut sum = 0.0;
    for (octave, (period, amplitude)) in [(16.0, 0.45), (8.0, 0.35), (4.0, 0.35)].into_iter().enumerate() {
        let s = seed.wrapping_add(octave as u64 * 0x1234_5678_9ABC);
        let (pu, pv) = (ru / period, rv / period);
        let (i, j) = (pu.floor(), pv.floor());
        let (fx, fy) = (smoothstep(pu - i), smoothstep(pv - j));
        let (i, j) = (i as i64, j as i64);
        let top = lattice(s, i, j) * (1.0 - fx) + lattice(s, i + 1, j) * fx;
        let bottom = lattice(s, i, j + 1) * (1.0 - fx) + lattice(s, i + 1, j + 1) * fx;
        sum += amplitude * (top * (1.0 - fy) + bottom * fy);
    }
    sum
}

fn to_grey(v: f64) -> u8 {
    (v + 0.5).floor().clamp(0.0, 255.0) as u8
}

/// One leaf-shaped patch: a union of discs, in layer coordinates.
#[derive(Debug, Clone)]
pub struct Leaf {
    discs: Vec<(i64, i64, i64)>,
    seed: u64,
}

impl Leaf {
    /// A lumpy patch around `(cx, cy)` of about radius `r`: a core disc and four lobes.
    pub fn blob(rng: &mut SplitMix64, cx: i64, cy: i64, r: i64) -> Leaf {
        let mut discs = vec![(cx, cy, r * 7 / 10)];
        for _ in 0..4 {
            let (dx, dy) = (rng.range(-r / 2, r / 2 + 1), rng.range(-r / 2, r / 2 + 1));
            discs.push((cx + dx, cy + dy, rng.range(r * 4 / 10, r * 6 / 10 + 1)));
        }
        Leaf {
            discs,
            seed: rng.next_u64(),
        }
    }

    fn contains(&self, u: i64, v: i64) -> bool {
        self.discs
            .iter()
            .any(|&(cx, cy, r)| (u - cx) * (u - cx) + (v - cy) * (v - cy) <= r * r)
    }
}

/// Which way content moves from A to B (mirrors `--direction`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    Leftward,
    Rightward,
}

/// Everything that defines a synthetic pair.
#[derive(Debug, Clone)]
pub struct Scene {
    pub width: usize,
    pub height: usize,
    pub motion: Motion,
    pub leaf_shift_px: i64,
    pub background_shift_px: i64,
    /// Rows at the top that show a flat sky (constant grey, ±1 noise) in front of nothing.
    pub sky_rows: usize,
    pub leaves: Vec<Leaf>,
    pub seed: u64,
}

/// A rendered pair and where the leaves are in each frame.
#[derive(Debug, Clone)]
pub struct Pair {
    pub a: Vec<u8>,
    pub b: Vec<u8>,
    pub leaf_a: Vec<bool>,
    pub leaf_b: Vec<bool>,
}

/// Layer columns start this far left of frame A's column 0, so both frames see texture.
const LAYER_MARGIN_PX: i64 = 128;

impl Scene {
    /// The demo pair shipped in `examples/pair`: 480×640 portrait, leaves moving 24 px leftward
    /// over a background moving 6 px, flat sky over the top 80 rows.
    pub fn demo() -> Scene {
        let mut rng = SplitMix64::new(0x5F1A_2026);
        // Leaf centres and sizes in frame-A pixels: several inside the centred 200 px band
        // (columns 140..340), a few outside it so the picture reads as a plant.
        let layout = [
            (230, 175, 62),
            (110, 330, 56),
            (300, 405, 66),
            (195, 560, 52),
            (410, 240, 50),
            (425, 540, 48),
        ];
        let leaves = layout
            .iter()
            .map(|&(x, y, r)| Leaf::blob(&mut rng, x + LAYER_MARGIN_PX, y, r))
            .collect();
        Scene {
            width: 480,
            height: 640,
            motion: Motion::Leftward,
            leaf_shift_px: 24,
            background_shift_px: 6,
            sky_rows: 80,
            leaves,
            seed: rng.next_u64(),
        }
    }

    /// A single textured layer moving `shift_px` (no leaves, no sky).
    pub fn plain(width: usize, height: usize, motion: Motion, shift_px: i64, seed: u64) -> Scene {
        Scene {
            width,
            height,
            motion,
            leaf_shift_px: shift_px,
            background_shift_px: shift_px,
            sky_rows: 0,
            leaves: Vec::new(),
            seed,
        }
    }

    /// Layer column seen by frame `k` (0 = A, 1 = B) at column `x`, for a layer moving `shift`.
    ///
    /// Leftward means `A(x) = B(x - d)`: B at `x` shows what A showed at `x + d`.
    fn layer_u(&self, x: usize, k: i64, shift: i64) -> i64 {
        let sign = match self.motion {
            Motion::Leftward => 1,
            Motion::Rightward => -1,
        };
        x as i64 + LAYER_MARGIN_PX + sign * k * shift
    }

    fn leaf_at(&self, u: i64, v: i64) -> Option<&Leaf> {
        self.leaves.iter().find(|leaf| leaf.contains(u, v))
    }

    /// Renders frame `k` (0 = A, 1 = B) and its leaf mask.
    fn frame(&self, k: i64) -> (Vec<u8>, Vec<bool>) {
        let mut noise = SplitMix64::new(self.seed ^ (0xA5A5 + k as u64));
        let mut pixels = Vec::with_capacity(self.width * self.height);
        let mut mask = Vec::with_capacity(self.width * self.height);
        for y in 0..self.height {
            for x in 0..self.width {
                // Sensor noise of ±1 grey level on every pixel, different in each frame.
                let n = (noise.next_u64() % 3) as f64 - 1.0;
                let v = y as i64;
                let (value, is_leaf) = if y < self.sky_rows {
                    (200.0, false)
                } else if let Some(leaf) = self.leaf_at(self.layer_u(x, k, self.leaf_shift_px), v) {
                    (
                        150.0 + 80.0 * texture(leaf.seed, self.layer_u(x, k, self.leaf_shift_px), v),
                        true,
                    )
                } else {
                    (
                        95.0 + 70.0 * texture(self.seed, self.layer_u(x, k, self.background_shift_px), v),
                        false,
                    )
                };
                pixels.push(to_grey(value + n));
                mask.push(is_leaf);
            }
        }
        (pixels, mask)
    }

    /// Both frames.
    pub fn render(&self) -> Pair {
        let (a, leaf_a) = self.frame(0);
        let (b, leaf_b) = self.frame(1);
        Pair { a, b, leaf_a, leaf_b }
    }
}

/// What a cell should read, judged from the masks with a margin around its footprint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Truth {
    /// Every pixel the cell (and its median neighbours) sees is leaf, in both frames.
    Leaf,
    /// Every pixel is background in A, and still background where it lands in B.
    Background,
    /// The cell lies entirely in the sky band.
    Sky,
    /// Anything else: edges of patches, occlusions, the sky's border.
    Mixed,
}

impl Scene {
    /// Classifies the cell centred at `(cx, cy)` with footprint `fw × fh`; `margin_px` widens
    /// the footprint on every side (the 3×3 median reads the neighbours' footprints too).
    pub fn truth(&self, pair: &Pair, cx: f64, cy: f64, fw: f64, fh: f64, margin_px: f64) -> Truth {
        let (x0, x1) = (
            (cx - fw / 2.0 - margin_px).floor() as i64,
            (cx + fw / 2.0 + margin_px).ceil() as i64,
        );
        let (y0, y1) = (
            (cy - fh / 2.0 - margin_px).floor() as i64,
            (cy + fh / 2.0 + margin_px).ceil() as i64,
        );
        if cy + fh / 2.0 <= self.sky_rows as f64 {
            return Truth::Sky;
        }
        if y0 < self.sky_rows as i64 {
            return Truth::Mixed;
        }
        let sign = match self.motion {
            Motion::Leftward => -1,
            Motion::Rightward => 1,
        };
        let at = |mask: &[bool], x: i64, y: i64| -> Option<bool> {
            (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
                .then(|| mask[y as usize * self.width + x as usize])
        };
        let all = |f: &dyn Fn(i64, i64) -> Option<bool>| (y0..y1).all(|y| (x0..x1).all(|x| f(x, y) == Some(true)));
        if all(&|x, y| at(&pair.leaf_a, x, y)) {
            return Truth::Leaf;
        }
        let bg = self.background_shift_px * sign;
        if all(&|x, y| Some(!at(&pair.leaf_a, x, y)? && !at(&pair.leaf_b, x + bg, y)?)) {
            return Truth::Background;
        }
        Truth::Mixed
    }
}
