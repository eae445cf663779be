//! What the unit tests of this crate and its integration tests (`tests/*.rs`) share: the
//! synthetic texture of their walls.
//!
//! Public because integration tests see only the public API, and hidden from the docs because
//! it is no part of it: a `tests/common/mod.rs` cannot be reached from the unit tests in
//! `src/`, which need the crate's private items and so cannot move to `tests/`.

/// Value noise along `x` (1-unit cells, linear interpolation), hashed per 4-row band of `y`
/// and per `salt` (one salt a plane): a texture that every shift matches unambiguously.
pub fn texture(x: f64, y: usize, salt: u64) -> u8 {
    let cell = x.floor() as i64;
    let h = |c: i64| {
        let mut v = (c as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ ((y / 4) as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9)
            ^ salt;
        v ^= v >> 29;
        v = v.wrapping_mul(0x94D0_49BB_1331_11EB);
        (v >> 56) as f64
    };
    let t = x - cell as f64;
    (h(cell) * (1.0 - t) + h(cell + 1) * t) as u8
}
