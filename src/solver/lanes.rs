//! Two lanes computed in lockstep. The check factorisation and the solve factorisation
//! (and their two triangular solves) visit the same indices in the same order, so each
//! step is one two-wide operation: SSE2 (part of every x86-64) does both for the price of
//! one. LLVM does not find this pairing by itself, hence the explicit type. Elsewhere the
//! same type is two scalars; the cargo feature `portable-lanes` selects that version on
//! x86-64 too, so CI tests it (a feature, not a `--cfg`: it shares every dependency's
//! build with the other test runs).
//!
//! Every `unsafe` block of the solver is in this file.

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "sse2",
    not(feature = "portable-lanes")
))]
mod imp {
    use std::arch::x86_64::*;

    #[derive(Clone, Copy, Debug)]
    pub struct F2(__m128d);

    impl F2 {
        #[inline(always)]
        pub fn new(lane0: f64, lane1: f64) -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_set_pd(lane1, lane0)) }
        }
        #[inline(always)]
        pub fn zero() -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_setzero_pd()) }
        }
        #[inline(always)]
        pub fn splat(x: f64) -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_set1_pd(x)) }
        }
        #[inline(always)]
        pub fn mul(self, b: Self) -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_mul_pd(self.0, b.0)) }
        }
        #[inline(always)]
        pub fn sub(self, b: Self) -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_sub_pd(self.0, b.0)) }
        }
        #[inline(always)]
        pub fn add(self, b: Self) -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_add_pd(self.0, b.0)) }
        }
        /// `[a0 + a1, b0 + b1]`.
        #[inline(always)]
        pub fn lane_sums(a: Self, b: Self) -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_add_pd(_mm_unpacklo_pd(a.0, b.0), _mm_unpackhi_pd(a.0, b.0))) }
        }
        #[inline(always)]
        pub fn recip(self) -> Self {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { Self(_mm_div_pd(_mm_set1_pd(1.0), self.0)) }
        }
        #[inline(always)]
        pub fn lane0(self) -> f64 {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { _mm_cvtsd_f64(self.0) }
        }
        #[inline(always)]
        pub fn lane1(self) -> f64 {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { _mm_cvtsd_f64(_mm_unpackhi_pd(self.0, self.0)) }
        }
        /// Bit m set when lane m is > 0 (clear for NaN).
        #[inline(always)]
        pub fn positive_mask(self) -> u32 {
            // SAFETY: SSE2 is enabled for this build (the cfg above).
            unsafe { _mm_movemask_pd(_mm_cmpgt_pd(self.0, _mm_setzero_pd())) as u32 }
        }
    }
}

#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "sse2",
    not(feature = "portable-lanes")
)))]
mod imp {
    #[derive(Clone, Copy, Debug)]
    pub struct F2([f64; 2]);

    impl F2 {
        #[inline(always)]
        pub fn new(lane0: f64, lane1: f64) -> Self {
            Self([lane0, lane1])
        }
        #[inline(always)]
        pub fn zero() -> Self {
            Self([0.0; 2])
        }
        #[inline(always)]
        pub fn splat(x: f64) -> Self {
            Self([x; 2])
        }
        #[inline(always)]
        pub fn mul(self, b: Self) -> Self {
            Self([self.0[0] * b.0[0], self.0[1] * b.0[1]])
        }
        #[inline(always)]
        pub fn sub(self, b: Self) -> Self {
            Self([self.0[0] - b.0[0], self.0[1] - b.0[1]])
        }
        #[inline(always)]
        pub fn add(self, b: Self) -> Self {
            Self([self.0[0] + b.0[0], self.0[1] + b.0[1]])
        }
        /// `[a0 + a1, b0 + b1]`.
        #[inline(always)]
        pub fn lane_sums(a: Self, b: Self) -> Self {
            Self([a.0[0] + a.0[1], b.0[0] + b.0[1]])
        }
        #[inline(always)]
        pub fn recip(self) -> Self {
            Self([1.0 / self.0[0], 1.0 / self.0[1]])
        }
        #[inline(always)]
        pub fn lane0(self) -> f64 {
            self.0[0]
        }
        #[inline(always)]
        pub fn lane1(self) -> f64 {
            self.0[1]
        }
        /// Bit m set when lane m is > 0 (clear for NaN).
        #[inline(always)]
        pub fn positive_mask(self) -> u32 {
            (self.0[0] > 0.0) as u32 | ((self.0[1] > 0.0) as u32) << 1
        }
    }
}

pub use imp::F2;
