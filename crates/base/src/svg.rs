//! Dependency-free SVG figures: stacked panels with line series, point series and heat maps.
//!
//! Used by every command that draws (maps, zones, trajectories, logs, diagnosis) so the plots look alike.

use std::fmt::Write as _;
use std::path::Path;

const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

/// A heat map on a rectilinear grid: `z[iy * x.len() + ix]`. NaN cells are left blank.
#[derive(Debug, Clone, Default)]
pub struct Heat {
    /// Column coordinates (ascending), one per cell column.
    pub x: Vec<f64>,
    /// Row coordinates (ascending), one per cell row.
    pub y: Vec<f64>,
    /// Cell values, row-major: `z[iy * x.len() + ix]`; NaN leaves the cell blank.
    pub z: Vec<f64>,
    /// Label of the colour scale.
    pub z_label: String,
}

#[derive(Debug, Clone)]
enum Kind {
    Line,
    Points,
}

#[derive(Debug, Clone)]
struct Series {
    name: String,
    kind: Kind,
    pts: Vec<(f64, f64)>,
}

/// One panel (axes) of a figure.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
    heat: Option<Heat>,
}

impl Panel {
    /// An empty panel with a title and axis labels (units in the label text).
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Panel {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Default::default()
        }
    }
    /// Add a polyline series (non-finite points break the line).
    pub fn line(mut self, name: &str, pts: Vec<(f64, f64)>) -> Self {
        self.series.push(Series {
            name: name.into(),
            kind: Kind::Line,
            pts,
        });
        self
    }
    /// Add a scatter series.
    pub fn points(mut self, name: &str, pts: Vec<(f64, f64)>) -> Self {
        self.series.push(Series {
            name: name.into(),
            kind: Kind::Points,
            pts,
        });
        self
    }
    /// Set the panel's heat map (drawn below the series).
    pub fn heat(mut self, h: Heat) -> Self {
        self.heat = Some(h);
        self
    }

    fn bounds(&self) -> (f64, f64, f64, f64) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut add = |x: f64, y: f64| {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        };
        for s in &self.series {
            for &(x, y) in &s.pts {
                add(x, y);
            }
        }
        if let Some(h) = &self.heat {
            for &x in &h.x {
                for &y in &h.y {
                    add(x, y);
                }
            }
        }
        if !x0.is_finite() {
            return (0.0, 1.0, 0.0, 1.0);
        }
        if x1 - x0 <= 0.0 {
            x0 -= 0.5;
            x1 += 0.5;
        }
        if y1 - y0 <= 0.0 {
            y0 -= 0.5;
            y1 += 0.5;
        }
        let pad = 0.03 * (y1 - y0);
        (x0, x1, y0 - pad, y1 + pad)
    }
}

/// A figure of vertically stacked panels.
#[derive(Debug, Clone)]
pub struct Figure {
    title: String,
    panels: Vec<Panel>,
    width: f64,
    panel_height: f64,
}

/// Errors of writing a figure.
#[derive(Debug, thiserror::Error)]
pub enum SvgError {
    /// The file could not be created or written.
    #[error("cannot write SVG {path}")]
    Io {
        /// The path that was written to.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// "Nice" tick positions covering [lo, hi].
fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = hi - lo;
    let raw = span / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= n as f64)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut v = Vec::new();
    while t <= hi + 1e-9 * span && v.len() < 50 {
        v.push(if t.abs() < 1e-12 * step { 0.0 } else { t });
        t += step;
    }
    v
}

fn fmt_tick(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        format!("{v:.2e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

/// Map a value in [0, 1] to a blue→yellow colour.
fn colormap(t: f64) -> String {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let f = t * (stops.len() - 1) as f64;
    let i = (f.floor() as usize).min(stops.len() - 2);
    let w = f - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    let c = |x: f64, y: f64| (x + (y - x) * w).round() as u8;
    format!("#{:02x}{:02x}{:02x}", c(a.0, b.0), c(a.1, b.1), c(a.2, b.2))
}

impl Figure {
    /// An empty figure, 900 px wide with 320 px per panel.
    pub fn new(title: &str) -> Self {
        Figure {
            title: title.into(),
            panels: Vec::new(),
            width: 900.0,
            panel_height: 320.0,
        }
    }
    /// Append a panel below the existing ones.
    pub fn panel(mut self, p: Panel) -> Self {
        self.panels.push(p);
        self
    }
    /// Set the width and the height of each panel, in px.
    pub fn size(mut self, width: f64, panel_height: f64) -> Self {
        self.width = width;
        self.panel_height = panel_height;
        self
    }

    /// Render to SVG text.
    pub fn to_svg(&self) -> String {
        let (ml, mr, mt, mb) = (80.0, 170.0, 30.0, 50.0);
        let top = 30.0;
        let h = top + self.panels.len().max(1) as f64 * self.panel_height;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#,
            w = self.width
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = writeln!(
            s,
            r#"<text x="{}" y="20" text-anchor="middle" font-size="15">{}</text>"#,
            self.width / 2.0,
            esc(&self.title)
        );
        for (k, p) in self.panels.iter().enumerate() {
            let y_off = top + k as f64 * self.panel_height;
            let (px0, px1) = (ml, self.width - mr);
            let (py0, py1) = (y_off + mt, y_off + self.panel_height - mb);
            let (x0, x1, y0, y1) = p.bounds();
            let sx = |x: f64| px0 + (x - x0) / (x1 - x0) * (px1 - px0);
            let sy = |y: f64| py1 - (y - y0) / (y1 - y0) * (py1 - py0);
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{}" text-anchor="middle" font-size="13">{}</text>"#,
                (px0 + px1) / 2.0,
                py0 - 8.0,
                esc(&p.title)
            );
            if let Some(hm) = &p.heat {
                let finite: Vec<f64> = hm.z.iter().copied().filter(|v| v.is_finite()).collect();
                let zmin = finite.iter().copied().fold(f64::INFINITY, f64::min);
                let zmax = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let zr = if zmax > zmin { zmax - zmin } else { 1.0 };
                let (nx, ny) = (hm.x.len(), hm.y.len());
                let edge = |v: &[f64], i: usize| -> (f64, f64) {
                    let lo = if i == 0 {
                        v[0] - (v.get(1).unwrap_or(&(v[0] + 1.0)) - v[0]) / 2.0
                    } else {
                        (v[i - 1] + v[i]) / 2.0
                    };
                    let hi = if i + 1 == v.len() {
                        v[i] + (v[i] - if i > 0 { v[i - 1] } else { v[i] - 1.0 }) / 2.0
                    } else {
                        (v[i] + v[i + 1]) / 2.0
                    };
                    (lo, hi)
                };
                for iy in 0..ny {
                    let (ya, yb) = edge(&hm.y, iy);
                    for ix in 0..nx {
                        let z = hm.z.get(iy * nx + ix).copied().unwrap_or(f64::NAN);
                        if !z.is_finite() {
                            continue;
                        }
                        let (xa, xb) = edge(&hm.x, ix);
                        let (ax, bx) = (sx(xa.max(x0)), sx(xb.min(x1)));
                        let (ay, by) = (sy(yb.min(y1)), sy(ya.max(y0)));
                        let _ = writeln!(
                            s,
                            r#"<rect x="{ax:.2}" y="{ay:.2}" width="{:.2}" height="{:.2}" fill="{}"/>"#,
                            (bx - ax).max(0.1) + 0.3,
                            (by - ay).max(0.1) + 0.3,
                            colormap((z - zmin) / zr)
                        );
                    }
                }
                // colour bar
                let (cx, cy0, cy1) = (px1 + 95.0, py0, py1);
                for i in 0..50 {
                    let t = i as f64 / 49.0;
                    let yy = cy1 - t * (cy1 - cy0);
                    let _ = writeln!(
                        s,
                        r#"<rect x="{cx}" y="{:.2}" width="12" height="{:.2}" fill="{}"/>"#,
                        yy - (cy1 - cy0) / 49.0,
                        (cy1 - cy0) / 49.0 + 0.5,
                        colormap(t)
                    );
                }
                let _ = writeln!(
                    s,
                    r#"<text x="{}" y="{}" font-size="10">{}</text>"#,
                    cx + 15.0,
                    cy0 + 8.0,
                    fmt_tick(zmax)
                );
                let _ = writeln!(
                    s,
                    r#"<text x="{}" y="{}" font-size="10">{}</text>"#,
                    cx + 15.0,
                    cy1,
                    fmt_tick(zmin)
                );
                let _ = writeln!(
                    s,
                    r#"<text x="{}" y="{}" font-size="10">{}</text>"#,
                    cx - 5.0,
                    cy0 - 4.0,
                    esc(&hm.z_label)
                );
            }
            // axes and ticks
            let _ = writeln!(
                s,
                r#"<rect x="{px0}" y="{py0}" width="{}" height="{}" fill="none" stroke="black"/>"#,
                px1 - px0,
                py1 - py0
            );
            for t in ticks(x0, x1, 8) {
                let x = sx(t);
                let _ = writeln!(
                    s,
                    r##"<line x1="{x:.2}" y1="{py1}" x2="{x:.2}" y2="{}" stroke="black"/><line x1="{x:.2}" y1="{py0}" x2="{x:.2}" y2="{py1}" stroke="#ddd" stroke-width="0.5"/><text x="{x:.2}" y="{}" text-anchor="middle" font-size="10">{}</text>"##,
                    py1 + 4.0,
                    py1 + 16.0,
                    fmt_tick(t)
                );
            }
            for t in ticks(y0, y1, 6) {
                let y = sy(t);
                let _ = writeln!(
                    s,
                    r##"<line x1="{}" y1="{y:.2}" x2="{px0}" y2="{y:.2}" stroke="black"/><line x1="{px0}" y1="{y:.2}" x2="{px1}" y2="{y:.2}" stroke="#ddd" stroke-width="0.5"/><text x="{}" y="{:.2}" text-anchor="end" font-size="10">{}</text>"##,
                    px0 - 4.0,
                    px0 - 6.0,
                    y + 3.0,
                    fmt_tick(t)
                );
            }
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
                (px0 + px1) / 2.0,
                py1 + 34.0,
                esc(&p.x_label)
            );
            let _ = writeln!(
                s,
                r#"<text transform="translate({},{}) rotate(-90)" text-anchor="middle">{}</text>"#,
                px0 - 55.0,
                (py0 + py1) / 2.0,
                esc(&p.y_label)
            );
            let _ = writeln!(
                s,
                r#"<clipPath id="c{k}"><rect x="{px0}" y="{py0}" width="{}" height="{}"/></clipPath><g clip-path="url(#c{k})">"#,
                px1 - px0,
                py1 - py0
            );
            for (i, ser) in p.series.iter().enumerate() {
                let col = PALETTE[i % PALETTE.len()];
                match ser.kind {
                    Kind::Line => {
                        let mut d = String::new();
                        let mut pen = false;
                        for &(x, y) in &ser.pts {
                            if x.is_finite() && y.is_finite() {
                                let _ = write!(
                                    d,
                                    "{}{:.2},{:.2} ",
                                    if pen { "L" } else { "M" },
                                    sx(x),
                                    sy(y)
                                );
                                pen = true;
                            } else {
                                pen = false;
                            }
                        }
                        let _ = writeln!(
                            s,
                            r#"<path d="{d}" fill="none" stroke="{col}" stroke-width="1.5"/>"#
                        );
                    }
                    Kind::Points => {
                        for &(x, y) in ser
                            .pts
                            .iter()
                            .filter(|(x, y)| x.is_finite() && y.is_finite())
                        {
                            let _ = writeln!(
                                s,
                                r#"<circle cx="{:.2}" cy="{:.2}" r="2.5" fill="{col}"/>"#,
                                sx(x),
                                sy(y)
                            );
                        }
                    }
                }
            }
            let _ = writeln!(s, "</g>");
            // legend
            let lx = if p.heat.is_some() {
                px1 + 5.0
            } else {
                px1 + 10.0
            };
            for (i, ser) in p.series.iter().enumerate() {
                let col = PALETTE[i % PALETTE.len()];
                let ly = py0 + 14.0 + 16.0 * i as f64;
                let _ = writeln!(
                    s,
                    r#"<rect x="{lx}" y="{}" width="10" height="10" fill="{col}"/><text x="{}" y="{ly}" font-size="10">{}</text>"#,
                    ly - 9.0,
                    lx + 14.0,
                    esc(&ser.name)
                );
            }
        }
        s.push_str("</svg>\n");
        s
    }

    /// Write the figure to a file.
    pub fn save(&self, path: &Path) -> Result<(), SvgError> {
        std::fs::write(path, self.to_svg()).map_err(|e| SvgError::Io {
            path: path.display().to_string(),
            source: e,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_series_and_heat_with_escaping() {
        let fig = Figure::new("a < b")
            .panel(
                Panel::new("p", "x", "y")
                    .line(
                        "l",
                        vec![(0.0, 0.0), (1.0, 2.0), (f64::NAN, 1.0), (2.0, 3.0)],
                    )
                    .points("pt", vec![(0.5, 1.0)]),
            )
            .panel(Panel::new("h", "dw", "p").heat(Heat {
                x: vec![0.0, 1.0],
                y: vec![0.0, 1.0, 2.0],
                z: vec![0.0, 0.5, 1.0, 0.2, f64::NAN, 0.7],
                z_label: "P".into(),
            }));
        let s = fig.to_svg();
        assert!(s.starts_with("<svg") && s.ends_with("</svg>\n"));
        assert!(s.contains("a &lt; b"));
        // the NaN point breaks the line into two sub-paths
        let path = s.lines().find(|l| l.starts_with("<path")).unwrap();
        assert_eq!(path.matches('M').count(), 2, "{path}");
        assert_eq!(s.matches("<circle").count(), 1);
        // 2 panel frames + 2 clip rects + 2 legend swatches + 5 finite cells (NaN left blank) + 50 colour-bar steps
        assert_eq!(s.matches("<rect x=").count(), 2 + 2 + 2 + 5 + 50);
    }

    #[test]
    fn ticks_cover_range() {
        let t = ticks(0.0, 9.0e5, 6);
        assert!(
            t.first().copied().unwrap() >= 0.0 && *t.last().unwrap() <= 9.0e5 && t.len() >= 3,
            "{t:?}"
        );
    }
}
