//! The bench's SVG plot: percentile distributions on log scales, as HdrHistogram's own
//! plotter draws them.

/// An SVG of percentile distributions: x = 1/(1-percentile) on a log axis (the usual
/// HdrHistogram plot), y = latency in us on a log axis. One function: it is a drawing,
/// top to bottom (frame, grid, axes, curves, legend), with shared scale closures.
pub(super) fn svg_plot(title: &str, curves: &[(String, Vec<(f64, f64)>)]) -> String {
    use std::fmt::Write as _;
    let (w, h, ml, mr, mt, mb) = (900.0, 520.0, 70.0, 250.0, 40.0, 50.0);
    let (x_lo, x_hi) = (0.0f64, 5.0f64); // log10 of 1/(1-p): 1 .. 100000
    let all_y: Vec<f64> = curves
        .iter()
        .flat_map(|(_, c)| c.iter().map(|p| p.1))
        .filter(|v| *v > 0.0)
        .collect();
    let y_lo = all_y
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min)
        .max(0.01)
        .log10()
        .floor();
    let y_hi = all_y
        .iter()
        .cloned()
        .fold(0.0, f64::max)
        .max(1.0)
        .log10()
        .ceil()
        .max(y_lo + 1.0);
    let px = |x: f64| ml + (x.clamp(x_lo, x_hi) - x_lo) / (x_hi - x_lo) * (w - ml - mr);
    let py = |y: f64| h - mb - (y.max(10f64.powf(y_lo)).log10() - y_lo) / (y_hi - y_lo) * (h - mt - mb);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        s,
        r#"<rect width="100%" height="100%" fill="white"/><text x="{ml}" y="24" font-size="15">{title}</text>"#
    );
    for d in 0..=5 {
        let x = px(d as f64);
        let label = ["0%", "90%", "99%", "99.9%", "99.99%", "99.999%"][d];
        let _ = writeln!(
            s,
            r##"<line x1="{x}" y1="{mt}" x2="{x}" y2="{}" stroke="#ddd"/><text x="{x}" y="{}" text-anchor="middle">{label}</text>"##,
            h - mb,
            h - mb + 18.0
        );
    }
    let mut e = y_lo;
    while e <= y_hi {
        let y = py(10f64.powf(e));
        let _ = writeln!(
            s,
            r##"<line x1="{ml}" y1="{y}" x2="{}" y2="{y}" stroke="#ddd"/><text x="{}" y="{}" text-anchor="end">{} us</text>"##,
            w - mr,
            ml - 6.0,
            y + 4.0,
            10f64.powf(e)
        );
        e += 1.0;
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">percentile</text>"#,
        (ml + w - mr) / 2.0,
        h - 12.0
    );
    let colors = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
    ];
    for (i, (name, c)) in curves.iter().enumerate() {
        let color = colors[i % colors.len()];
        let pts: Vec<String> = c
            .iter()
            .filter(|(q, v)| *q < 1.0 && *v > 0.0)
            .map(|(q, v)| format!("{:.1},{:.1}", px((1.0 / (1.0 - q)).log10()), py(*v)))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline fill="none" stroke="{color}" stroke-width="2" points="{}"/>"#,
            pts.join(" ")
        );
        let ly = mt + 20.0 + i as f64 * 20.0;
        let _ = writeln!(
            s,
            r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{color}" stroke-width="3"/><text x="{}" y="{}">{name}</text>"#,
            w - mr + 10.0,
            w - mr + 35.0,
            w - mr + 40.0,
            ly + 4.0
        );
    }
    s.push_str("</svg>\n");
    s
}
