//! Run-time choice of the kernels' instruction set.
//!
//! The scalar kernels are the specification; the SIMD ones must give bit-identical
//! shift maps (see the equivalence tests). The best level this CPU supports is detected
//! once; the environment variable `SFLM_CPU` lowers it (`scalar`, or `avx2` on an AVX-512
//! machine). A level the CPU lacks is never used.

use std::sync::OnceLock;

/// Instruction set used by the matching kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CpuLevel {
    /// Portable Rust, the specification.
    Scalar,
    /// x86-64 AVX2.
    Avx2,
    /// x86-64 AVX-512 (F, BW and VL) on top of AVX2: the projection matcher has its own
    /// kernel (`strips.rs`); every other kernel runs its AVX2 version.
    Avx512,
    /// AArch64 Advanced SIMD (NEON), as on the Raspberry Pi 4 and Odroid boards of the paper's
    /// prototype.
    Neon,
}

impl CpuLevel {
    /// The best level this CPU supports, lowered by `SFLM_CPU` (detected once, then cached).
    pub fn detect() -> Self {
        static LEVEL: OnceLock<CpuLevel> = OnceLock::new();
        *LEVEL.get_or_init(|| {
            let best = Self::best_supported();
            match std::env::var("SFLM_CPU").as_deref() {
                Ok("scalar") => CpuLevel::Scalar,
                Ok("avx2") if best == CpuLevel::Avx512 => CpuLevel::Avx2,
                _ => best,
            }
        })
    }

    /// The best level this CPU supports, ignoring `SFLM_CPU`.
    pub fn best_supported() -> Self {
        #[cfg(target_arch = "aarch64")]
        {
            if std::arch::is_aarch64_feature_detected!("neon") {
                return CpuLevel::Neon;
            }
        }
        #[cfg(target_arch = "x86_64")]
        {
            if CpuLevel::Avx512.is_supported() {
                return CpuLevel::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return CpuLevel::Avx2;
            }
        }
        CpuLevel::Scalar
    }

    /// True when this CPU can run the level's kernels.
    pub fn is_supported(self) -> bool {
        match self {
            CpuLevel::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            CpuLevel::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            CpuLevel::Avx512 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512vl")
            }
            #[cfg(target_arch = "aarch64")]
            CpuLevel::Neon => std::arch::is_aarch64_feature_detected!("neon"),
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// This level if the CPU supports it, else the scalar specification.
    pub fn clamp_to_supported(self) -> Self {
        if self.is_supported() { self } else { CpuLevel::Scalar }
    }

    /// Every level this CPU supports, lowest first (for equivalence tests and benchmarks).
    pub fn all_supported() -> Vec<CpuLevel> {
        [CpuLevel::Scalar, CpuLevel::Avx2, CpuLevel::Avx512, CpuLevel::Neon]
            .into_iter()
            .filter(|l| l.is_supported())
            .collect()
    }

    /// True for the levels that run the AVX2 code (AVX-512 machines run it too).
    #[cfg(target_arch = "x86_64")]
    pub(crate) fn has_avx2(self) -> bool {
        matches!(self, CpuLevel::Avx2 | CpuLevel::Avx512)
    }

    /// True for any SIMD level (the 16-bit projection kernel has a SIMD version for each).
    pub(crate) fn has_simd(self) -> bool {
        self != CpuLevel::Scalar
    }

    /// Name for logs and benchmarks.
    pub fn as_str(self) -> &'static str {
        match self {
            CpuLevel::Scalar => "scalar",
            CpuLevel::Avx2 => "avx2",
            CpuLevel::Avx512 => "avx512",
            CpuLevel::Neon => "neon",
        }
    }
}
