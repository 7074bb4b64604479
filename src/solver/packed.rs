//! The fast solve's arithmetic on a symmetric 6x6 matrix: packed storage (the lower
//! triangle, 21 numbers), the Gram matrices `J^T J` and `J J^T` of a Jacobian, and two
//! LDL^T factorisations of shifted copies at once on the two lanes of [`F2`] (the check
//! factor and the damped one share every operation).
//!
//! Invariant: no allocation, no clock, no I/O; fixed-size arrays only.

// `unroll6!` turns loop bounds into constants, so some comparisons (`i > j` with `i = 0`)
// are constant by design: that is how the triangular index patterns are selected.
#![allow(clippy::absurd_extreme_comparisons)]

use super::lanes::F2;
use crate::kinematics::{Jacobian, JointVec, MAX_DOF, Twist};

pub(super) type V6 = [f64; 6];
/// A symmetric 6x6 matrix as its packed lower triangle, row by row: `(i, k)`, `k <= i`,
/// at `i (i + 1) / 2 + k`. 168 bytes instead of 288: every copy counts at this size.
pub(super) type Sym6 = [f64; 21];

/// Index of `(i, k)` in a [`Sym6`], either triangle.
#[inline(always)]
pub(super) const fn at(i: usize, k: usize) -> usize {
    if k <= i {
        i * (i + 1) / 2 + k
    } else {
        k * (k + 1) / 2 + i
    }
}

/// Straight-line code over `0..6`: the body is expanded six times with `$i` a constant, so
/// triangular loops become fixed index sequences and the untaken branches vanish. (LLVM
/// does not fully unroll the nested triangular loops by itself, and their loop control
/// cost more than the arithmetic.)
macro_rules! unroll6 {
    ($i:ident => $body:block) => {
        unroll6!(@ $i, $body, 0 1 2 3 4 5)
    };
    (@ $i:ident, $body:block, $($n:literal)*) => {{
        $({
            #[allow(non_upper_case_globals)]
            const $i: usize = $n;
            $body
        })*
    }};
}

/// Two LDL^T factorisations of shifted copies of one symmetric 6x6 matrix, in place in
/// packed storage, lane m holding factor m: the strictly lower part holds the unit lower
/// factor L, the diagonal the reciprocal pivots 1/d (the solves multiply instead of
/// dividing).
#[derive(Clone, Copy, Debug)]
pub(super) struct LdlPair {
    a: [F2; 21],
}

impl LdlPair {
    /// Factors `g - shift[m] I` for m = 0, 1. Returns the factors and, per lane, whether
    /// every pivot was positive (the shifted matrix is positive definite, up to rounding).
    /// Right-looking form: after each pivot the trailing updates are independent.
    #[inline(always)]
    pub(super) fn factor(g: &Sym6, shift: [f64; 2]) -> (LdlPair, [bool; 2]) {
        let mut a: [F2; 21] = std::array::from_fn(|i| F2::new(g[i], g[i]));
        let shift = F2::new(shift[0], shift[1]);
        unroll6!(j => {
            a[at(j, j)] = a[at(j, j)].sub(shift);
        });
        let mut positive = 0b11;
        unroll6!(j => {
            let dj = a[at(j, j)];
            // Also rejects NaN. Going on after a bad pivot is harmless (the result is
            // discarded) and keeps the code free of early exits.
            positive &= dj.positive_mask();
            let inv = dj.recip();
            a[at(j, j)] = inv;
            // Column j below the pivot, unscaled, before it is overwritten by L.
            let col: [F2; 6] = std::array::from_fn(|i| if i > j { a[at(i, j)] } else { F2::zero() });
            unroll6!(i => {
                if i > j {
                    let lij = col[i].mul(inv);
                    a[at(i, j)] = lij;
                    unroll6!(k => {
                        if k > j && k <= i {
                            a[at(i, k)] = a[at(i, k)].sub(lij.mul(col[k]));
                        }
                    });
                }
            });
        });
        (LdlPair { a }, [positive & 1 != 0, positive & 2 != 0])
    }

    /// Solves `L D L^T x = b[m]` with factor m, for both lanes.
    #[inline(always)]
    pub(super) fn solve(&self, b: [&V6; 2]) -> [V6; 2] {
        let a = &self.a;
        let mut y: [F2; 6] = std::array::from_fn(|i| F2::new(b[0][i], b[1][i]));
        unroll6!(i => {
            unroll6!(k => {
                if k < i {
                    y[i] = y[i].sub(a[at(i, k)].mul(y[k]));
                }
            });
        });
        unroll6!(i => {
            y[i] = y[i].mul(a[at(i, i)]);
        });
        unroll6!(r => {
            const I: usize = 5 - r;
            unroll6!(k => {
                if k > I {
                    y[I] = y[I].sub(a[at(k, I)].mul(y[k]));
                }
            });
        });
        [
            std::array::from_fn(|i| y[i].lane0()),
            std::array::from_fn(|i| y[i].lane1()),
        ]
    }
}

/// `G = J^T J` (packed) and `J^T v`, for the first six columns.
#[inline(always)]
pub(super) fn gram(j: &Jacobian, v: &Twist) -> (Sym6, V6) {
    let d = j.as_slice();
    // nalgebra is column-major, so columns are contiguous and G_ab = col_a . col_b: three
    // two-wide products over the row pairs (0,1), (2,3), (4,5), then the two lanes summed,
    // two entries at a time (consecutive entries are consecutive in packed storage).
    let pairs = |x: &[f64]| [F2::new(x[0], x[1]), F2::new(x[2], x[3]), F2::new(x[4], x[5])];
    let cols: [[F2; 3]; 6] = std::array::from_fn(|c| pairs(&d[6 * c..6 * c + 6]));
    let vv = pairs(v.as_slice());
    let pdot = |x: &[F2; 3], y: &[F2; 3]| x[0].mul(y[0]).add(x[1].mul(y[1])).add(x[2].mul(y[2]));
    let g = packed_gram(&cols, pdot);
    let mut jtv = [0.0; 6];
    for p in 0..3 {
        let s = F2::lane_sums(pdot(&cols[2 * p], &vv), pdot(&cols[2 * p + 1], &vv));
        jtv[2 * p] = s.lane0();
        jtv[2 * p + 1] = s.lane1();
    }
    (g, jtv)
}

/// `G = J J^T` (packed). Columns past `dof` are zero, so the sum runs over all
/// `MAX_DOF` of them: each row of J as four two-wide column pairs.
#[inline(always)]
pub(super) fn gram_rows(j: &Jacobian) -> Sym6 {
    let d = j.as_slice();
    // Row r, columns (2p, 2p + 1): entries at 6 (2p) + r and 6 (2p + 1) + r.
    let rows: [[F2; MAX_DOF / 2]; 6] =
        std::array::from_fn(|r| std::array::from_fn(|p| F2::new(d[12 * p + r], d[12 * p + 6 + r])));
    let rdot = |x: &[F2; MAX_DOF / 2], y: &[F2; MAX_DOF / 2]| {
        x[0].mul(y[0])
            .add(x[1].mul(y[1]))
            .add(x[2].mul(y[2]).add(x[3].mul(y[3])))
    };
    packed_gram(&rows, rdot)
}

/// The packed Gram matrix of six vectors held as two-wide pieces: `G_ab = v_a . v_b`, with
/// `pdot` the lane-wise partial product, then the two lanes summed, two entries at a time
/// (consecutive entries are consecutive in packed storage).
#[inline(always)]
fn packed_gram<const K: usize>(v: &[[F2; K]; 6], pdot: impl Fn(&[F2; K], &[F2; K]) -> F2) -> Sym6 {
    let mut partial = [F2::zero(); 21];
    unroll6!(a => {
        unroll6!(b => {
            if b <= a {
                partial[at(a, b)] = pdot(&v[a], &v[b]);
            }
        });
    });
    let mut g = [0.0; 21];
    for p in 0..10 {
        let s = F2::lane_sums(partial[2 * p], partial[2 * p + 1]);
        g[2 * p] = s.lane0();
        g[2 * p + 1] = s.lane1();
    }
    g[20] = F2::lane_sums(partial[20], partial[20]).lane0();
    g
}

// `gram_rows` reads the columns in pairs.
const _: () = assert!(MAX_DOF.is_multiple_of(2));

/// `J^T x` over all `MAX_DOF` columns (those past `dof` are zero): each column's dot
/// product with `x` as three two-wide products over the row pairs, two columns per lane
/// sum (the same pattern as `gram`).
#[inline(always)]
pub(super) fn jt_times(j: &Jacobian, x: &V6) -> JointVec {
    let d = j.as_slice();
    let xx = [F2::new(x[0], x[1]), F2::new(x[2], x[3]), F2::new(x[4], x[5])];
    let col = |c: usize| {
        F2::new(d[6 * c], d[6 * c + 1])
            .mul(xx[0])
            .add(F2::new(d[6 * c + 2], d[6 * c + 3]).mul(xx[1]))
            .add(F2::new(d[6 * c + 4], d[6 * c + 5]).mul(xx[2]))
    };
    let mut out = JointVec::zeros();
    for p in 0..MAX_DOF / 2 {
        let s = F2::lane_sums(col(2 * p), col(2 * p + 1));
        out[2 * p] = s.lane0();
        out[2 * p + 1] = s.lane1();
    }
    out
}

#[inline(always)]
pub(super) fn dot(a: &V6, b: &V6) -> f64 {
    (a[0] * b[0] + a[1] * b[1]) + (a[2] * b[2] + a[3] * b[3]) + (a[4] * b[4] + a[5] * b[5])
}

#[inline(always)]
pub(super) fn normalized(y: &V6) -> V6 {
    let inv = 1.0 / dot(y, y).sqrt();
    std::array::from_fn(|i| y[i] * inv)
}

/// `|J x|^2 = x^T G x` for the first six columns, from J (cheaper than from G, and without
/// the Gram matrix's rounding): `J x` as a sum of columns, two rows per lane pair.
#[inline(always)]
pub(super) fn jx_norm_sq(j: &Jacobian, x: &V6) -> f64 {
    let d = j.as_slice();
    let mut jx = [F2::zero(); 3];
    unroll6!(c => {
        let xc = F2::splat(x[c]);
        jx[0] = jx[0].add(F2::new(d[6 * c], d[6 * c + 1]).mul(xc));
        jx[1] = jx[1].add(F2::new(d[6 * c + 2], d[6 * c + 3]).mul(xc));
        jx[2] = jx[2].add(F2::new(d[6 * c + 4], d[6 * c + 5]).mul(xc));
    });
    let sq = jx[0].mul(jx[0]).add(jx[1].mul(jx[1])).add(jx[2].mul(jx[2]));
    F2::lane_sums(sq, sq).lane0()
}

#[inline(always)]
pub(super) fn trace(g: &Sym6) -> f64 {
    (g[at(0, 0)] + g[at(1, 1)]) + (g[at(2, 2)] + g[at(3, 3)]) + (g[at(4, 4)] + g[at(5, 5)])
}

/// `|J^T x|^2`.
#[inline(always)]
pub(super) fn jtx_norm_sq(j: &Jacobian, x: &V6) -> f64 {
    jt_times(j, x).norm_squared()
}
