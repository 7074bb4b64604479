//! URDF -> the servo's chain: the path from a base link to a tip link, its movable joints
//! in path order, fixed joints folded into the transforms, and the limits URDF carries.
//!
//! Parsing is `urdf-rs`'s; everything the servo relies on is checked here, and each
//! problem is one [`UrdfError`] naming the element (`joint "name"` or `link "name"`) and
//! the reason, which `config` turns into a `ConfigError` naming the URDF file (exit 2).
//! The `<collision>` elements of the links on the path are read for the body model
//! (`UrdfLink`); visual, inertial, gazebo and transmission elements are not read.

use crate::kinematics::{JointKind, JointSpec, MAX_DOF};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::{BTreeMap, BTreeSet};

/// One problem in a URDF: the element it is about and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UrdfError {
    /// `joint "name"`, `link "name"` or `(file)` / `(xml)`.
    pub element: String,
    pub reason: String,
}

fn joint_err(name: &str, reason: impl Into<String>) -> UrdfError {
    UrdfError {
        element: format!("joint {name:?}"),
        reason: reason.into(),
    }
}

fn link_err(name: &str, reason: impl Into<String>) -> UrdfError {
    UrdfError {
        element: format!("link {name:?}"),
        reason: reason.into(),
    }
}

/// A movable joint on the path, with the limits the URDF gives.
#[derive(Clone, Debug, PartialEq)]
pub struct UrdfJoint {
    pub name: String,
    pub spec: JointSpec,
    /// `continuous`: no position bound.
    pub continuous: bool,
    /// `<limit lower upper>` (rad or m); infinite for continuous joints.
    pub lower: f64,
    pub upper: f64,
    /// `<limit velocity>` (rad/s or m/s); `None` when absent or not positive (an override
    /// in the TOML must then give one).
    pub velocity: Option<f64>,
    /// `<limit acceleration>` of URDF 1.2, when finite and positive.
    pub acceleration: Option<f64>,
}

/// The chain a URDF describes between two links.
#[derive(Clone, Debug, PartialEq)]
pub struct UrdfChain {
    /// `<robot name>`.
    pub robot_name: String,
    pub base_link: String,
    pub tip_link: String,
    pub joints: Vec<UrdfJoint>,
    /// Pose of the tip link in the last movable joint's frame (fixed joints composed).
    pub tip: Isometry3<f64>,
    /// Fixed joints on the path (folded into the transforms).
    pub folded: Vec<String>,
    /// Joints not on the path (fingers, sensors, other branches).
    pub ignored: Vec<String>,
    /// The links on the path, base first, with where each is carried and its
    /// `<collision>` elements.
    pub links: Vec<UrdfLink>,
}

/// A link on the path: which movable joint carries it and its collision geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct UrdfLink {
    pub name: String,
    /// Index of the movable joint whose child frame carries it (`None`: the base, or a
    /// link fixed to it).
    pub carrier: Option<usize>,
    /// The link's frame in the carrier's child-link frame (or the base link's frame):
    /// the fixed joints since the carrier, composed.
    pub in_carrier: Isometry3<f64>,
    /// `<collision>` elements: origin (in the link frame) and geometry.
    pub collisions: Vec<(Isometry3<f64>, UrdfGeometry)>,
}

/// A `<collision><geometry>` (m).
#[derive(Clone, Debug, PartialEq)]
pub enum UrdfGeometry {
    Sphere {
        radius: f64,
    },
    /// Along the link frame's z, centred on the origin.
    Cylinder {
        radius: f64,
        length: f64,
    },
    Capsule {
        radius: f64,
        length: f64,
    },
    Box {
        size: [f64; 3],
    },
    /// A mesh file (`package://`, `file://` or relative), its vertices scaled by `scale`.
    Mesh {
        filename: String,
        scale: [f64; 3],
    },
}

impl UrdfGeometry {
    fn of(g: &urdf_rs::Geometry) -> Self {
        match g {
            urdf_rs::Geometry::Sphere { radius } => Self::Sphere { radius: *radius },
            urdf_rs::Geometry::Cylinder { radius, length } => Self::Cylinder {
                radius: *radius,
                length: *length,
            },
            urdf_rs::Geometry::Capsule { radius, length } => Self::Capsule {
                radius: *radius,
                length: *length,
            },
            urdf_rs::Geometry::Box { size } => Self::Box { size: size.0 },
            urdf_rs::Geometry::Mesh { filename, scale } => Self::Mesh {
                filename: filename.clone(),
                scale: scale.as_ref().map_or([1.0; 3], |s| s.0),
            },
        }
    }
}

fn finite3(name: &str, what: &str, v: &[f64; 3]) -> Result<Vector3<f64>, UrdfError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::from(*v))
    } else {
        Err(joint_err(name, format!("{what} must be finite, got {v:?}")))
    }
}

fn origin(j: &urdf_rs::Joint) -> Result<Isometry3<f64>, UrdfError> {
    let xyz = finite3(&j.name, "origin xyz", &j.origin.xyz.0)?;
    let max = super::ranges::bounds::LENGTH_M;
    if xyz.amax() > max {
        return Err(joint_err(
            &j.name,
            format!(
                "origin xyz must be within {max} m on each axis (a larger offset is a unit error), got {xyz:?}",
                xyz = j.origin.xyz.0
            ),
        ));
    }
    let rpy = finite3(&j.name, "origin rpy", &j.origin.rpy.0)?;
    // URDF rpy: roll about fixed x, then pitch about fixed y, then yaw about fixed z,
    // R = Rz(yaw) Ry(pitch) Rx(roll): nalgebra's `from_euler_angles` is exactly that.
    Ok(Isometry3::from_parts(
        Translation3::from(xyz),
        UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z),
    ))
}

/// Elements nested deeper than this are refused before parsing: a URDF needs six levels
/// (robot, link, collision, geometry, mesh), vendor extensions a few more, and the parser
/// recurses per level (20,000 levels overflow its stack).
pub const MAX_XML_DEPTH: usize = 64;

/// One streaming pass over the XML before the parser sees it (quick-xml's reader, which
/// keeps no tree and does not recurse): the nesting within [`MAX_XML_DEPTH`], and the
/// root element `<robot>`.
fn prescan(text: &str) -> Result<(), UrdfError> {
    use quick_xml::events::Event;
    let xml_err = |reason: String| UrdfError {
        element: "(xml)".into(),
        reason,
    };
    let mut reader = quick_xml::Reader::from_str(text);
    let mut depth = 0usize;
    let mut root_seen = false;
    loop {
        let event = reader.read_event().map_err(|e| {
            xml_err(format!(
                "not a readable URDF: malformed XML at byte {}: {e}",
                reader.buffer_position()
            ))
        })?;
        let (name, opens) = match &event {
            Event::Start(e) => (e.name(), true),
            Event::Empty(e) => (e.name(), false),
            Event::End(_) => {
                depth = depth.saturating_sub(1);
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        if depth == 0 {
            if root_seen {
                return Err(xml_err("more than one root element".into()));
            }
            root_seen = true;
            if name.as_ref() != b"robot" {
                return Err(xml_err(format!(
                    "not a URDF: the root element is <{}>, a URDF's is <robot>",
                    String::from_utf8_lossy(name.as_ref())
                )));
            }
        }
        if opens {
            depth += 1;
            if depth > MAX_XML_DEPTH {
                return Err(xml_err(format!(
                    "elements nested more than {MAX_XML_DEPTH} deep (at byte {}): not a robot description",
                    reader.buffer_position()
                )));
            }
        }
    }
    if !root_seen {
        return Err(xml_err("no root element: the file is empty or not XML".into()));
    }
    Ok(())
}

/// Refuses a cycle of joints in linear time: each link is walked up from at most once, a
/// walk stopping at the first link already known to reach a root.
fn check_acyclic<'a>(
    links: &BTreeSet<&'a str>,
    parent: impl Fn(&'a str) -> Option<&'a str>,
) -> Result<(), UrdfError> {
    // 1: on the current walk; 2: reaches a root.
    let mut mark: BTreeMap<&str, u8> = BTreeMap::new();
    let mut walk = Vec::new();
    for &start in links {
        let mut link = start;
        loop {
            match mark.get(link) {
                Some(2) => break,
                Some(_) => return Err(link_err(link, "lies on a cycle of joints")),
                None => {}
            }
            mark.insert(link, 1);
            walk.push(link);
            match parent(link) {
                Some(p) => link = p,
                None => break,
            }
        }
        for l in walk.drain(..) {
            mark.insert(l, 2);
        }
    }
    Ok(())
}

/// Parses URDF text and extracts the chain `base -> tip`. `None` for `base` is the root
/// link; `None` for `tip` is the unique leaf below the base.
pub fn chain(text: &str, base: Option<&str>, tip: Option<&str>) -> Result<UrdfChain, UrdfError> {
    prescan(text)?;
    let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError {
        element: "(xml)".into(),
        reason: format!("not a readable URDF: {}", e.to_string().replace('\n', " ")),
    })?;
    let tree = Tree::of(&robot)?;
    let base = tree.base(base)?;
    let tip = tree.tip(&base, tip)?;
    let path = tree.path(&base, &tip)?;
    let Movable {
        joints,
        tip: tip_pose,
        folded,
        links: carried,
    } = movable_joints(&robot, &path, &base, &tip)?;
    let mut links = Vec::with_capacity(carried.len());
    for (name, carrier, in_carrier) in carried {
        let mut collisions = Vec::new();
        if let Some(l) = robot.links.iter().find(|l| l.name == name) {
            for c in &l.collision {
                collisions.push((pose_of(&name, &c.origin)?, UrdfGeometry::of(&c.geometry)));
            }
        }
        links.push(UrdfLink {
            name,
            carrier,
            in_carrier,
            collisions,
        });
    }
    let on_path: BTreeSet<usize> = path.iter().copied().collect();
    let ignored = (0..robot.joints.len())
        .filter(|k| !on_path.contains(k))
        .map(|k| robot.joints[k].name.clone())
        .collect();
    Ok(UrdfChain {
        robot_name: robot.name,
        base_link: base,
        tip_link: tip,
        joints,
        tip: tip_pose,
        folded,
        ignored,
        links,
    })
}

/// A `<collision><origin>` as an isometry, checked like a joint's origin.
fn pose_of(link: &str, p: &urdf_rs::Pose) -> Result<Isometry3<f64>, UrdfError> {
    let xyz = p.xyz.0;
    let rpy = p.rpy.0;
    if !xyz.iter().chain(rpy.iter()).all(|v| v.is_finite()) {
        return Err(link_err(
            link,
            format!("<collision><origin> must be finite, got xyz {xyz:?} rpy {rpy:?}"),
        ));
    }
    let max = super::ranges::bounds::LENGTH_M;
    if xyz.iter().any(|v| v.abs() > max) {
        return Err(link_err(
            link,
            format!("<collision><origin xyz> beyond {max} m: {xyz:?}"),
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

/// A URDF's links and joints as a tree: each link's parent joint and each link's child
/// joints, checked to be a tree (every name once, every link a joint names exists, one
/// parent per link, no cycle).
struct Tree<'a> {
    robot: &'a urdf_rs::Robot,
    links: BTreeSet<&'a str>,
    /// Child link -> the index of the joint that has it as child.
    parent_of: BTreeMap<&'a str, usize>,
    /// Parent link -> its joints.
    children: BTreeMap<&'a str, Vec<usize>>,
}

impl<'a> Tree<'a> {
    fn of(robot: &'a urdf_rs::Robot) -> Result<Self, UrdfError> {
        let mut links = BTreeSet::new();
        for l in &robot.links {
            if !links.insert(l.name.as_str()) {
                return Err(link_err(&l.name, "defined twice"));
            }
        }
        // child link -> index of the joint that has it as child; parent link -> its joints.
        let mut parent_of: BTreeMap<&str, usize> = BTreeMap::new();
        let mut children: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
        let mut joint_names = BTreeSet::new();
        for (k, j) in robot.joints.iter().enumerate() {
            if !joint_names.insert(j.name.as_str()) {
                return Err(joint_err(&j.name, "defined twice"));
            }
            for (role, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !links.contains(link.as_str()) {
                    return Err(joint_err(
                        &j.name,
                        format!("its {role} link {link:?} does not exist"),
                    ));
                }
            }
            if let Some(&other) = parent_of.get(j.child.link.as_str()) {
                return Err(link_err(
                    &j.child.link,
                    format!(
                        "is the child of two joints ({:?} and {:?}): a URDF is a tree",
                        robot.joints[other].name, j.name
                    ),
                ));
            }
            parent_of.insert(&j.child.link, k);
            children.entry(&j.parent.link).or_default().push(k);
        }
        check_acyclic(&links, |l| {
            parent_of.get(l).map(|&k| robot.joints[k].parent.link.as_str())
        })?;
        Ok(Self {
            robot,
            links,
            parent_of,
            children,
        })
    }

    /// The base link: the one named, or the unique root.
    fn base(&self, base: Option<&str>) -> Result<String, UrdfError> {
        let (links, parent_of) = (&self.links, &self.parent_of);
        let base = match base {
            Some(b) => {
                if !links.contains(b) {
                    return Err(link_err(b, "base link does not exist"));
                }
                b.to_string()
            }
            None => {
                let roots: Vec<&str> = links
                    .iter()
                    .copied()
                    .filter(|l| !parent_of.contains_key(l))
                    .collect();
                match roots.as_slice() {
                    [r] => r.to_string(),
                    _ => {
                        return Err(UrdfError {
                            element: "(robot)".into(),
                            reason: format!("has {} root links {roots:?}: give --base-link", roots.len()),
                        });
                    }
                }
            }
        };
        Ok(base)
    }

    /// The tip link: the one named, or the unique leaf below `base`.
    fn tip(&self, base: &str, tip: Option<&str>) -> Result<String, UrdfError> {
        let (links, children, robot) = (&self.links, &self.children, self.robot);
        let tip = match tip {
            Some(t) => {
                if !links.contains(t) {
                    return Err(link_err(t, "tip link does not exist"));
                }
                t.to_string()
            }
            None => {
                let mut leaves = Vec::new();
                let mut stack = vec![base];
                while let Some(l) = stack.pop() {
                    match children.get(l) {
                        Some(ks) => stack.extend(ks.iter().map(|&k| robot.joints[k].child.link.as_str())),
                        None => leaves.push(l),
                    }
                }
                leaves.sort_unstable();
                match leaves.as_slice() {
                    [t] if *t != base => t.to_string(),
                    [_] => return Err(link_err(base, "has no joints below it")),
                    _ => {
                        return Err(link_err(
                            base,
                            format!("the tree below it branches: give --tip-link, one of {leaves:?}"),
                        ));
                    }
                }
            }
        };
        Ok(tip)
    }

    /// The joints from `base` to `tip`, base first.
    fn path(&self, base: &str, tip: &str) -> Result<Vec<usize>, UrdfError> {
        let (parent_of, robot) = (&self.parent_of, self.robot);
        // The path, tip to base.
        let mut path = Vec::new();
        let mut link = tip;
        while link != base {
            let Some(&k) = parent_of.get(link) else {
                return Err(link_err(tip, format!("is not below the base link {base:?}")));
            };
            path.push(k);
            link = &robot.joints[k].parent.link;
        }
        path.reverse();
        if path.is_empty() {
            return Err(link_err(tip, "is the base link itself: the chain has no joints"));
        }
        Ok(path)
    }
}

/// What [`movable_joints`] finds on a path.
struct Movable {
    joints: Vec<UrdfJoint>,
    /// The tip link's pose in the last movable joint's frame.
    tip: Isometry3<f64>,
    /// The fixed joints folded in.
    folded: Vec<String>,
    /// The links on the path: name, carrier joint, pose in the carrier's child frame.
    links: Vec<(String, Option<usize>, Isometry3<f64>)>,
}

/// The movable joints on `path` with their limits, fixed joints folded into the next
/// one's origin; also the tip's pose after the last movable joint and the folded joints.
fn movable_joints(
    robot: &urdf_rs::Robot,
    path: &[usize],
    base: &str,
    tip: &str,
) -> Result<Movable, UrdfError> {
    let mut joints = Vec::new();
    let mut folded = Vec::new();
    let mut links = vec![(base.to_string(), None, Isometry3::identity())];
    // Fixed transforms since the last movable joint.
    let mut pending = Isometry3::identity();
    for &k in path {
        let j = &robot.joints[k];
        let o = origin(j)?;
        let kind = match &j.joint_type {
            urdf_rs::JointType::Fixed => {
                pending *= o;
                folded.push(j.name.clone());
                links.push((j.child.link.clone(), joints.len().checked_sub(1), pending));
                continue;
            }
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => JointKind::Revolute,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            other => {
                return Err(joint_err(
                    &j.name,
                    format!(
                        "type {other:?} is not supported on the chain (revolute, continuous, prismatic or fixed)"
                    ),
                ));
            }
        };
        if j.mimic.is_some() {
            return Err(joint_err(
                &j.name,
                "a mimic joint on the chain is not supported (the servo commands every joint on it)",
            ));
        }
        let axis = finite3(&j.name, "axis", &j.axis.xyz.0)?;
        if axis.norm() == 0.0 {
            return Err(joint_err(&j.name, "axis is zero"));
        }
        let continuous = j.joint_type == urdf_rs::JointType::Continuous;
        let l = &j.limit;
        let (lower, upper) = if continuous {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            let max = super::ranges::bounds::POSITION;
            for (what, v) in [("lower", l.lower), ("upper", l.upper)] {
                if !v.is_finite() || v.abs() > max {
                    return Err(joint_err(
                        &j.name,
                        format!("<limit {what}> must be finite and within {max} (rad or m), got {v}"),
                    ));
                }
            }
            if l.lower > l.upper {
                return Err(joint_err(
                    &j.name,
                    format!("<limit> lower ({}) is above upper ({})", l.lower, l.upper),
                ));
            }
            (l.lower, l.upper)
        };
        if l.velocity.is_nan() || l.velocity < 0.0 {
            return Err(joint_err(
                &j.name,
                format!("<limit velocity> must be positive, got {}", l.velocity),
            ));
        }
        joints.push(UrdfJoint {
            name: j.name.clone(),
            spec: JointSpec {
                origin: pending * o,
                axis,
                kind,
            },
            continuous,
            lower,
            upper,
            velocity: (l.velocity > 0.0 && l.velocity.is_finite()).then_some(l.velocity),
            acceleration: (l.acceleration > 0.0 && l.acceleration.is_finite()).then_some(l.acceleration),
        });
        pending = Isometry3::identity();
        links.push((
            j.child.link.clone(),
            Some(joints.len() - 1),
            Isometry3::identity(),
        ));
        if joints.len() > MAX_DOF {
            return Err(joint_err(
                &j.name,
                format!("more than {MAX_DOF} movable joints between {base:?} and {tip:?}"),
            ));
        }
    }
    if joints.is_empty() {
        return Err(link_err(
            tip,
            format!("only fixed joints lie between {base:?} and it"),
        ));
    }
    Ok(Movable {
        joints,
        tip: pending,
        folded,
        links,
    })
}
