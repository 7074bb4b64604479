//! The robot's body and its cell: swept spheres fixed to the links, obstacles and virtual
//! walls in the base frame, the distances between them at a configuration, and the
//! velocity damper that keeps them apart.
//!
//! - [`distance`]: the closed-form distance of a swept sphere to each kind of shape.
//! - [`model`]: what a configuration describes: bodies per link, obstacles, the pairs to
//!   check, the damper's parameters; built once, read-only after.
//! - [`world`]: one configuration evaluated: every pair's distance (after a bounding-sphere
//!   broad phase) and, for the pairs within the influence distance, the damper rows.
//! - [`damper`]: the least change of the joint rates that satisfies every row.
//!
//! Invariant: no allocation, no clock, no I/O per evaluation (the model is built at
//! configuration time); fixed capacities ([`MAX_ROWS`] rows a tick); finite inputs give
//! finite outputs.

pub mod damper;
pub mod distance;
pub mod excess;
pub mod fit;
pub mod model;
pub mod world;

pub use damper::{DamperOutcome, project};
pub use distance::{Contact, OrientedBox, SweptSphere};
pub use model::{Body, BodyModel, CollisionModel, DamperParams, Obstacle, ObstacleShape, Workspace};
pub use world::{Evaluation, OutputMotion, PairRef, Row, evaluate, evaluate_at};

/// The most damper rows one tick solves: the most urgent contacts within reach (the least
/// slack between the closing speed the previous rates give and the speed allowed), so a
/// pair closing fast is never crowded out by near pairs that hold still. A near pair gives
/// up to five rows (its closest points and the capsules' ends).
pub const MAX_ROWS: usize = 16;
