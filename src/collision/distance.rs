//! Distances between a swept sphere (a segment with a radius: a sphere when the segment is
//! a point, else a capsule) and the shapes of a cell: another swept sphere, a half-space
//! and an oriented box. Closed forms, a bounded number of operations each, no allocation.
//!
//! Every function returns a [`Contact`]: the signed distance between the two surfaces
//! (negative when they overlap), the unit normal pointing from the other shape toward
//! the body, and the closest points. The body's point is on its *core* segment, which is
//! what the velocity damper needs: for a point `c` of the core and the surface point
//! `c - r n` of the same rigid body, `n . v` is the same (`n . (w x r n) = 0`).
//!
//! Why not a general collision crate (parry3d-f64, the GJK family): the body model is
//! swept spheres only, against four kinds of obstacle, and each of those pairs has an
//! exact closed form that costs tens of operations, takes no branch on iteration
//! counts and needs no workspace. GJK would be general where nothing needs it, iterative
//! where the loop needs a bound, and a large dependency besides. The Python suite checks
//! every function here against coal (hpp-fcl) at thousands of random placements.
//!
//! Invariant: no allocation, no panic; finite inputs give finite outputs (a degenerate
//! normal, two cores that touch, falls back to a fixed unit vector).

use nalgebra::{Matrix3, Vector3};

/// The result of one distance query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Surface-to-surface distance (m); negative when the shapes overlap, by the depth
    /// along `normal` for a half-space or a box, by the overlap of the radii otherwise.
    pub distance: f64,
    /// Unit vector from the other shape toward the body: moving the body along it
    /// increases the distance.
    pub normal: Vector3<f64>,
    /// The point of the body's core segment nearest the other shape (base frame).
    pub on_body: Vector3<f64>,
    /// The point of the other shape nearest the body: on a swept sphere's core, on a
    /// half-space's boundary plane, on a box's surface.
    pub on_other: Vector3<f64>,
}

/// A segment with a radius: a sphere (`a == b`) or a capsule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweptSphere {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub radius: f64,
}

/// The normal used when the two closest points coincide (cores that touch): any unit
/// vector is as good as another for a distance of `-(r_a + r_b)`; +z points out of a
/// floor, the most common such case.
const FALLBACK_NORMAL: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);

fn unit_or_fallback(v: &Vector3<f64>) -> (Vector3<f64>, f64) {
    let n = v.norm();
    if n > 0.0 && n.is_finite() {
        (v / n, n)
    } else {
        (FALLBACK_NORMAL, 0.0)
    }
}

/// Parameters `(s, t)` in `[0, 1]` of the closest points of segments `p1 + s (q1 - p1)`
/// and `p2 + t (q2 - p2)` (Ericson, Real-Time Collision Detection, 5.1.9). Parallel
/// segments have many closest pairs; one of them is returned.
pub fn closest_on_segments(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> (f64, f64) {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let clamp = |x: f64| if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
    if a == 0.0 && e == 0.0 {
        return (0.0, 0.0);
    }
    if a == 0.0 {
        return (0.0, clamp(f / e));
    }
    let c = d1.dot(&r);
    if e == 0.0 {
        return (clamp(-c / a), 0.0);
    }
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    // Relative test: for (nearly) parallel segments the unclamped solution is ill-posed.
    let mut s = if denom > 1e-14 * a * e {
        clamp((b * f - c * e) / denom)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = clamp(-c / a);
    } else if t > 1.0 {
        t = 1.0;
        s = clamp((b - c) / a);
    }
    (s, clamp(t))
}

/// Two swept spheres: the distance between their cores minus both radii.
pub fn swept_swept(body: &SweptSphere, other: &SweptSphere) -> Contact {
    let (s, t) = closest_on_segments(&body.a, &body.b, &other.a, &other.b);
    let on_body = body.a + (body.b - body.a) * s;
    let on_other = other.a + (other.b - other.a) * t;
    let (normal, core) = unit_or_fallback(&(on_body - on_other));
    Contact {
        distance: core - body.radius - other.radius,
        normal,
        on_body,
        on_other,
    }
}

/// A swept sphere and the half-space `{x : normal . (x - point) <= 0}` (a table top, a
/// wall; `normal` unit, pointing into free space).
pub fn swept_halfspace(body: &SweptSphere, point: &Vector3<f64>, normal: &Vector3<f64>) -> Contact {
    let (da, db) = (normal.dot(&(body.a - point)), normal.dot(&(body.b - point)));
    // The lower end; on a tie (a capsule lying parallel to the plane) the midpoint, so the
    // contact point does not flip between the two ends tick to tick.
    let (on_body, d) = if (da - db).abs() <= 1e-12 * (1.0 + da.abs()) {
        ((body.a + body.b) * 0.5, 0.5 * (da + db))
    } else if da < db {
        (body.a, da)
    } else {
        (body.b, db)
    };
    Contact {
        distance: d - body.radius,
        normal: *normal,
        on_body,
        on_other: on_body - normal * d,
    }
}

/// An oriented box: centre, rotation (its axes as columns, base frame) and half extents.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    pub center: Vector3<f64>,
    pub rotation: Matrix3<f64>,
    pub half: Vector3<f64>,
}

/// Squared distance from `x` (box frame) to the box `|x_k| <= h_k`.
fn box_sq_distance(x: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    (0..3).map(|k| (x[k].abs() - h[k]).max(0.0).powi(2)).sum()
}

/// A swept sphere and an oriented box.
///
/// Outside, the squared distance from the point `x(t) = a + t (b - a)` (box frame) to
/// the box is a sum over axes of `(x_k - h_k)^2`, `(x_k + h_k)^2` or 0, depending on which
/// slab `x_k` is in: a quadratic in `t` between the (at most six) parameters where the
/// segment crosses a face plane. Its minimum on each piece is closed-form, so the
/// minimum over the segment is exact. When the segment enters the box, the signed
/// distance `max_k(|x_k| - h_k)` is convex and piecewise linear in `t`, so its minimum
/// lies at a vertex: an end, a kink (`x_k = 0`) or a crossing of two of its pieces.
pub fn swept_box(body: &SweptSphere, obstacle: &OrientedBox) -> Contact {
    let rt = obstacle.rotation.transpose();
    let (a, b) = (rt * (body.a - obstacle.center), rt * (body.b - obstacle.center));
    let h = obstacle.half;
    let d = b - a;
    let (best_t, best) = outside_minimum(&a, &d, &h);
    if best > 0.0 {
        let x = a + d * best_t;
        let clamped = Vector3::from_fn(|k, _| x[k].clamp(-h[k], h[k]));
        let on_body = obstacle.center + obstacle.rotation * x;
        let on_other = obstacle.center + obstacle.rotation * clamped;
        let (normal, dist) = unit_or_fallback(&(on_body - on_other));
        return Contact {
            distance: dist - body.radius,
            normal,
            on_body,
            on_other,
        };
    }
    let (best_t, depth, k) = inside_minimum(&a, &d, &h);
    let x = a + d * best_t;
    let sign = if x[k] < 0.0 { -1.0 } else { 1.0 };
    let mut face = x;
    face[k] = sign * h[k];
    let normal = obstacle.rotation * (Vector3::from_fn(|i, _| if i == k { sign } else { 0.0 }));
    Contact {
        distance: depth - body.radius,
        normal,
        on_body: obstacle.center + obstacle.rotation * x,
        on_other: obstacle.center + obstacle.rotation * face,
    }
}

/// The least squared distance from the segment `a + t d`, `t` in [0, 1], to the box
/// `|x_k| <= h_k` (box frame), and its `t`: the quadratic of each piece between face-plane
/// crossings minimised in closed form. Inlined: it is the hot half of `swept_box`.
#[inline(always)]
fn outside_minimum(a: &Vector3<f64>, d: &Vector3<f64>, h: &Vector3<f64>) -> (f64, f64) {
    // Breakpoints: 0, 1 and every crossing of a face plane inside (0, 1).
    let mut bp = [0.0f64; 8];
    let mut n = 0;
    bp[n] = 0.0;
    n += 1;
    for k in 0..3 {
        if d[k] != 0.0 {
            for face in [-h[k], h[k]] {
                let t = (face - a[k]) / d[k];
                if t > 0.0 && t < 1.0 {
                    bp[n] = t;
                    n += 1;
                }
            }
        }
    }
    bp[n] = 1.0;
    n += 1;
    bp[..n].sort_unstable_by(f64::total_cmp);
    let (mut best_t, mut best) = (0.0, f64::INFINITY);
    for w in bp[..n].windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let mid = a + d * (0.5 * (lo + hi));
        // f(t) = sum over the axes outside their slab of (a_k + t d_k - edge_k)^2.
        let (mut qa, mut qb) = (0.0, 0.0);
        for k in 0..3 {
            let edge = if mid[k] > h[k] {
                h[k]
            } else if mid[k] < -h[k] {
                -h[k]
            } else {
                continue;
            };
            qa += d[k] * d[k];
            qb += 2.0 * d[k] * (a[k] - edge);
        }
        let t = if qa > 0.0 {
            (-qb / (2.0 * qa)).clamp(lo, hi)
        } else {
            lo
        };
        for t in [t, lo, hi] {
            let v = box_sq_distance(&(a + d * t), h);
            if v < best {
                best = v;
                best_t = t;
            }
        }
    }
    (best_t, best)
}

/// For a segment that enters the box: the least signed distance `max_k(|x_k(t)| - h_k)`
/// over `t` in [0, 1], its `t` and the axis `k` of the face it is measured to. The
/// function is convex and piecewise linear, so the minimum is at an end, a kink
/// (`x_k = 0`) or a crossing of two pieces.
#[inline(always)]
fn inside_minimum(a: &Vector3<f64>, d: &Vector3<f64>, h: &Vector3<f64>) -> (f64, f64, usize) {
    let sd = |t: f64| -> (f64, usize) {
        let x = a + d * t;
        let mut m = (f64::NEG_INFINITY, 0);
        for k in 0..3 {
            let v = x[k].abs() - h[k];
            if v > m.0 {
                m = (v, k);
            }
        }
        m
    };
    let (mut best_t, mut best) = (0.0, sd(0.0));
    let mut consider = |t: f64| {
        if (0.0..=1.0).contains(&t) {
            let v = sd(t);
            if v.0 < best.0 {
                best = v;
                best_t = t;
            }
        }
    };
    consider(1.0);
    for k in 0..3 {
        if d[k] != 0.0 {
            consider(-a[k] / d[k]);
        }
        for j in k + 1..3 {
            for (sk, sj) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                // sk x_k(t) - h_k = sj x_j(t) - h_j
                let den = sk * d[k] - sj * d[j];
                if den != 0.0 {
                    consider((h[k] - h[j] - sk * a[k] + sj * a[j]) / den);
                }
            }
        }
    }
    (best_t, best.0, best.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn crossed_capsules_are_their_gap_minus_the_radii_apart() {
        let a = SweptSphere {
            a: v(-1.0, 0.0, 0.0),
            b: v(1.0, 0.0, 0.0),
            radius: 0.1,
        };
        let b = SweptSphere {
            a: v(0.0, -1.0, 1.0),
            b: v(0.0, 1.0, 1.0),
            radius: 0.2,
        };
        let c = swept_swept(&a, &b);
        assert!((c.distance - 0.7).abs() < 1e-15);
        assert_eq!(c.normal, v(0.0, 0.0, -1.0));
    }

    #[test]
    fn a_capsule_flat_on_a_table_touches_it_at_its_middle() {
        let a = SweptSphere {
            a: v(0.0, 0.0, 0.3),
            b: v(1.0, 0.0, 0.3),
            radius: 0.1,
        };
        let c = swept_halfspace(&a, &v(0.0, 0.0, 0.0), &v(0.0, 0.0, 1.0));
        assert!((c.distance - 0.2).abs() < 1e-15);
        assert_eq!(c.on_body, v(0.5, 0.0, 0.3));
    }

    #[test]
    fn a_segment_through_a_box_is_inside_by_its_deepest_point() {
        let bx = OrientedBox {
            center: Vector3::zeros(),
            rotation: Matrix3::identity(),
            half: v(1.0, 2.0, 3.0),
        };
        let a = SweptSphere {
            a: v(-5.0, 0.5, 0.0),
            b: v(5.0, 0.5, 0.0),
            radius: 0.0,
        };
        let c = swept_box(&a, &bx);
        // Deepest at x = 0: 1 from the x faces, 1.5 from the y faces, 3 from the z faces.
        assert!((c.distance + 1.0).abs() < 1e-15, "{c:?}");
    }
}
