//! The triangle rasteriser: an orthographic camera and a z-buffer of the
//! image's size that keeps, per pixel, the nearest triangle's corners and
//! the pixel centre's barycentric weights on them. Values are not drawn
//! here: they arrive later, frame by frame of store rows
//! ([`FrameBuckets`]), and are interpolated with the kept weights, so no
//! per-vertex array of the mesh is ever built.

/// An orthographic view: screen x along `right`, screen y down along
/// −`up`, depth along `toward` (from the surface to the viewer, so a larger
/// depth is nearer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub right: [f64; 3],
    pub up: [f64; 3],
    pub toward: [f64; 3],
    /// Pixels per length unit.
    pub scale: f64,
    /// The point (in `right`, `up` coordinates) at the image's centre.
    pub centre: [f64; 2],
    pub width: u32,
    pub height: u32,
}

impl Camera {
    /// The camera looking along −`toward` whose image of the extent
    /// `[min right, max right, min up, max up]` fills `width` × `height`
    /// less `margin` pixels on every side, keeping the aspect ratio.
    pub fn fit(
        [right, up, toward]: [[f64; 3]; 3],
        extent: [f64; 4],
        width: u32,
        height: u32,
        margin: u32,
    ) -> Camera {
        let [r0, r1, u0, u1] = extent;
        let (span_r, span_u) = ((r1 - r0).max(0.0), (u1 - u0).max(0.0));
        let (w, h) = (
            (width.saturating_sub(2 * margin)).max(1) as f64,
            (height.saturating_sub(2 * margin)).max(1) as f64,
        );
        let scale = match (span_r > 0.0, span_u > 0.0) {
            (true, true) => (w / span_r).min(h / span_u),
            (true, false) => w / span_r,
            (false, true) => h / span_u,
            (false, false) => 1.0,
        };
        Camera {
            right,
            up,
            toward,
            scale,
            centre: [0.5 * (r0 + r1), 0.5 * (u0 + u1)],
            width,
            height,
        }
    }

    /// Screen x, y (pixels, y down; pixel (i, j) has its centre at
    /// (i + 0.5, j + 0.5)) and depth of the point `p`.
    #[inline]
    pub fn project(&self, p: [f64; 3]) -> [f64; 3] {
        let dot = |a: [f64; 3]| a[0] * p[0] + a[1] * p[1] + a[2] * p[2];
        [
            0.5 * self.width as f64 + (dot(self.right) - self.centre[0]) * self.scale,
            0.5 * self.height as f64 - (dot(self.up) - self.centre[1]) * self.scale,
            dot(self.toward),
        ]
    }
}

/// What the depth test kept: per pixel (row-major) the depth, the corners
/// of the nearest triangle and the first two barycentric weights (the third
/// is one less their sum).
pub struct Coverage {
    pub width: u32,
    pub height: u32,
    depth: Vec<f32>,
    corners: Vec<[u32; 3]>,
    weights: Vec<[f32; 2]>,
}

impl Coverage {
    pub fn new(width: u32, height: u32) -> Coverage {
        let n = width as usize * height as usize;
        Coverage {
            width,
            height,
            depth: vec![f32::NEG_INFINITY; n],
            corners: vec![[u32::MAX; 3]; n],
            weights: vec![[0.0; 2]; n],
        }
    }

    pub fn pixel_count(&self) -> usize {
        self.depth.len()
    }

    /// Whether a triangle covers pixel `px`.
    #[inline]
    pub fn covered(&self, px: usize) -> bool {
        self.corners[px][0] != u32::MAX
    }

    /// The corners of the triangle seen at pixel `px` (`u32::MAX` if none).
    #[inline]
    pub fn corners(&self, px: usize) -> [u32; 3] {
        self.corners[px]
    }

    /// The barycentric weights of the pixel centre on its corners.
    #[inline]
    pub fn weights(&self, px: usize) -> [f32; 3] {
        let [a, b] = self.weights[px];
        [a, b, 1.0 - a - b]
    }

    /// `f` of the corners interpolated at pixel `px` (`None` if uncovered).
    pub fn interpolate(&self, px: usize, f: impl Fn(u32) -> f64) -> Option<f64> {
        if !self.covered(px) {
            return None;
        }
        let c = self.corners(px);
        let w = self.weights(px);
        Some((0..3).map(|k| w[k] as f64 * f(c[k])).sum())
    }

    /// Draws the triangle with screen points `s` (from [`Camera::project`])
    /// and vertex numbers `corners`: each pixel whose centre it covers, and
    /// where it is nearer than what was drawn there, takes it. Pixel centres
    /// on an edge belong to the triangle on its top or left side only
    /// (the top-left rule), so triangles sharing an edge cover each pixel
    /// once, without gaps. Ties in depth keep the first triangle drawn.
    pub fn triangle(&mut self, s: [[f64; 3]; 3], corners: [u32; 3]) {
        if s.iter().flatten().any(|v| !v.is_finite()) {
            return;
        }
        let (a, mut b, mut c) = (s[0], s[1], s[2]);
        let (ia, mut ib, mut ic) = (corners[0], corners[1], corners[2]);
        let mut area = edge(a, b, c);
        if area == 0.0 {
            return;
        }
        // One orientation for the edge functions: interior where all are > 0.
        if area < 0.0 {
            std::mem::swap(&mut b, &mut c);
            std::mem::swap(&mut ib, &mut ic);
            area = -area;
        }
        let (w, h) = (self.width as f64, self.height as f64);
        let lo_x = a[0].min(b[0]).min(c[0]);
        let hi_x = a[0].max(b[0]).max(c[0]);
        let lo_y = a[1].min(b[1]).min(c[1]);
        let hi_y = a[1].max(b[1]).max(c[1]);
        if hi_x < 0.0 || hi_y < 0.0 || lo_x > w || lo_y > h {
            return;
        }
        // Pixels whose centre (i + 0.5) lies in [lo, hi].
        let x0 = (lo_x - 0.5).ceil().max(0.0) as u32;
        let x1 = ((hi_x - 0.5).floor()).min(w - 1.0);
        let y0 = (lo_y - 0.5).ceil().max(0.0) as u32;
        let y1 = ((hi_y - 0.5).floor()).min(h - 1.0);
        if x1 < x0 as f64 || y1 < y0 as f64 {
            return;
        }
        let (x1, y1) = (x1 as u32, y1 as u32);
        let inclusive = [top_left(b, c), top_left(c, a), top_left(a, b)];
        let inv = 1.0 / area;
        let row = self.width as usize;
        for y in y0..=y1 {
            let py = y as f64 + 0.5;
            for x in x0..=x1 {
                let p = [x as f64 + 0.5, py, 0.0];
                let e = [edge(b, c, p), edge(c, a, p), edge(a, b, p)];
                let inside = (0..3).all(|k| e[k] > 0.0 || (e[k] == 0.0 && inclusive[k]));
                if !inside {
                    continue;
                }
                let (wa, wb) = (e[0] * inv, e[1] * inv);
                let wc = 1.0 - wa - wb;
                let z = (wa * a[2] + wb * b[2] + wc * c[2]) as f32;
                let px = y as usize * row + x as usize;
                if z > self.depth[px] {
                    self.depth[px] = z;
                    self.corners[px] = [ia, ib, ic];
                    self.weights[px] = [wa as f32, wb as f32];
                }
            }
        }
    }
}

/// Twice the signed area of (a, b, p) in screen coordinates: positive when
/// p is on the interior side of the edge a→b of a positively oriented
/// triangle.
#[inline]
fn edge(a: [f64; 3], b: [f64; 3], p: [f64; 3]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

/// Whether pixel centres exactly on the edge a→b belong to the triangle:
/// a left edge (the interior to its right on screen) or a top edge (the
/// interior below it, y down).
fn top_left(a: [f64; 3], b: [f64; 3]) -> bool {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    dy < 0.0 || (dy == 0.0 && dx > 0.0)
}

/// The covered pixels' corners bucketed by frame of store rows: the
/// values of frame f reach the pixels listed in `slots(f)`.
pub struct FrameBuckets {
    /// Per frame, where its slots start in `slots`.
    offsets: Vec<usize>,
    /// `3 · pixel + corner`, grouped by the corner's frame.
    slots: Vec<u32>,
    frame_rows: usize,
}

impl FrameBuckets {
    /// Buckets `coverage` for frames of `frame_rows` rows of a mesh of
    /// `rows` vertices.
    pub fn new(coverage: &Coverage, frame_rows: usize, rows: usize) -> FrameBuckets {
        let frame_rows = frame_rows.max(1);
        let frames = rows.div_ceil(frame_rows);
        let mut offsets = vec![0usize; frames + 1];
        let corners = || {
            (0..coverage.pixel_count())
                .filter(|&px| coverage.covered(px))
                .flat_map(|px| (0..3).map(move |k| (px, k, coverage.corners(px)[k])))
        };
        for (_, _, v) in corners() {
            offsets[v as usize / frame_rows + 1] += 1;
        }
        for f in 0..frames {
            offsets[f + 1] += offsets[f];
        }
        let mut at = offsets.clone();
        let mut slots = vec![0u32; offsets[frames]];
        for (px, k, v) in corners() {
            let f = v as usize / frame_rows;
            slots[at[f]] = (3 * px + k) as u32;
            at[f] += 1;
        }
        FrameBuckets {
            offsets,
            slots,
            frame_rows,
        }
    }

    pub fn frames(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn frame_rows(&self) -> usize {
        self.frame_rows
    }

    /// The slots (`3 · pixel + corner`) whose corner is in frame `f`.
    pub fn slots(&self, f: usize) -> &[u32] {
        &self.slots[self.offsets[f]..self.offsets[f + 1]]
    }
}

/// Per pixel, the value interpolated from the corners' values, which
/// arrive frame by frame ([`FrameBuckets`]); NaN where nothing was drawn.
pub struct PixelValues {
    sums: Vec<f64>,
}

impl PixelValues {
    pub fn new(coverage: &Coverage) -> PixelValues {
        PixelValues {
            sums: (0..coverage.pixel_count())
                .map(|px| if coverage.covered(px) { 0.0 } else { f64::NAN })
                .collect(),
        }
    }

    /// Adds the corner values `values` of the slots `slots` (one value per
    /// slot, in order).
    pub fn add(&mut self, coverage: &Coverage, slots: &[u32], values: &[f32]) {
        for (&slot, &v) in slots.iter().zip(values) {
            let (px, k) = (slot as usize / 3, slot as usize % 3);
            self.sums[px] += coverage.weights(px)[k] as f64 * v as f64;
        }
    }

    pub fn get(&self, px: usize) -> f64 {
        self.sums[px]
    }

    pub fn values(&self) -> &[f64] {
        &self.sums
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A regular grid of `side` × `side` vertices over [-1, 1]², z = f(x, y),
    /// two triangles per cell.
    fn grid(side: usize, f: impl Fn(f64, f64) -> f64) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let mut p = Vec::new();
        for j in 0..side {
            for i in 0..side {
                let (x, y) = (
                    -1.0 + 2.0 * i as f64 / (side - 1) as f64,
                    -1.0 + 2.0 * j as f64 / (side - 1) as f64,
                );
                p.push([x, y, f(x, y)]);
            }
        }
        let mut t = Vec::new();
        for j in 0..side - 1 {
            for i in 0..side - 1 {
                let v = (j * side + i) as u32;
                let s = side as u32;
                t.push([v, v + 1, v + s + 1]);
                t.push([v, v + s + 1, v + s]);
            }
        }
        (p, t)
    }

    fn draw(
        camera: &Camera,
        points: &[[f64; 3]],
        triangles: &[[u32; 3]],
        values: &[f64],
    ) -> (Coverage, PixelValues) {
        let mut cov = Coverage::new(camera.width, camera.height);
        for t in triangles {
            cov.triangle(t.map(|v| camera.project(points[v as usize])), *t);
        }
        // Values arrive in frames of 7 rows, as a store's would.
        let buckets = FrameBuckets::new(&cov, 7, points.len());
        let mut pv = PixelValues::new(&cov);
        for f in 0..buckets.frames() {
            let slots = buckets.slots(f);
            let vals: Vec<f32> = slots
                .iter()
                .map(|&s| {
                    let v = cov.corners(s as usize / 3)[s as usize % 3];
                    assert_eq!(v as usize / 7, f, "slot in its frame");
                    values[v as usize] as f32
                })
                .collect();
            pv.add(&cov, slots, &vals);
        }
        (cov, pv)
    }

    fn top_view(width: u32, height: u32, extent: [f64; 4]) -> Camera {
        Camera::fit(
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            extent,
            width,
            height,
            0,
        )
    }

    /// A tilted plane seen from above, coloured by its height, is a linear
    /// ramp: each column one colour, the colours stepping evenly from
    /// left to right, and every pixel covered exactly once (no gaps along
    /// the shared diagonals).
    #[test]
    fn a_tilted_plane_is_a_linear_ramp_of_colours() {
        let (points, triangles) = grid(9, |x, _| 0.5 * x);
        let heights: Vec<f64> = points.iter().map(|p| p[2]).collect();
        let cam = top_view(64, 48, [-1.0, 1.0, -1.0, 1.0]);
        let (cov, pv) = draw(&cam, &points, &triangles, &heights);
        use super::super::colour::{diverging, oklab_of};
        // The image of [-1, 1]² at 24 px per unit: columns 8..56.
        let mut ramp = Vec::new();
        for x in 8..56usize {
            let column: Vec<f64> = (0..48).map(|y| pv.get(y * 64 + x)).collect();
            assert!(column.iter().all(|v| v.is_finite()), "column {x} covered");
            let expect = 0.5 * ((x as f64 + 0.5 - 32.0) / 24.0);
            for v in &column {
                assert!((v - expect).abs() < 1e-6, "column {x}: {v} vs {expect}");
            }
            ramp.push(diverging(column[0] / 0.5));
        }
        // Outside the plane nothing is drawn.
        assert!(!cov.covered(3) && pv.get(3).is_nan());
        // The ramp runs from blue through the light neutral to red: its
        // lightness rises evenly to the middle and falls evenly after it.
        let l: Vec<f64> = ramp.iter().map(|&c| oklab_of(c)[0]).collect();
        let step = (l[24] - l[0]) / 24.0;
        for i in 0..47 {
            let d = l[i + 1] - l[i];
            let want = if i < 23 {
                step
            } else if i > 23 {
                -step
            } else {
                d
            };
            assert!(
                (d - want).abs() < 0.3 * step,
                "column {}: step {d:.4}, {want:.4}",
                i + 8
            );
        }
        assert!(ramp[0][2] > ramp[0][0] && ramp[47][0] > ramp[47][2]);
        // Each pixel centre is in exactly one triangle of the grid.
        let mut count = vec![0u32; 64 * 48];
        for t in &triangles {
            let mut one = Coverage::new(64, 48);
            one.triangle(t.map(|v| cam.project(points[v as usize])), *t);
            for (px, c) in count.iter_mut().enumerate() {
                *c += u32::from(one.covered(px));
            }
        }
        for y in 0..48 {
            for x in 8..56 {
                assert_eq!(count[y * 64 + x], 1, "pixel ({x}, {y})");
            }
        }
    }

    /// A closed UV sphere of radius 1 seen along any axis is a disc of the
    /// camera's scale in pixels: every pixel well inside covered, every
    /// pixel well outside not, and the covered count near π r².
    #[test]
    fn a_sphere_is_a_disc_of_its_radius_in_pixels() {
        let s = crate::synth::generate(&{
            let mut c = crate::synth::SynthConfig::new(crate::synth::Surface::Sphere);
            c.rough_sigma = 0.0;
            c.wave_amplitude = 0.0;
            c.segments = 96;
            c.rings = 48;
            c
        });
        let points = &s.mesh.positions;
        let mut triangles = Vec::new();
        s.mesh
            .faces
            .view()
            .for_each_triangle(|_, c| triangles.push(c));
        let r = points
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt());
        let radius = r.fold(0.0, f64::max);
        let zeros = vec![0.0; points.len()];
        for axes in [
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]],
        ] {
            let cam = Camera::fit(axes, [-radius, radius, -radius, radius], 200, 200, 20);
            let (cov, _) = draw(&cam, points, &triangles, &zeros);
            let r_px = radius * cam.scale;
            assert!((r_px - 80.0).abs() < 1e-9, "{r_px}");
            let mut covered = 0usize;
            for y in 0..200usize {
                for x in 0..200usize {
                    let d = ((x as f64 + 0.5 - 100.0).powi(2) + (y as f64 + 0.5 - 100.0).powi(2))
                        .sqrt();
                    let c = cov.covered(y * 200 + x);
                    covered += usize::from(c);
                    // The polygon's rim lies between cos(π/96)·r and r.
                    if d < 0.99 * r_px {
                        assert!(c, "pixel ({x}, {y}) at {d:.1} px uncovered");
                    }
                    if d > r_px + 0.5 {
                        assert!(!c, "pixel ({x}, {y}) at {d:.1} px covered");
                    }
                }
            }
            let disc = std::f64::consts::PI * r_px * r_px;
            assert!(
                (covered as f64 - disc).abs() < 0.01 * disc,
                "{covered} pixels, a disc of {disc:.0}"
            );
        }
    }

    /// Of two overlapping triangles the nearer wins, whichever is drawn
    /// first; where only one is, it shows.
    #[test]
    fn the_nearer_of_two_overlapping_triangles_wins() {
        let points = [
            // Far (depth 0): a large triangle.
            [-1.0, -1.0, 0.0],
            [1.0, -1.0, 0.0],
            [0.0, 1.0, 0.0],
            // Near (depth 0.5): a smaller one over its centre.
            [-0.5, -0.5, 0.5],
            [0.5, -0.5, 0.5],
            [0.0, 0.5, 0.5],
        ];
        let values = [1.0, 1.0, 1.0, 2.0, 2.0, 2.0];
        let cam = top_view(40, 40, [-1.0, 1.0, -1.0, 1.0]);
        for order in [[[0, 1, 2], [3, 4, 5]], [[3, 4, 5], [0, 1, 2]]] {
            let (cov, pv) = draw(&cam, &points, &order, &values);
            let centre = 20 * 40 + 20;
            assert!(
                (pv.get(centre) - 2.0).abs() < 1e-6,
                "the near triangle at the centre"
            );
            let mut seen = cov.corners(centre);
            seen.sort_unstable();
            assert_eq!(seen, [3, 4, 5]);
            // Low in the big triangle, beside the small one: the far one.
            let side = 36 * 40 + 6;
            assert!((pv.get(side) - 1.0).abs() < 1e-6);
            let near = |px: usize| (pv.get(px) - 2.0).abs() < 1e-6;
            let far = |px: usize| (pv.get(px) - 1.0).abs() < 1e-6;
            let n_near = (0..1600).filter(|&px| near(px)).count();
            let n_far = (0..1600).filter(|&px| far(px)).count();
            // Areas 0.5 and 2 of the 4 square units: 200 and 800 pixels.
            assert!((n_near as f64 - 200.0).abs() < 20.0, "{n_near}");
            assert!(
                ((n_near + n_far) as f64 - 800.0).abs() < 40.0,
                "{}",
                n_near + n_far
            );
        }
    }
}
