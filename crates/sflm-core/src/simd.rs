//! Run-time choice of the kernels' instruction set (the kernels themselves, and the one place
//! that dispatches on the level, are in `kernels/`).
//!
//! The scalar kernels are the specification; the SIMD ones must give bit-identical
//! shift maps (see the equivalence tests). The best level this CPU supports is detected
//! once; the environment variable `SFLM_CPU` lowers it (`scalar`, or `avx2` on an AVX-512
//! machine), as rav1e's `RAV1E_CPU_TARGET`: a level above the detected one is capped at the
//! detected one, so a level the CPU lacks is never used. A value that names no level is an
//! error for [`CpuLevel::from_env`], which binaries call at start; the cached
//! [`CpuLevel::detect`] never fails and uses the detected level then.

use std::sync::OnceLock;

use crate::error::ParseError;

/// The environment variable that lowers the detected level.
const ENV: &str = "SFLM_CPU";

/// What `SFLM_CPU` accepts, for the error message.
const VALID: &str = "expected one of scalar, avx2, avx512 (x86-64), neon (aarch64)";

/// Instruction set used by the matching kernels.
///
/// Ordered from the specification up, as on the CPU: `Scalar < Avx2 < Avx512` on x86-64,
/// `Scalar < Neon` on aarch64. Levels of different architectures are never compared by the
/// crate (a CPU supports only its own), and a requested level of another architecture is
/// not "below" the detected one: [`CpuLevel::resolve`] gives the detected level for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum CpuLevel {
    /// Portable Rust, the specification.
    Scalar,
    /// x86-64 AVX2.
    Avx2,
    /// x86-64 AVX-512 (F, BW and VL) on top of AVX2: the projection matcher has its own
    /// kernel (`kernels/x86/avx512.rs`); every other kernel runs its AVX2 version.
    Avx512,
    /// AArch64 Advanced SIMD (NEON), as on the Raspberry Pi 4 and Odroid boards of the paper's
    /// prototype.
    Neon,
}

impl CpuLevel {
    /// The best level this CPU supports, lowered by `SFLM_CPU` (detected once, then cached).
    ///
    /// Never fails: when `SFLM_CPU` names no level it is ignored and the detected level used
    /// (binaries call [`CpuLevel::from_env`] first and refuse to run on such a value).
    pub fn detect() -> Self {
        static LEVEL: OnceLock<CpuLevel> = OnceLock::new();
        *LEVEL.get_or_init(|| Self::from_env().unwrap_or_else(|_| Self::best_supported()))
    }

    /// The level this process uses: the best this CPU supports, lowered by `SFLM_CPU` (see
    /// [`CpuLevel::resolve`]), or an error naming `SFLM_CPU`, its value and the valid values
    /// when the value names no level. Binaries call it at start and refuse to run on an error,
    /// so that a mistyped `SFLM_CPU=sclar` does not silently test the SIMD kernels; the
    /// kernels themselves use [`CpuLevel::detect`], which gives the same level when this
    /// succeeds.
    ///
    /// ```
    /// use sflm_core::CpuLevel;
    /// match CpuLevel::from_env() {
    ///     Ok(level) => assert!(level.is_supported() && level == CpuLevel::detect()),
    ///     // A binary prints this and exits: "invalid SFLM_CPU "sclar" (expected one of …)".
    ///     Err(e) => assert!(e.to_string().contains("SFLM_CPU")),
    /// }
    /// ```
    pub fn from_env() -> Result<Self, ParseError> {
        match std::env::var_os(ENV) {
            None => Ok(Self::best_supported()),
            Some(value) => match value.to_str() {
                Some(value) => Self::resolve(Some(value), Self::best_supported()),
                None => Err(ParseError {
                    what: ENV,
                    input: value.to_string_lossy().into_owned(),
                    expected: VALID.to_string(),
                }),
            },
        }
    }

    /// The level used when `SFLM_CPU` is `requested` (`None`: not set) on a CPU whose best
    /// level is `detected`: the requested level, capped at the detected one. A level of
    /// another architecture than the detected one's is one the CPU lacks, and gives the
    /// detected level too; an empty value counts as not set. A value that names no level is an
    /// error naming `SFLM_CPU`, the value and the valid ones.
    ///
    /// ```
    /// use sflm_core::CpuLevel;
    /// assert_eq!(CpuLevel::resolve(Some("avx2"), CpuLevel::Avx512)?, CpuLevel::Avx2);
    /// assert_eq!(CpuLevel::resolve(Some("avx512"), CpuLevel::Avx2)?, CpuLevel::Avx2);
    /// assert_eq!(CpuLevel::resolve(None, CpuLevel::Neon)?, CpuLevel::Neon);
    /// assert!(CpuLevel::resolve(Some("avx3"), CpuLevel::Avx2).is_err());
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn resolve(requested: Option<&str>, detected: CpuLevel) -> Result<Self, ParseError> {
        let requested = match requested {
            None | Some("") => return Ok(detected),
            Some(value) => value.parse::<CpuLevel>().map_err(|e| ParseError { what: ENV, ..e })?,
        };
        let same_family = requested == CpuLevel::Scalar || requested.is_x86() == detected.is_x86();
        Ok(if same_family { requested.min(detected) } else { detected })
    }

    /// True for the x86-64 levels (a family of its own for [`CpuLevel::resolve`]'s cap).
    fn is_x86(self) -> bool {
        matches!(self, CpuLevel::Avx2 | CpuLevel::Avx512)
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

    /// Name for logs and benchmarks, as `SFLM_CPU` spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            CpuLevel::Scalar => "scalar",
            CpuLevel::Avx2 => "avx2",
            CpuLevel::Avx512 => "avx512",
            CpuLevel::Neon => "neon",
        }
    }
}

impl std::str::FromStr for CpuLevel {
    type Err = ParseError;

    /// A level by its name (`scalar`, `avx2`, `avx512`, `neon`: [`CpuLevel::as_str`]), whether
    /// or not this CPU supports it.
    fn from_str(s: &str) -> Result<Self, ParseError> {
        [CpuLevel::Scalar, CpuLevel::Avx2, CpuLevel::Avx512, CpuLevel::Neon]
            .into_iter()
            .find(|l| l.as_str() == s)
            .ok_or_else(|| ParseError {
                what: "CPU level",
                input: s.to_string(),
                expected: VALID.to_string(),
            })
    }
}

impl std::fmt::Display for CpuLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use CpuLevel::*;

    #[test]
    fn levels_are_ordered_from_the_specification_up() {
        assert!(Scalar < Avx2 && Avx2 < Avx512);
        assert!(Scalar < Neon);
        let mut all = CpuLevel::all_supported();
        all.sort();
        assert_eq!(all, CpuLevel::all_supported(), "all_supported lists the lowest first");
    }

    #[test]
    fn names_round_trip() {
        for level in [Scalar, Avx2, Avx512, Neon] {
            assert_eq!(level.as_str().parse::<CpuLevel>(), Ok(level));
            assert_eq!(level.to_string(), level.as_str());
        }
    }

    #[test]
    fn no_value_or_an_empty_one_keeps_the_detected_level() {
        for detected in [Scalar, Avx2, Avx512, Neon] {
            assert_eq!(CpuLevel::resolve(None, detected), Ok(detected));
            assert_eq!(CpuLevel::resolve(Some(""), detected), Ok(detected));
        }
    }

    #[test]
    fn a_requested_level_is_capped_at_the_detected_one() {
        let cases = [
            // (SFLM_CPU, detected, used)
            ("scalar", Avx512, Scalar),
            ("scalar", Avx2, Scalar),
            ("scalar", Neon, Scalar),
            ("scalar", Scalar, Scalar),
            ("avx2", Avx512, Avx2),
            ("avx2", Avx2, Avx2),
            ("avx2", Scalar, Scalar),
            ("avx512", Avx512, Avx512),
            ("avx512", Avx2, Avx2),
            ("avx512", Scalar, Scalar),
            ("neon", Neon, Neon),
            ("neon", Scalar, Scalar),
            // Another architecture's level: one the CPU lacks, so the detected one (as before
            // `SFLM_CPU` was checked).
            ("neon", Avx512, Avx512),
            ("neon", Avx2, Avx2),
            ("avx2", Neon, Neon),
            ("avx512", Neon, Neon),
        ];
        for (value, detected, want) in cases {
            assert_eq!(
                CpuLevel::resolve(Some(value), detected),
                Ok(want),
                "SFLM_CPU={value} on {detected}"
            );
        }
    }

    #[test]
    fn an_unknown_value_is_an_error_naming_the_variable_and_the_valid_values() {
        for value in ["sclar", "AVX2", "avx-512", " scalar", "sse4"] {
            for detected in [Scalar, Avx2, Avx512, Neon] {
                let e = CpuLevel::resolve(Some(value), detected).unwrap_err();
                assert_eq!((e.what, e.input.as_str()), ("SFLM_CPU", value));
                let text = e.to_string();
                assert!(
                    text.contains("SFLM_CPU") && text.contains(&format!("{value:?}")),
                    "{text}"
                );
                for valid in ["scalar", "avx2", "avx512", "neon"] {
                    assert!(text.contains(valid), "{text}");
                }
            }
        }
    }

    #[test]
    fn the_cached_level_is_supported_and_agrees_with_from_env() {
        let level = CpuLevel::detect();
        assert!(level.is_supported() && level <= CpuLevel::best_supported());
        if let Ok(from_env) = CpuLevel::from_env() {
            assert_eq!(from_env, level);
        }
    }
}
