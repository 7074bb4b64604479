//! `servoloop plot`: an SVG of a recording (or a time span of it): the joint rates, the
//! smallest singular value and the status over time, for a user without Foxglove or
//! PlotJuggler. Each series is reduced to at most [`COLUMNS`] columns of (min, max), so
//! a one-tick spike stays visible however long the span.

use crate::contract::{MAX_JOINTS, StatusCode};
use crate::recording::Recording;
use crate::recording::TickRecord;
use std::fmt::Write as _;

/// Horizontal resolution: one (min, max) pair per column.
pub const COLUMNS: usize = 1200;
const WIDTH: f64 = 1200.0;
const PANEL: f64 = 220.0;
const LEFT: f64 = 70.0;
const COLORS: [&str; MAX_JOINTS] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
];

/// `servoloop plot`: the recording in `a.files` drawn; the SVG's path and its tick count.
pub fn command(a: &crate::cli::args::PlotArgs) -> Result<(std::path::PathBuf, usize), crate::cli::ToolError> {
    let rec = crate::recording::read(&a.files).map_err(|e| crate::cli::UsageError(e.to_string()))?;
    Ok(write(&rec, a.from, a.to, a.output.clone())?)
}

/// The SVG of `rec` between `from` and `to` (s) written to `output` (default: the first
/// file's name with `.svg`); the path written and the ticks drawn.
pub fn write(
    rec: &Recording,
    from: Option<f64>,
    to: Option<f64>,
    output: Option<std::path::PathBuf>,
) -> Result<(std::path::PathBuf, usize), std::io::Error> {
    let ticks = span(rec, from, to);
    let first = rec.files.first().cloned().unwrap_or_default();
    let title = format!(
        "{}: {}",
        rec.meta.get("robot").map_or("?", String::as_str),
        first.display()
    );
    let svg = svg(&ticks, &rec.joint_names(), &title);
    let out = output.unwrap_or_else(|| first.with_extension("svg"));
    // A new file renamed over the name: a symlink planted at it is replaced, not followed.
    let written = match (out.parent(), out.file_name().and_then(|n| n.to_str())) {
        (Some(dir), Some(name)) => {
            let dir = if dir.as_os_str().is_empty() {
                std::path::Path::new(".")
            } else {
                dir
            };
            crate::sys::files::replace_file(dir, name, svg.as_bytes())
        }
        _ => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a file name",
        )),
    };
    written.map_err(|e| std::io::Error::new(e.kind(), format!("writing {}: {e}", out.display())))?;
    Ok((out, ticks.len()))
}

/// The ticks between `from` and `to` seconds after the recording's first tick.
pub fn span(rec: &Recording, from: Option<f64>, to: Option<f64>) -> Vec<TickRecord> {
    let Some(t0) = rec.ticks.first().map(|r| r.wake_ns) else {
        return Vec::new();
    };
    let at = |r: &TickRecord| (r.wake_ns.saturating_sub(t0)) as f64 * 1e-9;
    rec.ticks
        .iter()
        .filter(|r| from.is_none_or(|f| at(r) >= f) && to.is_none_or(|t| at(r) <= t))
        .copied()
        .collect()
}

/// (min, max) of `value` per column over `ticks`.
fn columns(ticks: &[TickRecord], value: impl Fn(&TickRecord) -> f64) -> Vec<(usize, f64, f64)> {
    let n = ticks.len().max(1);
    let mut out: Vec<(usize, f64, f64)> = Vec::new();
    for (i, r) in ticks.iter().enumerate() {
        let v = value(r);
        if !v.is_finite() {
            continue;
        }
        let c = i * COLUMNS / n;
        match out.last_mut() {
            Some(last) if last.0 == c => {
                last.1 = last.1.min(v);
                last.2 = last.2.max(v);
            }
            _ => out.push((c, v, v)),
        }
    }
    out
}

/// The SVG of `ticks` (joint names for the legend).
pub fn svg(ticks: &[TickRecord], joint_names: &[String], title: &str) -> String {
    let mut s = String::new();
    let height = 3.0 * PANEL + 80.0;
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{height}" font-family="sans-serif" font-size="12">"#,
        WIDTH + LEFT + 20.0
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{LEFT}" y="20" font-size="15">{}</text>"#,
        escape(title)
    );
    let Some((first, last)) = ticks.first().zip(ticks.last()) else {
        let _ = writeln!(s, r#"<text x="{LEFT}" y="60">no ticks in this span</text></svg>"#);
        return s;
    };
    let seconds = last.wake_ns.saturating_sub(first.wake_ns) as f64 * 1e-9;
    let dof = joint_names.len().clamp(1, MAX_JOINTS);
    let x = |c: usize| LEFT + c as f64 * WIDTH / COLUMNS as f64;

    // Panel 1: the joint rates.
    let series: Vec<_> = (0..dof)
        .map(|j| columns(ticks, |r| r.rates.velocity[j]))
        .collect();
    let (lo, hi) = bounds(series.iter().flatten());
    let top = 40.0;
    frame(&mut s, top, "joint rates (rad/s)", lo, hi);
    for (j, col) in series.iter().enumerate() {
        polyline(&mut s, col, top, lo, hi, COLORS[j], &x);
        let name = joint_names.get(j).map_or("", String::as_str);
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" fill="{}">{}</text>"#,
            LEFT + 10.0 + j as f64 * 110.0,
            top + 14.0,
            COLORS[j],
            escape(name)
        );
    }

    // Panel 2: sigma_min (the wire's -1 for "no joint state" left out).
    let sigma = columns(ticks, |r| {
        if r.rates.sigma_min >= 0.0 {
            r.rates.sigma_min
        } else {
            f64::NAN
        }
    });
    let (lo, hi) = bounds(sigma.iter());
    let top = 40.0 + PANEL + 20.0;
    frame(&mut s, top, "sigma_min", lo.min(0.0), hi);
    polyline(&mut s, &sigma, top, lo.min(0.0), hi, "#333333", &x);

    // Panel 3: the status, one band per tick run of one code.
    let top = 40.0 + 2.0 * (PANEL + 20.0);
    let _ = writeln!(s, r#"<text x="{LEFT}" y="{}">status</text>"#, top - 4.0);
    let n = ticks.len();
    let mut start = 0;
    for i in 1..=n {
        if i == n || ticks[i].rates.status != ticks[start].rates.status {
            let code = ticks[start].rates.status;
            let (x0, x1) = (
                x(start * COLUMNS / n),
                x(i * COLUMNS / n).max(x(start * COLUMNS / n) + 0.5),
            );
            let _ = writeln!(
                s,
                r#"<rect x="{x0:.1}" y="{top}" width="{:.1}" height="30" fill="{}"><title>{}</title></rect>"#,
                x1 - x0,
                status_color(code),
                StatusCode::from_u32(code).map_or("?", |c| c.name())
            );
            start = i;
        }
    }
    let mut seen: Vec<u32> = ticks.iter().map(|r| r.rates.status).collect();
    seen.sort_unstable();
    seen.dedup();
    for (k, code) in seen.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<rect x="{}" y="{}" width="10" height="10" fill="{}"/><text x="{}" y="{}">{}</text>"#,
            LEFT + k as f64 * 150.0,
            top + 40.0,
            status_color(*code),
            LEFT + 14.0 + k as f64 * 150.0,
            top + 49.0,
            StatusCode::from_u32(*code).map_or("?", |c| c.name())
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{LEFT}" y="{}">{} ticks, {seconds:.3} s from tick {}</text>"#,
        height - 10.0,
        n,
        first.tick
    );
    s.push_str("</svg>\n");
    s
}

fn bounds<'a>(it: impl Iterator<Item = &'a (usize, f64, f64)>) -> (f64, f64) {
    let (lo, hi) = it.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), c| {
        (l.min(c.1), h.max(c.2))
    });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-12 {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo, hi)
    }
}

fn frame(s: &mut String, top: f64, label: &str, lo: f64, hi: f64) {
    let _ = writeln!(
        s,
        r##"<rect x="{LEFT}" y="{top}" width="{WIDTH}" height="{PANEL}" fill="none" stroke="#999"/>"##
    );
    let _ = writeln!(s, r#"<text x="{LEFT}" y="{}">{label}</text>"#, top - 4.0);
    let _ = writeln!(s, r#"<text x="4" y="{}">{hi:.3}</text>"#, top + 10.0);
    let _ = writeln!(s, r#"<text x="4" y="{}">{lo:.3}</text>"#, top + PANEL);
}

fn polyline(
    s: &mut String,
    col: &[(usize, f64, f64)],
    top: f64,
    lo: f64,
    hi: f64,
    color: &str,
    x: &dyn Fn(usize) -> f64,
) {
    let y = |v: f64| top + PANEL - (v - lo) / (hi - lo) * PANEL;
    let mut pts = String::new();
    for &(c, a, b) in col {
        let _ = write!(pts, "{:.1},{:.1} {:.1},{:.1} ", x(c), y(a), x(c), y(b));
    }
    let _ = writeln!(
        s,
        r#"<polyline fill="none" stroke="{color}" stroke-width="1" points="{pts}"/>"#
    );
}

fn status_color(code: u32) -> &'static str {
    match StatusCode::from_u32(code) {
        Some(StatusCode::Ok | StatusCode::Arrived) => "#2ca02c",
        Some(StatusCode::Damped | StatusCode::Scaled | StatusCode::Ramping) => "#bcbd22",
        Some(StatusCode::JointLimit | StatusCode::CollisionLimited) => "#ff7f0e",
        Some(StatusCode::CommandTimeout | StatusCode::NoCommand) => "#aec7e8",
        Some(StatusCode::StaleJointState | StatusCode::InvalidInput | StatusCode::SourceConflict) => {
            "#d62728"
        }
        None => "#000000",
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_one_tick_spike_survives_the_reduction_to_columns() {
        let mut ticks: Vec<TickRecord> = (1..=100_000u64)
            .map(|t| TickRecord {
                tick: t,
                wake_ns: t * 100_000,
                ..TickRecord::default()
            })
            .collect();
        ticks[54_321].rates.velocity[0] = 2.5;
        let c = columns(&ticks, |r| r.rates.velocity[0]);
        assert!(c.len() <= COLUMNS);
        assert_eq!(c.iter().map(|c| c.2).fold(0.0, f64::max), 2.5);
        let svg = svg(&ticks, &["a".into()], "t");
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        assert!(svg.contains("100000 ticks"));
    }
}
