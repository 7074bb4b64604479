//! One configuration evaluated against the model: the bodies placed in the base frame,
//! every pair's distance (a bounding-sphere test first, the exact query only for the pairs
//! that pass it), and, for the nearest pairs within reach, the damper rows
//! `a . qdot >= b` with `a = n^T (J(p_body) - J(p_other))` (the other term only for a body
//! of the robot) and `b = -DamperParams::allowed(d)`, the most urgent kept when there are
//! more than `MAX_ROWS` (`Row::slack`).
//!
//! A pair is within reach inside its influence distance, or inside its stopping distance
//! at the speed the previous rates close it at (`DamperParams::reach`); that speed is
//! bounded per body, from the previous rates, by the speed of its bounding sphere's
//! centre plus its angular speed times the sphere's radius.
//!
//! Invariant: no allocation, no panic, bounded work: at most every listed pair once.

use super::MAX_ROWS;
use super::distance::{Contact, SweptSphere, swept_box, swept_halfspace, swept_swept};
use super::model::{Body, CollisionModel, DamperParams, MAX_BODIES, ObstacleShape, Workspace};
use crate::kinematics::{Chain, JointKind, JointVec, MovingFrames};
use nalgebra::Vector3;

/// What a pair is: a robot body against another body, an obstacle, or a face of the
/// workspace box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PairRef {
    /// Self-collision: two body indices.
    Bodies(u16, u16),
    /// A body and an obstacle index.
    Obstacle(u16, u16),
    /// The tool point and a workspace face: axis 0-2, `false` the min face.
    Workspace(u8, bool),
}

/// One damper row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// `d' = a . qdot`: the rate of change of the pair's distance.
    pub a: JointVec,
    /// The bound the projection asks for: the damper's own bound, `-allowed(d) <= 0`,
    /// raised by the lag compensation (`lag_compensated`).
    pub b: f64,
    /// How far the previous rates are from breaking the row, `a . prev + allowed(d)` (m/s):
    /// the rows kept when there are more than `MAX_ROWS` are the most urgent (least slack),
    /// so a pair closing fast is never crowded out by near pairs that hold still.
    pub slack: f64,
    pub distance: f64,
    pub pair: PairRef,
    pub contact: Contact,
}

/// One configuration's evaluation.
#[derive(Clone, Copy, Debug)]
pub struct Evaluation {
    /// The most urgent contacts within reach, nearest first.
    pub rows: [Row; MAX_ROWS],
    pub n_rows: usize,
    /// The smallest distance of any pair checked (m); infinite when nothing is near
    /// enough to pass the broad phase.
    pub min_distance: f64,
    /// The pair at `min_distance`.
    pub min_pair: Option<PairRef>,
    /// Pairs that passed the broad phase and got the exact query.
    pub pairs_checked: u32,
    /// Pairs listed (self pairs, body-obstacle pairs, workspace faces).
    pub pairs_listed: u32,
}

impl Default for Evaluation {
    fn default() -> Self {
        let c = Contact {
            distance: f64::INFINITY,
            normal: Vector3::z(),
            on_body: Vector3::zeros(),
            on_other: Vector3::zeros(),
        };
        Self {
            rows: [Row {
                a: JointVec::zeros(),
                b: 0.0,
                slack: f64::INFINITY,
                distance: f64::INFINITY,
                pair: PairRef::Workspace(0, false),
                contact: c,
            }; MAX_ROWS],
            n_rows: 0,
            min_distance: f64::INFINITY,
            min_pair: None,
            pairs_checked: 0,
            pairs_listed: 0,
        }
    }
}

impl Evaluation {
    pub fn rows(&self) -> &[Row] {
        &self.rows[..self.n_rows]
    }

    /// Whether a row of urgency `slack` would be kept: a free slot, or more urgent than the
    /// least urgent kept.
    #[inline]
    fn wants(&self, slack: f64) -> bool {
        self.n_rows < MAX_ROWS || slack < self.rows[MAX_ROWS - 1].slack
    }

    /// Keeps `row` if it is among the `MAX_ROWS` most urgent so far (sorted insertion: the
    /// projection meets the most urgent rows first).
    fn offer(&mut self, row: Row) {
        if !self.wants(row.slack) {
            return;
        }
        let mut i = self.n_rows.min(MAX_ROWS - 1);
        while i > 0 && self.rows[i - 1].slack > row.slack {
            self.rows[i] = self.rows[i - 1];
            i -= 1;
        }
        self.rows[i] = row;
        self.n_rows = (self.n_rows + 1).min(MAX_ROWS);
    }

    fn note(&mut self, d: f64, pair: PairRef) {
        if d < self.min_distance {
            self.min_distance = d;
            self.min_pair = Some(pair);
        }
    }
}

/// `n . J(p) qdot` as a row over the joints that move a point `p` carried by joint
/// `carrier`: revolute columns `z_j x (p - o_j)`, prismatic `z_j`, for `j <= carrier`.
#[inline]
fn point_row(
    f: &MovingFrames,
    chain: &Chain,
    carrier: Option<usize>,
    p: &Vector3<f64>,
    n: &Vector3<f64>,
    row: &mut JointVec,
) {
    let Some(c) = carrier else { return };
    for j in 0..=c {
        let z = f.rot[j].column(2).into_owned();
        row[j] += match chain.kind(j) {
            JointKind::Revolute => n.dot(&z.cross(&(p - f.pos[j]))),
            JointKind::Prismatic => n.dot(&z),
        };
    }
}

/// The ends of a capsule, as spheres, other than the one at `closest`: none for a sphere.
///
/// The distance along a capsule's core to a convex shape is a convex function of the core
/// parameter; when its minimum is a whole stretch (a capsule lying parallel to a table, or
/// beside another capsule), the rate of change of the distance is the least over that
/// stretch's ends, and one contact point would leave the other end free to dip in. So a
/// near capsule also gets a row for each end, which costs nothing to satisfy away from a tie.
fn ends(s: &SweptSphere, closest: &Vector3<f64>) -> impl Iterator<Item = SweptSphere> {
    let sphere = |p: Vector3<f64>| SweptSphere {
        a: p,
        b: p,
        radius: s.radius,
    };
    let capsule = s.a != s.b;
    [s.a, s.b]
        .into_iter()
        .filter(move |e| capsule && e != closest)
        .map(sphere)
}

/// Evaluates `model` at `q` at rest: distances of every listed pair, rows for the nearest.
pub fn evaluate(model: &CollisionModel, chain: &Chain, q: &JointVec, out: &mut Evaluation) {
    let frames = chain.moving_frames(q);
    let rest = JointVec::zeros();
    let motion = OutputMotion {
        prev: &rest,
        lag: 0.0,
        acceleration: &JointVec::repeat(f64::INFINITY),
    };
    evaluate_at(model, chain, &frames, &motion, out);
}

/// The speed of point `p` (carried by joint `carrier`) and the angular speed of its link
/// under rates `qdot` (m/s, rad/s).
#[inline]
fn point_speed(
    f: &MovingFrames,
    chain: &Chain,
    carrier: Option<usize>,
    p: &Vector3<f64>,
    qdot: &JointVec,
) -> (f64, f64) {
    let Some(c) = carrier else { return (0.0, 0.0) };
    let (mut v, mut w) = (Vector3::zeros(), Vector3::zeros());
    for j in 0..=c {
        let z = f.rot[j].column(2).into_owned();
        match chain.kind(j) {
            JointKind::Revolute => {
                v += z.cross(&(p - f.pos[j])) * qdot[j];
                w += z * qdot[j];
            }
            JointKind::Prismatic => v += z * qdot[j],
        }
    }
    (v.norm(), w.norm())
}

/// What the damper needs of the output stage: the rates it published last (the pairs'
/// closing speeds), how far it lags its target (s), and the joints' acceleration limits.
#[derive(Clone, Copy, Debug)]
pub struct OutputMotion<'a> {
    pub prev: &'a JointVec,
    pub lag: f64,
    pub acceleration: &'a JointVec,
}

/// The deceleration of a pair's distance the joints can give along row `a` (m/s^2): half
/// of `sum_i |a_i| amax_i`, the most the acceleration box allows, for the output stage
/// moves all joints along one line at the rate of its tightest joint. Near a singularity
/// the row is short and so is the braking: the damper starts braking earlier.
#[inline]
fn braking(a: &JointVec, amax: &JointVec) -> f64 {
    0.5 * a.abs().dot(amax)
}

/// The row's bound `b`, raised by ten times what the previous rates missed it by. The
/// output stage follows a moving target with a lag (its acceleration and jerk limits), so a
/// target exactly on the bound leaves the published rates on the wrong side of it by that
/// lag, tick after tick: at a corner of walls, a drift of centimetres per second into the
/// security distance. Asking the target for more than the bound by a multiple of the
/// shortfall pulls the published rates back onto it; a lag-free output (no shortfall)
/// sees the plain bound. The factor is measured (tests/integration/collision.rs, 256
/// random twists into a workspace box's corners): the worst run came 23 mm inside `d_s`
/// without it, 12 mm with 3, 9 mm with 6, 8 mm with 10.
#[inline]
fn lag_compensated(a: &JointVec, b: f64, prev: &JointVec) -> f64 {
    let shortfall = (b - a.dot(prev)).max(0.0);
    b + 10.0 * shortfall
}

/// The velocity field of every link under rates `qdot`, as prefix sums over the joints:
/// a point `x` carried by joint `c` moves at `w_c x x - s_c + p_c`, with `w_c` the sum of
/// `z_j qdot_j` and `s_c` that of `qdot_j z_j x o_j` over the revolute joints `j <= c`,
/// and `p_c` the sum of `z_j qdot_j` over the prismatic ones. One pass over the joints,
/// then one cross product per body.
#[derive(Default)]
struct Sweep {
    w: [Vector3<f64>; crate::kinematics::MAX_DOF],
    s: [Vector3<f64>; crate::kinematics::MAX_DOF],
    p: [Vector3<f64>; crate::kinematics::MAX_DOF],
}

impl Sweep {
    fn of(f: &MovingFrames, chain: &Chain, qdot: &JointVec) -> Self {
        let mut out = Sweep::default();
        let (mut w, mut s, mut p) = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
        for j in 0..chain.dof() {
            let z = f.rot[j].column(2).into_owned();
            match chain.kind(j) {
                JointKind::Revolute => {
                    w += z * qdot[j];
                    s += z.cross(&f.pos[j]) * qdot[j];
                }
                JointKind::Prismatic => p += z * qdot[j],
            }
            (out.w[j], out.s[j], out.p[j]) = (w, s, p);
        }
        out
    }
}

/// As [`evaluate`], with the frames already computed, and the output stage's `motion`.
pub fn evaluate_at(
    model: &CollisionModel,
    chain: &Chain,
    f: &MovingFrames,
    motion: &OutputMotion,
    out: &mut Evaluation,
) {
    // Only the scalars: the rows past `n_rows` are never read, and clearing them would
    // cost a 2 KiB memset a tick.
    out.n_rows = 0;
    out.min_distance = f64::INFINITY;
    out.min_pair = None;
    out.pairs_checked = 0;
    out.pairs_listed = 0;
    let mut placed = Placed::zeros();
    placed.place(model, chain, f, motion.prev);
    let rows = RowMaker {
        f,
        chain,
        bodies: &model.body.bodies,
        motion,
    };
    self_pairs(model, &placed, &rows, out);
    obstacle_pairs(model, &placed, &rows, out);
    if let Some(w) = &model.workspace {
        workspace_rows(w, &model.params, placed.moving, &rows, out);
    }
    // Kept by urgency; solved nearest first, the order the ascent converges fastest in
    // (the nearest rows are the ones the others must make room for).
    let rows = &mut out.rows[..out.n_rows];
    for i in 1..rows.len() {
        let mut j = i;
        while j > 0 && rows[j - 1].distance > rows[j].distance {
            rows.swap(j - 1, j);
            j -= 1;
        }
    }
}

/// Every body placed in the world at this tick, with the broad phase's bounding sphere
/// (the segment's midpoint, half its length plus the radius) and an upper bound on the
/// speed of any of its points under the previous rates (m/s).
struct Placed {
    n: usize,
    moving: bool,
    body: [SweptSphere; MAX_BODIES],
    bound: [(Vector3<f64>, f64); MAX_BODIES],
    speed: [f64; MAX_BODIES],
}

impl Placed {
    #[inline(always)]
    fn zeros() -> Self {
        let zero = SweptSphere {
            a: Vector3::zeros(),
            b: Vector3::zeros(),
            radius: 0.0,
        };
        Self {
            n: 0,
            moving: false,
            body: [zero; MAX_BODIES],
            bound: [(Vector3::zeros(), 0.0f64); MAX_BODIES],
            speed: [0.0f64; MAX_BODIES],
        }
    }

    #[inline(always)]
    fn place(&mut self, model: &CollisionModel, chain: &Chain, f: &MovingFrames, prev: &JointVec) {
        let bodies = &model.body.bodies;
        let moving = prev.iter().any(|v| *v != 0.0);
        let p = self;
        p.n = bodies.len().min(MAX_BODIES);
        p.moving = moving;
        let sweep = if moving {
            Sweep::of(f, chain, prev)
        } else {
            Sweep::default()
        };
        for (i, b) in bodies.iter().take(p.n).enumerate() {
            let s = &b.shape;
            p.body[i] = match b.carrier {
                Some(c) => SweptSphere {
                    a: f.rot[c] * s.a + f.pos[c],
                    b: f.rot[c] * s.b + f.pos[c],
                    radius: s.radius,
                },
                None => *s,
            };
            let q = &p.body[i];
            p.bound[i] = ((q.a + q.b) * 0.5, 0.5 * (q.b - q.a).norm() + q.radius);
            if let (true, Some(c)) = (moving, b.carrier) {
                // v(m) = w_c x m - S_c + P_c (see `Sweep`), and any point within r of m
                // moves at most |w_c| r faster.
                let m = &p.bound[i].0;
                let v = sweep.w[c].cross(m) - sweep.s[c] + sweep.p[c];
                p.speed[i] = v.norm() + sweep.w[c].norm() * p.bound[i].1;
            }
        }
    }
}

/// What turns a contact into a row of the damper: the frames and the chain (the row is
/// the contact points' velocity along the normal), and the output stage's motion.
struct RowMaker<'a> {
    f: &'a MovingFrames,
    chain: &'a Chain,
    bodies: &'a [Body],
    motion: &'a OutputMotion<'a>,
}

impl RowMaker<'_> {
    /// Counts the exact query `c` of `pair` (body `body`, and `other` when it is a body
    /// too) and, within `reach`, offers its row.
    #[inline(always)]
    fn offer(
        &self,
        out: &mut Evaluation,
        (c, pair): (Contact, PairRef),
        (body, other): (usize, Option<usize>),
        params: &DamperParams,
        reach: f64,
    ) {
        out.pairs_checked += 1;
        out.note(c.distance, pair);
        if c.distance >= reach {
            return;
        }
        let mut a = JointVec::zeros();
        let (f, chain) = (self.f, self.chain);
        point_row(f, chain, self.bodies[body].carrier, &c.on_body, &c.normal, &mut a);
        if let Some(o) = other {
            point_row(
                f,
                chain,
                self.bodies[o].carrier,
                &c.on_other,
                &(-c.normal),
                &mut a,
            );
        }
        self.offer_row(out, a, c, pair, params);
    }

    /// The row `a` of a contact `c` at its distance, with the bound the damper allows.
    #[inline(always)]
    fn offer_row(&self, out: &mut Evaluation, a: JointVec, c: Contact, pair: PairRef, params: &DamperParams) {
        let m = self.motion;
        let plain = -params.allowed(c.distance, m.lag, braking(&a, m.acceleration));
        out.offer(Row {
            a,
            b: lag_compensated(&a, plain, m.prev),
            slack: a.dot(m.prev) - plain,
            distance: c.distance,
            pair,
            contact: c,
        });
    }
}

/// The self pairs: the broad phase on the bounding spheres, then the exact query, and
/// for two capsules near parallel the ends of each against the other too (see `ends`),
/// each contact oriented from the other body toward the one whose end it is.
#[inline(always)]
fn self_pairs(model: &CollisionModel, p: &Placed, rows: &RowMaker, out: &mut Evaluation) {
    let body = &model.body;
    let uniform = body.distances.is_empty();
    for &(i, j) in &body.self_pairs {
        let (i, j) = (i as usize, j as usize);
        if i >= p.n || j >= p.n {
            continue;
        }
        out.pairs_listed += 1;
        // A link's own distances: the larger of the two bodies' (each the section's when
        // its link has none), so neither body's is undercut.
        let own;
        let params = if uniform {
            &model.params
        } else {
            let d = |k: usize| {
                body.distances_of(k)
                    .unwrap_or((model.params.influence, model.params.security))
            };
            let ((ia, sa), (ib, sb)) = (d(i), d(j));
            own = model.params.with_distances(Some((ia.max(ib), sa.max(sb))));
            &own
        };
        let ((ci, ri), (cj, rj)) = (p.bound[i], p.bound[j]);
        let reach = params.reach(p.speed[i] + p.speed[j], rows.motion.lag);
        if (ci - cj).norm() - ri - rj >= reach {
            continue;
        }
        let pair = PairRef::Bodies(i as u16, j as u16);
        let c = swept_swept(&p.body[i], &p.body[j]);
        let near = c.distance < reach;
        rows.offer(out, (c, pair), (i, Some(j)), params, reach);
        if near {
            for e in ends(&p.body[i], &c.on_body) {
                rows.offer(
                    out,
                    (swept_swept(&e, &p.body[j]), pair),
                    (i, Some(j)),
                    params,
                    reach,
                );
            }
            for e in ends(&p.body[j], &c.on_other) {
                rows.offer(
                    out,
                    (swept_swept(&e, &p.body[i]), pair),
                    (j, Some(i)),
                    params,
                    reach,
                );
            }
        }
    }
}

/// Whether obstacle `o` lies beyond `reach` of the bounding sphere (`ci`, `ri`): the
/// broad phase.
#[inline(always)]
fn beyond(o: &ObstacleShape, ci: &Vector3<f64>, ri: f64, reach: f64) -> bool {
    match o {
        ObstacleShape::Swept(s) => {
            (ci - (s.a + s.b) * 0.5).norm() - ri - 0.5 * (s.b - s.a).norm() - s.radius >= reach
        }
        ObstacleShape::HalfSpace { point, normal } => normal.dot(&(ci - point)) - ri >= reach,
        ObstacleShape::Box(b) => {
            // The bounding sphere's centre to the box, exactly: clamp in the box frame.
            let x = b.rotation.transpose() * (ci - b.center);
            let out_of = Vector3::from_fn(|k, _| (x[k].abs() - b.half[k]).max(0.0));
            out_of.norm() - ri >= reach
        }
    }
}

/// Every moving body against every obstacle: the broad phase, the exact query, and near
/// one the body's ends and a capsule obstacle's own ends (where the two lie parallel, the
/// stretch that binds may end at either's ends).
#[inline(always)]
fn obstacle_pairs(model: &CollisionModel, p: &Placed, rows: &RowMaker, out: &mut Evaluation) {
    let bodies = rows.bodies;
    for (k, o) in model.obstacles.iter().enumerate() {
        let query = |body: &SweptSphere| match &o.shape {
            ObstacleShape::Swept(s) => swept_swept(body, s),
            ObstacleShape::HalfSpace { point, normal } => swept_halfspace(body, point, normal),
            ObstacleShape::Box(b) => swept_box(body, b),
        };
        for i in 0..p.n {
            // A body on the base cannot move away from anything: the cell is placed
            // around it, and it meets the moving bodies as a self pair.
            if bodies[i].carrier.is_none() {
                continue;
            }
            out.pairs_listed += 1;
            // The body's link's own distances, unless the obstacle gave its own.
            let own;
            let params = match model.body.distances_of(i) {
                Some(d) if !o.own_distances => {
                    own = o.params.with_distances(Some(d));
                    &own
                }
                _ => &o.params,
            };
            let (ci, ri) = p.bound[i];
            let reach = params.reach(p.speed[i], rows.motion.lag);
            if beyond(&o.shape, &ci, ri, reach) {
                continue;
            }
            let pair = PairRef::Obstacle(i as u16, k as u16);
            let c = query(&p.body[i]);
            let near = c.distance < reach;
            rows.offer(out, (c, pair), (i, None), params, reach);
            if near {
                for e in ends(&p.body[i], &c.on_body) {
                    rows.offer(out, (query(&e), pair), (i, None), params, reach);
                }
                if let ObstacleShape::Swept(s) = &o.shape {
                    for e in ends(s, &c.on_other) {
                        rows.offer(out, (swept_swept(&p.body[i], &e), pair), (i, None), params, reach);
                    }
                }
            }
        }
    }
}

/// The tool point against each face of the keep-in box `w`.
#[inline(always)]
fn workspace_rows(w: &Workspace, params: &DamperParams, moving: bool, rows: &RowMaker, out: &mut Evaluation) {
    let (f, chain, prev) = (rows.f, rows.chain, rows.motion.prev);
    let tp = f.tool_point;
    let last = chain.dof().checked_sub(1);
    let tool_speed = if moving {
        point_speed(f, chain, last, &tp, prev).0
    } else {
        0.0
    };
    let reach = params.reach(tool_speed, rows.motion.lag);
    for axis in 0..3 {
        for (upper, d) in [(false, tp[axis] - w.min[axis]), (true, w.max[axis] - tp[axis])] {
            out.pairs_listed += 1;
            out.pairs_checked += 1;
            let pair = PairRef::Workspace(axis as u8, upper);
            out.note(d, pair);
            if d >= reach {
                continue;
            }
            let mut n = Vector3::zeros();
            n[axis] = if upper { -1.0 } else { 1.0 };
            let mut a = JointVec::zeros();
            point_row(f, chain, last, &tp, &n, &mut a);
            let contact = Contact {
                distance: d,
                normal: n,
                on_body: tp,
                on_other: tp - n * d,
            };
            rows.offer_row(out, a, contact, pair, params);
        }
    }
}
