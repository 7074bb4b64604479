//! The demo's watch over the cell: for every obstacle (the configuration's and the
//! scenario's, as published), the smallest distance to any moving body of the robot at
//! every joint state the simulator published, by the exact queries (no broad phase), and
//! the samples that came inside the obstacle's security distance.

use crate::collision::distance::{swept_box, swept_halfspace, swept_swept};
use crate::collision::{Obstacle, ObstacleShape, SweptSphere};
use crate::config::Config;
use crate::kinematics::JointVec;

/// A sample this far inside `d_s` counts as a violation (m): the jerk-limited output lags
/// the damper's target by a few ticks at the end of an approach (0.15 m/s * 2 ms = 0.3 mm
/// at the scenario's speeds), and the simulator integrates the rates once per tick.
pub const VIOLATION_TOL_M: f64 = 1.0e-3;

/// One obstacle's figures over the run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ObstacleReport {
    pub name: String,
    /// "configured" or "published" (the scenario's, on the obstacles service).
    pub source: String,
    pub security_distance_m: f64,
    /// The smallest distance of any moving body to it (m; negative: overlapping).
    pub min_distance_m: f64,
    /// Joint states with a distance below `security_distance_m - VIOLATION_TOL_M`.
    pub violations: u64,
}

/// The obstacles watched and their figures so far.
pub struct CellWatch {
    obstacles: Vec<Obstacle>,
    reports: Vec<ObstacleReport>,
}

impl CellWatch {
    /// The configured obstacles and `published` (name, obstacle), in that order.
    pub fn new(config: &Config, published: Vec<(String, Obstacle)>) -> Self {
        let m = config.collision();
        let configured = m.obstacle_names.iter().cloned().zip(m.obstacles.iter().copied());
        let mut obstacles = Vec::new();
        let mut reports = Vec::new();
        for (source, (name, o)) in configured
            .map(|c| ("configured", c))
            .chain(published.into_iter().map(|p| ("published", p)))
        {
            reports.push(ObstacleReport {
                name,
                source: source.into(),
                security_distance_m: o.params.security,
                min_distance_m: f64::INFINITY,
                violations: 0,
            });
            obstacles.push(o);
        }
        Self { obstacles, reports }
    }

    /// One joint state.
    pub fn sample(&mut self, config: &Config, q: &JointVec) {
        let m = config.collision();
        let f = config.robot().chain.moving_frames(q);
        let bodies: Vec<SweptSphere> = m
            .body
            .bodies
            .iter()
            .filter_map(|b| {
                let c = b.carrier?;
                Some(SweptSphere {
                    a: f.rot[c] * b.shape.a + f.pos[c],
                    b: f.rot[c] * b.shape.b + f.pos[c],
                    radius: b.shape.radius,
                })
            })
            .collect();
        for (o, r) in self.obstacles.iter().zip(&mut self.reports) {
            let d = bodies
                .iter()
                .map(|b| match &o.shape {
                    ObstacleShape::Swept(s) => swept_swept(b, s).distance,
                    ObstacleShape::HalfSpace { point, normal } => swept_halfspace(b, point, normal).distance,
                    ObstacleShape::Box(bx) => swept_box(b, bx).distance,
                })
                .fold(f64::INFINITY, f64::min);
            r.min_distance_m = r.min_distance_m.min(d);
            if d < o.params.security - VIOLATION_TOL_M {
                r.violations += 1;
            }
        }
    }

    pub fn finish(self) -> Vec<ObstacleReport> {
        self.reports
    }
}
