//! Human and JSON renderings of an [`Analysis`] and of a robot summary.
//! Keys and units of the JSON form are public (docs/commands.md, "analyze --json").

use crate::config::Config;
use crate::contract::LatencySummary;
use crate::kinematics::JointVec;
use crate::servo::analysis::Analysis;
use serde_json::{Value, json};
use std::fmt::Write as _;

fn joints(v: &JointVec, n: usize) -> Vec<f64> {
    v.iter().take(n).copied().collect()
}

/// `servoloop contract`: the contract's layout table as text, or as JSON with the
/// service names of `config`'s robot.
pub fn contract(a: &crate::cli::args::ContractArgs, config: &Config) -> String {
    if a.json {
        format!(
            "{}\n",
            crate::contract::table::contract_json(&config.robot().name)
        )
    } else {
        contract_text(&crate::contract::layouts())
    }
}

/// `servoloop analyze`: the Jacobian, its singular values and the solve at `--joints`
/// (with `--twist` or `--wrench`), and the collision distances there; JSON or text.
pub fn analyze(a: &crate::cli::args::AnalyzeArgs, config: &Config) -> Result<String, crate::cli::ToolError> {
    let i = a.inputs(config)?;
    let analysis = crate::servo::analysis::analyze(config, &i.q, i.twist.as_ref(), i.wrench.as_ref())
        .map_err(crate::cli::ToolError::failed(
            "solving the damped least-squares problem",
        ))?;
    Ok(if a.json {
        let mut json = analysis_json(config, &i.q, &analysis);
        json["collision"] = super::collision::analysis_json(config, &i.q);
        format!("{json}\n")
    } else {
        analysis_text(config, &i.q, &analysis)
    })
}

/// `servoloop analyze --json`: one object, SI units, radians.
pub fn analysis_json(config: &Config, q: &JointVec, a: &Analysis) -> Value {
    let n = config.robot().dof();
    let mask = config.servo().task_mask;
    let k = crate::solver::task_singular_count(n, mask.iter().filter(|t| **t).count());
    let rotation: Vec<Vec<f64>> = (0..3)
        .map(|r| (0..3).map(|c| a.rotation[(r, c)]).collect())
        .collect();
    let jacobian: Vec<Vec<f64>> = (0..6)
        .map(|r| (0..n).map(|c| a.jacobian[(r, c)]).collect())
        .collect();
    let mut out = json!({
        "robot": config.robot().name,
        "joints": joints(q, n),
        "position": [a.position.x, a.position.y, a.position.z],
        "rotation": rotation,
        "jacobian": jacobian,
        "singular_values": a.solution.singular_values[..k].to_vec(),
        "sigma_min": a.solution.sigma_min,
        "damping": a.solution.damping,
        "eps": config.servo().damping.eps,
        "manipulability": a.solution.manipulability,
        "singularity": a.singularity.as_str(),
        "lost_direction": a.solution.min_left_vector.to_vec(),
        "task_mask": mask.to_vec(),
        "nullspace_dimension": a.nullspace_dimension,
    });
    let obj = out.as_object_mut().expect("object literal");
    if let Some(r) = &a.dls_rates {
        obj.insert("dls_rates".into(), json!(joints(r, n)));
    }
    if let Some(r) = &a.joint_rates {
        obj.insert("joint_rates".into(), json!(joints(r, n)));
    }
    if let Some(s) = a.velocity_scale {
        obj.insert("velocity_scale".into(), json!(s));
    }
    if let Some(t) = &a.joint_torques {
        obj.insert("joint_torques".into(), json!(joints(t, n)));
    }
    if let Some(r) = &a.nullspace_rates {
        obj.insert("nullspace_rates".into(), json!(joints(r, n)));
    }
    out
}

fn row(values: impl Iterator<Item = f64>) -> String {
    values.map(|v| format!("{v:>10.5}")).collect::<Vec<_>>().join(" ")
}

/// `servoloop analyze` without `--json`.
pub fn analysis_text(config: &Config, q: &JointVec, a: &Analysis) -> String {
    let n = config.robot().dof();
    let mask = config.servo().task_mask;
    let k = crate::solver::task_singular_count(n, mask.iter().filter(|t| **t).count());
    let mut s = String::new();
    let _ = writeln!(
        s,
        "robot {} ({n} joints), base frame, SI units",
        config.robot().name
    );
    let _ = writeln!(s, "joints (rad)        {}", row(q.iter().take(n).copied()));
    let _ = writeln!(s, "tool point (m)      {}", row(a.position.iter().copied()));
    let _ = writeln!(s, "tool rotation");
    for r in 0..3 {
        let _ = writeln!(
            s,
            "                    {}",
            row((0..3).map(|c| a.rotation[(r, c)]))
        );
    }
    let _ = writeln!(s, "jacobian [vx vy vz wx wy wz] x joints");
    for r in 0..6 {
        let _ = writeln!(
            s,
            "                    {}",
            row((0..n).map(|c| a.jacobian[(r, c)]))
        );
    }
    let _ = writeln!(
        s,
        "singular values     {}",
        row(a.solution.singular_values[..k].iter().copied())
    );
    let _ = writeln!(
        s,
        "sigma_min           {:.6e}  (eps {}, damping lambda {:.6e})",
        a.solution.sigma_min,
        config.servo().damping.eps,
        a.solution.damping
    );
    let _ = writeln!(s, "manipulability      {:.6e}", a.solution.manipulability);
    let _ = writeln!(s, "singularity         {}", a.singularity.as_str());
    if let Some(r) = &a.dls_rates {
        let _ = writeln!(s, "dls rates (rad/s)   {}", row(r.iter().take(n).copied()));
    }
    if let (Some(r), Some(scale)) = (&a.joint_rates, a.velocity_scale) {
        let _ = writeln!(
            s,
            "joint rates (rad/s) {}  (velocity scale {scale:.4})",
            row(r.iter().take(n).copied())
        );
    }
    if let Some(t) = &a.joint_torques {
        let _ = writeln!(s, "joint torques (N m) {}", row(t.iter().take(n).copied()));
    }
    let _ = writeln!(
        s,
        "lost direction      {}  (task space, base frame: the twist closest to being lost)",
        row(a.solution.min_left_vector.iter().copied())
    );
    if let Some(r) = &a.nullspace_rates {
        let _ = writeln!(s, "null-space (rad/s)  {}", row(r.iter().take(n).copied()));
    }
    s
}

/// `servoloop check`: what the configuration says, in a few lines: the model and where
/// it came from, each joint's kinematics and limits with the rule that gave each limit,
/// the joints a URDF has off the chain.
pub fn robot_summary(config: &Config) -> String {
    use crate::kinematics::JointKind;
    let r = config.robot();
    let mut s = String::new();
    let _ = writeln!(s, "{}: valid", config.source());
    let kinds = |k: JointKind| (0..r.dof()).filter(|&i| r.chain.kind(i) == k).count();
    let _ = writeln!(
        s,
        "robot {}: {} joints ({} revolute, {} prismatic), closed form: {}",
        r.name,
        r.dof(),
        kinds(JointKind::Revolute),
        kinds(JointKind::Prismatic),
        if r.closed_form.is_some() {
            "irb1400"
        } else {
            "none"
        }
    );
    model_table(&mut s, r);
    limits_table(&mut s, r);
    servo_settings(&mut s, config);
    s
}

/// The model: the DH table, or the URDF chain's joints (origin and axis) with what was
/// folded in and what was left out.
fn model_table(s: &mut String, r: &crate::config::RobotModel) {
    use crate::config::ModelSource;
    match &r.model {
        ModelSource::Dh(rows) => {
            let _ = writeln!(s, "model: standard DH table");
            let _ = writeln!(
                s,
                "{:<8} {:>8} {:>8} {:>8} {:>8}",
                "joint", "a m", "alpha", "d m", "offset"
            );
            for (i, j) in rows.iter().enumerate() {
                let _ = writeln!(
                    s,
                    "{:<8} {:>8.4} {:>8.4} {:>8.4} {:>8.4}",
                    r.joint_names[i], j.a, j.alpha, j.d, j.theta_offset
                );
            }
        }
        ModelSource::Urdf(u) => {
            let _ = writeln!(
                s,
                "model: URDF {}, chain {:?} -> {:?}",
                u.file, u.base_link, u.tip_link
            );
            let list = |v: &[String]| {
                if v.is_empty() {
                    "none".to_string()
                } else {
                    v.join(", ")
                }
            };
            let _ = writeln!(s, "fixed joints folded into the chain: {}", list(&u.folded));
            let _ = writeln!(s, "joints off the chain, ignored: {}", list(&u.ignored));
            let _ = writeln!(
                s,
                "{:<20} {:<9} {:<28} {:<28}",
                "joint", "kind", "origin xyz (m)", "axis"
            );
            for (i, j) in r.chain.joints().iter().enumerate() {
                let p = j.origin.translation.vector;
                let _ = writeln!(
                    s,
                    "{:<20} {:<9} [{:>7.4}, {:>7.4}, {:>7.4}]   [{:>6.3}, {:>6.3}, {:>6.3}]",
                    r.joint_names[i],
                    j.kind.as_str(),
                    p.x,
                    p.y,
                    p.z,
                    j.axis.x,
                    j.axis.y,
                    j.axis.z
                );
            }
        }
    }
}

/// Each joint's limits and the rule that gave each one.
fn limits_table(s: &mut String, r: &crate::config::RobotModel) {
    let _ = writeln!(
        s,
        "{:<20} {:>9} {:>9} {:>9} {:>9} {:>9}  limits from",
        "joint", "min", "max", "vmax /s", "amax /s2", "jmax /s3"
    );
    let l = &r.limits;
    for i in 0..r.dof() {
        let src = &r.limit_sources[i];
        let _ = writeln!(
            s,
            "{:<20} {:>9.4} {:>9.4} {:>9.4} {:>9.4} {:>9}  position: {}; velocity: {}; acceleration: {}; jerk: {}",
            r.joint_names[i],
            l.lower[i],
            l.upper[i],
            l.velocity[i],
            l.acceleration[i],
            if l.jerk_limited() {
                format!("{:.1}", l.jerk[i])
            } else {
                "-".to_string()
            },
            src.position.describe(),
            src.velocity.describe(),
            src.acceleration.describe(),
            src.jerk.describe(),
        );
    }
}

/// The servo's settings that shape the motion: null space, task mask, tool, rate and
/// timeouts, damping.
fn servo_settings(s: &mut String, config: &Config) {
    let (r, sv) = (config.robot(), config.servo());
    if sv.nullspace.is_on() {
        let _ = writeln!(
            s,
            "null-space task: gain {} 1/s, target {}",
            sv.nullspace.gain,
            row(sv.nullspace.target.iter().take(r.dof()).copied())
        );
    }
    if sv.task_mask != [true; 6] {
        let names = ["vx", "vy", "vz", "wx", "wy", "wz"];
        let tracked: Vec<&str> = names
            .iter()
            .zip(sv.task_mask)
            .filter(|(_, t)| *t)
            .map(|(n, _)| *n)
            .collect();
        let _ = writeln!(s, "task mask: tracks {} only", tracked.join(" "));
    }
    let t = r.chain.tool().translation.vector;
    let _ = writeln!(
        s,
        "tool point in flange frame (m): [{:.4}, {:.4}, {:.4}]",
        t.x, t.y, t.z
    );
    let q0 = JointVec::zeros();
    let (_, p0) = r.chain.forward(&q0);
    let _ = writeln!(
        s,
        "tool point at q = 0 (m, base): [{:.4}, {:.4}, {:.4}]",
        p0.x, p0.y, p0.z
    );
    let _ = writeln!(
        s,
        "servo: {} Hz {}, command timeout {} s, state timeout {} s, position margin {} rad",
        sv.rate_hz,
        sv.mode.as_str(),
        sv.command_timeout,
        sv.state_timeout,
        r.limits.position_margin
    );
    let _ = writeln!(
        s,
        "damping: {:?}, eps {}, lambda_max {}",
        sv.damping.variant, sv.damping.eps, sv.damping.lambda_max
    );
}

/// `servoloop contract`: every payload type's layout as a table.
pub fn contract_text(layouts: &[crate::contract::TypeLayout]) -> String {
    let mut s = String::new();
    for t in layouts {
        let _ = writeln!(
            s,
            "{} (type name {:?}): {} bytes, align {}",
            t.rust_name, t.type_name, t.size, t.align
        );
        for f in &t.fields {
            let _ = writeln!(
                s,
                "  {:>4}  {:<24} {:>4} B  {} x {}",
                f.offset, f.name, f.size, f.count, f.element
            );
        }
    }
    s
}

/// The header of a latency table whose first column, `title`, is `width` wide.
pub fn latency_header(title: &str, width: usize) -> String {
    format!(
        "{title:<width$} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "count", "p50 us", "p99 us", "p99.9 us", "max us"
    )
}

/// One row of a latency table: the one tabular rendering of a [`LatencySummary`] (its
/// `Display` is the one-line form).
pub fn latency_row(name: &str, width: usize, l: &LatencySummary) -> String {
    let [p50, p99, p999, max] = l.percentiles_us();
    format!(
        "{name:<width$} {:>10} {p50:>10.1} {p99:>10.1} {p999:>10.1} {max:>10.1}",
        l.count
    )
}
