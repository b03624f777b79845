//! Plain SVG plots, written by hand: the trajectories of Fig. 4, metric distributions and
//! the crossing-angle sweep. No plotting dependency, a few hundred lines, text output that
//! diffs well and opens in any browser.

use std::fmt::Write as _;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    Line,
    Dashed,
    /// A line with a dot on every point.
    LineDots,
    Dots,
}

/// One named series of points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub color: &'static str,
    pub style: Style,
    pub points: Vec<(f64, f64)>,
}

/// An x–y plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// One metre is as long on both axes (maps, trajectories).
    pub equal_aspect: bool,
    /// Extra room around the data range, in data units.
    pub margin: f64,
    pub series: Vec<Series>,
}

/// Colours used consistently across plots.
pub const BLUE: &str = "#1f77b4";
pub const ORANGE: &str = "#d9730d";
pub const GREY: &str = "#7f7f7f";
pub const RED: &str = "#c62828";
pub const GREEN: &str = "#2e7d32";

const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 480.0;
const LEFT: f64 = 64.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 52.0;

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// About five round tick values covering [lo, hi].
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-9);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn fmt_tick(v: f64) -> String {
    let s = format!("{v:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Maps data coordinates into a plotting area.
struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    left: f64,
    top: f64,
    width: f64,
    height: f64,
}

impl Frame {
    fn x(&self, v: f64) -> f64 {
        self.left + (v - self.x0) / (self.x1 - self.x0) * self.width
    }
    fn y(&self, v: f64) -> f64 {
        self.top + self.height - (v - self.y0) / (self.y1 - self.y0) * self.height
    }

    /// Axes, grid, tick labels and axis labels.
    fn axes(&self, out: &mut String, x_label: &str, y_label: &str) {
        let (l, t, w, h) = (self.left, self.top, self.width, self.height);
        let _ = writeln!(
            out,
            r##"<rect x="{l}" y="{t}" width="{w}" height="{h}" fill="none" stroke="#444"/>"##
        );
        for v in ticks(self.x0, self.x1) {
            let x = self.x(v);
            let _ = writeln!(
                out,
                r##"<line x1="{x:.1}" y1="{t}" x2="{x:.1}" y2="{:.1}" stroke="#e4e4e4"/><text x="{x:.1}" y="{:.1}" font-size="11" text-anchor="middle">{}</text>"##,
                t + h,
                t + h + 15.0,
                fmt_tick(v)
            );
        }
        for v in ticks(self.y0, self.y1) {
            let y = self.y(v);
            let _ = writeln!(
                out,
                r##"<line x1="{l}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e4e4e4"/><text x="{:.1}" y="{:.1}" font-size="11" text-anchor="end">{}</text>"##,
                l + w,
                l - 5.0,
                y + 4.0,
                fmt_tick(v)
            );
        }
        let _ = writeln!(
            out,
            r##"<text x="{:.1}" y="{:.1}" font-size="12" text-anchor="middle">{}</text>"##,
            l + w / 2.0,
            t + h + 36.0,
            escape(x_label)
        );
        let (yx, yy) = (l - 44.0, t + h / 2.0);
        let _ = writeln!(
            out,
            r##"<text x="{yx:.1}" y="{yy:.1}" font-size="12" text-anchor="middle" transform="rotate(-90 {yx:.1} {yy:.1})">{}</text>"##,
            escape(y_label)
        );
    }
}

fn header(out: &mut String, width: f64, height: f64, title: &str) {
    let _ = writeln!(
        out,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif">"##
    );
    let _ = writeln!(
        out,
        r##"<rect width="{width}" height="{height}" fill="white"/><text x="12" y="24" font-size="15">{}</text>"##,
        escape(title)
    );
}

impl Plot {
    /// The plot as an SVG document.
    pub fn render(&self) -> String {
        let all = self.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = all.fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |(a, b, c, d), (x, y)| (a.min(*x), b.max(*x), c.min(*y), d.max(*y)),
        );
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        (x0, x1, y0, y1) = (
            x0 - self.margin,
            x1 + self.margin,
            y0 - self.margin,
            y1 + self.margin,
        );
        if x1 - x0 < 1e-9 {
            (x0, x1) = (x0 - 0.5, x1 + 0.5);
        }
        if y1 - y0 < 1e-9 {
            (y0, y1) = (y0 - 0.5, y1 + 0.5);
        }
        let (mut width, height) = (WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM);
        if self.equal_aspect {
            // Keep the height; size the width so that one unit is as long on both axes,
            // widening the x range instead if the plot would get too wide.
            let per_unit = height / (y1 - y0);
            let wanted = (x1 - x0) * per_unit;
            if wanted <= width {
                width = wanted.max(320.0);
                let mid = (x0 + x1) / 2.0;
                let half = width / per_unit / 2.0;
                (x0, x1) = (mid - half, mid + half);
            } else {
                let per_unit = width / (x1 - x0);
                let mid = (y0 + y1) / 2.0;
                let half = height / per_unit / 2.0;
                (y0, y1) = (mid - half, mid + half);
            }
        }
        let frame = Frame {
            x0,
            x1,
            y0,
            y1,
            left: LEFT,
            top: TOP,
            width,
            height,
        };
        let total_width = LEFT + width + RIGHT + 150.0;
        let mut out = String::new();
        header(&mut out, total_width, HEIGHT, &self.title);
        frame.axes(&mut out, &self.x_label, &self.y_label);
        for s in &self.series {
            let path: Vec<String> = s
                .points
                .iter()
                .map(|(x, y)| format!("{:.2},{:.2}", frame.x(*x), frame.y(*y)))
                .collect();
            if s.style != Style::Dots && path.len() > 1 {
                let dash = if s.style == Style::Dashed {
                    r#" stroke-dasharray="6 4""#
                } else {
                    ""
                };
                let _ = writeln!(
                    out,
                    r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="2"{dash}/>"#,
                    path.join(" "),
                    s.color
                );
            }
            if matches!(s.style, Style::Dots | Style::LineDots) || path.len() == 1 {
                for (x, y) in &s.points {
                    let _ = writeln!(
                        out,
                        r#"<circle cx="{:.2}" cy="{:.2}" r="3" fill="{}"/>"#,
                        frame.x(*x),
                        frame.y(*y),
                        s.color
                    );
                }
            }
        }
        for (i, s) in self.series.iter().enumerate() {
            let (x, y) = (LEFT + width + 16.0, TOP + 14.0 + 20.0 * i as f64);
            let _ = writeln!(
                out,
                r#"<line x1="{x:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{}" stroke-width="3"/><text x="{:.1}" y="{:.1}" font-size="12">{}</text>"#,
                x + 22.0,
                s.color,
                x + 28.0,
                y + 4.0,
                escape(&s.label)
            );
        }
        out.push_str("</svg>\n");
        out
    }
}

/// One panel of a distribution figure: a metric's values for each controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    pub title: String,
    /// (label, colour, values, a reference value drawn as a diamond, e.g. the paper's mean).
    pub groups: Vec<(String, &'static str, Vec<f64>, Option<f64>)>,
}

/// Box plots (quartiles, whiskers to the extremes, every value as a dot) in a row of
/// panels, with the reference values as diamonds.
pub fn distributions(title: &str, panels: &[Panel]) -> String {
    let panel_w = 200.0;
    let (top, height) = (TOP + 10.0, 300.0);
    let total_width = LEFT + panels.len() as f64 * (panel_w + LEFT) + RIGHT;
    let mut out = String::new();
    header(&mut out, total_width, top + height + BOTTOM + 30.0, title);
    for (p, panel) in panels.iter().enumerate() {
        let values = panel
            .groups
            .iter()
            .flat_map(|g| g.2.iter().copied().chain(g.3));
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        let pad = ((hi - lo) * 0.08).max(0.5);
        let frame = Frame {
            x0: 0.0,
            x1: panel.groups.len() as f64,
            y0: lo - pad,
            y1: hi + pad,
            left: LEFT + p as f64 * (panel_w + LEFT),
            top,
            width: panel_w,
            height,
        };
        let _ = writeln!(
            out,
            r##"<rect x="{}" y="{top}" width="{panel_w}" height="{height}" fill="none" stroke="#444"/>"##,
            frame.left
        );
        for v in ticks(frame.y0, frame.y1) {
            let y = frame.y(v);
            let _ = writeln!(
                out,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e4e4e4"/><text x="{:.1}" y="{:.1}" font-size="11" text-anchor="end">{}</text>"##,
                frame.left,
                frame.left + panel_w,
                frame.left - 5.0,
                y + 4.0,
                fmt_tick(v)
            );
        }
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" font-size="13" text-anchor="middle">{}</text>"#,
            frame.left + panel_w / 2.0,
            top + height + 40.0,
            escape(&panel.title)
        );
        for (g, (label, color, values, reference)) in panel.groups.iter().enumerate() {
            let cx = frame.x(g as f64 + 0.5);
            let mut sorted = values.clone();
            sorted.sort_unstable_by(f64::total_cmp);
            if let (Some(min), Some(max)) = (sorted.first(), sorted.last()) {
                let q = |f| frame.y(super::stats::quantile(&sorted, f));
                let (q1, med, q3) = (q(0.25), q(0.5), q(0.75));
                let _ = writeln!(
                    out,
                    r#"<line x1="{cx:.1}" y1="{:.1}" x2="{cx:.1}" y2="{:.1}" stroke="{color}"/><rect x="{:.1}" y="{q3:.1}" width="36" height="{:.1}" fill="{color}" fill-opacity="0.2" stroke="{color}"/><line x1="{:.1}" y1="{med:.1}" x2="{:.1}" y2="{med:.1}" stroke="{color}" stroke-width="3"/>"#,
                    frame.y(*min),
                    frame.y(*max),
                    cx - 18.0,
                    (q1 - q3).max(0.5),
                    cx - 18.0,
                    cx + 18.0
                );
            }
            for (i, v) in values.iter().enumerate() {
                // Deterministic jitter so that equal values stay visible.
                let jitter = ((i * 7919) % 17) as f64 - 8.0;
                let _ = writeln!(
                    out,
                    r#"<circle cx="{:.1}" cy="{:.1}" r="2" fill="{color}" fill-opacity="0.6"/>"#,
                    cx + 26.0 + jitter * 0.6,
                    frame.y(*v)
                );
            }
            if let Some(r) = reference {
                let y = frame.y(*r);
                let _ = writeln!(
                    out,
                    r#"<path d="M {:.1} {y:.1} l 6 -6 l 6 6 l -6 6 z" fill="none" stroke="black"/>"#,
                    cx - 6.0
                );
            }
            let _ = writeln!(
                out,
                r#"<text x="{cx:.1}" y="{:.1}" font-size="11" text-anchor="middle">{}</text>"#,
                top + height + 16.0,
                escape(label)
            );
        }
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 30.0), vec![0.0, 10.0, 20.0, 30.0]);
        assert_eq!(ticks(-2.5, 12.0), vec![0.0, 5.0, 10.0]);
        assert_eq!(
            ticks(0.0, 1.0),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(fmt_tick(0.6000000000000001), "0.6");
    }

    #[test]
    fn a_plot_is_one_svg_document_with_every_series_and_label() {
        let plot = Plot {
            title: "a < b".into(),
            x_label: "x, m".into(),
            y_label: "y, m".into(),
            equal_aspect: true,
            margin: 1.0,
            series: vec![
                Series {
                    label: "own".into(),
                    color: BLUE,
                    style: Style::Line,
                    points: vec![(0.0, 0.0), (0.0, 30.0)],
                },
                Series {
                    label: "intruder".into(),
                    color: GREY,
                    style: Style::Dashed,
                    points: vec![(1.0, 30.0), (1.0, 0.0)],
                },
            ],
        };
        let svg = plot.render();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert!(svg.contains("a &lt; b") && svg.contains("stroke-dasharray"));
        let d = distributions(
            "metrics",
            &[Panel {
                title: "minDis".into(),
                groups: vec![("mcvi".into(), BLUE, vec![1.0, 2.0, 3.0], Some(2.5))],
            }],
        );
        assert_eq!(d.matches("<circle").count(), 3);
        assert!(d.contains("<path"), "the reference diamond");
    }
}
