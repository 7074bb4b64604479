//! The fast damped solve: the same outputs as `solver::solve_svd` (uniform variant, any
//! chain of 1 to `MAX_DOF` joints, any task mask) without a full SVD.
//!
//! `G` is a 6x6 Gram matrix with `sigma_min^2 = lambda_min(G)`: `J^T J` when the chain has
//! no more joints than tracked task rows (`n <= m`: the six-joint arms, shorter chains
//! padded), `J J^T` when it has more (`n > m`: redundant arms, or a masked task). Unused
//! coordinates (joints past `n` for `J^T J`, masked rows for `J J^T`) have zero rows and
//! columns in `G`; their diagonal is padded with `trace(G) + 1`, above every true
//! eigenvalue, so the smallest eigenvalue of the padded matrix is the chain's own and the
//! padded coordinates of every solve are zero. With `J J^T` the damped solve is
//! `(G + lambda^2 I) y = V`, `qdot = J^T y`: the minimum-norm damped least squares, the
//! same as the SVD's. Everything below rests on one
//! certificate: for a trial value `mu` that is a Rayleigh quotient of `G` (so
//! `mu >= lambda_min`), factor `G - (mu - w) I` as LDL^T; if every pivot is positive, by
//! Sylvester's law of inertia every eigenvalue exceeds `mu - w`, so
//! `lambda_min in (mu - w, mu]` and `sigma_min = sqrt(mu)` is proven to within that
//! interval. The width is `w = max(DELTA mu, ROUNDING_MARGIN eps trace(G))`: 1e-10
//! relative, but never narrower than what the rounding in `G` and in the factorisation
//! allows (that floor, ~3e-14 for the IRB 1400, wins below sigma_min ~ 0.02).
//!
//! Three tiers, cheapest first:
//!
//! 1. **Predicted.** The unit eigenvector of `lambda_min` is extrapolated from the last two
//!    ticks (`2 x_k - x_{k-1}`: consecutive configurations are close and smooth, so the
//!    prediction is off by O(dq^2)), `mu = |J x|^2 / |x|^2` (`= x^T G x / x^T x`), and the
//!    certificate is tried. The damped normal matrix `G + lambda^2 I` is factored in the
//!    same pass, as the second lane of the same two-wide (SSE2) operations. One
//!    inverse-iteration step with the check factor (shifted within `w` of the eigenvalue)
//!    refreshes the eigenvector for the next tick; it shares its lanes with the damped
//!    solve.
//! 2. **Iterated.** When the prediction fails the check (the first tick, a jump, noisy
//!    input, two singular values crossing): inverse iteration from the last eigenvector,
//!    shifted just below its Rayleigh quotient (`mu (1 - SHIFT)`) when that shift is still
//!    below `lambda_min` (its factorisation is positive definite), otherwise shifted to
//!    `-floor` (always valid; converges fast exactly near a singularity, where
//!    `lambda_min / lambda_2` is small); then the certificate at the final vector.
//! 3. **SVD.** When tier 2's certificate fails too (after a large jump, or when two singular
//!    values are too close for four iteration steps): the reference SVD, which also
//!    re-seeds the warm start.
//!
//! Trust criterion, in one line: the result of tiers 1 and 2 is used only when
//! `G - (mu - max(1e-10 mu, 16 eps trace G)) I` factors with positive pivots; otherwise the
//! SVD decides. This proves `sigma_min` to 5e-11 relative where `1e-10 mu` is the wider
//! term, and to `min(w / sigma, sqrt(w))` absolute below (6e-12 at sigma = 5e-3; at most
//! 1.7e-7 at the singular set itself, where the reference's own value is meaningful only
//! to ~eps sigma_max). The damping depends on `sigma_min^2`, which is certified to `w`:
//! `lambda^2` agrees to `(lambda_max / eps)^2 w`, 3e-14 with the defaults.
//!
//! The solve is `(G + lambda^2 I) qdot = J^T V`. Its condition number is at most
//! `(sigma_max^2 + lambda^2) / max(sigma_min^2, lambda^2) <= 4.4 / 0.0025` for the IRB 1400
//! with the default eps and lambda_max, so the normal equations lose at most ~1e-13
//! relative: inside the 1e-9 agreement the tests require. The `lambda^2` difference above
//! moves `qdot` by at most `DELTA (lambda_max / eps)^2` relative (1e-10 with the defaults).
//!
//! The selective variant has no cheap form (it damps each singular direction separately)
//! and always uses the SVD.
//!
//! Cost: the SVD answers only cold starts and jumps, so the step costs about the same
//! through the damped region and across the singular set as away from it; the figures,
//! against the reference solver, are in docs/benchmarks.md (`benches/step.rs`).
//!
//! Invariant: no allocation, no clock, no I/O; fixed-size arrays only.

use super::packed::{
    LdlPair, Sym6, V6, at, dot, gram, gram_rows, jt_times, jtx_norm_sq, jx_norm_sq, normalized, trace,
};
use crate::kinematics::{Jacobian, JointVec, MAX_DOF, Twist};
use crate::solver::{Damping, DampingVariant, SolveError, solve_svd_task};

/// Relative width of the certified interval for `lambda_min(G) = sigma_min^2`: it gives
/// `sigma_min` to 5e-11 relative (the tests ask for 1e-9; the margin keeps `qdot` inside
/// 1e-9 too, see the module doc). Narrower costs tier 1 more fallbacks to tier 2.
const DELTA: f64 = 1e-10;
/// Tier 2: relative shift below the warm Rayleigh quotient; each inverse-iteration step
/// then gains ~4 digits while the shift stays below the eigenvalue.
const SHIFT: f64 = 1e-4;
/// The certified width is never below `ROUNDING_MARGIN eps trace(G)`. Measured rounding in
/// `lambda_min(G)` is ~eps trace(G) / 40, so 16 leaves a margin of ~600 between what the
/// inertia check can resolve and what it claims.
const ROUNDING_MARGIN: f64 = 16.0;
/// Tier 2: inverse-iteration steps before the check.
const MAX_ITER: usize = 4;

/// The result of a fast solve (the fields the servo step uses).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FastSolution {
    pub qdot: JointVec,
    pub sigma_min: f64,
    pub damping: f64,
    /// Which tier produced it.
    pub tier: Tier,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tier {
    Predicted,
    Iterated,
    Svd,
}

/// How often each tier answered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FastStats {
    pub predicted: u64,
    pub iterated: u64,
    pub svd: u64,
}

/// Which Gram matrix a solve works on (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Form {
    /// `J^T J`: at most as many joints as tracked rows; eigenvectors in joint space.
    Cols,
    /// `J J^T`: more joints than tracked rows; eigenvectors in task space.
    Rows,
}

/// One solve's problem beside its padded Gram matrix and right-hand side (kept apart, as
/// the caller's locals: moving 27 numbers into a struct cost the hot path a copy): how a
/// solution of the 6x6 system maps back to joint rates.
struct Problem<'a> {
    j: &'a Jacobian,
    form: Form,
    /// The padding on each diagonal entry (0 on the chain's own coordinates).
    pad: V6,
    padded: bool,
    /// Trace of the unpadded `G`: the scale of its rounding.
    trace: f64,
}

impl<'a> Problem<'a> {
    /// The Gram matrix and right-hand side of `form`.
    #[inline(always)]
    fn gram(form: Form, j: &Jacobian, mask: &[bool; 6], v: &Twist) -> (Sym6, V6) {
        match form {
            // Columns past `dof` and masked rows of `j` are zero, so these are the
            // chain's own J^T J and J^T V.
            Form::Cols => gram(j, v),
            Form::Rows => (
                gram_rows(j),
                std::array::from_fn(|i| if mask[i] { v[i] } else { 0.0 }),
            ),
        }
    }

    /// Pads `g` (module doc).
    #[inline(always)]
    fn new(j: &'a Jacobian, dof: usize, mask: &[bool; 6], form: Form, g: &mut Sym6) -> Self {
        let all_rows = mask.iter().all(|m| *m);
        let trace = trace(g);
        let padded = match form {
            Form::Cols => dof < 6,
            Form::Rows => !all_rows,
        };
        let mut pad = [0.0; 6];
        if padded {
            let pad_value = trace + 1.0;
            for (i, p) in pad.iter_mut().enumerate() {
                let unused = match form {
                    Form::Cols => i >= dof,
                    Form::Rows => !mask[i],
                };
                if unused {
                    *p = pad_value;
                    g[at(i, i)] += pad_value;
                }
            }
        }
        Self {
            j,
            form,
            pad,
            padded,
            trace,
        }
    }

    /// `x^T G x` (of the padded `G`), from J: cheaper than from G, and without the Gram
    /// matrix's rounding.
    #[inline(always)]
    fn quad(&self, x: &V6) -> f64 {
        let base = match self.form {
            Form::Cols => jx_norm_sq(self.j, x),
            Form::Rows => jtx_norm_sq(self.j, x),
        };
        if self.padded {
            base + (0..6).map(|i| self.pad[i] * x[i] * x[i]).sum::<f64>()
        } else {
            base
        }
    }

    /// The right-hand side for a task-space vector `t` (whose masked rows are zero).
    #[inline(always)]
    fn rhs_of(&self, t: &Twist) -> V6 {
        match self.form {
            Form::Cols => {
                // Columns past six are zero in this form (n <= 6).
                let x: V6 = std::array::from_fn(|i| t[i]);
                let r = jt_times(self.j, &x);
                std::array::from_fn(|i| r[i])
            }
            Form::Rows => std::array::from_fn(|i| t[i]),
        }
    }

    /// Joint rates from the solution `y` of `(G + lambda^2 I) y = rhs`.
    #[inline(always)]
    fn qdot(&self, y: &V6) -> JointVec {
        match self.form {
            // Padded coordinates of `y` are exactly 0 (their rows of G and of the
            // right-hand side are zero off the diagonal).
            Form::Cols => JointVec::from_fn(|i, _| if i < 6 { y[i] } else { 0.0 }),
            Form::Rows => jt_times(self.j, y),
        }
    }
}

/// The fast solver's state: the eigenvector history for the next prediction.
#[derive(Clone, Copy, Debug)]
pub struct FastSolver {
    /// Unit eigenvectors of `lambda_min(G)` from the last three calls, a ring with the
    /// newest at `head`, each sign-aligned with the one before, for the prediction. A ring,
    /// not a shifted list: the shifting cost more than the prediction.
    history: [V6; 3],
    head: usize,
    /// How many of `history` come from consecutive ticks without a restart (1..=3).
    run: u8,
    /// The form (and so the space) the history's vectors belong to.
    form: Form,
    /// The last solve's secondary joint rates projected into the (damped) null space of
    /// the task, `z - DLS(J z)`, when a secondary motion `z` was given (untouched
    /// otherwise). Adding it to `qdot` leaves `J qdot` unchanged (exactly where undamped).
    /// A field, not part of the result: a larger result costs the hot path a copy.
    pub secondary: JointVec,
    pub stats: FastStats,
}

impl Default for FastSolver {
    fn default() -> Self {
        // A cold start that is not orthogonal to any coordinate direction; the first call
        // almost always falls through to the SVD, which then seeds the history.
        let w = 1.0 / 6f64.sqrt();
        Self {
            history: [[w; 6]; 3],
            head: 0,
            run: 1,
            form: Form::Cols,
            secondary: JointVec::zeros(),
            stats: FastStats::default(),
        }
    }
}

impl FastSolver {
    /// The newest eigenvector.
    fn last(&self) -> &V6 {
        &self.history[self.head]
    }

    /// Damped least squares of `J qdot = v`, the same result as `solve_svd` (module doc).
    pub fn solve(
        &mut self,
        j: &Jacobian,
        dof: usize,
        v: &Twist,
        damping: &Damping,
    ) -> Result<FastSolution, SolveError> {
        self.solve_masked(j, dof, &[true; 6], v, damping, None)
    }

    /// [`Self::solve`] for a task of the rows `mask` selects; the other rows of `j` must be
    /// zero (the servo step zeroes them). The same result as `solve_svd_task`. With a
    /// `secondary` joint motion, also its projection into the null space (one more solve
    /// with the same factor).
    pub fn solve_masked(
        &mut self,
        j: &Jacobian,
        dof: usize,
        mask: &[bool; 6],
        v: &Twist,
        damping: &Damping,
        secondary: Option<&JointVec>,
    ) -> Result<FastSolution, SolveError> {
        let tasks = mask.iter().filter(|m| **m).count();
        if damping.variant == DampingVariant::Selective || dof == 0 || dof > MAX_DOF || tasks == 0 {
            return self.svd(j, dof, mask, v, damping, secondary);
        }
        // A non-finite J poisons G and fails every check below, ending in the SVD, which
        // reports it; a non-finite twist would not (it only enters the solve).
        if !v.as_slice().iter().all(|x| x.is_finite()) {
            return Err(SolveError::NonFinite);
        }
        let form = if dof > tasks { Form::Rows } else { Form::Cols };
        let (mut g, rhs) = Problem::gram(form, j, mask, v);
        let p = Problem::new(j, dof, mask, form, &mut g);
        if p.form != self.form {
            // The history lives in the other space: start cold.
            *self = Self {
                form: p.form,
                stats: self.stats,
                secondary: self.secondary,
                ..Self::default()
            };
        }

        // Tier 1: predicted eigenvector, certified in the same pass as the solve factor.
        // Quadratic extrapolation (error O(dq^3)) once three ticks of history exist: near a
        // singularity the certified width is an absolute ~3e-14 and a linear prediction's
        // O(dq^2) error fails it on about a quarter of the ticks. Not normalised: it only
        // enters the Rayleigh quotient and the right-hand side of one inverse-iteration
        // step, whose result is normalised.
        let h = &self.history;
        let (l, pv, p2) = (&h[self.head], &h[(self.head + 2) % 3], &h[(self.head + 1) % 3]);
        let x = match self.run {
            3 => std::array::from_fn(|i| 3.0 * (l[i] - pv[i]) + p2[i]),
            2 => std::array::from_fn(|i| 2.0 * l[i] - pv[i]),
            _ => *l,
        };
        let mu0 = p.quad(&x) / dot(&x, &x);
        if let Some(s) = self.certified(&p, &g, &rhs, &x, mu0, damping, Tier::Predicted, secondary) {
            self.stats.predicted += 1;
            return Ok(s);
        }

        // Tier 2: shifted inverse iteration from the last eigenvector. Lane 0 shifts just
        // below the warm Rayleigh quotient (fast convergence, valid while that is still
        // below lambda_min); lane 1 shifts to minus the rounding floor, always valid since
        // G is positive semi-definite, converging by lambda_min / lambda_2 per step: fast
        // exactly near a singularity, where lane 0's shift tends to overshoot.
        let mut x = *self.last();
        let mu_last = p.quad(&x);
        let floor = ROUNDING_MARGIN * f64::EPSILON * p.trace;
        let shifts = [mu_last * (1.0 - SHIFT), -floor];
        let (f, ok) = LdlPair::factor(&g, shifts);
        let lane = if ok[0] {
            Some(0)
        } else if ok[1] {
            Some(1)
        } else {
            None
        };
        if let (true, Some(lane)) = (mu_last.is_finite(), lane) {
            let shift = shifts[lane];
            let mut mu = f64::INFINITY;
            for _ in 0..MAX_ITER {
                let y = f.solve([&x, &x])[lane];
                // Rayleigh quotient of y: G y = x + shift y, so
                // y^T G y / y^T y = shift + y^T x / y^T y.
                let next = shift + dot(&y, &x) / dot(&y, &y);
                x = normalized(&y);
                let converged = (mu - next).abs() <= 0.25 * DELTA * next;
                mu = next;
                if converged {
                    break;
                }
            }
            // Start the history afresh: the jump that sent us here breaks the linear trend.
            self.run = 1;
            // The certified quantity is the Rayleigh quotient of the final x itself.
            let mu = p.quad(&x);
            if let Some(s) = self.certified(&p, &g, &rhs, &x, mu, damping, Tier::Iterated, secondary) {
                self.stats.iterated += 1;
                return Ok(s);
            }
        }
        self.svd(j, dof, mask, v, damping, secondary)
    }

    /// The inertia check at `mu` and the damped solve, factored together; on success also
    /// refreshes the eigenvector history. `None` when the check fails.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn certified(
        &mut self,
        p: &Problem<'_>,
        g: &Sym6,
        rhs: &V6,
        x: &V6,
        mu: f64,
        damping: &Damping,
        tier: Tier,
        secondary: Option<&JointVec>,
    ) -> Option<FastSolution> {
        if !mu.is_finite() {
            return None;
        }
        // The inertia check proves an interval only if its width is well above the rounding
        // in G and in the factorisation, a few eps ||G|| (||G|| <= trace G): DELTA relative,
        // but never narrower than that floor (which wins near a singularity).
        let width = (DELTA * mu).max(ROUNDING_MARGIN * f64::EPSILON * p.trace);
        let sigma_min = mu.sqrt();
        let lambda_sq = damping.lambda_sq(sigma_min);
        let (f, ok) = LdlPair::factor(g, [mu - width, -lambda_sq]);
        if !(ok[0] && ok[1]) {
            return None;
        }
        // Lane 0: one step of inverse iteration shifted within `width` of the eigenvalue, the
        // new eigenvector to working precision, for the next prediction. Lane 1: the
        // damped solve.
        let [y, q] = f.solve([x, rhs]);
        let mut next = normalized(&y);
        if dot(&next, self.last()) < 0.0 {
            next = next.map(|c| -c); // keep the sign continuous for the extrapolation
        }
        self.head = (self.head + 1) % 3;
        self.history[self.head] = next;
        self.run = (self.run + 1).min(3);
        if let Some(z) = secondary {
            let rhs = p.rhs_of(&(p.j * z));
            let [_, y] = f.solve([&rhs, &rhs]);
            self.secondary = z - p.qdot(&y);
        }
        Some(FastSolution {
            qdot: p.qdot(&q),
            sigma_min,
            damping: lambda_sq.sqrt(),
            tier,
        })
    }

    /// Tier 3: the reference SVD, re-seeding the history from its smallest singular vector
    /// (right for `J^T J`, left for `J J^T`).
    #[cold]
    #[inline(never)]
    fn svd(
        &mut self,
        j: &Jacobian,
        dof: usize,
        mask: &[bool; 6],
        v: &Twist,
        damping: &Damping,
        secondary: Option<&JointVec>,
    ) -> Result<FastSolution, SolveError> {
        self.stats.svd += 1;
        let tasks = mask.iter().filter(|m| **m).count();
        let v_task = Twist::from_fn(|i, _| if mask[i] { v[i] } else { 0.0 });
        let s = solve_svd_task(j, dof, tasks, &v_task, damping)?;
        let form = if dof > tasks { Form::Rows } else { Form::Cols };
        let seed = match form {
            Form::Cols => s.min_right_vector,
            Form::Rows => Some(s.min_left_vector),
        };
        if let Some(w) = seed {
            self.form = form;
            self.history[self.head] = w;
            self.run = 1;
        }
        if let Some(z) = secondary {
            self.secondary = z - solve_svd_task(j, dof, tasks, &(j * z), damping)?.qdot;
        }
        Ok(FastSolution {
            qdot: s.qdot,
            sigma_min: s.sigma_min,
            damping: s.damping,
            tier: Tier::Svd,
        })
    }
}
