//! Two lanes computed in lockstep. The check factorisation and the solve factorisation
//! (and their two triangular solves) visit the same indices in the same order, so each
//! step is one two-wide operation: SSE2 (part of every x86-64) does both for the price of
//! one. LLVM does not find this pairing by itself, hence the explicit type. Elsewhere the
//! same type is two scalars (`portable`), which the cargo feature `portable-lanes` selects
//! on x86-64 too.
//!
//! Both versions are compiled on x86-64, and the test below checks that every operation
//! gives the same bits in both, lane by lane: IEEE 754 rounds `+ - * /` exactly, SSE2's
//! packed instructions and the scalar ones alike, and Rust neither reassociates nor fuses
//! them. The solver is a fixed sequence of these operations, so the portable build
//! computes what the SSE2 build computes, bit for bit, and the solver's own tests (run on
//! the SSE2 build) cover both.
//!
//! Every `unsafe` block of the solver is in this file.

#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[cfg_attr(feature = "portable-lanes", allow(dead_code))]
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

/// The same operations on two scalars.
#[cfg_attr(
    all(
        target_arch = "x86_64",
        target_feature = "sse2",
        not(feature = "portable-lanes")
    ),
    allow(dead_code)
)]
mod portable {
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

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "sse2",
    not(feature = "portable-lanes")
))]
pub use imp::F2;
#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "sse2",
    not(feature = "portable-lanes")
)))]
pub use portable::F2;

#[cfg(all(test, target_arch = "x86_64", target_feature = "sse2"))]
mod tests {
    use super::{imp::F2 as S, portable::F2 as P};

    /// Equal bits, or both NaN (a NaN's payload is not part of any result the solver uses).
    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    fn lanes_agree(s: S, p: P, what: &str, x: [f64; 4]) {
        assert!(
            same(s.lane0(), p.lane0()) && same(s.lane1(), p.lane1()),
            "{what} of {x:?}: sse2 [{}, {}], portable [{}, {}]",
            s.lane0(),
            s.lane1(),
            p.lane0(),
            p.lane1()
        );
    }

    #[test]
    fn every_operation_gives_the_same_bits_in_the_portable_and_the_sse2_version() {
        // Values the solver meets (magnitudes from 1e-300 to 1e300, both signs) and the
        // edge cases of IEEE 754: signed zeros, subnormals, infinities, NaN.
        let special = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::MIN_POSITIVE,
            f64::MIN_POSITIVE / 4.0,
            -5e-324,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            1.0 + f64::EPSILON,
            1e-8,
        ];
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            // xorshift64*: a log-uniform magnitude and a random sign.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            let r = state.wrapping_mul(0x2545_f491_4f6c_dd1d);
            let mantissa = (r >> 11) as f64 / (1u64 << 53) as f64;
            let exponent = ((r & 0x3ff) as f64 / 1023.0 - 0.5) * 600.0;
            let sign = if r & 0x400 == 0 { 1.0 } else { -1.0 };
            sign * (1.0 + mantissa) * 10f64.powf(exponent)
        };
        let mut inputs: Vec<[f64; 4]> = Vec::new();
        for &a in &special {
            for &b in &special {
                inputs.push([a, b, b, a]);
                inputs.push([a, 1.5, b, -0.25]);
            }
        }
        for _ in 0..200_000 {
            inputs.push([next(), next(), next(), next()]);
        }
        for x in inputs {
            let (s, t) = (S::new(x[0], x[1]), S::new(x[2], x[3]));
            let (p, q) = (P::new(x[0], x[1]), P::new(x[2], x[3]));
            lanes_agree(s, p, "new", x);
            lanes_agree(s.mul(t), p.mul(q), "mul", x);
            lanes_agree(s.add(t), p.add(q), "add", x);
            lanes_agree(s.sub(t), p.sub(q), "sub", x);
            lanes_agree(s.recip(), p.recip(), "recip", x);
            lanes_agree(S::lane_sums(s, t), P::lane_sums(p, q), "lane_sums", x);
            lanes_agree(S::splat(x[0]), P::splat(x[0]), "splat", x);
            assert_eq!(s.positive_mask(), p.positive_mask(), "positive_mask of {x:?}");
        }
        lanes_agree(S::zero(), P::zero(), "zero", [0.0; 4]);
    }
}
