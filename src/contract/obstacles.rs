//! The obstacles service (contract version 7): the cell's dynamic obstacles, as a
//! perception process sees them, in one fixed-capacity table. The newest table replaces
//! the previous one (and the obstacles the configuration marks `dynamic`); the
//! configured static obstacles stay. docs/ipc-contract.md, "Obstacles".

use iceoryx2::prelude::ZeroCopySend;

/// Entries an [`ObstacleTable`] holds.
pub const MAX_OBSTACLE_ENTRIES: usize = 16;

/// [`ObstacleEntry::kind`]: the wire values. 0 is an unused slot.
pub const OBSTACLE_NONE: u32 = 0;
/// `params = [cx, cy, cz, radius]`.
pub const OBSTACLE_SPHERE: u32 = 1;
/// `params = [ax, ay, az, bx, by, bz, radius]`: the segment a-b swept by the radius.
pub const OBSTACLE_CAPSULE: u32 = 2;
/// `params = [cx, cy, cz, sx, sy, sz, qx, qy, qz, qw]`: centre, full extents along the
/// box's own axes, and its orientation as a unit quaternion (the box's axes in the base
/// frame).
pub const OBSTACLE_BOX: u32 = 3;
/// `params = [px, py, pz, nx, ny, nz]`: a point on the plane and the normal into the free
/// side (any length above 1e-9; normalised). The obstacle is the other side.
pub const OBSTACLE_HALFSPACE: u32 = 4;

/// One obstacle of a table, base frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::ObstacleEntry")]
#[repr(C)]
pub struct ObstacleEntry {
    /// `OBSTACLE_*`.
    pub kind: u32,
    /// 1: checked; 0: kept in its slot but not checked (a tracked object out of the
    /// cell). Any other value is rejected.
    pub enabled: u32,
    /// The publisher's own code for the object (a tracker id): not interpreted; the
    /// status reports the slot index, which the publisher maps back.
    pub id: u32,
    pub reserved: u32,
    /// The shape's parameters (see `OBSTACLE_*`); unused entries zero.
    pub params: [f64; 10],
    /// The damper's influence and security distances for this obstacle (m), or both
    /// zero for the configured `[collision]` ones. Otherwise `0 <= security < influence
    /// <= 2`.
    pub influence_distance: f64,
    pub security_distance: f64,
}

/// The dynamic obstacles: `count` entries from the start of `entries`, the rest zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("servoloop::ObstacleTable")]
#[repr(C)]
pub struct ObstacleTable {
    /// Increases by one per table; a decrease means the publisher restarted.
    pub seq: u64,
    /// When the scene was perceived (CLOCK_MONOTONIC ns); a table from the future is
    /// rejected as any input. A table does not time out: the obstacles stay until the
    /// next one (an empty table clears them).
    pub stamp_ns: u64,
    /// Valid entries, at most [`MAX_OBSTACLE_ENTRIES`].
    pub count: u32,
    pub reserved: u32,
    pub entries: [ObstacleEntry; MAX_OBSTACLE_ENTRIES],
}

impl ObstacleEntry {
    /// A sphere at `center` (m) of `radius` (m), enabled, with the configured distances.
    pub fn sphere(id: u32, center: [f64; 3], radius: f64) -> Self {
        let mut params = [0.0; 10];
        params[..3].copy_from_slice(&center);
        params[3] = radius;
        Self::with(OBSTACLE_SPHERE, id, params)
    }
    /// A capsule: segment `a`-`b`, `radius` (m).
    pub fn capsule(id: u32, a: [f64; 3], b: [f64; 3], radius: f64) -> Self {
        let mut params = [0.0; 10];
        params[..3].copy_from_slice(&a);
        params[3..6].copy_from_slice(&b);
        params[6] = radius;
        Self::with(OBSTACLE_CAPSULE, id, params)
    }
    /// A box: `center`, full extents `size` (m), orientation `[x, y, z, w]`.
    pub fn cuboid(id: u32, center: [f64; 3], size: [f64; 3], orientation: [f64; 4]) -> Self {
        let mut params = [0.0; 10];
        params[..3].copy_from_slice(&center);
        params[3..6].copy_from_slice(&size);
        params[6..].copy_from_slice(&orientation);
        Self::with(OBSTACLE_BOX, id, params)
    }
    /// A half-space: `point` on the plane, `normal` into the free side.
    pub fn halfspace(id: u32, point: [f64; 3], normal: [f64; 3]) -> Self {
        let mut params = [0.0; 10];
        params[..3].copy_from_slice(&point);
        params[3..6].copy_from_slice(&normal);
        Self::with(OBSTACLE_HALFSPACE, id, params)
    }
    fn with(kind: u32, id: u32, params: [f64; 10]) -> Self {
        Self {
            kind,
            enabled: 1,
            id,
            params,
            ..Self::default()
        }
    }
}

impl ObstacleTable {
    /// A table of `entries` (at most [`MAX_OBSTACLE_ENTRIES`]; the rest are dropped).
    pub fn new(seq: u64, stamp_ns: u64, entries: &[ObstacleEntry]) -> Self {
        let n = entries.len().min(MAX_OBSTACLE_ENTRIES);
        let mut t = Self {
            seq,
            stamp_ns,
            count: n as u32,
            ..Self::default()
        };
        t.entries[..n].copy_from_slice(&entries[..n]);
        t
    }
}
