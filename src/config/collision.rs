//! `[collision]` and the URDF's `<collision>` elements -> the [`CollisionModel`]: the
//! links on the chain and the joint that carries each, their swept spheres in that joint's
//! moving frame, the self-collision pairs, the obstacles and the workspace box, every
//! value checked (each error names its key).
//!
//! URDF geometry becomes the swept sphere that contains it: a sphere as is, a cylinder
//! as the capsule on its axis with its radius, a box as the capsule along its longest
//! axis whose radius is the half-diagonal of the other two; meshes are skipped and listed
//! in the warnings (configure such a link in `[[collision.bodies]]`).

use super::ranges::{bounds, finite, non_negative_at_most, positive_at_most};
use super::raw::{RawBox, RawCapsule, RawCollision, RawSphere, RawWorkspace};
use super::urdf::{UrdfChain, UrdfGeometry};
use super::validate::Invalid;
use crate::collision::model::{
    Body, BodyModel, BodySource, CollisionModel, DEFAULT_PARAMS, DamperParams, Link, MAX_BODIES,
    MAX_CONFIGURED_OBSTACLES, Obstacle, ObstacleShape, Workspace,
};
use crate::collision::{OrientedBox, SweptSphere};
use crate::kinematics::Chain;
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

/// The largest influence distance (m): the damper acts on the last stretch of an
/// approach, and a metre is already the whole cell of a small arm.
const MAX_INFLUENCE_M: f64 = 2.0;
/// The largest braking deceleration (m/s^2): 5 g, beyond any arm's.
const MAX_DECELERATION: f64 = 50.0;

fn vec3(key: &str, v: &[f64; 3]) -> Result<Vector3<f64>, Invalid> {
    for x in v {
        finite(key, *x)?;
        if x.abs() > bounds::LENGTH_M {
            return Err((
                key.into(),
                format!("must be within {} m, got {v:?}", bounds::LENGTH_M),
            ));
        }
    }
    Ok(Vector3::from(*v))
}

fn radius(key: &str, r: f64) -> Result<f64, Invalid> {
    positive_at_most(key, r, bounds::LENGTH_M, "m")
}

fn capsule(key: &str, c: &RawCapsule) -> Result<SweptSphere, Invalid> {
    Ok(SweptSphere {
        a: vec3(&format!("{key}.a"), &c.a)?,
        b: vec3(&format!("{key}.b"), &c.b)?,
        radius: radius(&format!("{key}.radius"), c.radius)?,
    })
}

fn sphere(key: &str, s: &RawSphere) -> Result<SweptSphere, Invalid> {
    let c = vec3(&format!("{key}.center"), &s.center)?;
    Ok(SweptSphere {
        a: c,
        b: c,
        radius: radius(&format!("{key}.radius"), s.radius)?,
    })
}

fn oriented_box(key: &str, b: &RawBox) -> Result<OrientedBox, Invalid> {
    let size = vec3(&format!("{key}.size"), &b.size)?;
    if size.iter().any(|s| *s <= 0.0) {
        return Err((
            format!("{key}.size"),
            format!("every extent must be > 0, got {:?}", b.size),
        ));
    }
    for x in &b.rpy {
        finite(&format!("{key}.rpy"), *x)?;
    }
    Ok(OrientedBox {
        center: vec3(&format!("{key}.center"), &b.center)?,
        rotation: UnitQuaternion::from_euler_angles(b.rpy[0], b.rpy[1], b.rpy[2])
            .to_rotation_matrix()
            .into_inner(),
        half: size * 0.5,
    })
}

/// The swept sphere that contains a URDF geometry, in the geometry's own frame; `None`
/// for a mesh.
fn contain(g: &UrdfGeometry) -> Option<Result<SweptSphere, String>> {
    let ok = |v: f64| v.is_finite() && v > 0.0 && v <= bounds::LENGTH_M;
    let s = match *g {
        UrdfGeometry::Mesh { .. } => return None,
        UrdfGeometry::Sphere { radius } => (ok(radius), Vector3::zeros(), radius),
        UrdfGeometry::Cylinder { radius, length } | UrdfGeometry::Capsule { radius, length } => (
            ok(radius) && ok(length),
            Vector3::new(0.0, 0.0, 0.5 * length),
            radius,
        ),
        UrdfGeometry::Box { size } => {
            let k = (0..3).max_by(|&i, &j| size[i].total_cmp(&size[j])).unwrap_or(2);
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let mut half = Vector3::zeros();
            half[k] = 0.5 * size[k];
            let r = 0.5 * (size[i] * size[i] + size[j] * size[j]).sqrt();
            (size.iter().all(|v| ok(*v)), half, r)
        }
    };
    Some(if s.0 {
        Ok(SweptSphere {
            a: -s.1,
            b: s.1,
            radius: s.2,
        })
    } else {
        Err(format!(
            "<collision> geometry must have finite sizes in (0, {}] m, got {g:?}",
            bounds::LENGTH_M
        ))
    })
}

/// The links of a chain without a URDF (a DH table): `base`, then `link1`..`linkN`, link
/// `i` moved by joint `i` (its frame is DH frame `i - 1` turned by `q_i`).
fn dh_links(dof: usize) -> Vec<(String, Option<usize>, Isometry3<f64>)> {
    std::iter::once(("base".to_string(), None, Isometry3::identity()))
        .chain((0..dof).map(|i| (format!("link{}", i + 1), Some(i), Isometry3::identity())))
        .collect()
}

/// A swept sphere given in a link's frame, moved into its carrier's moving frame.
fn to_carrier(
    chain: &Chain,
    carrier: Option<usize>,
    in_carrier: &Isometry3<f64>,
    s: &SweptSphere,
) -> SweptSphere {
    let m = |p: &Vector3<f64>| {
        let p = in_carrier * Point3::from(*p);
        match carrier {
            Some(c) => chain.link_to_moving(c) * p.coords,
            None => p.coords,
        }
    };
    SweptSphere {
        a: m(&s.a),
        b: m(&s.b),
        radius: s.radius,
    }
}

/// `[collision]` and the URDF's geometry -> the model. `urdf`: the chain's URDF, when the
/// kinematics came from one.
pub(super) fn collision(
    raw: Option<&RawCollision>,
    chain: &Chain,
    urdf: Option<&UrdfChain>,
) -> Result<CollisionModel, Invalid> {
    let empty = RawCollision::default();
    let c = raw.unwrap_or(&empty);
    let params = params(
        "collision",
        [c.influence_distance, c.security_distance, c.gain, c.deceleration],
        &DEFAULT_PARAMS,
    )?;
    let links_info: Vec<(String, Option<usize>, Isometry3<f64>)> = match urdf {
        Some(u) => u
            .links
            .iter()
            .map(|l| (l.name.clone(), l.carrier, l.in_carrier))
            .collect(),
        None => dh_links(chain.dof()),
    };
    let link_index = |key: &str, name: &str| {
        links_info.iter().position(|(n, _, _)| n == name).ok_or_else(|| {
            let names: Vec<&str> = links_info.iter().map(|(n, _, _)| n.as_str()).collect();
            (
                key.to_string(),
                format!("{name:?} is not a link on the chain ({})", names.join(", ")),
            )
        })
    };
    let mut model = CollisionModel {
        params,
        ..CollisionModel::default()
    };
    let body = &mut model.body;
    body.links = links_info
        .iter()
        .map(|(name, carrier, _)| Link {
            name: name.clone(),
            carrier: *carrier,
        })
        .collect();
    // The TOML's bodies, by link.
    let mut toml_links = Vec::new();
    for (k, b) in c.bodies.iter().enumerate() {
        let key = format!("collision.bodies[{k}]");
        let li = link_index(&format!("{key}.link"), &b.link)?;
        let shape = match (&b.capsule, &b.sphere) {
            (Some(cap), None) => capsule(&format!("{key}.capsule"), cap)?,
            (None, Some(s)) => sphere(&format!("{key}.sphere"), s)?,
            _ => return Err((key, "give exactly one of `capsule` and `sphere`".into())),
        };
        let (_, carrier, in_carrier) = &links_info[li];
        body.bodies.push(Body {
            link: li,
            carrier: *carrier,
            shape: to_carrier(chain, *carrier, in_carrier, &shape),
        });
        body.in_link.push(shape);
        if !toml_links.contains(&li) {
            toml_links.push(li);
            let source = match &b.fitted {
                Some(note) => {
                    body.fit_notes.push((li, note.clone()));
                    BodySource::Fitted
                }
                None => BodySource::Toml,
            };
            body.sources.push((li, source));
        }
    }
    // The URDF's, for the links the TOML leaves alone.
    let mut meshes = match urdf {
        Some(u) => urdf_bodies(u, chain, &toml_links, body)?,
        None => Vec::new(),
    };
    if body.bodies.len() > MAX_BODIES {
        return Err((
            "collision.bodies".into(),
            format!("at most {MAX_BODIES} bodies in all, got {}", body.bodies.len()),
        ));
    }
    meshes.dedup();
    if !meshes.is_empty() {
        model.warnings.push(format!(
            "mesh <collision> geometry skipped on {} (describe those links in [[collision.bodies]])",
            meshes.join(", ")
        ));
    }
    self_pairs(c, &mut model, &link_index)?;
    link_distances(c, &mut model, &link_index)?;
    obstacles(c, &mut model)?;
    model.workspace = c.workspace.as_ref().map(workspace).transpose()?;
    let wants_bodies = !model.obstacles.is_empty();
    if wants_bodies && model.body.bodies.is_empty() {
        let why = if meshes.is_empty() {
            "the robot has no body to check against the obstacles".to_string()
        } else {
            format!(
                "the URDF's <collision> geometry is only meshes ({})",
                meshes.join(", ")
            )
        };
        return Err((
            "collision.bodies".into(),
            format!("{why}: describe the links in [[collision.bodies]]"),
        ));
    }
    Ok(model)
}

/// The bodies of each link's `<collision>` elements that the TOML leaves alone, into
/// `body`; the links whose geometry is a mesh (skipped), by name.
fn urdf_bodies(
    u: &UrdfChain,
    chain: &Chain,
    toml_links: &[usize],
    body: &mut BodyModel,
) -> Result<Vec<String>, Invalid> {
    let mut meshes = Vec::new();
    for (li, l) in u.links.iter().enumerate() {
        if toml_links.contains(&li) {
            continue;
        }
        let mut any = false;
        for (origin, g) in &l.collisions {
            match contain(g) {
                None => meshes.push(l.name.clone()),
                Some(Err(reason)) => return Err((format!("link {:?}", l.name), reason)),
                Some(Ok(s)) => {
                    let at = |p: &Vector3<f64>| (origin * Point3::from(*p)).coords;
                    let s = SweptSphere {
                        a: at(&s.a),
                        b: at(&s.b),
                        radius: s.radius,
                    };
                    body.bodies.push(Body {
                        link: li,
                        carrier: l.carrier,
                        shape: to_carrier(chain, l.carrier, &l.in_carrier, &s),
                    });
                    body.in_link.push(s);
                    any = true;
                }
            }
        }
        if any {
            body.sources.push((li, BodySource::Urdf));
        }
    }
    Ok(meshes)
}

/// `collision.workspace`: a box with min below max on every axis.
fn workspace(w: &RawWorkspace) -> Result<Workspace, Invalid> {
    let (min, max) = (
        vec3("collision.workspace.min", &w.min)?,
        vec3("collision.workspace.max", &w.max)?,
    );
    if (0..3).any(|k| min[k] >= max[k]) {
        return Err((
            "collision.workspace".into(),
            format!(
                "min must be below max on every axis, got {:?} and {:?}",
                w.min, w.max
            ),
        ));
    }
    Ok(Workspace { min, max })
}

/// `[influence_distance, security_distance, gain, deceleration]` under `key`, each or its
/// default.
fn params(key: &str, given: [Option<f64>; 4], default: &DamperParams) -> Result<DamperParams, Invalid> {
    let [influence, security, gain, deceleration] = given;
    let influence = positive_at_most(
        &format!("{key}.influence_distance"),
        influence.unwrap_or(default.influence),
        MAX_INFLUENCE_M,
        "m",
    )?;
    let security = non_negative_at_most(
        &format!("{key}.security_distance"),
        security.unwrap_or(default.security),
        MAX_INFLUENCE_M,
        "m",
    )?;
    if security >= influence {
        return Err((
            format!("{key}.security_distance"),
            format!("must be below the influence distance ({influence} m), got {security}"),
        ));
    }
    let gain = positive_at_most(
        &format!("{key}.gain"),
        gain.unwrap_or(default.gain),
        bounds::LINEAR_SPEED,
        "m/s",
    )?;
    let deceleration = positive_at_most(
        &format!("{key}.deceleration"),
        deceleration.unwrap_or(default.deceleration),
        MAX_DECELERATION,
        "m/s^2",
    )?;
    Ok(DamperParams {
        influence,
        security,
        gain,
        deceleration,
    })
}

/// Every pair of bodies on links whose carriers are at least two joints apart (the base
/// counting as one before the first joint), minus `collision.allowed`.
fn self_pairs(
    c: &RawCollision,
    model: &mut CollisionModel,
    link_index: &impl Fn(&str, &str) -> Result<usize, Invalid>,
) -> Result<(), Invalid> {
    let mut allowed = Vec::new();
    for (k, [a, b]) in c.allowed.iter().enumerate() {
        let key = format!("collision.allowed[{k}]");
        allowed.push((link_index(&key, a)?, link_index(&key, b)?));
        model.body.allowed.push((a.clone(), b.clone()));
    }
    if c.self_collision == Some(false) {
        return Ok(());
    }
    let rank = |carrier: Option<usize>| carrier.map_or(0, |c| c as i64 + 1);
    let bodies = &model.body.bodies;
    for i in 0..bodies.len() {
        for j in i + 1..bodies.len() {
            let (a, b) = (&bodies[i], &bodies[j]);
            if (rank(a.carrier) - rank(b.carrier)).abs() <= 1 {
                continue;
            }
            if allowed
                .iter()
                .any(|&(x, y)| (x, y) == (a.link, b.link) || (y, x) == (a.link, b.link))
            {
                continue;
            }
            model.body.self_pairs.push((i as u16, j as u16));
        }
    }
    Ok(())
}

/// `[[collision.links]]`: a link's own influence and security distances for its bodies'
/// pairs, each resolved against the section's and checked as the section's are.
fn link_distances(
    c: &RawCollision,
    model: &mut CollisionModel,
    link_index: &impl Fn(&str, &str) -> Result<usize, Invalid>,
) -> Result<(), Invalid> {
    if c.links.is_empty() {
        return Ok(());
    }
    let mut distances = vec![None; model.body.links.len()];
    for (k, l) in c.links.iter().enumerate() {
        let key = format!("collision.links[{k}]");
        let li = link_index(&format!("{key}.link"), &l.link)?;
        if distances[li].is_some() {
            return Err((format!("{key}.link"), format!("{:?} is given twice", l.link)));
        }
        if l.influence_distance.is_none() && l.security_distance.is_none() {
            return Err((
                key,
                "give `influence_distance`, `security_distance` or both".into(),
            ));
        }
        let given = [l.influence_distance, l.security_distance, None, None];
        let p = params(&key, given, &model.params)?;
        distances[li] = Some((p.influence, p.security));
    }
    model.body.distances = distances;
    Ok(())
}

fn obstacles(c: &RawCollision, model: &mut CollisionModel) -> Result<(), Invalid> {
    if c.obstacles.len() > MAX_CONFIGURED_OBSTACLES {
        return Err((
            "collision.obstacles".into(),
            format!("at most {MAX_CONFIGURED_OBSTACLES}, got {}", c.obstacles.len()),
        ));
    }
    for (k, o) in c.obstacles.iter().enumerate() {
        let key = format!("collision.obstacles[{k}]");
        super::validate::validate_name(&o.name).map_err(|e| (format!("{key}.name"), e))?;
        if model.obstacle_names.contains(&o.name) {
            return Err((format!("{key}.name"), format!("{:?} is used twice", o.name)));
        }
        let shape = match (&o.sphere, &o.capsule, &o.halfspace, &o.cuboid) {
            (Some(s), None, None, None) => ObstacleShape::Swept(sphere(&format!("{key}.sphere"), s)?),
            (None, Some(cap), None, None) => ObstacleShape::Swept(capsule(&format!("{key}.capsule"), cap)?),
            (None, None, Some(h), None) => {
                let point = vec3(&format!("{key}.halfspace.point"), &h.point)?;
                let n = vec3(&format!("{key}.halfspace.normal"), &h.normal)?;
                let len = n.norm();
                if len.is_nan() || len <= 1e-9 {
                    return Err((
                        format!("{key}.halfspace.normal"),
                        format!("must not be zero, got {:?}", h.normal),
                    ));
                }
                ObstacleShape::HalfSpace {
                    point,
                    normal: n / len,
                }
            }
            (None, None, None, Some(b)) => ObstacleShape::Box(oriented_box(&format!("{key}.box"), b)?),
            _ => {
                return Err((
                    key,
                    "give exactly one of `sphere`, `capsule`, `halfspace` and `box`".into(),
                ));
            }
        };
        let given = [o.influence_distance, o.security_distance, o.gain, o.deceleration];
        let params = params(&key, given, &model.params)?;
        model.obstacles.push(Obstacle {
            shape,
            params,
            own_distances: o.influence_distance.is_some() || o.security_distance.is_some(),
        });
        model.obstacle_names.push(o.name.clone());
        model.obstacle_dynamic.push(o.dynamic);
    }
    Ok(())
}
