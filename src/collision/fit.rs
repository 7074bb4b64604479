//! Capsules that enclose a triangle mesh: the body of a link whose URDF describes its
//! collision geometry only with meshes.
//!
//! A capsule is convex, so it holds a triangle when it holds the triangle's three
//! vertices, and a set of capsules holds a mesh's surface when each triangle is held whole
//! by one of them. That is the construction: the triangles are sorted along the mesh's
//! principal axis (by their centroids) into [`BUCKETS`], split at bucket edges into 1 to
//! [`MAX_CAPSULES`] groups, and each group gets the least-volume capsule found over a few
//! axes (the search runs on a sample of each bucket's hull). Its radius is then the
//! largest distance of every vertex of the group's triangles to its segment, so neither
//! the sample nor rounding leaves a vertex outside.
//!
//! Why the surface is enough: the distances the damper keeps are to things outside the
//! robot, and from outside a solid the distance to it is the distance to its surface.
//!
//! One capsule along an axis `u`: the points' projections onto the plane normal to `u`
//! have a least enclosing circle (centre `c`, radius `r0`); with the axis through `c` and
//! point `i` at height `s_i` and distance `rho_i` from it, a capsule of radius `r >= r0`
//! holds point `i` when its segment `[a, b]` (heights) comes within
//! `w_i = sqrt(r^2 - rho_i^2)` of `s_i`, so the shortest segment is
//! `a = min_i (s_i + w_i)`, `b = max_i (s_i - w_i)` (a single point when `a >= b`), and
//! the volume `pi r^2 (b - a) + 4/3 pi r^3` is minimised over `r` by a grid and a golden
//! section.

use super::distance::SweptSphere;
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, Unit, Vector2, Vector3};
use std::f64::consts::PI;

/// The most capsules one link gets.
pub const MAX_CAPSULES: usize = 3;
/// One capsule more is taken only when it cuts the summed volume by this fraction: a
/// second capsule always cuts a little, and every body costs each tick its pairs.
pub const GAIN_FOR_ONE_MORE: f64 = 0.2;
/// What the computed radius gets on top of the farthest vertex (m): 0.1 nm, far below
/// any distance the damper keeps, so a vertex is never outside by the last bit.
const RADIUS_PAD: f64 = 1e-10;

/// A triangle, vertices in the link's frame (m).
pub type Triangle = [Vector3<f64>; 3];

/// A link's fitted capsules and how they were chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    pub capsules: Vec<SweptSphere>,
    /// Their summed volume (m^3), the quantity minimised.
    pub volume: f64,
}

/// The capsules (1 to [`MAX_CAPSULES`]) that hold every triangle of `mesh`; `None` for an
/// empty mesh or one with a non-finite vertex.
pub fn fit(mesh: &[Triangle]) -> Option<Fit> {
    if mesh.is_empty() || mesh.iter().flatten().any(|v| !v.iter().all(|x| x.is_finite())) {
        return None;
    }
    let all: Vec<Vector3<f64>> = mesh.iter().flatten().copied().collect();
    let axis = principal_axes(&all).0[0];
    let mut order: Vec<usize> = (0..mesh.len()).collect();
    let key = |t: &Triangle| (t[0] + t[1] + t[2]).dot(&axis);
    order.sort_by(|&i, &j| key(&mesh[i]).total_cmp(&key(&mesh[j])));
    // The sorted triangles in buckets; a group is a run of buckets. The searches run on
    // each bucket's extreme points (a sample of its hull, which is what a capsule must
    // hold); the chosen capsules' radii are then computed from every vertex.
    let n = mesh.len();
    let nb = BUCKETS.min(n);
    let edge: Vec<usize> = (0..=nb).map(|k| n * k / nb).collect();
    let vertices = |b0: usize, b1: usize| -> Vec<Vector3<f64>> {
        let mut pts: Vec<Vector3<f64>> = order[edge[b0]..edge[b1]].iter().flat_map(|&i| mesh[i]).collect();
        dedup(&mut pts);
        pts
    };
    let extremes: Vec<Vec<Vector3<f64>>> = (0..nb).map(|b| hull_sample(vertices(b, b + 1))).collect();
    let reduced = |b0: usize, b1: usize| -> Vec<Vector3<f64>> {
        let mut pts: Vec<Vector3<f64>> = extremes[b0..b1].concat();
        dedup(&mut pts);
        pts
    };
    let fit_runs = |cuts: &[usize], thorough: bool| -> Fit {
        let fits: Vec<(SweptSphere, f64)> = cuts
            .windows(2)
            .map(|w| {
                let (mut c, _) = best_capsule(&reduced(w[0], w[1]), thorough);
                if thorough {
                    c.radius = vertices(w[0], w[1])
                        .iter()
                        .map(|p| segment_distance(p, &c.a, &c.b))
                        .fold(0.0, f64::max)
                        + RADIUS_PAD;
                }
                (c, capsule_volume(&c))
            })
            .collect();
        Fit {
            volume: fits.iter().map(|f| f.1).sum(),
            capsules: fits.into_iter().map(|f| f.0).collect(),
        }
    };
    let mut best = fit_runs(&[0, nb], true);
    // Two groups split at any bucket edge, three at every other one; each split compared
    // by a quick search (the three principal axes), the best one fitted thoroughly.
    for parts in 2..=MAX_CAPSULES.min(nb) {
        let step = parts - 1;
        let inner: Vec<usize> = (step..nb).step_by(step).collect();
        let cuts: Vec<Vec<usize>> = match parts {
            2 => inner.iter().map(|&i| vec![0, i, nb]).collect(),
            _ => inner
                .iter()
                .flat_map(|&i| {
                    inner
                        .iter()
                        .filter(move |&&j| j > i)
                        .map(move |&j| vec![0, i, j, nb])
                })
                .collect(),
        };
        let chosen = cuts
            .iter()
            .map(|c| (c, fit_runs(c, false).volume))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((cut, _)) = chosen else { break };
        let r = fit_runs(cut, true);
        if r.volume <= (1.0 - GAIN_FOR_ONE_MORE) * best.volume {
            best = r;
        } else {
            break;
        }
    }
    Some(best)
}

/// Buckets of the sorted triangles (the finest split of a link's mesh into capsules).
const BUCKETS: usize = 20;
/// Directions a bucket's hull is sampled in.
const HULL_DIRECTIONS: usize = 96;

/// The points extreme in each of [`HULL_DIRECTIONS`] directions spread over the sphere
/// (a Fibonacci spiral): a subset of the hull's vertices that steers the search; all the
/// points when there are fewer.
fn hull_sample(pts: Vec<Vector3<f64>>) -> Vec<Vector3<f64>> {
    if pts.len() <= HULL_DIRECTIONS {
        return pts;
    }
    let golden = PI * (3.0 - 5f64.sqrt());
    let mut out: Vec<Vector3<f64>> = (0..HULL_DIRECTIONS)
        .filter_map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / HULL_DIRECTIONS as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f64;
            let d = Vector3::new(r * phi.cos(), r * phi.sin(), z);
            pts.iter().copied().max_by(|a, b| a.dot(&d).total_cmp(&b.dot(&d)))
        })
        .collect();
    dedup(&mut out);
    out
}

fn capsule_volume(c: &SweptSphere) -> f64 {
    PI * c.radius * c.radius * (c.b - c.a).norm() + 4.0 / 3.0 * PI * c.radius.powi(3)
}

/// Sorts and removes repeated points (a mesh repeats each vertex in every triangle that
/// has it).
fn dedup(pts: &mut Vec<Vector3<f64>>) {
    let bits = |p: &Vector3<f64>| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
    pts.sort_by_key(bits);
    pts.dedup_by_key(|p| bits(p));
}

/// The eigenvectors of the points' covariance, largest spread first, and the centroid.
pub(super) fn principal_axes(pts: &[Vector3<f64>]) -> ([Vector3<f64>; 3], Vector3<f64>) {
    let mean = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let cov = pts.iter().fold(Matrix3::zeros(), |m, p| {
        let d = p - mean;
        m + d * d.transpose()
    });
    let e = SymmetricEigen::new(cov);
    let mut idx = [0, 1, 2];
    idx.sort_by(|&i, &j| e.eigenvalues[j].total_cmp(&e.eigenvalues[i]));
    (idx.map(|i| e.eigenvectors.column(i).into_owned()), mean)
}

/// The least-volume capsule over the candidate axes that holds every point, and its
/// volume. Candidates: the three principal axes, and when `thorough` the first tilted by
/// 8 and 16 degrees toward the other two both ways (a mesh's spread need not lie along
/// its best axis).
fn best_capsule(pts: &[Vector3<f64>], thorough: bool) -> (SweptSphere, f64) {
    let (e, _) = principal_axes(pts);
    let mut axes = e.to_vec();
    for other in [e[1], e[2]].into_iter().filter(|_| thorough) {
        let turn = Unit::new_normalize(e[0].cross(&other));
        for deg in [-16.0f64, -8.0, 8.0, 16.0] {
            axes.push(Rotation3::from_axis_angle(&turn, deg.to_radians()) * e[0]);
        }
    }
    axes.iter()
        .map(|u| capsule_along(pts, &u.normalize()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or_else(|| capsule_along(pts, &Vector3::z()))
}

/// The least-volume capsule with its axis along unit `u` that holds every point (module
/// doc), with its radius recomputed from the points, and its volume.
fn capsule_along(pts: &[Vector3<f64>], u: &Vector3<f64>) -> (SweptSphere, f64) {
    let (v, w) = across(u);
    let flat: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.dot(&v), p.dot(&w))).collect();
    let (centre, r0) = enclosing_circle(&flat);
    let rho: Vec<f64> = flat.iter().map(|q| (q - centre).norm()).collect();
    let s: Vec<f64> = pts.iter().map(|p| p.dot(u)).collect();
    let span = |r: f64| -> (f64, f64) {
        let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
        for (si, ri) in s.iter().zip(&rho) {
            let wi = (r * r - ri * ri).max(0.0).sqrt();
            a = a.min(si + wi);
            b = b.max(si - wi);
        }
        (a, b)
    };
    let volume = |r: f64| {
        let (a, b) = span(r);
        PI * r * r * (b - a).max(0.0) + 4.0 / 3.0 * PI * r * r * r
    };
    let (lo, hi) = s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |m, x| {
        (m.0.min(*x), m.1.max(*x))
    });
    let reach = 0.5 * (hi - lo) + r0;
    // A grid denser near r0 (where the least volume usually is), then a golden section
    // between the best grid point's neighbours.
    const GRID: usize = 16;
    let at = |j: usize| r0 + (reach - r0) * (j as f64 / (GRID - 1) as f64).powi(2);
    let best_j = (0..GRID)
        .min_by(|&i, &j| volume(at(i)).total_cmp(&volume(at(j))))
        .unwrap_or(0);
    let (mut x0, mut x1) = (at(best_j.saturating_sub(1)), at((best_j + 1).min(GRID - 1)));
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut m0, mut m1) = (x1 - g * (x1 - x0), x0 + g * (x1 - x0));
    let (mut v0, mut v1) = (volume(m0), volume(m1));
    for _ in 0..20 {
        if v0 <= v1 {
            (x1, m1, v1) = (m1, m0, v0);
            m0 = x1 - g * (x1 - x0);
            v0 = volume(m0);
        } else {
            (x0, m0, v0) = (m0, m1, v1);
            m1 = x0 + g * (x1 - x0);
            v1 = volume(m1);
        }
    }
    let r = if volume(0.5 * (x0 + x1)) <= volume(at(best_j)) {
        0.5 * (x0 + x1)
    } else {
        at(best_j)
    };
    let (a, b) = span(r);
    let (a, b) = if a < b {
        (a, b)
    } else {
        (0.5 * (a + b), 0.5 * (a + b))
    };
    let foot = v * centre.x + w * centre.y;
    let mut cap = SweptSphere {
        a: foot + u * a,
        b: foot + u * b,
        radius: 0.0,
    };
    cap.radius = pts
        .iter()
        .map(|p| segment_distance(p, &cap.a, &cap.b))
        .fold(0.0, f64::max)
        + RADIUS_PAD;
    let vol = capsule_volume(&cap);
    (cap, vol)
}

/// Two unit vectors that make `(u, v, w)` a right-handed orthonormal frame, for unit `u`.
pub(super) fn across(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let v = u.cross(&helper).normalize();
    (v, u.cross(&v))
}

/// Distance from `p` to the segment `[a, b]`.
pub fn segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let d = b - a;
    let len2 = d.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + d * t)).norm()
}

/// The least circle that holds every point (Welzl's algorithm, iterative, on a fixed
/// pseudo-random order: expected linear time, and the same answer every run).
fn enclosing_circle(pts: &[Vector2<f64>]) -> (Vector2<f64>, f64) {
    let mut p = pts.to_vec();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    for i in (1..p.len()).rev() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        p.swap(i, (state % (i as u64 + 1)) as usize);
    }
    // A point counts as inside within a relative tolerance; the capsule's radius is
    // recomputed from the points afterwards, so this only steers the search.
    let inside = |c: &(Vector2<f64>, f64), q: &Vector2<f64>| (q - c.0).norm() <= c.1 * (1.0 + 1e-12) + 1e-15;
    let Some(&first) = p.first() else {
        return (Vector2::zeros(), 0.0);
    };
    let mut c = (first, 0.0);
    for i in 1..p.len() {
        if inside(&c, &p[i]) {
            continue;
        }
        c = (p[i], 0.0);
        for j in 0..i {
            if inside(&c, &p[j]) {
                continue;
            }
            c = ((p[i] + p[j]) / 2.0, (p[i] - p[j]).norm() / 2.0);
            for k in 0..j {
                if !inside(&c, &p[k]) {
                    c = circumcircle(&p[i], &p[j], &p[k]);
                }
            }
        }
    }
    c
}

/// The circle through three points; for (nearly) collinear ones, the circle on the two
/// farthest apart.
fn circumcircle(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>) -> (Vector2<f64>, f64) {
    let (ab, ac) = (b - a, c - a);
    let d = 2.0 * (ab.x * ac.y - ab.y * ac.x);
    if d.abs() <= 1e-300 {
        let pairs = [(a, b), (a, c), (b, c)];
        let (p, q) = pairs
            .into_iter()
            .max_by(|x, y| (x.0 - x.1).norm().total_cmp(&(y.0 - y.1).norm()))
            .unwrap_or((a, b));
        return ((p + q) / 2.0, (p - q).norm() / 2.0);
    }
    let (b2, c2) = (ab.norm_squared(), ac.norm_squared());
    let centre = Vector2::new(ac.y * b2 - ab.y * c2, ab.x * c2 - ac.x * b2) / d;
    (a + centre, centre.norm())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed box mesh (12 triangles) of half-sizes `h` at `centre`.
    fn box_mesh(h: Vector3<f64>, centre: Vector3<f64>) -> Vec<Triangle> {
        let corner = |i: usize| {
            centre
                + Vector3::new(
                    if i & 1 == 0 { -h.x } else { h.x },
                    if i & 2 == 0 { -h.y } else { h.y },
                    if i & 4 == 0 { -h.z } else { h.z },
                )
        };
        let faces = [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ];
        faces
            .iter()
            .flat_map(|f| {
                [
                    [corner(f[0]), corner(f[1]), corner(f[2])],
                    [corner(f[0]), corner(f[2]), corner(f[3])],
                ]
            })
            .collect()
    }

    fn holds_every_vertex(fit: &Fit, mesh: &[Triangle]) -> bool {
        mesh.iter().all(|t| {
            fit.capsules
                .iter()
                .any(|c| t.iter().all(|v| segment_distance(v, &c.a, &c.b) <= c.radius))
        })
    }

    #[test]
    fn a_long_box_gets_one_capsule_along_its_length_that_holds_every_vertex() {
        let mesh = box_mesh(Vector3::new(0.02, 0.02, 0.2), Vector3::new(0.1, 0.0, 0.3));
        let f = fit(&mesh).unwrap();
        assert_eq!(f.capsules.len(), 1, "{f:?}");
        assert!(holds_every_vertex(&f, &mesh));
        let c = &f.capsules[0];
        // The cross-section's enclosing circle is the half-diagonal 0.02 sqrt 2; the
        // length then trades against the radius, within a few per cent of the corners.
        assert!((c.radius - 0.02 * 2f64.sqrt()).abs() < 2e-3, "{c:?}");
        assert!(((c.b - c.a).normalize().z.abs() - 1.0).abs() < 1e-6, "{c:?}");
    }

    #[test]
    fn an_l_shaped_mesh_gets_two_capsules_each_holding_whole_triangles() {
        let mut mesh = box_mesh(Vector3::new(0.2, 0.02, 0.02), Vector3::new(0.2, 0.0, 0.0));
        mesh.extend(box_mesh(
            Vector3::new(0.02, 0.02, 0.2),
            Vector3::new(0.42, 0.0, 0.2),
        ));
        let f = fit(&mesh).unwrap();
        assert!(f.capsules.len() >= 2, "{f:?}");
        assert!(holds_every_vertex(&f, &mesh));
        let single = best_capsule(&mesh.iter().flatten().copied().collect::<Vec<_>>(), true).1;
        assert!(
            f.volume <= (1.0 - GAIN_FOR_ONE_MORE) * single,
            "{} vs {single}",
            f.volume
        );
    }

    #[test]
    fn random_meshes_are_held_whole_and_their_excess_is_measured_on_the_surface() {
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..20 {
            let mesh: Vec<Triangle> = (0..60)
                .map(|_| {
                    let c = Vector3::new(next() * 0.4, next() * 0.1, next() * 0.1);
                    [0, 1, 2].map(|_| c + Vector3::new(next(), next(), next()) * 0.05)
                })
                .collect();
            let f = fit(&mesh).unwrap();
            assert!(holds_every_vertex(&f, &mesh), "{f:?}");
            // Every point of every triangle (its vertices and a grid inside) is held.
            for t in &mesh {
                for (i, j) in [(1.0, 0.0), (0.3, 0.3), (0.5, 0.5), (0.1, 0.8)] {
                    let p = t[0] + (t[1] - t[0]) * i + (t[2] - t[0]) * j * (1.0 - i).max(0.0);
                    assert!(
                        f.capsules
                            .iter()
                            .any(|c| segment_distance(&p, &c.a, &c.b) <= c.radius)
                    );
                }
            }
            let (mean, worst) = crate::collision::excess::excess(&f.capsules, &mesh);
            assert!(mean >= 0.0 && mean <= worst && worst < 0.5, "{mean} {worst}");
        }
    }

    #[test]
    fn an_empty_mesh_or_a_nan_vertex_has_no_fit() {
        assert!(fit(&[]).is_none());
        let mut mesh = box_mesh(Vector3::repeat(0.1), Vector3::zeros());
        mesh[3][1].y = f64::NAN;
        assert!(fit(&mesh).is_none());
    }
}
