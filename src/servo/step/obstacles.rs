//! The obstacles service's tables -> the cell's obstacles: every entry checked (the
//! configuration's bounds, the input channels' reasons), converted to the collision
//! layer's shapes, and swapped in without allocating. The cell is the configured static
//! obstacles, in configuration order, then the table's enabled entries in slot order; a
//! table replaces the previous one and the obstacles configured `dynamic`.
//!
//! Invariant: a table is taken whole or not at all; no allocation (the obstacle list has
//! room for `MAX_OBSTACLES`, the origins are an array), no panic on any input.

use super::Servo;
use crate::collision::model::{
    DamperParams, MAX_CONFIGURED_OBSTACLES, MAX_OBSTACLES, Obstacle, ObstacleShape,
};
use crate::collision::{OrientedBox, PairRef, SweptSphere};
use crate::contract::{
    Channel, MAX_OBSTACLE_ENTRIES, OBSTACLE_BOX, OBSTACLE_CAPSULE, OBSTACLE_HALFSPACE, OBSTACLE_SPHERE,
    ObstacleEntry, ObstacleTable, PairKind, RejectReason,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// The largest coordinate, radius or extent of a published obstacle (m): the
/// configuration's bound on lengths.
const MAX_LENGTH_M: f64 = crate::config::ranges::bounds::LENGTH_M;
/// The largest influence distance a table may give (m), as the configuration's.
const MAX_INFLUENCE_M: f64 = 2.0;
/// How far a box's quaternion may be from unit norm, as a pose command's.
const QUATERNION_TOLERANCE: f64 = 1e-3;

// The configured obstacles (config refuses more than MAX_CONFIGURED_OBSTACLES) and a full
// table always fit in the room the servo reserves: taking a table never allocates.
const _: () = assert!(MAX_CONFIGURED_OBSTACLES + MAX_OBSTACLE_ENTRIES <= MAX_OBSTACLES);

/// Where each obstacle of the cell came from, for the status: the configuration (its
/// index in `collision.obstacles`) or the newest table (its slot).
#[derive(Clone, Debug)]
pub(super) struct Cell {
    /// The configured obstacles and whether each is `dynamic` (replaced by a table).
    configured: Vec<(Obstacle, bool)>,
    /// `origin[k]` for obstacle `k` of the collision model's list.
    origin: [(PairKind, u16); MAX_OBSTACLES],
    /// The table in force: its seq (0: none) and enabled entries.
    pub table_seq: u64,
    pub dynamic: u32,
}

impl Cell {
    pub(super) fn new(model: Option<&crate::collision::CollisionModel>) -> Self {
        let mut origin = [(PairKind::Obstacle, 0u16); MAX_OBSTACLES];
        for (k, o) in origin.iter_mut().enumerate() {
            o.1 = k as u16;
        }
        Self {
            configured: model.map_or_else(Vec::new, |m| {
                m.obstacles
                    .iter()
                    .copied()
                    .zip(m.obstacle_dynamic.iter().copied())
                    .collect()
            }),
            origin,
            table_seq: 0,
            dynamic: 0,
        }
    }
}

/// Why [`Servo::set_obstacles`] refused a list.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SetObstaclesError {
    #[error("the robot has no body model to check obstacles against")]
    NoBody,
    #[error("{0} obstacles, more than the {MAX_OBSTACLES} the cell holds")]
    TooMany(usize),
}

/// Every value finite and within `MAX_LENGTH_M`.
fn lengths(v: &[f64]) -> Result<(), RejectReason> {
    if v.iter().any(|x| !x.is_finite()) {
        return Err(RejectReason::NonFinite);
    }
    if v.iter().any(|x| x.abs() > MAX_LENGTH_M) {
        return Err(RejectReason::OutOfRange);
    }
    Ok(())
}

/// A radius or extent: above zero (a zero one is degenerate).
fn positive(x: f64) -> Result<f64, RejectReason> {
    if x > 0.0 {
        Ok(x)
    } else {
        Err(RejectReason::BadShape)
    }
}

/// One table entry as an obstacle; `None` for an entry that is not enabled.
pub fn entry_obstacle(e: &ObstacleEntry, defaults: &DamperParams) -> Result<Option<Obstacle>, RejectReason> {
    let p = &e.params;
    lengths(p)?;
    let v = |i: usize| Vector3::new(p[i], p[i + 1], p[i + 2]);
    let shape = match e.kind {
        OBSTACLE_SPHERE => ObstacleShape::Swept(SweptSphere {
            a: v(0),
            b: v(0),
            radius: positive(p[3])?,
        }),
        OBSTACLE_CAPSULE => ObstacleShape::Swept(SweptSphere {
            a: v(0),
            b: v(3),
            radius: positive(p[6])?,
        }),
        OBSTACLE_BOX => {
            for k in 3..6 {
                positive(p[k])?;
            }
            let q = Quaternion::new(p[9], p[6], p[7], p[8]);
            if (q.norm() - 1.0).abs() > QUATERNION_TOLERANCE {
                return Err(RejectReason::BadQuaternion);
            }
            ObstacleShape::Box(OrientedBox {
                center: v(0),
                rotation: UnitQuaternion::from_quaternion(q)
                    .to_rotation_matrix()
                    .into_inner(),
                half: v(3) * 0.5,
            })
        }
        OBSTACLE_HALFSPACE => {
            let n = v(3);
            let len = n.norm();
            if len <= 1e-9 {
                return Err(RejectReason::BadShape);
            }
            ObstacleShape::HalfSpace {
                point: v(0),
                normal: n / len,
            }
        }
        _ => return Err(RejectReason::BadShape),
    };
    let (i, s) = (e.influence_distance, e.security_distance);
    if !i.is_finite() || !s.is_finite() {
        return Err(RejectReason::NonFinite);
    }
    let params = if i == 0.0 && s == 0.0 {
        *defaults
    } else if i > MAX_INFLUENCE_M {
        return Err(RejectReason::OutOfRange);
    } else if !(0.0 <= s && s < i) {
        return Err(RejectReason::BadShape);
    } else {
        DamperParams {
            influence: i,
            security: s,
            ..*defaults
        }
    };
    match e.enabled {
        0 => Ok(None),
        1 => Ok(Some(Obstacle {
            shape,
            params,
            own_distances: !(i == 0.0 && s == 0.0),
        })),
        _ => Err(RejectReason::BadShape),
    }
}

impl Servo {
    /// Takes the newest obstacle table (the obstacles service), received at `now_ns`:
    /// checked whole, then its enabled entries replace the previous table's (and the
    /// configured `dynamic` obstacles). A bad table is rejected and counted on the
    /// obstacles channel (INVALID_INPUT until a good one), and the cell stays as it was.
    pub fn offer_obstacles(&mut self, table: &ObstacleTable, now_ns: u64) -> Result<(), RejectReason> {
        let checked = self.check_obstacles(table, now_ns);
        let parsed = match checked {
            Ok(p) => p,
            Err(r) => {
                self.reject(Channel::Obstacles, r);
                return Err(r);
            }
        };
        let Some(model) = self.collision.as_mut() else {
            // check_obstacles refused this already; kept total all the same.
            return Err(RejectReason::ObstaclesRefused);
        };
        model.obstacles.clear();
        let mut n = 0;
        for (k, (o, dynamic)) in self.cell.configured.iter().enumerate() {
            if !dynamic {
                model.obstacles.push(*o);
                self.cell.origin[n] = (PairKind::Obstacle, k as u16);
                n += 1;
            }
        }
        let mut enabled = 0;
        for (slot, o) in parsed.iter().enumerate() {
            if let Some(o) = o {
                model.obstacles.push(*o);
                self.cell.origin[n] = (PairKind::DynamicObstacle, slot as u16);
                n += 1;
                enabled += 1;
            }
        }
        self.note_seq(Channel::Obstacles, table.seq);
        self.invalid[Channel::Obstacles.index()] = false;
        self.counters.obstacle_tables += 1;
        self.cell.table_seq = table.seq;
        self.cell.dynamic = enabled;
        Ok(())
    }

    fn check_obstacles(
        &self,
        table: &ObstacleTable,
        now_ns: u64,
    ) -> Result<[Option<Obstacle>; MAX_OBSTACLE_ENTRIES], RejectReason> {
        self.check_stamp(table.stamp_ns, now_ns)?;
        let model = self
            .collision
            .as_ref()
            .filter(|m| !m.body.bodies.is_empty())
            .ok_or(RejectReason::ObstaclesRefused)?;
        let count = table.count as usize;
        if count > MAX_OBSTACLE_ENTRIES {
            return Err(RejectReason::OutOfRange);
        }
        let mut parsed = [None; MAX_OBSTACLE_ENTRIES];
        for (p, e) in parsed.iter_mut().zip(&table.entries[..count]) {
            *p = entry_obstacle(e, &model.params)?;
        }
        Ok(parsed)
    }

    /// Replaces the cell's obstacles (the configured ones, or the previous table) with
    /// `obstacles`, already validated, each reported as a configured obstacle of its index.
    /// Allocates nothing: the list has room for `MAX_OBSTACLES`. Refused (the cell
    /// unchanged) with more than that, or without a body model to check them against.
    pub fn set_obstacles(&mut self, obstacles: &[Obstacle]) -> Result<(), SetObstaclesError> {
        let Some(model) = self.collision.as_mut().filter(|m| !m.body.bodies.is_empty()) else {
            return Err(SetObstaclesError::NoBody);
        };
        if obstacles.len() > MAX_OBSTACLES {
            return Err(SetObstaclesError::TooMany(obstacles.len()));
        }
        model.obstacles.clear();
        model.obstacles.extend_from_slice(obstacles);
        for (k, o) in self.cell.origin.iter_mut().enumerate() {
            *o = (PairKind::Obstacle, k as u16);
        }
        Ok(())
    }

    /// The status's collision fields for the latest tick: distance, pair kind, body, other
    /// (docs/ipc-contract.md, versions 6 and 7). (-1, none) when collision checking is
    /// off; [`MIN_DISTANCE_NONE`](crate::contract::MIN_DISTANCE_NONE) when no pair was
    /// near enough to be measured.
    pub fn collision_fields(&self) -> (f64, PairKind, u32, u32) {
        let Some(r) = self.collision_report().filter(|_| self.collision_on()) else {
            return (-1.0, PairKind::None, 0, 0);
        };
        let d = if r.min_distance.is_finite() {
            r.min_distance
        } else {
            crate::contract::MIN_DISTANCE_NONE
        };
        match r.min_pair {
            None => (d, PairKind::None, 0, 0),
            Some(PairRef::Bodies(a, b)) => (d, PairKind::SelfCollision, a.into(), b.into()),
            Some(PairRef::Obstacle(a, o)) => {
                let (kind, index) = self
                    .cell
                    .origin
                    .get(usize::from(o))
                    .copied()
                    .unwrap_or((PairKind::Obstacle, o));
                (d, kind, a.into(), index.into())
            }
            Some(PairRef::Workspace(axis, upper)) => {
                (d, PairKind::Workspace, 0, 2 * u32::from(axis) + u32::from(upper))
            }
        }
    }

    /// The obstacle table in force: its seq (0: none) and how many of its entries are
    /// checked.
    pub fn obstacle_table(&self) -> (u64, u32) {
        (self.cell.table_seq, self.cell.dynamic)
    }
}
