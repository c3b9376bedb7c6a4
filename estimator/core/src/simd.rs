//! Which vector instructions the hand-written kernels run on (the scan, the
//! convolution, the plain-loop network, and the simulator's image
//! formation): each is compiled for every [`Simd`] level and the level is
//! chosen at run time,
//! so that one binary runs on any x86-64 and uses AVX-512 where the CPU has
//! it. The levels give the same bits: the kernels spell out every fused
//! multiply-add (`mul_add`, a library call at the baseline level) and every
//! order of summation, and the compiler may not reorder floating-point
//! sums, so only the speed depends on the level.

/// An instruction set the kernels are compiled for, narrowest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Simd {
    /// The x86-64 baseline (SSE2, 4 lanes), or any other architecture.
    Baseline,
    /// AVX2 with FMA (8 lanes).
    Avx2,
    /// AVX-512 F and VL (16 lanes), with AVX2 and FMA.
    Avx512,
}

impl Simd {
    /// The widest level this CPU runs (its detection is cached by `std`).
    pub fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx512f") && has!("avx512vl") && has!("avx2") && has!("fma") {
                return Self::Avx512;
            }
            if has!("avx2") && has!("fma") {
                return Self::Avx2;
            }
        }
        Self::Baseline
    }

    /// Every level this CPU runs, narrowest first.
    pub fn available() -> Vec<Self> {
        let best = Self::best();
        [Self::Baseline, Self::Avx2, Self::Avx512]
            .into_iter()
            .filter(|level| *level <= best)
            .collect()
    }
}

/// Runs `$body` compiled for `$simd`, or for the widest level below it that
/// the CPU runs. `$body` must be `#[inline(always)]`, with everything hot it
/// calls, so that it is compiled inside each level's function. Exported
/// (as [`with_simd`]) for the simulator's image formation.
#[doc(hidden)]
#[macro_export]
macro_rules! __with_simd {
    ($simd:expr, $body:ident, ($($arg:ident: $ty:ty),*) -> $ret:ty) => {{
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
        unsafe fn avx512($($arg: $ty),*) -> $ret {
            $body($($arg),*)
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2($($arg: $ty),*) -> $ret {
            $body($($arg),*)
        }
        #[cfg(target_arch = "x86_64")]
        let level = $crate::simd::Simd::min($simd, $crate::simd::Simd::best());
        #[cfg(target_arch = "x86_64")]
        if level == $crate::simd::Simd::Avx512 {
            // SAFETY: the CPU has AVX-512 F and VL, AVX2 and FMA: `level`
            // is at most `Simd::best()`, which checked them.
            return unsafe { avx512($($arg),*) };
        }
        #[cfg(target_arch = "x86_64")]
        if level == $crate::simd::Simd::Avx2 {
            // SAFETY: the CPU has AVX2 and FMA, as above.
            return unsafe { avx2($($arg),*) };
        }
        $body($($arg),*)
    }};
}
#[doc(inline)]
pub use crate::__with_simd as with_simd;
