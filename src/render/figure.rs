//! The band picture around the rendered surface: its layout, the caption
//! (name, limits, Sq), the colour bar with its limits and unit, and the
//! scale bar in the store's length unit.

use super::canvas::{Align, BLACK, Canvas, Pen, Text, Weight};
use super::colour::{Rgb, diverging};

/// Where things go in a band picture of a given width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    pub width: u32,
    pub height: u32,
    /// The surface's panel: left, top, width, height.
    pub panel: [u32; 4],
    /// Font size of the caption's first line; the rest scale with it.
    pub text: f32,
}

/// Band pictures are at least this wide, so the caption fits.
pub const MIN_WIDTH: u32 = 480;
/// Bare pictures (thumbnails) are at least this wide.
pub const MIN_BARE_WIDTH: u32 = 16;

impl Layout {
    /// The layout for a picture `width` pixels wide of a surface whose
    /// projection is `aspect` times as high as wide.
    pub fn new(width: u32, aspect: f64) -> Layout {
        let width = width.max(MIN_WIDTH);
        let s = width as f32 / 1000.0;
        let margin = (16.0 * s).round() as u32;
        let caption = (78.0 * s).round() as u32;
        let bar_column = (160.0 * s).round() as u32;
        let footer = (52.0 * s).round() as u32;
        let pw = width - 2 * margin - bar_column;
        let ph = panel_height(pw, aspect);
        Layout {
            width,
            height: caption + ph + footer,
            panel: [margin, caption, pw, ph],
            text: 20.0 * s,
        }
    }

    /// The layout of a bare picture: the panel alone, `width` pixels wide
    /// (at least [`MIN_BARE_WIDTH`]), as high as a figure's panel of that
    /// width would be.
    pub fn bare(width: u32, aspect: f64) -> Layout {
        let width = width.max(MIN_BARE_WIDTH);
        let height = panel_height(width, aspect);
        Layout {
            width,
            height,
            panel: [0, 0, width, height],
            text: 0.0,
        }
    }
}

/// The height of a panel `width` pixels wide showing a surface `aspect`
/// times as high as wide; very flat or tall surfaces get a panel of
/// bounded shape, the camera fitting them inside.
fn panel_height(width: u32, aspect: f64) -> u32 {
    let aspect = if aspect.is_finite() { aspect } else { 1.0 };
    (width as f64 * aspect.clamp(0.35, 1.2)).round() as u32
}

/// What the decorations say.
pub struct Decorations<'a> {
    /// The band's name, bold, then the rest of the first line.
    pub title: &'a str,
    pub subtitle: &'a str,
    /// The second line.
    pub detail: &'a str,
    /// What the colours are (`height`), and in which unit.
    pub quantity: &'a str,
    pub unit: &'a str,
    /// The colour limits: the colour bar runs from −limit to +limit.
    pub limit: f64,
    /// Pixels per length unit, and the length unit's name, for the scale
    /// bar (none when the picture has no length scale).
    pub scale: Option<(f64, &'a str)>,
    /// What the view is (bottom right).
    pub view: &'a str,
    /// Whether edge (end-effect) pixels are drawn, so the key shows them.
    pub edge_key: Option<&'a str>,
}

/// The grey of edge (end-effect) vertices.
pub const EDGE_GREY: Rgb = [150, 150, 150];

/// Draws the caption, colour bar and scale bar around the panel.
pub fn decorate(canvas: &mut Canvas, layout: &Layout, d: &Decorations) {
    let t = layout.text;
    let [px, py, pw, ph] = layout.panel.map(|v| v as f32);
    let x0 = px;
    let w = canvas.text(
        d.title,
        x0,
        0.2 * py + t,
        Text {
            size: t,
            weight: Weight::Bold,
            align: Align::Left,
            colour: BLACK,
        },
    );
    canvas.text(
        d.subtitle,
        x0 + w + 0.6 * t,
        0.2 * py + t,
        Text {
            size: 0.8 * t,
            weight: Weight::Regular,
            align: Align::Left,
            colour: BLACK,
        },
    );
    canvas.text(
        d.detail,
        x0,
        0.2 * py + 2.2 * t,
        Text {
            size: 0.7 * t,
            weight: Weight::Regular,
            align: Align::Left,
            colour: [60, 60, 60],
        },
    );
    canvas.frame(px - 1.0, py - 1.0, pw + 2.0, ph + 2.0, [200, 200, 200]);
    colour_bar(canvas, layout, d);
    if let Some((scale, unit)) = d.scale {
        scale_bar(canvas, layout, scale, unit);
    }
    canvas.text(
        d.view,
        px + pw,
        py + ph + 0.35 * layout.panel[1] as f32,
        Text {
            size: 0.6 * t,
            weight: Weight::Regular,
            align: Align::Right,
            colour: [90, 90, 90],
        },
    );
}

fn colour_bar(canvas: &mut Canvas, layout: &Layout, d: &Decorations) {
    let t = layout.text;
    let [px, py, pw, ph] = layout.panel.map(|v| v as f32);
    let bx = px + pw + 0.9 * t;
    let bw = 1.1 * t;
    let top = py + 1.6 * t;
    let bottom = py + (ph - 2.8 * t).max(3.0 * t);
    canvas.text(
        d.quantity,
        bx,
        py + 0.6 * t,
        Text {
            size: 0.7 * t,
            weight: Weight::Bold,
            align: Align::Left,
            colour: BLACK,
        },
    );
    canvas.text(
        &format!("({})", d.unit),
        bx,
        py + 1.3 * t,
        Text {
            size: 0.6 * t,
            weight: Weight::Regular,
            align: Align::Left,
            colour: BLACK,
        },
    );
    let (y0, y1) = (top.round() as u32, bottom.round() as u32);
    for y in y0..y1 {
        let s = 1.0 - 2.0 * (y - y0) as f64 / (y1 - y0).max(1) as f64;
        let c = diverging(s);
        for x in bx.round() as u32..(bx + bw).round() as u32 {
            if x < canvas.width() && y < canvas.height() {
                canvas.set(x, y, c);
            }
        }
    }
    canvas.frame(bx, top, bw, bottom - top, BLACK);
    for k in 0..=4 {
        let s = 1.0 - k as f64 / 2.0;
        let y = top + (bottom - top) * k as f32 / 4.0;
        canvas.line((bx + bw, y), (bx + bw + 0.3 * t, y), Pen::solid(BLACK, 1.0));
        canvas.text(
            &number(s * d.limit),
            bx + bw + 0.45 * t,
            y + 0.25 * t,
            Text {
                size: 0.6 * t,
                weight: Weight::Regular,
                align: Align::Left,
                colour: BLACK,
            },
        );
    }
    if let Some(label) = d.edge_key {
        let y = bottom + 0.9 * t;
        canvas.fill_rect(bx, y, bw, 0.8 * t, EDGE_GREY, 1.0);
        canvas.frame(bx, y, bw, 0.8 * t, BLACK);
        canvas.text(
            label,
            bx + bw + 0.45 * t,
            y + 0.65 * t,
            Text {
                size: 0.6 * t,
                weight: Weight::Regular,
                align: Align::Left,
                colour: BLACK,
            },
        );
    }
}

/// A bar about a fifth of the panel wide, of a round length.
fn scale_bar(canvas: &mut Canvas, layout: &Layout, scale: f64, unit: &str) {
    if !(scale.is_finite() && scale > 0.0) {
        return;
    }
    let t = layout.text;
    let [px, py, pw, ph] = layout.panel.map(|v| v as f32);
    let length = round_length(0.2 * pw as f64 / scale);
    let len_px = (length * scale) as f32;
    let y = py + ph + 0.5 * (layout.height as f32 - py - ph) + 0.3 * t;
    let pen = Pen::solid(BLACK, (0.15 * t).max(2.0));
    canvas.line((px, y), (px + len_px, y), pen);
    for x in [px, px + len_px] {
        canvas.line((x, y - 0.3 * t), (x, y + 0.3 * t), Pen::solid(BLACK, 1.5));
    }
    canvas.text(
        &format!("{} {unit}", number(length)),
        px + len_px + 0.5 * t,
        y + 0.25 * t,
        Text {
            size: 0.7 * t,
            weight: Weight::Regular,
            align: Align::Left,
            colour: BLACK,
        },
    );
}

/// The largest 1, 2 or 5 × 10^k not above `x`.
pub fn round_length(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let decade = 10f64.powf(x.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * decade)
        .find(|&v| v <= x * (1.0 + 1e-9))
        .unwrap_or(decade)
}

/// A number for a label: four significant digits, plain between 0.001 and
/// 10⁴, else with an exponent; a true minus sign.
pub fn number(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    let s = if (1e-3..1e4).contains(&a) {
        let digits = (3 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{a:.digits$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        let s = format!("{a:.3e}");
        let (m, e) = s.split_once('e').expect("exponent form");
        let m = if m.contains('.') {
            m.trim_end_matches('0').trim_end_matches('.')
        } else {
            m
        };
        format!("{m}e{e}")
    };
    if v < 0.0 { format!("−{s}") } else { s }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_and_scale_bars_are_round() {
        assert_eq!(number(0.0054), "0.0054");
        assert_eq!(number(-1.8006e-3), "−0.001801");
        assert_eq!(number(2.5e-5), "2.5e-5");
        assert_eq!(number(1234.6), "1235");
        assert_eq!(number(0.25), "0.25");
        assert_eq!(round_length(0.37), 0.2);
        assert_eq!(round_length(7.0), 5.0);
        assert_eq!(round_length(1.0), 1.0);
        assert_eq!(round_length(0.0019), 0.001);
    }
}
