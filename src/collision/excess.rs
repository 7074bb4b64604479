//! How far a link's fitted capsules reach beyond its mesh ([`super::fit`]'s report): the
//! distance from points spread over the capsules' surface to the nearest triangle.

use super::distance::SweptSphere;
use super::fit::{Triangle, across, principal_axes, segment_distance};
use nalgebra::Vector3;
use std::f64::consts::PI;

/// How far a link's capsules reach beyond its mesh: at points spread over the surface
/// of their union (each capsule's surface where no other capsule of the link covers
/// it), the distance to the nearest triangle. `(mean, worst)` (m).
pub fn excess(capsules: &[SweptSphere], mesh: &[Triangle]) -> (f64, f64) {
    // Each triangle's bounding sphere, sorted by the centre's height along one axis: a
    // triangle whose sphere is farther than the nearest so far cannot be nearer, and
    // neither can any beyond it in height once the height difference alone is (the
    // scan from the sample's height outward stops there).
    let axis = principal_axes(&mesh.iter().flatten().copied().collect::<Vec<_>>()).0[0];
    let mut spheres: Vec<(f64, Vector3<f64>, f64, usize)> = mesh
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let c = (t[0] + t[1] + t[2]) / 3.0;
            (
                c.dot(&axis),
                c,
                t.iter().map(|v| (v - c).norm()).fold(0.0, f64::max),
                k,
            )
        })
        .collect();
    spheres.sort_by(|a, b| a.0.total_cmp(&b.0));
    let widest = spheres.iter().map(|s| s.2).fold(0.0, f64::max);
    let nearest = |p: &Vector3<f64>| {
        let h = p.dot(&axis);
        let start = spheres.partition_point(|s| s.0 < h);
        let mut best = f64::INFINITY;
        let mut visit = |s: &(f64, Vector3<f64>, f64, usize)| {
            if (h - s.0).abs() - widest >= best {
                return false;
            }
            if (p - s.1).norm() - s.2 < best {
                best = best.min((p - closest_on_triangle(p, &mesh[s.3])).norm());
            }
            true
        };
        for s in &spheres[start..] {
            if !visit(s) {
                break;
            }
        }
        for s in spheres[..start].iter().rev() {
            if !visit(s) {
                break;
            }
        }
        best
    };
    let mut sum = 0.0;
    let mut worst: f64 = 0.0;
    let mut count = 0usize;
    for (ci, c) in capsules.iter().enumerate() {
        for p in surface_points(c, 400) {
            let covered = capsules
                .iter()
                .enumerate()
                .any(|(cj, o)| cj != ci && segment_distance(&p, &o.a, &o.b) < o.radius * (1.0 - 1e-9));
            if covered {
                continue;
            }
            let d = nearest(&p);
            sum += d;
            worst = worst.max(d);
            count += 1;
        }
    }
    (if count > 0 { sum / count as f64 } else { 0.0 }, worst)
}

/// About `n` points on a capsule's surface: a Fibonacci spiral on the sphere, its two
/// halves moved to the segment's ends, and rings along the cylinder between.
fn surface_points(c: &SweptSphere, n: usize) -> Vec<Vector3<f64>> {
    let d = c.b - c.a;
    let len = d.norm();
    let u = if len > 0.0 { d / len } else { Vector3::z() };
    let (v, w) = across(&u);
    let golden = PI * (3.0 - 5f64.sqrt());
    let mut out = Vec::with_capacity(2 * n);
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let phi = golden * i as f64;
        let dir = u * z + v * (r * phi.cos()) + w * (r * phi.sin());
        let end = if z >= 0.0 { c.b } else { c.a };
        out.push(end + dir * c.radius);
    }
    let rings = ((len / c.radius.max(1e-6)) * 4.0).ceil().min(200.0) as usize;
    for k in 1..rings {
        let base = c.a + d * (k as f64 / rings as f64);
        for m in 0..24 {
            let phi = 2.0 * PI * m as f64 / 24.0;
            out.push(base + (v * phi.cos() + w * phi.sin()) * c.radius);
        }
    }
    out
}

/// The point of triangle `t` nearest `p` (Ericson, Real-Time Collision Detection, 5.1.5:
/// the Voronoi region of a vertex, an edge or the face).
pub fn closest_on_triangle(p: &Vector3<f64>, t: &Triangle) -> Vector3<f64> {
    let (a, b, c) = (t[0], t[1], t[2]);
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if denom.abs() <= f64::MIN_POSITIVE {
        // A degenerate (zero-area) triangle not caught above: its nearest vertex.
        return [a, b, c]
            .into_iter()
            .min_by(|x, y| (p - x).norm().total_cmp(&(p - y).norm()))
            .unwrap_or(a);
    }
    a + ab * (vb / denom) + ac * (vc / denom)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_point_of_a_triangle_is_in_each_voronoi_region() {
        let t = [Vector3::zeros(), Vector3::x(), Vector3::y()];
        let near = |p: Vector3<f64>| closest_on_triangle(&p, &t);
        assert_eq!(near(Vector3::new(-1.0, -1.0, 0.5)), t[0]);
        assert_eq!(near(Vector3::new(2.0, -0.1, 0.0)), t[1]);
        assert_eq!(near(Vector3::new(0.25, 0.25, 3.0)), Vector3::new(0.25, 0.25, 0.0));
        assert!((near(Vector3::new(0.5, -2.0, 0.0)) - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-15);
        assert!((near(Vector3::new(1.0, 1.0, 0.0)) - Vector3::new(0.5, 0.5, 0.0)).norm() < 1e-15);
    }
}
