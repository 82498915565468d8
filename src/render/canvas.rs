//! The 2-D canvas every picture is drawn on: an opaque RGBA image
//! (tiny-skia for lines, rectangles and dashes), text in the embedded
//! DejaVu Sans (ab_glyph), and its encoding as PNG (png).

use std::path::Path;
use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use tiny_skia::{
    Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, StrokeDash, Transform,
};

use super::colour::Rgb;
use crate::store::{StoreError, write_atomic};

/// DejaVu Sans (Bitstream Vera licence), reduced to the characters the
/// pictures use; how to make them again: assets/fonts/README.md.
static REGULAR: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");
static BOLD: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-Bold-subset.ttf");

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weight {
    Regular,
    Bold,
}

/// Where a text's anchor point is, horizontally.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    Left,
    Centre,
    Right,
}

fn font(weight: Weight) -> &'static FontRef<'static> {
    static FONTS: OnceLock<[FontRef<'static>; 2]> = OnceLock::new();
    let fonts = FONTS.get_or_init(|| {
        [
            FontRef::try_from_slice(REGULAR).expect("the embedded font parses"),
            FontRef::try_from_slice(BOLD).expect("the embedded font parses"),
        ]
    });
    &fonts[match weight {
        Weight::Regular => 0,
        Weight::Bold => 1,
    }]
}

pub const BLACK: Rgb = [0, 0, 0];
pub const WHITE: Rgb = [255, 255, 255];

fn paint(colour: Rgb, alpha: f32) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(
        colour[0],
        colour[1],
        colour[2],
        (alpha.clamp(0.0, 1.0) * 255.0).round() as u8,
    ));
    p.anti_alias = true;
    p
}

/// A text's look.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Text {
    /// Pixels per em.
    pub size: f32,
    pub weight: Weight,
    pub align: Align,
    pub colour: Rgb,
}

/// A line's look.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pen {
    pub colour: Rgb,
    pub width: f32,
    pub alpha: f32,
    /// Dash and gap lengths, pixels.
    pub dash: Option<(f32, f32)>,
}

impl Pen {
    pub fn solid(colour: Rgb, width: f32) -> Pen {
        Pen {
            colour,
            width,
            alpha: 1.0,
            dash: None,
        }
    }
}

/// An opaque picture of `width` × `height` pixels, white to start with.
pub struct Canvas {
    pixmap: Pixmap,
}

impl Canvas {
    pub fn new(width: u32, height: u32) -> Canvas {
        let mut pixmap = Pixmap::new(width.max(1), height.max(1)).expect("a non-empty canvas");
        pixmap.fill(Color::WHITE);
        Canvas { pixmap }
    }

    pub fn width(&self) -> u32 {
        self.pixmap.width()
    }

    pub fn height(&self) -> u32 {
        self.pixmap.height()
    }

    /// Sets pixel (x, y); the canvas stays opaque, so its premultiplied
    /// bytes are plain RGB.
    #[inline]
    pub fn set(&mut self, x: u32, y: u32, c: Rgb) {
        let i = 4 * (y as usize * self.width() as usize + x as usize);
        self.pixmap.data_mut()[i..i + 4].copy_from_slice(&[c[0], c[1], c[2], 255]);
    }

    pub fn get(&self, x: u32, y: u32) -> Rgb {
        let i = 4 * (y as usize * self.width() as usize + x as usize);
        let d = self.pixmap.data();
        [d[i], d[i + 1], d[i + 2]]
    }

    /// Mixes `c` into pixel (x, y) with opacity `a`.
    fn blend(&mut self, x: i32, y: i32, c: Rgb, a: f32) {
        if x < 0 || y < 0 || x as u32 >= self.width() || y as u32 >= self.height() || a <= 0.0 {
            return;
        }
        let a = a.min(1.0);
        let old = self.get(x as u32, y as u32);
        let mix = |o: u8, n: u8| (o as f32 + (n as f32 - o as f32) * a).round() as u8;
        self.set(
            x as u32,
            y as u32,
            [mix(old[0], c[0]), mix(old[1], c[1]), mix(old[2], c[2])],
        );
    }

    pub fn fill_rect(&mut self, x: f32, y: f32, w: f32, h: f32, colour: Rgb, alpha: f32) {
        if let Some(r) = Rect::from_xywh(x, y, w, h) {
            self.pixmap
                .fill_rect(r, &paint(colour, alpha), Transform::identity(), None);
        }
    }

    /// A polyline through `points` (pixels), clipped to `clip` (x, y, w, h).
    pub fn polyline(&mut self, points: &[(f32, f32)], pen: Pen, clip: Option<[f32; 4]>) {
        if points.len() < 2 {
            return;
        }
        let mut pb = PathBuilder::new();
        pb.move_to(points[0].0, points[0].1);
        for &(x, y) in &points[1..] {
            pb.line_to(x, y);
        }
        let Some(path) = pb.finish() else {
            return;
        };
        let mut stroke = Stroke {
            width: pen.width,
            line_cap: LineCap::Butt,
            ..Stroke::default()
        };
        if let Some((on, off)) = pen.dash {
            stroke.dash = StrokeDash::new(vec![on, off], 0.0);
        }
        let mask = clip.and_then(|[x, y, w, h]| {
            let mut m = tiny_skia::Mask::new(self.width(), self.height())?;
            let rect = PathBuilder::from_rect(Rect::from_xywh(x, y, w, h)?);
            m.fill_path(&rect, FillRule::Winding, false, Transform::identity());
            Some(m)
        });
        self.pixmap.stroke_path(
            &path,
            &paint(pen.colour, pen.alpha),
            &stroke,
            Transform::identity(),
            mask.as_ref(),
        );
    }

    pub fn line(&mut self, a: (f32, f32), b: (f32, f32), pen: Pen) {
        self.polyline(&[a, b], pen, None);
    }

    /// The outline of a rectangle, 1 px wide on whole pixels.
    pub fn frame(&mut self, x: f32, y: f32, w: f32, h: f32, colour: Rgb) {
        let (x, y) = (x.round() + 0.5, y.round() + 0.5);
        let (w, h) = (w.round() - 1.0, h.round() - 1.0);
        self.polyline(
            &[(x, y), (x + w, y), (x + w, y + h), (x, y + h), (x, y)],
            Pen::solid(colour, 1.0),
            None,
        );
    }

    /// Draws `text` with its baseline at `y` and its anchor at `x`.
    /// Returns its width in pixels.
    pub fn text(&mut self, text: &str, x: f32, y: f32, style: Text) -> f32 {
        let width = text_width(text, style.size, style.weight);
        let x0 = match style.align {
            Align::Left => x,
            Align::Centre => x - 0.5 * width,
            Align::Right => x - width,
        };
        for_each_glyph_pixel(text, style.size, style.weight, |gx, gy, a| {
            self.blend(
                (x0 + gx).round() as i32,
                (y + gy).round() as i32,
                style.colour,
                a,
            )
        });
        width
    }

    /// Draws `text` turned a quarter anticlockwise (reading upwards), its
    /// baseline at x = `x` and its centre at height `y`.
    pub fn text_upwards(&mut self, text: &str, x: f32, y: f32, size: f32, colour: Rgb) {
        let width = text_width(text, size, Weight::Regular);
        // Glyph (gx, gy), gy measured down from the baseline, goes to
        // (x + gy, y + width/2 - gx).
        for_each_glyph_pixel(text, size, Weight::Regular, |gx, gy, a| {
            self.blend(
                (x + gy).round() as i32,
                (y + 0.5 * width - gx).round() as i32,
                colour,
                a,
            )
        });
    }

    /// The picture as an 8-bit RGB PNG.
    pub fn png(&self) -> Vec<u8> {
        let rgb: Vec<u8> = self
            .pixmap
            .data()
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width(), self.height());
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Balanced);
            let mut w = enc.write_header().expect("PNG header into memory");
            w.write_image_data(&rgb).expect("PNG data into memory");
        }
        out
    }

    /// Writes the PNG to `path` (under a temporary name, then renamed).
    pub fn save(&self, path: &Path) -> Result<(), StoreError> {
        write_atomic(path, &self.png())
    }
}

/// The advance width of `text` in pixels.
pub fn text_width(text: &str, size: f32, weight: Weight) -> f32 {
    let f = font(weight).as_scaled(PxScale::from(size));
    let mut w = 0.0;
    let mut last = None;
    for c in text.chars() {
        let id = f.glyph_id(c);
        if let Some(prev) = last {
            w += f.kern(prev, id);
        }
        w += f.h_advance(id);
        last = Some(id);
    }
    w
}

/// Calls `f(x, y, coverage)` for every pixel of `text` laid out from the
/// origin on its baseline (y down).
fn for_each_glyph_pixel(text: &str, size: f32, weight: Weight, mut f: impl FnMut(f32, f32, f32)) {
    let fr = font(weight);
    let sf = fr.as_scaled(PxScale::from(size));
    let mut x = 0.0;
    let mut last = None;
    for c in text.chars() {
        let id = sf.glyph_id(c);
        if let Some(prev) = last {
            x += sf.kern(prev, id);
        }
        let glyph = id.with_scale_and_position(PxScale::from(size), point(x, 0.0));
        x += sf.h_advance(id);
        last = Some(id);
        if let Some(outlined) = fr.outline_glyph(glyph) {
            let b = outlined.px_bounds();
            outlined.draw(|gx, gy, a| f(b.min.x + gx as f32, b.min.y + gy as f32, a));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Text is drawn where it is asked for, in its colour, and as wide as
    /// it measures; the PNG decodes to the same pixels.
    #[test]
    fn text_lands_where_it_measures_and_the_png_reads_back() {
        let mut c = Canvas::new(200, 40);
        let w = c.text(
            "Sq 1.25e-3 µm",
            10.0,
            30.0,
            Text {
                size: 16.0,
                weight: Weight::Regular,
                align: Align::Left,
                colour: BLACK,
            },
        );
        assert!(w > 80.0 && w < 150.0, "{w}");
        let dark: Vec<(u32, u32)> = (0..40)
            .flat_map(|y| (0..200).map(move |x| (x, y)))
            .filter(|&(x, y)| c.get(x, y)[0] < 128)
            .collect();
        assert!(dark.len() > 100, "{} dark pixels", dark.len());
        let xs = dark.iter().map(|p| p.0);
        let (lo, hi) = (xs.clone().min().unwrap(), xs.max().unwrap());
        assert!(
            lo >= 10 && (hi as f32) <= 10.0 + w + 1.0,
            "{lo}..{hi}, width {w}"
        );
        assert!(dark.iter().all(|p| p.1 <= 34), "the baseline is at 30");
        let png = c.png();
        let dec = png::Decoder::new(std::io::Cursor::new(&png));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (200, 40));
        for &(x, y) in &dark {
            let i = 3 * (y as usize * 200 + x as usize);
            assert_eq!(&buf[i..i + 3], &c.get(x, y)[..]);
        }
    }
}
