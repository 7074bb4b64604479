//! `servoloop collision`, and the collision parts of `check` and `analyze --json`: the
//! body model per link, the pairs near a configuration, the suggested `allowed` pairs
//! from sampled configurations (MoveIt's setup assistant's idea), and a distance query
//! on explicit shapes (what the Python suite checks against coal).

use crate::collision::distance::{Contact, swept_box, swept_halfspace, swept_swept};
use crate::collision::model::ObstacleShape;
use crate::collision::{Evaluation, OrientedBox, PairRef, SweptSphere, evaluate};
use crate::config::Config;
use crate::kinematics::JointVec;
use nalgebra::{Matrix3, Vector3};
use serde_json::{Value, json};
use std::fmt::Write as _;

fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// A pair's two names: the robot body, and the body, obstacle or workspace face it meets.
pub fn pair_names(config: &Config, pair: PairRef) -> (String, String) {
    let m = config.collision();
    match pair {
        PairRef::Bodies(a, b) => (m.body_name(a.into()), m.body_name(b.into())),
        PairRef::Obstacle(a, o) => (
            m.body_name(a.into()),
            m.obstacle_names.get(usize::from(o)).cloned().unwrap_or_default(),
        ),
        PairRef::Workspace(axis, upper) => (
            "tool point".into(),
            format!(
                "workspace {}{}",
                if upper { "max " } else { "min " },
                ["x", "y", "z"][usize::from(axis) % 3]
            ),
        ),
    }
}

/// `servoloop collision` without `--query`: a sweep's replay, a sweep, the suggested
/// pairs, or the summary; what it prints (a sweep's replay traces to `trace`).
pub fn command(
    a: &crate::cli::args::CollisionArgs,
    config: &Config,
    trace: &mut dyn std::io::Write,
) -> String {
    use crate::tools::sweep;
    if let (Some(state), Some(run)) = (a.replay, a.run) {
        let worst = sweep::replay(config, state, run as usize, a.ticks as usize, trace);
        format!("{{\"worst_margin\": {worst}}}\n")
    } else if let Some(runs) = a.sweep {
        let report = sweep::sweep(config, runs as usize, a.ticks as usize, a.seed);
        format!(
            "{}\n",
            serde_json::to_value(&report).map_or_else(|e| e.to_string(), |v| v.to_string())
        )
    } else if a.suggest {
        suggest(config, a.samples as usize, a.seed)
    } else if a.fit {
        fit_toml(config)
    } else {
        summary(config)
    }
}

/// `servoloop collision --fit`: the bodies fitted to the URDF's meshes at load, as
/// `[[collision.bodies]]` TOML to keep in a configuration (each link's fit in a comment
/// and in its `fitted` key).
pub fn fit_toml(config: &Config) -> String {
    let b = &config.collision().body;
    use crate::config::mesh_fit::FittedBody;
    let fitted: Vec<FittedBody> = b
        .bodies
        .iter()
        .zip(&b.in_link)
        .filter_map(|(body, s)| {
            let (_, note) = b.fit_notes.iter().find(|(k, _)| *k == body.link)?;
            Some(FittedBody {
                link: b.links[body.link].name.clone(),
                capsule: *s,
                note: note.clone(),
            })
        })
        .collect();
    if fitted.is_empty() {
        return "# no link has only mesh <collision> geometry: nothing to fit\n".into();
    }
    crate::config::mesh_fit::bodies_toml(&fitted)
}

/// `check --json`: the robot (name, joints) and its body model, each body with its link,
/// the source of its link's bodies, its shape (`sphere` or `capsule`), its points `a` and
/// `b` in the link's own frame (m; equal for a sphere) and its radius, the self pairs by
/// body index, the obstacles (name, kind, influence and security distances) and the
/// workspace box.
pub fn summary_json(config: &Config) -> String {
    let robot = config.robot();
    let m = config.collision();
    let source = |li: usize| {
        m.body
            .sources
            .iter()
            .find(|(k, _)| *k == li)
            .map_or("", |(_, s)| s.as_str())
    };
    let bodies: Vec<Value> = m
        .body
        .bodies
        .iter()
        .zip(&m.body.in_link)
        .enumerate()
        .map(|(i, (b, s))| {
            json!({
                "index": i,
                "link": m.body.links[b.link].name,
                "source": source(b.link),
                "fit": m.body.fit_notes.iter().find(|(k, _)| *k == b.link).map(|(_, n)| n),
                "shape": if s.a == s.b { "sphere" } else { "capsule" },
                "a": [s.a.x, s.a.y, s.a.z],
                "b": [s.b.x, s.b.y, s.b.z],
                "radius": s.radius,
            })
        })
        .collect();
    let obstacles: Vec<Value> = m
        .obstacles
        .iter()
        .enumerate()
        .map(|(k, o)| {
            json!({
                "name": m.obstacle_names[k],
                "kind": o.shape.kind(),
                "influence_distance": o.params.influence,
                "security_distance": o.params.security,
            })
        })
        .collect();
    let p = &m.params;
    let v = json!({
        "robot": robot.name,
        "joints": robot.joint_names,
        "collision": {
            "on": m.is_on(),
            "influence_distance": p.influence,
            "security_distance": p.security,
            "gain": p.gain,
            "bodies": bodies,
            "self_pairs": m.body.self_pairs,
            "links": m.body.links.iter().enumerate().filter_map(|(li, l)| {
                m.body.distances.get(li).copied().flatten().map(|(i, d)| json!({
                    "link": l.name,
                    "influence_distance": i,
                    "security_distance": d,
                }))
            }).collect::<Vec<Value>>(),
            "obstacles": obstacles,
            "workspace": m.workspace.as_ref().map(|w| json!({
                "min": [w.min.x, w.min.y, w.min.z],
                "max": [w.max.x, w.max.y, w.max.z],
            })),
        },
    });
    format!("{v:#}")
}

/// `check`'s collision section: the damper's parameters, the bodies per link with their
/// source, the self pairs, the obstacles and the workspace.
pub fn summary(config: &Config) -> String {
    let m = config.collision();
    let mut s = String::new();
    let p = &m.params;
    let _ = writeln!(
        s,
        "collision: {} (influence {} m, security {} m, gain {} m/s); {} bodies, {} self pairs, {} obstacles{}",
        if m.is_on() { "on" } else { "off" },
        p.influence,
        p.security,
        p.gain,
        m.body.bodies.len(),
        m.body.self_pairs.len(),
        m.obstacles.len(),
        if m.workspace.is_some() {
            ", workspace box"
        } else {
            ""
        }
    );
    for (li, l) in m.body.links.iter().enumerate() {
        let bodies: Vec<usize> = (0..m.body.bodies.len())
            .filter(|&i| m.body.bodies[i].link == li)
            .collect();
        if bodies.is_empty() {
            continue;
        }
        let source = m
            .body
            .sources
            .iter()
            .find(|(k, _)| *k == li)
            .map_or("", |(_, src)| src.as_str());
        let own = match m.body.distances.get(li).copied().flatten() {
            Some((i, d)) => format!(", own distances: influence {i} m, security {d} m"),
            None => String::new(),
        };
        let _ = writeln!(s, "  {} ({source}{own}):", l.name);
        if let Some((_, note)) = m.body.fit_notes.iter().find(|(k, _)| *k == li) {
            let _ = writeln!(s, "    {note}");
        }
        for i in bodies {
            let b = &m.body.bodies[i].shape;
            let _ = writeln!(
                s,
                "    [{i}] {} radius {:.4} m, segment {:.4} m",
                if b.a == b.b { "sphere" } else { "capsule" },
                b.radius,
                (b.b - b.a).norm()
            );
        }
    }
    for (k, o) in m.obstacles.iter().enumerate() {
        let _ = writeln!(
            s,
            "  obstacle [{k}] {:?}: {} (influence {} m, security {} m){}",
            m.obstacle_names[k],
            o.shape.kind(),
            o.params.influence,
            o.params.security,
            if m.obstacle_dynamic.get(k) == Some(&true) {
                ", dynamic: replaced by the first obstacle table"
            } else {
                ""
            }
        );
    }
    if let Some(w) = &m.workspace {
        let _ = writeln!(
            s,
            "  workspace: tool point within {:?} .. {:?} m",
            v3(&w.min),
            v3(&w.max)
        );
    }
    if let Some(ts) = config.servo().tool_speed_limit {
        let _ = writeln!(s, "  tool speed limit: {ts} m/s");
    }
    for w in &m.warnings {
        let _ = writeln!(s, "  warning: {w}");
    }
    s
}

/// `analyze --json`'s `collision`: every pair within its influence distance at `q`, with
/// names, distance, normal and closest points, and the minimum.
pub fn analysis_json(config: &Config, q: &JointVec) -> Value {
    let m = config.collision();
    let mut e = Evaluation::default();
    evaluate(m, &config.robot().chain, q, &mut e);
    let pairs: Vec<Value> = e
        .rows()
        .iter()
        .map(|r| {
            let (a, b) = pair_names(config, r.pair);
            json!({
                "body": a, "other": b, "distance": r.distance,
                "normal": v3(&r.contact.normal),
                "point_body": v3(&r.contact.on_body), "point_other": v3(&r.contact.on_other),
            })
        })
        .collect();
    let min = e.min_pair.map(|p| {
        let (a, b) = pair_names(config, p);
        json!({ "body": a, "other": b, "distance": e.min_distance })
    });
    json!({
        "on": m.is_on(),
        "pairs": pairs,
        "min": min,
        "pairs_listed": e.pairs_listed,
        "pairs_checked": e.pairs_checked,
    })
}

/// Every self pair's distance at `q` (no broad phase), for `--suggest` and the tests.
pub fn self_distances(config: &Config, q: &JointVec) -> Vec<f64> {
    let m = config.collision();
    let f = config.robot().chain.moving_frames(q);
    let place = |i: usize| {
        let b = &m.body.bodies[i];
        match b.carrier {
            Some(c) => SweptSphere {
                a: f.rot[c] * b.shape.a + f.pos[c],
                b: f.rot[c] * b.shape.b + f.pos[c],
                radius: b.shape.radius,
            },
            None => b.shape,
        }
    };
    m.body
        .self_pairs
        .iter()
        .map(|&(i, j)| swept_swept(&place(i.into()), &place(j.into())).distance)
        .collect()
}

/// `servoloop collision --suggest`: samples `samples` configurations uniformly within the
/// position limits (a seeded generator: the same list each run) and lists the link pairs
/// always within the security distance (in contact by construction: allow them) and those
/// within the influence distance at the simulator's start pose (the damper would slow
/// every motion from there), as a `collision.allowed` line to paste.
pub fn suggest(config: &Config, samples: usize, seed: u64) -> String {
    let m = config.collision();
    let r = config.robot();
    let n = r.dof();
    let pairs = &m.body.self_pairs;
    let mut always = vec![true; pairs.len()];
    let mut never_near = vec![true; pairs.len()];
    let mut rng = seed | 1;
    let mut next = || {
        // xorshift64*: enough for sampling a box, and no dependency.
        rng ^= rng >> 12;
        rng ^= rng << 25;
        rng ^= rng >> 27;
        (rng.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..samples {
        let mut q = JointVec::zeros();
        for i in 0..n {
            let (lo, hi) = (
                r.limits.lower[i].max(-std::f64::consts::PI),
                r.limits.upper[i].min(std::f64::consts::PI),
            );
            q[i] = lo + (hi - lo) * next();
        }
        for (k, d) in self_distances(config, &q).into_iter().enumerate() {
            always[k] &= d < m.params.security;
            never_near[k] &= d >= m.params.influence;
        }
    }
    let at_start = self_distances(config, config.sim_initial());
    let link_pair = |k: usize| {
        let (i, j) = pairs[k];
        let l = |b: u16| m.body.links[m.body.bodies[usize::from(b)].link].name.clone();
        (l(i), l(j))
    };
    let mut out = String::new();
    let mut allow: Vec<(String, String)> = m.body.allowed.clone();
    let configured = allow.len();
    let _ = writeln!(
        out,
        "# {samples} configurations sampled within the position limits (seed {seed}); {} self pairs",
        pairs.len()
    );
    for k in 0..pairs.len() {
        let (a, b) = link_pair(k);
        let why = if always[k] {
            Some("always within the security distance")
        } else if at_start[k] < m.params.influence {
            Some("within the influence distance at sim.initial_joints")
        } else {
            None
        };
        if let Some(why) = why {
            let _ = writeln!(out, "# {a} - {b}: {why}");
            if !allow.contains(&(a.clone(), b.clone())) {
                allow.push((a, b));
            }
        }
    }
    let never = never_near.iter().filter(|x| **x).count();
    let _ = writeln!(
        out,
        "# {never} pairs were never within the influence distance (kept: a sample is not a proof)"
    );
    let list: Vec<String> = allow.iter().map(|(a, b)| format!("[{a:?}, {b:?}]")).collect();
    let _ = writeln!(
        out,
        "# {configured} pairs configured, {} suggested: the whole list",
        allow.len() - configured
    );
    let _ = writeln!(out, "allowed = [{}]", list.join(", "));
    out
}

/// One shape of a distance query, as JSON: `{"sphere": {"center", "radius"}}`,
/// `{"capsule": {"a", "b", "radius"}}`, `{"halfspace": {"point", "normal"}}` or
/// `{"box": {"center", "rotation" (row-major 3x3), "half"}}`.
enum Shape {
    Swept(SweptSphere),
    Obstacle(ObstacleShape),
}

fn parse_shape(v: &Value) -> Result<Shape, String> {
    let vec = |v: &Value, k: &str| -> Result<Vector3<f64>, String> {
        let a = v.get(k).and_then(Value::as_array).ok_or(format!("missing {k}"))?;
        let x: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
        if x.len() != 3 {
            return Err(format!("{k} must have 3 numbers"));
        }
        Ok(Vector3::new(x[0], x[1], x[2]))
    };
    let num = |v: &Value, k: &str| v.get(k).and_then(Value::as_f64).ok_or(format!("missing {k}"));
    let radius = |v: &Value| {
        let r = num(v, "radius")?;
        if r >= 0.0 {
            Ok(r)
        } else {
            Err(format!("radius {r}: must be at least 0"))
        }
    };
    if let Some(s) = v.get("sphere") {
        let c = vec(s, "center")?;
        return Ok(Shape::Swept(SweptSphere {
            a: c,
            b: c,
            radius: radius(s)?,
        }));
    }
    if let Some(s) = v.get("capsule") {
        return Ok(Shape::Swept(SweptSphere {
            a: vec(s, "a")?,
            b: vec(s, "b")?,
            radius: radius(s)?,
        }));
    }
    if let Some(s) = v.get("halfspace") {
        let n = vec(s, "normal")?;
        if n.norm() == 0.0 {
            return Err("normal: must not be zero".into());
        }
        return Ok(Shape::Obstacle(ObstacleShape::HalfSpace {
            point: vec(s, "point")?,
            normal: n.normalize(),
        }));
    }
    if let Some(s) = v.get("box") {
        let r: Vec<f64> = s
            .get("rotation")
            .and_then(Value::as_array)
            .ok_or("missing rotation")?
            .iter()
            .filter_map(Value::as_f64)
            .collect();
        if r.len() != 9 {
            return Err("rotation must have 9 numbers (row-major)".into());
        }
        return Ok(Shape::Obstacle(ObstacleShape::Box(OrientedBox {
            center: vec(s, "center")?,
            rotation: Matrix3::from_row_slice(&r),
            half: vec(s, "half")?,
        })));
    }
    Err("a shape is one of sphere, capsule, halfspace, box".into())
}

fn contact_json(c: &Contact) -> Value {
    json!({ "distance": c.distance, "normal": v3(&c.normal), "point_body": v3(&c.on_body), "point_other": v3(&c.on_other) })
}

/// `servoloop collision --query`: [`query`] on standard input's pairs.
pub fn query_stdin() -> Result<Value, crate::cli::ToolError> {
    let mut input = String::new();
    std::io::Read::read_to_string(&mut std::io::stdin(), &mut input)?;
    query(&input).map_err(|e| crate::cli::UsageError(format!("--query: {e}")).into())
}

/// `servoloop collision --query`: a JSON array of `[body, other]` pairs (the body a sphere
/// or a capsule) -> a JSON array of contacts, in order.
pub fn query(input: &str) -> Result<Value, String> {
    let pairs: Vec<[Value; 2]> =
        serde_json::from_str(input).map_err(|e| format!("not a JSON array of pairs: {e}"))?;
    let mut out = Vec::with_capacity(pairs.len());
    for (k, [a, b]) in pairs.iter().enumerate() {
        let Shape::Swept(body) = parse_shape(a).map_err(|e| format!("pair {k}: {e}"))? else {
            return Err(format!("pair {k}: the first shape must be a sphere or a capsule"));
        };
        let c = match parse_shape(b).map_err(|e| format!("pair {k}: {e}"))? {
            Shape::Swept(s) => swept_swept(&body, &s),
            Shape::Obstacle(ObstacleShape::HalfSpace { point, normal }) => {
                swept_halfspace(&body, &point, &normal)
            }
            Shape::Obstacle(ObstacleShape::Box(bx)) => swept_box(&body, &bx),
            Shape::Obstacle(ObstacleShape::Swept(s)) => swept_swept(&body, &s),
        };
        // Whatever the shapes' checks let through, an answer is numbers, never `null`.
        let finite = [c.distance]
            .iter()
            .chain(c.normal.iter())
            .chain(c.on_body.iter())
            .chain(c.on_other.iter())
            .all(|x| x.is_finite());
        if !finite {
            return Err(format!(
                "pair {k}: the shapes give no finite contact (a degenerate box or rotation?)"
            ));
        }
        out.push(contact_json(&c));
    }
    Ok(Value::Array(out))
}
