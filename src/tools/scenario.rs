//! Scripted command streams ("scenarios"), as data: TOML files in `config/scenarios/`
//! (embedded, so `servoloop demo --scenario NAME` works anywhere) or any file a user
//! writes. The format is documented in `config/scenarios/README.md`.
//!
//! A scenario is a command rate and a list of segments played back to back; the
//! [`Scenario::command_at`] function says what to publish at time `t` (pure).

use crate::config::ConfigError;
use crate::contract::{
    MAX_OBSTACLE_ENTRIES, OBSTACLE_BOX, OBSTACLE_CAPSULE, OBSTACLE_SPHERE, ObstacleEntry, TwistFrame,
};
use crate::kinematics::MAX_DOF;
use serde::Deserialize;
use std::path::Path;

/// The built-in scenarios: (name, TOML text).
pub const BUILTIN: &[(&str, &str)] = &[
    ("tour", include_str!("../../config/scenarios/tour.toml")),
    ("line", include_str!("../../config/scenarios/line.toml")),
    ("circle", include_str!("../../config/scenarios/circle.toml")),
    (
        "tool_rotation",
        include_str!("../../config/scenarios/tool_rotation.toml"),
    ),
    (
        "wrist_singularity",
        include_str!("../../config/scenarios/wrist_singularity.toml"),
    ),
    ("shoulder", include_str!("../../config/scenarios/shoulder.toml")),
    (
        "joint_limit",
        include_str!("../../config/scenarios/joint_limit.toml"),
    ),
    ("timeout", include_str!("../../config/scenarios/timeout.toml")),
    ("garbage", include_str!("../../config/scenarios/garbage.toml")),
    ("pose", include_str!("../../config/scenarios/pose.toml")),
    // The cell through the obstacles service: a table and a box, for any arm with a body.
    ("table", include_str!("../../config/scenarios/table.toml")),
    // The shipped robots' own tours (their TOMLs' `[demo] scenario`).
    ("ur5e_tour", include_str!("../../config/scenarios/ur5e_tour.toml")),
    (
        "panda_tour",
        include_str!("../../config/scenarios/panda_tour.toml"),
    ),
    (
        "iiwa14_tour",
        include_str!("../../config/scenarios/iiwa14_tour.toml"),
    ),
];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    #[serde(default)]
    description: String,
    command_rate_hz: f64,
    #[serde(default)]
    initial_joints: Option<Vec<f64>>,
    segments: Vec<RawSegment>,
    /// Obstacles the demo publishes on the obstacles service before the first segment.
    #[serde(default)]
    obstacles: Vec<RawObstacle>,
}

/// A scenario's obstacle: a name and one shape, its points relative to the tool point at
/// the scenario's start (base axes, m), so one scenario fits every robot.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    name: String,
    sphere: Option<RawSphere>,
    capsule: Option<RawCapsule>,
    #[serde(rename = "box")]
    cuboid: Option<RawBox>,
    halfspace: Option<RawHalfSpace>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSphere {
    center: [f64; 3],
    radius: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCapsule {
    a: [f64; 3],
    b: [f64; 3],
    radius: f64,
}

/// Axis-aligned in the base frame.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    center: [f64; 3],
    size: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHalfSpace {
    point: [f64; 3],
    normal: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSegment {
    name: String,
    kind: String,
    duration: f64,
    #[serde(default)]
    frame: Option<String>,
    #[serde(default)]
    linear: Option<[f64; 3]>,
    #[serde(default)]
    angular: Option<[f64; 3]>,
    #[serde(default)]
    radius: Option<f64>,
    #[serde(default)]
    period: Option<f64>,
    #[serde(default)]
    plane: Option<String>,
    #[serde(default)]
    velocity: Option<Vec<f64>>,
    #[serde(default)]
    offset: Option<[f64; 3]>,
    #[serde(default)]
    rotation: Option<[f64; 3]>,
    #[serde(default)]
    rate_hz: Option<f64>,
    #[serde(default)]
    noise: Option<f64>,
}

/// What a segment publishes.
#[derive(Clone, Debug, PartialEq)]
pub enum SegmentKind {
    /// A constant twist of the tool point (m/s, rad/s) in `frame`.
    Twist { frame: TwistFrame, twist: [f64; 6] },
    /// The tool point on a circle in a base-frame plane, constant orientation.
    Circle {
        radius: f64,
        period: f64,
        axes: (usize, usize),
    },
    /// A constant joint jog (rad/s).
    Jog { velocity: [f64; MAX_DOF] },
    /// A zero twist, kept fresh.
    Hold,
    /// Nothing at all: the command times out.
    Silence,
    /// Twists with a NaN in them.
    Nan,
    /// Jogs with a `dof` one larger than the robot's.
    WrongDof,
    /// A pose target relative to the tool pose at the segment's start (base frame):
    /// `offset` (m) plus `velocity * t` (m/s), orientation turned by the rotation vector
    /// `rotation` (rad); published at `rate_hz`, its position with Gaussian noise of
    /// standard deviation `noise` (m), as a camera would stream it.
    Pose {
        offset: [f64; 3],
        rotation: [f64; 3],
        velocity: [f64; 3],
        rate_hz: f64,
        noise: f64,
    },
}

impl SegmentKind {
    /// The kind's name in a scenario file (`kind = "..."`), for reports.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Twist { .. } => "twist",
            Self::Circle { .. } => "circle",
            Self::Jog { .. } => "jog",
            Self::Hold => "hold",
            Self::Silence => "silence",
            Self::Nan => "nan",
            Self::WrongDof => "wrong_dof",
            Self::Pose { .. } => "pose",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub name: String,
    /// Start time within the scenario (s).
    pub start: f64,
    pub duration: f64,
    pub kind: SegmentKind,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub command_rate_hz: f64,
    /// Start configuration for the simulator (rad), if the scenario needs one.
    pub initial_joints: Option<Vec<f64>>,
    pub segments: Vec<Segment>,
    /// Obstacles to publish on the obstacles service before the first segment: names and
    /// entries whose points are relative to the tool point at the start (see
    /// [`ScenarioObstacle::placed`]).
    pub obstacles: Vec<ScenarioObstacle>,
}

/// One of a scenario's obstacles, checked as the daemon checks a table's entries.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioObstacle {
    pub name: String,
    pub entry: ObstacleEntry,
}

impl ScenarioObstacle {
    /// The entry with its points moved by `origin` (the tool point at the start, m).
    pub fn placed(&self, origin: [f64; 3]) -> ObstacleEntry {
        let mut e = self.entry;
        let points: &[usize] = match e.kind {
            OBSTACLE_CAPSULE => &[0, 3],
            _ => &[0],
        };
        for &at in points {
            for k in 0..3 {
                e.params[at + k] += origin[k];
            }
        }
        e
    }
}

/// A scenario obstacle's entry, checked: `(key under obstacles[i], reason)` otherwise.
fn obstacle_entry(o: &RawObstacle) -> Result<ObstacleEntry, (String, String)> {
    let e = match (&o.sphere, &o.capsule, &o.cuboid, &o.halfspace) {
        (Some(s), None, None, None) => ObstacleEntry::sphere(0, s.center, s.radius),
        (None, Some(c), None, None) => ObstacleEntry::capsule(0, c.a, c.b, c.radius),
        (None, None, Some(b), None) => ObstacleEntry::cuboid(0, b.center, b.size, [0.0, 0.0, 0.0, 1.0]),
        (None, None, None, Some(h)) => ObstacleEntry::halfspace(0, h.point, h.normal),
        _ => {
            return Err((
                String::new(),
                "give exactly one of `sphere`, `capsule`, `box` and `halfspace`".into(),
            ));
        }
    };
    crate::servo::step::entry_obstacle(&e, &Default::default())
        .map(|_| e)
        .map_err(|r| (format!(".{}", shape_key(&e)), r.to_string()))
}

fn shape_key(e: &ObstacleEntry) -> &'static str {
    match e.kind {
        OBSTACLE_SPHERE => "sphere",
        OBSTACLE_CAPSULE => "capsule",
        OBSTACLE_BOX => "box",
        _ => "halfspace",
    }
}

/// One command to publish.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    Twist {
        frame: TwistFrame,
        twist: [f64; 6],
    },
    Jog {
        dof_offset: u32,
        velocity: [f64; MAX_DOF],
    },
    /// The pose target (relative to the segment's start pose, noise-free) sampled at the
    /// segment's `slot`-th publication; the caller publishes once per new slot and adds
    /// the noise.
    Pose {
        segment: usize,
        slot: u64,
        offset: [f64; 3],
        rotation: [f64; 3],
        noise: f64,
    },
}

impl Scenario {
    /// A built-in scenario by name, or a file.
    pub fn load(name_or_path: &str) -> Result<Self, ConfigError> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_toml(text, &format!("<built-in scenario {name_or_path}>"));
        }
        let path = Path::new(name_or_path);
        let text =
            crate::config::read_bounded(path, crate::config::MAX_CONFIG_BYTES).map_err(|e| ConfigError {
                file: name_or_path.to_string(),
                key: "(file)".into(),
                reason: format!(
                    "{e} (built-in scenarios: {})",
                    BUILTIN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
                ),
            })?;
        Self::from_toml(&text, name_or_path)
    }

    pub fn from_toml(text: &str, file: &str) -> Result<Self, ConfigError> {
        let err = |key: String, reason: String| ConfigError {
            file: file.to_string(),
            key,
            reason,
        };
        let de =
            toml::Deserializer::parse(text).map_err(|e| err("(syntax)".into(), e.message().to_string()))?;
        let raw: RawScenario = serde_path_to_error::deserialize(de)
            .map_err(|e| err(e.path().to_string(), e.inner().message().to_string()))?;
        let rate = raw.command_rate_hz;
        if !(rate.is_finite() && (1.0..=1000.0).contains(&rate)) {
            return Err(err(
                "command_rate_hz".into(),
                format!("must be within 1..=1000 Hz, got {rate}"),
            ));
        }
        if raw.segments.is_empty() {
            return Err(err("segments".into(), "needs at least one segment".into()));
        }
        let mut segments = Vec::new();
        let mut start = 0.0;
        for (i, s) in raw.segments.into_iter().enumerate() {
            let key = |f: &str| format!("segments[{i}].{f}");
            if !(s.duration.is_finite() && s.duration > 0.0) {
                return Err(err(key("duration"), format!("must be > 0 s, got {}", s.duration)));
            }
            let mut kind = segment_kind(&s).map_err(|(k, reason)| err(key(k), reason))?;
            // A pose segment without its own rate publishes at the scenario's.
            if let SegmentKind::Pose { rate_hz, .. } = &mut kind
                && *rate_hz == 0.0
            {
                *rate_hz = rate;
            }
            segments.push(Segment {
                name: s.name,
                start,
                duration: s.duration,
                kind,
            });
            start += s.duration;
        }
        if raw.obstacles.len() > MAX_OBSTACLE_ENTRIES {
            return Err(err(
                "obstacles".into(),
                format!(
                    "at most {MAX_OBSTACLE_ENTRIES} (one obstacle table), got {}",
                    raw.obstacles.len()
                ),
            ));
        }
        let mut obstacles = Vec::new();
        for (i, o) in raw.obstacles.iter().enumerate() {
            let entry = obstacle_entry(o).map_err(|(k, reason)| err(format!("obstacles[{i}]{k}"), reason))?;
            let id = i as u32;
            obstacles.push(ScenarioObstacle {
                name: o.name.clone(),
                entry: ObstacleEntry { id, ..entry },
            });
        }
        Ok(Self {
            name: raw.name,
            description: raw.description,
            command_rate_hz: rate,
            initial_joints: raw.initial_joints,
            segments,
            obstacles,
        })
    }

    pub fn duration(&self) -> f64 {
        self.segments.last().map(|s| s.start + s.duration).unwrap_or(0.0)
    }

    /// The segment in force at `t` (s), if any.
    pub fn segment_at(&self, t: f64) -> Option<(usize, &Segment)> {
        self.segments
            .iter()
            .enumerate()
            .find(|(_, s)| t >= s.start && t < s.start + s.duration)
    }

    /// What to publish at `t` (s): `None` in a silent segment or after the end.
    pub fn command_at(&self, t: f64) -> Option<Command> {
        let (index, seg) = self.segment_at(t)?;
        let tau = t - seg.start;
        Some(match &seg.kind {
            SegmentKind::Twist { frame, twist } => Command::Twist {
                frame: *frame,
                twist: *twist,
            },
            SegmentKind::Circle { radius, period, axes } => {
                let w = 2.0 * std::f64::consts::PI / period;
                let mut twist = [0.0; 6];
                twist[axes.0] = -radius * w * (w * tau).sin();
                twist[axes.1] = radius * w * (w * tau).cos();
                Command::Twist {
                    frame: TwistFrame::Base,
                    twist,
                }
            }
            SegmentKind::Jog { velocity } => Command::Jog {
                dof_offset: 0,
                velocity: *velocity,
            },
            SegmentKind::Hold => Command::Twist {
                frame: TwistFrame::Base,
                twist: [0.0; 6],
            },
            SegmentKind::Silence => return None,
            SegmentKind::Nan => Command::Twist {
                frame: TwistFrame::Base,
                twist: [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            },
            SegmentKind::WrongDof => Command::Jog {
                dof_offset: 1,
                velocity: [0.0; MAX_DOF],
            },
            SegmentKind::Pose {
                offset,
                rotation,
                velocity,
                rate_hz,
                noise,
            } => {
                let slot = (tau * rate_hz).floor() as u64;
                let at = slot as f64 / rate_hz;
                Command::Pose {
                    segment: index,
                    slot,
                    offset: std::array::from_fn(|i| offset[i] + velocity[i] * at),
                    rotation: *rotation,
                    noise: *noise,
                }
            }
        })
    }

    /// A pose segment's target at `t` without noise (relative to its start pose), for
    /// judging the tracking: `None` outside pose segments.
    pub fn pose_target_at(&self, t: f64) -> Option<([f64; 3], [f64; 3])> {
        match self.command_at(t)? {
            Command::Pose { offset, rotation, .. } => Some((offset, rotation)),
            _ => None,
        }
    }
}

/// A segment's error: the field (under `segments[i]`) and the reason.
type Invalid = (&'static str, String);

/// What a segment does, checked.
fn segment_kind(s: &RawSegment) -> Result<SegmentKind, Invalid> {
    let finite3 = |f: &'static str, v: Option<[f64; 3]>| -> Result<[f64; 3], Invalid> {
        let v = v.unwrap_or([0.0; 3]);
        if v.iter().all(|x| x.is_finite()) {
            Ok(v)
        } else {
            Err((f, "must be finite".into()))
        }
    };
    Ok(match s.kind.as_str() {
        "twist" => {
            let frame = match s.frame.as_deref().unwrap_or("base") {
                "base" => TwistFrame::Base,
                "tool" => TwistFrame::Tool,
                other => {
                    return Err(("frame", format!("must be \"base\" or \"tool\", got {other:?}")));
                }
            };
            let l = finite3("linear", s.linear)?;
            let a = finite3("angular", s.angular)?;
            SegmentKind::Twist {
                frame,
                twist: [l[0], l[1], l[2], a[0], a[1], a[2]],
            }
        }
        "circle" => {
            let radius = s.radius.unwrap_or(0.0);
            let period = s.period.unwrap_or(0.0);
            if !(radius.is_finite() && radius > 0.0) {
                return Err(("radius", format!("must be > 0 m, got {radius}")));
            }
            if !(period.is_finite() && period > 0.0) {
                return Err(("period", format!("must be > 0 s, got {period}")));
            }
            let axes = match s.plane.as_deref().unwrap_or("xy") {
                "xy" => (0, 1),
                "xz" => (0, 2),
                "yz" => (1, 2),
                other => {
                    return Err(("plane", format!("must be xy, xz or yz, got {other:?}")));
                }
            };
            SegmentKind::Circle { radius, period, axes }
        }
        "jog" => {
            let v = s.velocity.clone().unwrap_or_default();
            if v.is_empty() || v.len() > MAX_DOF || !v.iter().all(|x| x.is_finite()) {
                return Err(("velocity", format!("needs 1 to {MAX_DOF} finite rates (rad/s)")));
            }
            let mut velocity = [0.0; MAX_DOF];
            velocity[..v.len()].copy_from_slice(&v);
            SegmentKind::Jog { velocity }
        }
        "pose" => {
            let offset = finite3("offset", s.offset)?;
            let rotation = finite3("rotation", s.rotation)?;
            let velocity = match &s.velocity {
                None => [0.0; 3],
                Some(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => [v[0], v[1], v[2]],
                Some(_) => {
                    return Err((
                        "velocity",
                        "a pose segment's velocity is 3 finite values (m/s)".into(),
                    ));
                }
            };
            let rate_hz = s.rate_hz.unwrap_or(0.0);
            if s.rate_hz.is_some() && !(rate_hz.is_finite() && (1.0..=1000.0).contains(&rate_hz)) {
                return Err(("rate_hz", format!("must be within 1..=1000 Hz, got {rate_hz}")));
            }
            let noise = s.noise.unwrap_or(0.0);
            if !(noise.is_finite() && noise >= 0.0) {
                return Err(("noise", format!("must be >= 0 m, got {noise}")));
            }
            SegmentKind::Pose {
                offset,
                rotation,
                velocity,
                rate_hz,
                noise,
            }
        }
        "hold" => SegmentKind::Hold,
        "silence" => SegmentKind::Silence,
        "nan" => SegmentKind::Nan,
        "wrong_dof" => SegmentKind::WrongDof,
        other => {
            return Err((
                "kind",
                format!(
                    "must be one of twist, circle, jog, pose, hold, silence, nan, wrong_dof; got {other:?}"
                ),
            ));
        }
    })
}
