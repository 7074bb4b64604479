//! What a configuration says of the robot's body and its cell, built once and read-only
//! after: the swept spheres on each link (in the frame of the joint that moves them), the
//! pairs of them to check, the obstacles and the tool's keep-in box, and the velocity
//! damper's parameters.
//!
//! Invariant: built at configuration time only (the `Vec`s are never resized after);
//! every value here is finite and validated by `config` (radii and extents positive,
//! normals unit, `0 <= security < influence`, `gain > 0`).

use super::distance::{OrientedBox, SweptSphere};
use nalgebra::Vector3;

/// The most bodies a robot may have: enough for two or three per link of an 8-joint arm.
pub const MAX_BODIES: usize = 32;
/// The most obstacles `collision.obstacles` may configure.
pub const MAX_CONFIGURED_OBSTACLES: usize = 16;
/// The most obstacles the cell holds at run time: the configured static ones and a full
/// obstacle table (`contract::MAX_OBSTACLE_ENTRIES`).
pub const MAX_OBSTACLES: usize = 32;

/// The velocity damper's parameters. A pair at distance `d` may close at most at
///
/// `v(d) = min(gain (d - d_s) / (d_i - d_s), v_b(d))`, and not at all once `d <= d_s`,
///
/// where `v_b(d)` is the speed from which braking at `deceleration`, after the output
/// stage's lag `T`, stops exactly at `d_s`: `v_b^2 / (2 a) + v_b T = d - d_s`. The first
/// term is the classic velocity damper (Faverjon and Tournassoud), active within `d_i`;
/// the second makes a fast approach start braking before `d_i` where it must: a pair is
/// constrained within `d_i`, or within its stopping distance from `d_s` at the speed the
/// previous rates move it, whichever is farther.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DamperParams {
    /// `d_i` (m): pairs farther apart are not constrained, unless approaching fast.
    pub influence: f64,
    /// `d_s` (m): the distance the damper keeps.
    pub security: f64,
    /// `xi` (m/s): the approach speed allowed at the influence distance.
    pub gain: f64,
    /// `a` (m/s^2): the deceleration the braking term assumes of any point of the robot.
    pub deceleration: f64,
}

impl DamperParams {
    /// These parameters with a link's own `(influence, security)` distances, if any.
    #[inline(always)]
    pub fn with_distances(&self, d: Option<(f64, f64)>) -> Self {
        match d {
            Some((influence, security)) => Self {
                influence,
                security,
                ..*self
            },
            None => *self,
        }
    }

    /// The largest closing speed allowed at distance `d` (m/s, >= 0), after an output
    /// lag of `lag` s, braking at `a` (at most `deceleration`).
    #[inline]
    pub fn allowed(&self, d: f64, lag: f64, a: f64) -> f64 {
        let gap = (d - self.security).max(0.0);
        let line = self.gain * gap / (self.influence - self.security);
        let a = a.min(self.deceleration).max(1e-9);
        let brake = a * ((lag * lag + 2.0 * gap / a).sqrt() - lag);
        line.min(brake)
    }

    /// The distance from `d_s` within which a pair closing at `speed` must be
    /// constrained: its braking distance after the lag, and at least `d_i`.
    #[inline]
    pub fn reach(&self, speed: f64, lag: f64) -> f64 {
        let stop = self.security + speed * speed / (2.0 * self.deceleration) + speed * lag;
        stop.max(self.influence)
    }
}

/// A link of the chain that can carry bodies.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// The URDF link name (`link1`.. for a DH table, `base` for its base).
    pub name: String,
    /// The joint whose motion carries the link (its index); `None` for the base and the
    /// links fixed to it.
    pub carrier: Option<usize>,
}

/// One swept sphere fixed to a link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Index into [`BodyModel::links`].
    pub link: usize,
    /// The joint whose moving frame `shape` is expressed in (the link's carrier); `None`:
    /// the base frame.
    pub carrier: Option<usize>,
    /// The segment and radius, in the carrier's moving frame (z along the joint axis, as
    /// `kinematics::Chain` stores it) or the base frame.
    pub shape: SweptSphere,
}

/// The robot's body: links, their swept spheres, and the pairs of bodies checked for
/// self-collision.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BodyModel {
    pub links: Vec<Link>,
    pub bodies: Vec<Body>,
    /// Each body's shape in its link's own frame, as the URDF or the TOML gave it
    /// (`in_link[i]` for `bodies[i]`), for `check --json` and other tools that draw or
    /// check the body; the tick uses `bodies`, in the carriers' moving frames.
    pub in_link: Vec<SweptSphere>,
    /// Per link, its own `(influence, security)` distances (`[[collision.links]]`, each
    /// resolved against the section's), or `None`: the section's. `distances[l]` for
    /// `links[l]`; empty when no link has its own.
    pub distances: Vec<Option<(f64, f64)>>,
    /// Body index pairs `(i, j)`, `i < j`: bodies on links moved by joints at least two
    /// apart, minus the pairs `collision.allowed` lists.
    pub self_pairs: Vec<(u16, u16)>,
    /// `collision.allowed`, as configured (for `collision --suggest` to extend).
    pub allowed: Vec<(String, String)>,
    /// Where each link's bodies came from, for `check`: `(link index, source)`.
    pub sources: Vec<(usize, BodySource)>,
    /// For each link whose bodies were fitted to its meshes: `(link index, the fit's
    /// report)` (which meshes, how many capsules, the excess over the mesh).
    pub fit_notes: Vec<(usize, String)>,
}

impl BodyModel {
    /// Body `i`'s link's own `(influence, security)` distances, if it has them.
    #[inline(always)]
    pub fn distances_of(&self, i: usize) -> Option<(f64, f64)> {
        let link = self.bodies.get(i)?.link;
        self.distances.get(link).copied().flatten()
    }
}

/// Where a link's bodies came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodySource {
    /// The URDF's `<collision>` elements.
    Urdf,
    /// `[[collision.bodies]]` in the TOML (which replace the URDF's for that link).
    Toml,
    /// Capsules fitted to the link's collision meshes (at load, or kept in the TOML from
    /// `collision --fit`).
    Fitted,
}

impl BodySource {
    pub fn as_str(self) -> &'static str {
        match self {
            BodySource::Urdf => "URDF <collision>",
            BodySource::Toml => "[[collision.bodies]]",
            BodySource::Fitted => "fitted to the URDF's <collision> meshes",
        }
    }
}

/// The shape of an obstacle, in the base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ObstacleShape {
    /// A sphere or a capsule.
    Swept(SweptSphere),
    /// `{x : normal . (x - point) <= 0}`: a table, a wall, a virtual wall. `normal` is unit
    /// and points into the free side.
    HalfSpace {
        point: Vector3<f64>,
        normal: Vector3<f64>,
    },
    Box(OrientedBox),
}

impl ObstacleShape {
    pub fn kind(&self) -> &'static str {
        match self {
            ObstacleShape::Swept(s) if s.a == s.b => "sphere",
            ObstacleShape::Swept(_) => "capsule",
            ObstacleShape::HalfSpace { .. } => "halfspace",
            ObstacleShape::Box(_) => "box",
        }
    }
}

/// One obstacle of the cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    pub shape: ObstacleShape,
    /// The damper's parameters for the pairs with this obstacle.
    pub params: DamperParams,
    /// The obstacle gave its own influence or security distance: those win over a link's
    /// own (`BodyModel::distances`); otherwise the link's apply to its bodies' pairs.
    pub own_distances: bool,
}

/// The tool point's keep-in box (base frame), each face a virtual wall.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
}

/// Everything the collision layer knows: the body, the cell, the parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CollisionModel {
    pub body: BodyModel,
    pub obstacles: Vec<Obstacle>,
    /// `collision.obstacles[].name`, in the same order.
    pub obstacle_names: Vec<String>,
    /// `collision.obstacles[].dynamic`, in the same order: replaced by the first
    /// obstacle table (the obstacles service).
    pub obstacle_dynamic: Vec<bool>,
    pub workspace: Option<Workspace>,
    /// The damper's parameters for self-collision pairs and the workspace, and the
    /// default of every obstacle.
    pub params: DamperParams,
    /// What loading skipped (mesh geometry), for `check` and the daemon's log.
    pub warnings: Vec<String>,
}

impl Default for DamperParams {
    fn default() -> Self {
        DEFAULT_PARAMS
    }
}

/// The shipped defaults: constrained within 10 cm, kept 2 cm apart, approaching at most
/// 0.5 m/s at 10 cm (so the distance decays with a time constant of 0.16 s), braking at
/// 1 m/s^2 from a faster approach (a tenth of g: what the jerk-limited output stage
/// gives a point of the shipped arms along one line even near a singularity, measured
/// in tests/integration/collision.rs).
pub const DEFAULT_PARAMS: DamperParams = DamperParams {
    influence: 0.10,
    security: 0.02,
    gain: 0.5,
    deceleration: 1.0,
};

impl CollisionModel {
    /// Whether anything is checked: the workspace box, or bodies and something for them
    /// to meet.
    pub fn is_on(&self) -> bool {
        self.workspace.is_some()
            || (!self.body.bodies.is_empty()
                && (!self.body.self_pairs.is_empty() || !self.obstacles.is_empty()))
    }

    /// Body `i`'s name for reports: `link#k` (the k-th body of the link).
    pub fn body_name(&self, i: usize) -> String {
        let Some(b) = self.body.bodies.get(i) else {
            return format!("body {i}");
        };
        let k = self.body.bodies[..i].iter().filter(|o| o.link == b.link).count();
        format!("{}#{k}", self.body.links[b.link].name)
    }
}
