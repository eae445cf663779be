//! The aarch64 kernels: NEON (Advanced SIMD), as on the Raspberry Pi 4 and Odroid boards of
//! the paper's prototype.

pub(super) mod neon;
