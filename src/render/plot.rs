//! Line plots on a canvas, with linear or log axes, shaded spans along x
//! (band limits) and a legend: the spectrum of levels and the
//! transmission curves.

use super::canvas::{Align, BLACK, Canvas, Pen, Text, Weight, text_width};
use super::colour::Rgb;
use super::figure::number;

/// A line of points (x, y); points that cannot be shown (not finite, or
/// not positive on a log axis) break it.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: Option<String>,
    pub points: Vec<(f64, f64)>,
    pub pen: Pen,
    /// A dot at each point.
    pub markers: bool,
}

/// A stretch of the x axis, tinted and named at the top: `to` `None` runs
/// to the right end.
#[derive(Debug, Clone)]
pub struct Span {
    pub from: f64,
    pub to: Option<f64>,
    pub label: String,
    pub colour: Rgb,
}

#[derive(Debug, Clone, Default)]
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_log: bool,
    pub y_log: bool,
    /// The x range shown; else the data's.
    pub x_range: Option<(f64, f64)>,
    /// The y range shown; else the data's.
    pub y_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
    pub spans: Vec<Span>,
    /// Horizontal grey lines at these y.
    pub h_lines: Vec<f64>,
}

/// One axis: its range (as drawn, in log10 on a log axis) and pixels.
#[derive(Debug, Clone, Copy)]
struct Axis {
    log: bool,
    lo: f64,
    hi: f64,
    /// Pixel of `lo` and of `hi`.
    p0: f32,
    p1: f32,
}

impl Axis {
    fn new(log: bool, values: impl Iterator<Item = f64>, fixed: Option<(f64, f64)>) -> Axis {
        let (lo, hi) = match fixed {
            Some((lo, hi)) => (t(log, lo), t(log, hi)),
            None => {
                let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
                    lo = lo.min(t(log, v));
                    hi = hi.max(t(log, v));
                }
                if lo > hi {
                    (0.0, 1.0)
                } else {
                    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 };
                    (lo - pad, hi + pad)
                }
            }
        };
        Axis {
            log,
            lo,
            hi: if hi > lo { hi } else { lo + 1.0 },
            p0: 0.0,
            p1: 1.0,
        }
    }

    fn at(&self, v: f64) -> Option<f32> {
        if !v.is_finite() || (self.log && v <= 0.0) {
            return None;
        }
        let f = (t(self.log, v) - self.lo) / (self.hi - self.lo);
        Some(self.p0 + (self.p1 - self.p0) * f as f32)
    }

    fn contains(&self, v: f64) -> bool {
        v.is_finite() && (!self.log || v > 0.0) && {
            let x = t(self.log, v);
            x >= self.lo - 1e-9 && x <= self.hi + 1e-9
        }
    }

    /// Labelled ticks and unlabelled ones.
    fn ticks(&self) -> (Vec<f64>, Vec<f64>) {
        if self.log {
            let decades = self.hi - self.lo;
            let (mut major, mut minor) = (Vec::new(), Vec::new());
            let mut k = self.lo.floor() as i32;
            while k as f64 <= self.hi.ceil() {
                for m in 1..10 {
                    let v = m as f64 * 10f64.powi(k);
                    if !self.contains(v) {
                        continue;
                    }
                    let labelled = m == 1
                        || (decades < 2.5 && (m == 2 || m == 5))
                        || (decades < 0.8 && m <= 5);
                    if labelled { &mut major } else { &mut minor }.push(v);
                }
                k += 1;
            }
            (major, minor)
        } else {
            let step = super::figure::round_length((self.hi - self.lo) / 5.0);
            let mut v = (self.lo / step).ceil() * step;
            let mut major = Vec::new();
            while v <= self.hi + 1e-9 * step {
                major.push(if v.abs() < 1e-9 * step { 0.0 } else { v });
                v += step;
            }
            (major, Vec::new())
        }
    }
}

fn t(log: bool, v: f64) -> f64 {
    if log { v.log10() } else { v }
}

const GRID: Rgb = [225, 225, 225];

impl Plot {
    /// The plot as a picture of `width` × `height` pixels.
    pub fn draw(&self, width: u32, height: u32) -> Canvas {
        let mut c = Canvas::new(width, height);
        let s = width as f32 / 960.0;
        let ts = 13.0 * s;
        let labelled: Vec<&Series> = self.series.iter().filter(|x| x.label.is_some()).collect();
        let legend_w = labelled
            .iter()
            .filter_map(|x| x.label.as_deref())
            .map(|l| text_width(l, ts, Weight::Regular))
            .fold(0.0f32, f32::max);
        let right = if labelled.is_empty() {
            24.0 * s
        } else {
            legend_w + 60.0 * s
        };
        let (left, top, bottom) = (82.0 * s, 48.0 * s, 58.0 * s);
        let (pw, ph) = (width as f32 - left - right, height as f32 - top - bottom);
        let points = || self.series.iter().flat_map(|x| x.points.iter());
        let mut xa = Axis::new(self.x_log, points().map(|p| p.0), self.x_range);
        let mut ya = Axis::new(
            self.y_log,
            points().map(|p| p.1).chain(self.h_lines.iter().copied()),
            self.y_range,
        );
        (xa.p0, xa.p1) = (left, left + pw);
        (ya.p0, ya.p1) = (top + ph, top);
        let clip = [left, top, pw, ph];
        c.text(
            &self.title,
            left,
            28.0 * s,
            Text {
                size: 1.15 * ts,
                weight: Weight::Bold,
                align: Align::Left,
                colour: BLACK,
            },
        );
        // Spans under everything else.
        for sp in &self.spans {
            let x0 = xa.at(sp.from).unwrap_or(left).clamp(left, left + pw);
            let x1 = sp
                .to
                .and_then(|v| xa.at(v))
                .unwrap_or(left + pw)
                .clamp(left, left + pw);
            if x1 <= x0 {
                continue;
            }
            c.fill_rect(x0, top, x1 - x0, ph, sp.colour, 0.18);
            for x in [x0, x1] {
                if x > left + 0.5 && x < left + pw - 0.5 {
                    let pen = Pen {
                        dash: Some((5.0 * s, 3.0 * s)),
                        ..Pen::solid(sp.colour, 1.5 * s)
                    };
                    c.line((x, top), (x, top + ph), pen);
                }
            }
            let lw = text_width(&sp.label, 0.9 * ts, Weight::Bold);
            if lw + 4.0 < x1 - x0 {
                c.text(
                    &sp.label,
                    0.5 * (x0 + x1),
                    top + 16.0 * s,
                    Text {
                        size: 0.9 * ts,
                        weight: Weight::Bold,
                        align: Align::Centre,
                        colour: sp.colour.map(|v| (v as f32 * 0.6) as u8),
                    },
                );
            }
        }
        let (xmaj, xmin) = xa.ticks();
        let (ymaj, ymin) = ya.ticks();
        for &v in xmaj.iter().chain(&xmin) {
            if let Some(x) = xa.at(v) {
                c.line((x, top), (x, top + ph), Pen::solid(GRID, 1.0));
            }
        }
        for &v in ymaj.iter().chain(&ymin) {
            if let Some(y) = ya.at(v) {
                c.line((left, y), (left + pw, y), Pen::solid(GRID, 1.0));
            }
        }
        for &v in &self.h_lines {
            if let Some(y) = ya.at(v) {
                c.line((left, y), (left + pw, y), Pen::solid([150, 150, 150], 1.0));
            }
        }
        for &v in &xmaj {
            if let Some(x) = xa.at(v) {
                c.line(
                    (x, top + ph),
                    (x, top + ph + 5.0 * s),
                    Pen::solid(BLACK, 1.0),
                );
                c.text(
                    &number(v),
                    x,
                    top + ph + 20.0 * s,
                    Text {
                        size: ts,
                        weight: Weight::Regular,
                        align: Align::Centre,
                        colour: BLACK,
                    },
                );
            }
        }
        for &v in &ymaj {
            if let Some(y) = ya.at(v) {
                c.line((left - 5.0 * s, y), (left, y), Pen::solid(BLACK, 1.0));
                c.text(
                    &number(v),
                    left - 8.0 * s,
                    y + 4.0 * s,
                    Text {
                        size: ts,
                        weight: Weight::Regular,
                        align: Align::Right,
                        colour: BLACK,
                    },
                );
            }
        }
        c.text(
            &self.x_label,
            left + 0.5 * pw,
            height as f32 - 14.0 * s,
            Text {
                size: ts,
                weight: Weight::Regular,
                align: Align::Centre,
                colour: BLACK,
            },
        );
        c.text_upwards(&self.y_label, 18.0 * s, top + 0.5 * ph, ts, BLACK);
        for x in &self.series {
            let mut run: Vec<(f32, f32)> = Vec::new();
            let mut runs = Vec::new();
            for &(px, py) in &x.points {
                match (xa.at(px), ya.at(py)) {
                    (Some(a), Some(b)) => run.push((a, b)),
                    _ => runs.push(std::mem::take(&mut run)),
                }
            }
            runs.push(run);
            for r in &runs {
                c.polyline(r, x.pen, Some(clip));
                if x.markers {
                    for &(a, b) in r {
                        if a >= left && a <= left + pw && b >= top && b <= top + ph {
                            let m = 2.0 * x.pen.width.max(1.5 * s);
                            c.fill_rect(a - 0.5 * m, b - 0.5 * m, m, m, x.pen.colour, 1.0);
                        }
                    }
                }
            }
        }
        c.frame(left, top, pw, ph, BLACK);
        for (i, x) in labelled.iter().enumerate() {
            let (lx, ly) = (left + pw + 14.0 * s, top + 10.0 * s + 19.0 * s * i as f32);
            c.line(
                (lx, ly),
                (lx + 28.0 * s, ly),
                Pen {
                    alpha: 1.0,
                    ..x.pen
                },
            );
            c.text(
                x.label.as_deref().unwrap_or(""),
                lx + 36.0 * s,
                ly + 4.5 * s,
                Text {
                    size: ts,
                    weight: Weight::Regular,
                    align: Align::Left,
                    colour: BLACK,
                },
            );
        }
        c
    }
}

/// Colours of series and spans, told apart by people with the common
/// colour-vision deficiencies (Okabe and Ito).
pub const PALETTE: [Rgb; 8] = [
    [0, 114, 178],
    [213, 94, 0],
    [0, 158, 115],
    [204, 121, 167],
    [230, 159, 0],
    [86, 180, 233],
    [120, 120, 120],
    [240, 228, 66],
];

/// The spectrum of levels: each level's Sq (and the RMS of its whole
/// detail) against its cut-off wavelength, both axes log, with the bands'
/// wavelength spans.
pub fn spectrum(s: &crate::bands::spectrum::Spectrum, width: u32) -> Canvas {
    let unit = s.unit();
    let sq: Vec<(f64, f64)> = s
        .levels
        .iter()
        .map(|r| (r.cutoff, r.parameters.map_or(f64::NAN, |p| p.sq)))
        .collect();
    let rms: Vec<(f64, f64)> = s.levels.iter().map(|r| (r.cutoff, r.rms)).collect();
    // Room left of the first level for the shortest band's span, and
    // right of the last for the form's.
    let (first, last) = (
        s.levels.first().map_or(1.0, |r| r.cutoff),
        s.levels.last().map_or(1.0, |r| r.cutoff),
    );
    let x_range = (first > 0.0 && last >= first).then_some((first / 2.0, last * 1.6));
    let cutoffs = match s.cutoffs_from {
        crate::bands::spectrum::CutoffSource::Schedule => "scheduled",
        crate::bands::spectrum::CutoffSource::Measured => "measured",
        crate::bands::spectrum::CutoffSource::Estimate => "estimated",
    };
    let plot = Plot {
        title: format!("Spectrum of levels: {}", s.store),
        x_label: format!("cut-off wavelength of the level, {unit} ({cutoffs}, log)"),
        y_label: format!(
            "RMS, {} (log)",
            if s.field == "xyz" || s.field == "height" {
                unit
            } else {
                "field units"
            }
        ),
        x_log: true,
        y_log: true,
        x_range,
        series: vec![
            Series {
                label: Some("Sq of the level's height".into()),
                points: sq,
                pen: Pen::solid(PALETTE[0], 2.2),
                markers: true,
            },
            Series {
                label: Some("RMS of its whole detail".into()),
                points: rms,
                pen: Pen {
                    dash: Some((6.0, 4.0)),
                    ..Pen::solid(PALETTE[6], 1.5)
                },
                markers: false,
            },
        ],
        spans: s
            .bands
            .iter()
            .enumerate()
            .flat_map(|(i, b)| {
                let colour = PALETTE[(i + 1) % PALETTE.len()];
                b.spans.iter().map(move |&(from, to)| Span {
                    from,
                    to,
                    label: b.name.clone(),
                    colour,
                })
            })
            .collect(),
        ..Plot::default()
    };
    plot.draw(width, width * 5 / 8)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A line of slope one on log axes is drawn where its points are: the
    /// series' colour appears near the diagonal of the plot area and
    /// nowhere far from it.
    #[test]
    fn a_series_is_drawn_through_its_points() {
        let colour = [213, 94, 0];
        let plot = Plot {
            title: "test".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x_log: true,
            y_log: true,
            series: vec![Series {
                label: None,
                points: (0..=30)
                    .map(|k| 10f64.powf(k as f64 / 10.0))
                    .map(|v| (v, v))
                    .collect(),
                pen: Pen::solid(colour, 2.0),
                markers: false,
            }],
            ..Plot::default()
        };
        let c = plot.draw(400, 300);
        let xa = |v: f64| {
            let (lo, hi) = (-0.15, 3.15);
            let s = 400.0 / 960.0;
            let (left, right) = (82.0 * s, 400.0 - 24.0 * s);
            left + (right - left) * ((v.log10() - lo) / (hi - lo)) as f32
        };
        let ya = |v: f64| {
            let (lo, hi) = (-0.15, 3.15);
            let s = 400.0 / 960.0;
            let (top, bottom) = (48.0 * s, 300.0 - 58.0 * s);
            bottom - (bottom - top) * ((v.log10() - lo) / (hi - lo)) as f32
        };
        let mut on = 0;
        for y in 0..300 {
            for x in 0..400 {
                let p = c.get(x, y);
                if p[0] > 180 && p[2] < 60 {
                    on += 1;
                    // Distance to the diagonal through (1, 1) and (1000, 1000).
                    let (ax, ay, bx, by) = (xa(1.0), ya(1.0), xa(1000.0), ya(1000.0));
                    let (dx, dy) = (bx - ax, by - ay);
                    let d = ((x as f32 + 0.5 - ax) * dy - (y as f32 + 0.5 - ay) * dx).abs()
                        / (dx * dx + dy * dy).sqrt();
                    assert!(d < 3.0, "pixel ({x}, {y}) {d:.1} px off the line");
                }
            }
        }
        assert!(on > 200, "{on} pixels of the line");
    }
}
