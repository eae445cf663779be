//! The x86-64 kernels: AVX2 (`avx2.rs`) and AVX-512 F/BW/VL (`avx512.rs`: the projection
//! matcher's strips 32 at a time, the per-pixel disparity's sums, the per-pixel decision's tile
//! residuals and vegetation bins; every other kernel runs its AVX2 version on AVX-512).

pub(super) mod avx2;
pub(super) mod avx512;
