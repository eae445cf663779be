//! A small seeded generator and hash, written here so that a recording depends on the seed
//! alone and never on another crate's version.

/// SplitMix64 (Steele, Lea & Flood 2014): 64-bit state, full period, good enough for scene
/// layout and sensor noise, and stable across platforms and releases.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator for `seed`; `stream` separates independent uses of one seed (near row,
    /// back row, noise…) so that changing one does not move the others.
    pub fn new(seed: u64, stream: u64) -> Self {
        Self {
            state: mix(seed ^ mix(stream.wrapping_add(0x9E37_79B9_7F4A_7C15))),
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.state)
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Approximately normal with mean 0 and standard deviation 1 (Irwin–Hall, 4 terms):
    /// bounded to ±3.46, which keeps generated geometry inside its band.
    pub fn normal(&mut self) -> f64 {
        let s: f64 = (0..4).map(|_| self.unit()).sum();
        (s - 2.0) * 3f64.sqrt()
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

/// The SplitMix64 finaliser: a bijective 64-bit hash.
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A cheap 32-bit hash of two lattice coordinates and a salt, for textures.
#[inline]
pub fn hash2(x: i32, y: i32, salt: u32) -> u32 {
    let mut h =
        (x as u32).wrapping_mul(0x8DA6_B343) ^ (y as u32).wrapping_mul(0xD816_3841) ^ salt.wrapping_mul(0xCB1A_B31F);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297A_2D39);
    h ^ (h >> 15)
}

/// `floor(x)` as an integer without the libm call `f32::floor` becomes on baseline x86-64
/// (no SSE4.1 `roundss`): truncate, then step down for negative non-integers. Saturates like
/// `as i32` outside the `i32` range.
#[inline]
pub fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - ((x < i as f32) as i32)
}

/// The lattice value of [`value_noise`] at an integer point, in `[0, 1)`.
#[inline]
fn lattice(ix: i32, iy: i32, salt: u32) -> f32 {
    (hash2(ix, iy, salt) >> 8) as f32 * (1.0 / 16_777_216.0)
}

#[inline]
fn smoothstep(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Smooth value noise in `[0, 1]` at `(x, y)` (lattice spacing 1), bilinear with a smoothstep.
#[inline]
pub fn value_noise(x: f32, y: f32, salt: u32) -> f32 {
    let (ix, iy) = (floor_i32(x), floor_i32(y));
    let (sx, sy) = (smoothstep(x - ix as f32), smoothstep(y - iy as f32));
    let v = |dx: i32, dy: i32| lattice(ix + dx, iy + dy, salt);
    let a = v(0, 0) + (v(1, 0) - v(0, 0)) * sx;
    let b = v(0, 1) + (v(1, 1) - v(0, 1)) * sx;
    a + (b - a) * sy
}

/// [`value_noise`] along a line of constant `y` (an image row of the ground or the
/// backdrop), caching the four lattice values of the current cell: bit-identical to
/// `value_noise(x, y, salt)`, but hashes only when `x` enters a new cell.
#[derive(Debug, Clone)]
pub struct LineNoise {
    iy: i32,
    sy: f32,
    salt: u32,
    ix: i32,
    corners: [f32; 4],
    valid: bool,
}

impl LineNoise {
    /// The noise along `y` with `salt`.
    pub fn new(y: f32, salt: u32) -> Self {
        let iy = floor_i32(y);
        Self {
            iy,
            sy: smoothstep(y - iy as f32),
            salt,
            ix: 0,
            corners: [0.0; 4],
            valid: false,
        }
    }

    /// `value_noise(x, y, salt)`.
    #[inline]
    pub fn at(&mut self, x: f32) -> f32 {
        let ix = floor_i32(x);
        if !self.valid || ix != self.ix {
            let (iy, salt) = (self.iy, self.salt);
            self.corners = [
                lattice(ix, iy, salt),
                lattice(ix + 1, iy, salt),
                lattice(ix, iy + 1, salt),
                lattice(ix + 1, iy + 1, salt),
            ];
            self.ix = ix;
            self.valid = true;
        }
        let sx = smoothstep(x - ix as f32);
        let [v00, v10, v01, v11] = self.corners;
        let a = v00 + (v10 - v00) * sx;
        let b = v01 + (v11 - v01) * sx;
        a + (b - a) * self.sy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_deterministic_and_distinct() {
        let a: Vec<u64> = (0..4)
            .map({
                let mut r = Rng::new(7, 1);
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..4)
            .map({
                let mut r = Rng::new(7, 1);
                move |_| r.next_u64()
            })
            .collect();
        let mut c = Rng::new(7, 2);
        assert_eq!(a, b);
        assert_ne!(a[0], c.next_u64());
    }

    #[test]
    fn unit_and_noise_stay_in_range() {
        let mut r = Rng::new(1, 0);
        for _ in 0..10_000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
            assert!(r.normal().abs() <= 3.47);
        }
        for i in 0..1000 {
            let v = value_noise(i as f32 * 0.37, i as f32 * -0.11, 3);
            assert!((0.0..=1.0).contains(&v));
        }
    }

    #[test]
    fn floor_i32_matches_f32_floor() {
        for i in -5000..5000 {
            for x in [i as f32 * 0.013, i as f32, i as f32 - 1e-4, i as f32 * 1e-6] {
                assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
            }
        }
    }

    #[test]
    fn line_noise_is_bit_identical_to_value_noise() {
        for &y in &[-3.7f32, 0.0, 0.25, 12.9] {
            let mut line = LineNoise::new(y, 11);
            // Forwards, backwards and jumping, across many cells.
            for i in (0..2000).chain((0..500).rev()).chain((0..300).map(|i| i * 7 % 1999)) {
                let x = i as f32 * 0.0173 - 9.0;
                assert_eq!(line.at(x).to_bits(), value_noise(x, y, 11).to_bits(), "x {x} y {y}");
            }
        }
    }
}
