//! The paper's test surfaces (section 6.1, Table 1): saddle, sphere and egg-box
//! forms, plus a plane and a cylinder, textured with a sinusoidal waviness and Gaussian roughness
//! along the form's normal, with the true components kept for measuring separation.
//!
//! Every surface is `form + wave + rough`, where `wave` and `rough` are vectors
//! along the form's analytic unit normal:
//!
//! - waviness `wave_amplitude · sin(2π u/L) · sin(2π v/L)` with `L = wave_length`
//!   and `(u, v) = (x, y)` on the grid surfaces, `(R·φ, R·θ)` on the sphere,
//!   `(R·φ, z)` on the cylinder;
//! - roughness `N(0, rough_sigma²)`, independent per vertex.
//!
//! Random numbers come from a PRNG defined here (splitmix64 seeding xoshiro256**,
//! Box–Muller for normals), not from a crate, so that the same seed gives the
//! same mesh in every release of meshbands.

use std::f64::consts::PI;
use std::path::Path;

use rayon::prelude::*;

use crate::export::{ExportError, PlyOut};
use crate::mesh::{FaceBuf, Mesh};

/// Which test surface to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// `z = (x² − y²)/2` on `[-1, 1]²`: negative curvature.
    Saddle,
    /// Unit sphere, UV-meshed: positive curvature, closed.
    Sphere,
    /// `z = 0.1·sin(πx)·sin(πy)` on `[-1, 1]²`: four cells, non-constant curvature.
    Eggbox,
    /// `z = 0` on `[-1, 1]²`: the texture alone.
    Plane,
    /// Open tube of radius 1 about the z axis, `z ∈ [-1, 1]`: curved in one
    /// direction, with two rims.
    Cylinder,
}

impl Surface {
    pub const ALL: [Surface; 5] = [
        Surface::Saddle,
        Surface::Sphere,
        Surface::Eggbox,
        Surface::Plane,
        Surface::Cylinder,
    ];

    /// The name used on the command line: `saddle`, `sphere`, `eggbox`,
    /// `plane`, `cylinder`.
    pub fn name(self) -> &'static str {
        match self {
            Surface::Saddle => "saddle",
            Surface::Sphere => "sphere",
            Surface::Eggbox => "eggbox",
            Surface::Plane => "plane",
            Surface::Cylinder => "cylinder",
        }
    }

    pub fn from_name(name: &str) -> Option<Surface> {
        Surface::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Parameters of [`generate`]. Start from [`SynthConfig::new`], which holds the
/// paper's sizes and texture defaults for the chosen surface.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    pub surface: Surface,
    /// Grid surfaces: vertices per side of the `grid × grid` grid on `[-1, 1]²`
    /// (spacing `h = 2/(grid − 1)`). Default 121: 14641 vertices, 28800 faces.
    pub grid: usize,
    /// Sphere and cylinder: vertices around each circle. Default 48.
    pub segments: usize,
    /// Sphere: latitude bands from pole to pole, so `rings − 1` latitude circles.
    /// Default 49: with 48 segments, the paper's 2306 vertices and 4608 faces.
    /// Cylinder: bands along the axis, so `rings + 1` circles. Default 31
    /// (spacing 2/31 along the axis, about the sphere's latitude spacing).
    pub rings: usize,
    /// Standard deviation of the roughness, along the normal.
    pub rough_sigma: f64,
    /// Peak of the waviness, along the normal.
    pub wave_amplitude: f64,
    /// Period of the waviness in `u` and in `v`. On the sphere and the cylinder
    /// it is rounded to the nearest `2πR/k`, `k` a whole number of periods
    /// around.
    pub wave_length: f64,
    pub seed: u64,
    /// Grid surfaces: move interior grid points uniformly within a disc of radius
    /// `0.3·h` and Delaunay-triangulate, for an irregular mesh with the same
    /// vertex count. Boundary points stay on the square's edge. Ignored on the
    /// sphere and the cylinder.
    pub irregular: bool,
}

/// Why a [`SynthConfig`] cannot be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    #[error("grid must be between 2 and {GRID_MAX} vertices per side, got {0}")]
    Grid(usize),
    #[error(
        "sphere needs at least 3 segments and 2 rings, and at most 2^31 - 1 vertices, got {segments} segments and {rings} rings"
    )]
    Sphere { segments: usize, rings: usize },
    #[error(
        "cylinder needs at least 3 segments and 1 ring, and at most 2^31 - 1 vertices, got {segments} segments and {rings} rings"
    )]
    Cylinder { segments: usize, rings: usize },
    #[error("{name} must be finite and {rule}, got {value}")]
    Texture {
        name: &'static str,
        rule: &'static str,
        value: f64,
    },
}

/// Largest grid side whose vertex count fits a PLY `int` index.
pub const GRID_MAX: usize = 46340;

/// Sphere radius.
const RADIUS: f64 = 1.0;
/// Egg-box height amplitude: slopes up to `0.1π ≈ 0.31`.
const EGGBOX_HEIGHT: f64 = 0.1;
/// Jitter radius of irregular grids, in grid spacings.
const JITTER: f64 = 0.3;
/// Waves around the sphere's equator for the default wave length: `2π/7 ≈ 0.90`,
/// about 14 latitude spacings (the grids' 0.25 is 15 spacings).
const SPHERE_WAVES: f64 = 7.0;

impl SynthConfig {
    /// The defaults for `surface`:
    ///
    /// - grid surfaces: `grid` 121, `wave_length` 0.25 (15 spacings, 8 periods
    ///   across the domain), `wave_amplitude` 0.01, `rough_sigma` 0.002;
    /// - sphere: 48 segments, 49 rings, `wave_length` `2π/7` (14 latitude spacings,
    ///   7 periods around), and amplitude and sigma in the grids' ratio to the wave
    ///   length (`0.04·L ≈ 0.036`, `0.008·L ≈ 0.0072`);
    /// - cylinder: as the sphere, with 31 rings;
    /// - seed 1, regular mesh.
    pub fn new(surface: Surface) -> Self {
        let (wave_length, wave_amplitude, rough_sigma) = match surface {
            Surface::Sphere | Surface::Cylinder => {
                let l = 2.0 * PI * RADIUS / SPHERE_WAVES;
                (l, 0.04 * l, 0.008 * l)
            }
            _ => (0.25, 0.01, 0.002),
        };
        SynthConfig {
            surface,
            grid: 121,
            segments: 48,
            rings: if surface == Surface::Cylinder { 31 } else { 49 },
            rough_sigma,
            wave_amplitude,
            wave_length,
            seed: 1,
            irregular: false,
        }
    }

    /// Checks the sizes and texture parameters; [`generate`] panics on what this rejects.
    pub fn validate(&self) -> Result<(), SynthError> {
        match self.surface {
            Surface::Sphere => {
                let vertices = self
                    .segments
                    .checked_mul(self.rings.saturating_sub(1))
                    .and_then(|n| n.checked_add(2));
                let fits = vertices.is_some_and(|n| n <= i32::MAX as usize);
                if self.segments < 3 || self.rings < 2 || !fits {
                    return Err(SynthError::Sphere {
                        segments: self.segments,
                        rings: self.rings,
                    });
                }
            }
            Surface::Cylinder => {
                let vertices = self
                    .rings
                    .checked_add(1)
                    .and_then(|r| r.checked_mul(self.segments));
                let fits = vertices.is_some_and(|n| n <= i32::MAX as usize);
                if self.segments < 3 || self.rings < 1 || !fits {
                    return Err(SynthError::Cylinder {
                        segments: self.segments,
                        rings: self.rings,
                    });
                }
            }
            _ => {
                if !(2..=GRID_MAX).contains(&self.grid) {
                    return Err(SynthError::Grid(self.grid));
                }
            }
        }
        let checks = [
            (
                "rough_sigma",
                "at least 0",
                self.rough_sigma,
                self.rough_sigma >= 0.0,
            ),
            ("wave_amplitude", "finite", self.wave_amplitude, true),
            (
                "wave_length",
                "positive",
                self.wave_length,
                self.wave_length > 0.0,
            ),
        ];
        for (name, rule, value, ok) in checks {
            if !value.is_finite() || !ok {
                return Err(SynthError::Texture { name, rule, value });
            }
        }
        Ok(())
    }
}

/// A generated surface and its true components, all `#V` long, in vertex order.
#[derive(Debug, Clone, PartialEq)]
pub struct Synth {
    /// Positions `form + wave + rough` (summed in that order), triangles only.
    pub mesh: Mesh,
    pub form: Vec<[f64; 3]>,
    pub wave: Vec<[f64; 3]>,
    pub rough: Vec<[f64; 3]>,
    /// Unit normal of the form surface, analytic.
    pub normals: Vec<[f64; 3]>,
}

/// Generates the surface described by `cfg`.
///
/// Vertex order: grid surfaces row by row, `x` fastest (vertex `j·grid + i` at
/// grid point `(i, j)`), also when irregular; the sphere from the north pole
/// (`+z`) down circle by circle, `φ` fastest, then the south pole; the cylinder
/// circle by circle from `z = −1` up, `φ` fastest. Triangles are
/// counter-clockwise seen from the side the normal points to.
///
/// # Panics
///
/// If `cfg.validate()` fails.
pub fn generate(cfg: &SynthConfig) -> Synth {
    if let Err(e) = cfg.validate() {
        panic!("invalid synth config: {e}");
    }
    let base = match cfg.surface {
        Surface::Sphere => sphere(cfg.segments, cfg.rings),
        Surface::Cylinder => cylinder(cfg.segments, cfg.rings),
        surface => grid_surface(surface, cfg.grid, cfg.irregular, cfg.seed),
    };
    let wave_length = match cfg.surface {
        Surface::Sphere | Surface::Cylinder => {
            let around = 2.0 * PI * RADIUS;
            around / (around / cfg.wave_length).round().max(1.0)
        }
        _ => cfg.wave_length,
    };

    // Waviness: a product of sines in the surface coordinates, along the normal.
    let k = 2.0 * PI / wave_length;
    let wave: Vec<[f64; 3]> = base
        .uv
        .par_iter()
        .zip(&base.normals)
        .map(|(&[u, v], &n)| scale(n, cfg.wave_amplitude * (k * u).sin() * (k * v).sin()))
        .collect();

    // Roughness: one Gaussian draw per vertex, in vertex order, along the normal.
    let mut rng = Rng::new(cfg.seed, STREAM_ROUGH);
    let rough: Vec<[f64; 3]> = base
        .normals
        .iter()
        .map(|&n| scale(n, cfg.rough_sigma * rng.normal()))
        .collect();

    let positions = base
        .form
        .par_iter()
        .zip(&wave)
        .zip(&rough)
        .map(|((f, w), r)| std::array::from_fn(|c| f[c] + w[c] + r[c]))
        .collect();
    let triangles = base.triangles.len() / 3;
    let faces = FaceBuf {
        offsets: (0..=triangles as u64).map(|t| 3 * t).collect(),
        indices: base.triangles,
    };
    Synth {
        mesh: Mesh {
            positions,
            faces,
            field: None,
        },
        form: base.form,
        wave,
        rough,
        normals: base.normals,
    }
}

/// The textured saddle with default settings: the surface `meshbands run` uses
/// when no mesh is given.
pub fn builtin() -> Synth {
    generate(&SynthConfig::new(Surface::Saddle))
}

/// The vertex properties [`write()`] produces, in order.
pub const PLY_PROPS: [&str; 15] = [
    "x", "y", "z", "form_x", "form_y", "form_z", "wave_x", "wave_y", "wave_z", "rough_x",
    "rough_y", "rough_z", "nx", "ny", "nz",
];

/// Writes `synth` as a binary PLY with the vertex properties [`PLY_PROPS`]:
/// the position, the true form, waviness and roughness vectors, and the form's
/// unit normal.
pub fn write(synth: &Synth, path: &Path) -> Result<(), ExportError> {
    let comments = [
        "meshbands synth: x y z = form + wave + rough; nx ny nz = unit normal of the form"
            .to_string(),
    ];
    let width = PLY_PROPS.len();
    let mut out = PlyOut::create(
        path,
        synth.mesh.positions.len(),
        &PLY_PROPS,
        synth.mesh.faces.view(),
        &comments,
    )?;
    out.vertices_mut()
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(v, row)| {
            let columns = [
                &synth.mesh.positions[v],
                &synth.form[v],
                &synth.wave[v],
                &synth.rough[v],
                &synth.normals[v],
            ];
            for (dst, src) in row.chunks_mut(3).zip(columns) {
                dst.copy_from_slice(src);
            }
        });
    out.finish()
}

/// Writes only x, y, z and the faces: the benchmark meshes, where the true
/// components would multiply the file size by five.
pub fn write_positions_only(synth: &Synth, path: &Path) -> Result<(), ExportError> {
    crate::export::write_mesh_ply(path, &synth.mesh.positions, &[], synth.mesh.faces.view())
}

/// An untextured surface: form points, unit normals, texture coordinates, triangles.
struct Base {
    form: Vec<[f64; 3]>,
    normals: Vec<[f64; 3]>,
    uv: Vec<[f64; 2]>,
    triangles: Vec<u32>,
}

/// Height, x-slope and y-slope of a grid surface at `(x, y)`.
fn height(surface: Surface, x: f64, y: f64) -> (f64, f64, f64) {
    match surface {
        Surface::Saddle => ((x * x - y * y) / 2.0, x, -y),
        Surface::Eggbox => {
            let (sx, cx) = (PI * x).sin_cos();
            let (sy, cy) = (PI * y).sin_cos();
            let a = EGGBOX_HEIGHT;
            (a * sx * sy, a * PI * cx * sy, a * PI * sx * cy)
        }
        Surface::Plane | Surface::Sphere | Surface::Cylinder => (0.0, 0.0, 0.0),
    }
}

/// A height field over `[-1, 1]²` sampled on a `n × n` grid, optionally jittered.
fn grid_surface(surface: Surface, n: usize, irregular: bool, seed: u64) -> Base {
    let points = grid_points(n, irregular, seed);
    let triangles = if irregular {
        delaunay(&points)
    } else {
        grid_triangles(n)
    };
    let mut form = Vec::with_capacity(points.len());
    let mut normals = Vec::with_capacity(points.len());
    for &[x, y] in &points {
        // The unit normal of z = f(x, y) is (−f_x, −f_y, 1) normalised.
        let (z, fx, fy) = height(surface, x, y);
        form.push([x, y, z]);
        normals.push(normalize([-fx, -fy, 1.0]));
    }
    Base {
        form,
        normals,
        uv: points,
        triangles,
    }
}

/// Grid points `(i, j)`, row-major; interior points jittered if `irregular`.
fn grid_points(n: usize, irregular: bool, seed: u64) -> Vec<[f64; 2]> {
    // (2i − (n−1))/(n−1) is exact at both ends and symmetric about 0.
    let m = (n - 1) as f64;
    let coord = |i: usize| (2.0 * i as f64 - m) / m;
    let radius = JITTER * 2.0 / m;
    let mut rng = Rng::new(seed, STREAM_JITTER);
    let mut points = Vec::with_capacity(n * n);
    for j in 0..n {
        for i in 0..n {
            let mut p = [coord(i), coord(j)];
            let interior = i > 0 && j > 0 && i < n - 1 && j < n - 1;
            if irregular && interior {
                // Uniform in the disc: radius ∝ √u.
                let r = radius * rng.uniform().sqrt();
                let (s, c) = (2.0 * PI * rng.uniform()).sin_cos();
                p = [p[0] + r * c, p[1] + r * s];
            }
            points.push(p);
        }
    }
    points
}

/// Two triangles per grid cell, split along alternating diagonals (the diagonal
/// flips with the parity of `i + j`), counter-clockwise in `(x, y)`.
///
/// Alternating rather than one fixed diagonal: the mesh is then symmetric under
/// the mirrors `x → −x` and `y → −y` like the saddle and egg-box forms (for odd
/// `n`), so the triangulation favours no diagonal direction, and relaxation on
/// the curved forms has no directional bias from the mesh. (One fixed diagonal
/// gives every interior vertex valence 6 but a preferred direction.)
fn grid_triangles(n: usize) -> Vec<u32> {
    let id = |i: usize, j: usize| (j * n + i) as u32;
    let mut t = Vec::with_capacity(6 * (n - 1) * (n - 1));
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                t.extend_from_slice(&[a, b, c, a, c, d]);
            } else {
                t.extend_from_slice(&[a, b, d, b, c, d]);
            }
        }
    }
    t
}

/// 2D Delaunay triangulation of `points`, every triangle counter-clockwise.
pub(crate) fn delaunay(points: &[[f64; 2]]) -> Vec<u32> {
    let pts: Vec<delaunator::Point> = points
        .iter()
        .map(|&[x, y]| delaunator::Point { x, y })
        .collect();
    let mut t: Vec<u32> = delaunator::triangulate(&pts)
        .triangles
        .into_iter()
        .map(|i| i as u32)
        .collect();
    // Do not rely on the crate's orientation convention: fix each triangle.
    for tri in t.chunks_exact_mut(3) {
        let [a, b, c] = [0, 1, 2].map(|k| points[tri[k] as usize]);
        let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if cross < 0.0 {
            tri.swap(1, 2);
        }
    }
    t
}

/// UV sphere of radius [`RADIUS`]: poles plus `rings − 1` circles of `segments`
/// vertices; `segments·(rings − 1) + 2` vertices, `2·segments·(rings − 1)`
/// triangles. Texture coordinates are arc lengths `(R·φ, R·θ)`, `θ` from the
/// north pole.
fn sphere(segments: usize, rings: usize) -> Base {
    let count = segments * (rings - 1) + 2;
    let mut normals = Vec::with_capacity(count);
    let mut uv = Vec::with_capacity(count);
    normals.push([0.0, 0.0, 1.0]);
    uv.push([0.0, 0.0]);
    for r in 1..rings {
        let theta = PI * r as f64 / rings as f64;
        let (st, ct) = theta.sin_cos();
        for s in 0..segments {
            let phi = 2.0 * PI * s as f64 / segments as f64;
            let (sp, cp) = phi.sin_cos();
            normals.push([st * cp, st * sp, ct]);
            uv.push([RADIUS * phi, RADIUS * theta]);
        }
    }
    normals.push([0.0, 0.0, -1.0]);
    uv.push([0.0, RADIUS * PI]);
    let form = normals.iter().map(|&n| scale(n, RADIUS)).collect();

    // Circle r (1-based) vertex s; the poles are 0 and count − 1.
    let id = |r: usize, s: usize| (1 + (r - 1) * segments + s % segments) as u32;
    let south = (count - 1) as u32;
    let mut t = Vec::with_capacity(6 * segments * (rings - 1));
    for s in 0..segments {
        t.extend_from_slice(&[0, id(1, s), id(1, s + 1)]);
    }
    // Quads between circles r and r + 1; a step down in θ then along φ is
    // counter-clockwise seen from outside.
    for r in 1..rings - 1 {
        for s in 0..segments {
            let (a, b, c, d) = (id(r, s), id(r + 1, s), id(r + 1, s + 1), id(r, s + 1));
            if (r + s) % 2 == 0 {
                t.extend_from_slice(&[a, b, c, a, c, d]);
            } else {
                t.extend_from_slice(&[a, b, d, b, c, d]);
            }
        }
    }
    for s in 0..segments {
        t.extend_from_slice(&[id(rings - 1, s), south, id(rings - 1, s + 1)]);
    }
    Base {
        form,
        normals,
        uv,
        triangles: t,
    }
}

/// Open cylinder of radius [`RADIUS`] about the z axis, `z ∈ [−1, 1]`:
/// `rings + 1` circles of `segments` vertices, `2·segments·rings` triangles
/// (diagonals alternating as on the sphere). Texture coordinates `(R·φ, z)`.
fn cylinder(segments: usize, rings: usize) -> Base {
    let count = segments * (rings + 1);
    let mut form = Vec::with_capacity(count);
    let mut normals = Vec::with_capacity(count);
    let mut uv = Vec::with_capacity(count);
    for r in 0..=rings {
        // (2r − rings)/rings is exact at both ends and symmetric about 0.
        let z = (2.0 * r as f64 - rings as f64) / rings as f64;
        for s in 0..segments {
            let phi = 2.0 * PI * s as f64 / segments as f64;
            let (sp, cp) = phi.sin_cos();
            normals.push([cp, sp, 0.0]);
            form.push([RADIUS * cp, RADIUS * sp, z]);
            uv.push([RADIUS * phi, z]);
        }
    }
    let id = |r: usize, s: usize| (r * segments + s % segments) as u32;
    let mut t = Vec::with_capacity(6 * segments * rings);
    // Along φ then up z is counter-clockwise seen from outside.
    for r in 0..rings {
        for s in 0..segments {
            let (a, b, c, d) = (id(r, s), id(r, s + 1), id(r + 1, s + 1), id(r + 1, s));
            if (r + s) % 2 == 0 {
                t.extend_from_slice(&[a, b, c, a, c, d]);
            } else {
                t.extend_from_slice(&[a, b, d, b, c, d]);
            }
        }
    }
    Base {
        form,
        normals,
        uv,
        triangles: t,
    }
}

fn scale(v: [f64; 3], s: f64) -> [f64; 3] {
    v.map(|c| c * s)
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    scale(v, 1.0 / len)
}

/// Independent random streams of one seed, so that switching `irregular` on
/// does not change the roughness.
const STREAM_ROUGH: u64 = 0;
const STREAM_JITTER: u64 = 1;

/// xoshiro256** (Blackman & Vigna) seeded by splitmix64. Part of the output
/// contract: changing anything here changes every generated mesh, so don't.
/// (Box–Muller uses the platform's `ln`, `sin`, `cos`; the integer stream is
/// fixed, the normals may differ in the last bit between platforms.)
struct Rng {
    s: [u64; 4],
    spare: Option<f64>,
}

impl Rng {
    fn new(seed: u64, stream: u64) -> Rng {
        let mut x = seed ^ stream.wrapping_mul(0xd1b5_4a32_d192_ed03);
        let s = [(); 4].map(|_| splitmix64(&mut x));
        Rng { s, spare: None }
    }

    fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)`, 53 random bits.
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal, Box–Muller, both outputs used in turn.
    fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]: ln is finite
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{HashMap, HashSet};

    fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }

    fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }

    fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    fn norm(a: [f64; 3]) -> f64 {
        dot(a, a).sqrt()
    }

    fn small(surface: Surface, irregular: bool) -> SynthConfig {
        SynthConfig {
            grid: 9,
            segments: 8,
            rings: 6,
            irregular,
            ..SynthConfig::new(surface)
        }
    }

    /// Everything a valid mesh of `s` must satisfy; returns V − E + F.
    fn check_mesh(s: &Synth) -> i64 {
        let nv = s.mesh.positions.len();
        for a in [&s.form, &s.wave, &s.rough, &s.normals] {
            assert_eq!(a.len(), nv);
        }
        let faces = s.mesh.faces.view();
        assert!(matches!(faces, crate::mesh::FaceView::Triangles(_)));
        // Mean edge length, for a scale-free degeneracy threshold.
        let mut edge_sum = 0.0;
        faces.for_each_triangle(|_, t| {
            edge_sum += norm(sub(s.form[t[1] as usize], s.form[t[0] as usize]));
        });
        let h = edge_sum / faces.len() as f64;

        let mut directed = HashSet::new();
        let mut undirected: HashMap<(u32, u32), usize> = HashMap::new();
        faces.for_each_triangle(|f, t| {
            assert!(
                t.iter().all(|&i| (i as usize) < nv),
                "face {f} out of range"
            );
            for pos in [&s.form, &s.mesh.positions] {
                let [a, b, c] = t.map(|i| pos[i as usize]);
                let n = cross(sub(b, a), sub(c, a));
                assert!(norm(n) > 1e-3 * h * h, "face {f} degenerate");
                let normal = t.iter().fold([0.0; 3], |acc, &i| {
                    let m = s.normals[i as usize];
                    [acc[0] + m[0], acc[1] + m[1], acc[2] + m[2]]
                });
                assert!(dot(n, normal) > 0.0, "face {f} against the form normal");
            }
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                assert!(
                    directed.insert((a, b)),
                    "edge {a}-{b} twice in one direction"
                );
                *undirected.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        });
        assert!(undirected.values().all(|&n| n <= 2), "non-manifold edge");
        let used: HashSet<u32> = directed.iter().map(|e| e.0).collect();
        assert_eq!(used.len(), nv, "unused vertices");
        nv as i64 - undirected.len() as i64 + faces.len() as i64
    }

    #[test]
    fn default_sizes_match_table_1() {
        let want = [
            (Surface::Saddle, 14641, 28800),
            (Surface::Sphere, 2306, 4608),
            (Surface::Eggbox, 14641, 28800),
            (Surface::Plane, 14641, 28800),
        ];
        for (surface, nv, nf) in want {
            let s = generate(&SynthConfig::new(surface));
            assert_eq!(s.mesh.positions.len(), nv, "{surface:?}");
            assert_eq!(s.mesh.faces.len(), nf, "{surface:?}");
            let euler = check_mesh(&s);
            assert_eq!(
                euler,
                if surface == Surface::Sphere { 2 } else { 1 },
                "{surface:?}"
            );
        }
    }

    #[test]
    fn cylinder_is_an_open_tube_of_radius_one() {
        let cfg = SynthConfig::new(Surface::Cylinder);
        let s = generate(&cfg);
        assert_eq!(s.mesh.positions.len(), 48 * 32);
        assert_eq!(s.mesh.faces.len(), 2 * 48 * 31);
        assert_eq!(check_mesh(&s), 0, "a tube has Euler characteristic 0");
        for (p, n) in s.form.iter().zip(&s.normals) {
            assert!((p[0].hypot(p[1]) - RADIUS).abs() < 1e-15);
            assert!(p[2].abs() <= 1.0);
            assert!(norm(sub(*n, [p[0], p[1], 0.0])) < 1e-15);
        }
        assert_eq!(s.form[0][2], -1.0);
        assert_eq!(s.form.last().unwrap()[2], 1.0);
        // A whole number of periods around: the wave matches across the seam.
        let k = 2.0 * PI / SynthConfig::new(Surface::Cylinder).wave_length;
        assert!(((k * 2.0 * PI * RADIUS).sin()).abs() < 1e-12);
    }

    #[test]
    fn small_sizes_follow_the_formulas() {
        for surface in Surface::ALL {
            for irregular in [false, true] {
                let cfg = small(surface, irregular);
                let s = generate(&cfg);
                let (nv, nf) = match surface {
                    Surface::Sphere => (8 * 5 + 2, 2 * 8 * 5),
                    Surface::Cylinder => (8 * 7, 2 * 8 * 6),
                    _ => (81, 2 * 64),
                };
                assert_eq!((s.mesh.positions.len(), s.mesh.faces.len()), (nv, nf));
                check_mesh(&s);
            }
        }
    }

    #[test]
    fn components_sum_to_positions() {
        for surface in Surface::ALL {
            let s = generate(&small(surface, true));
            for v in 0..s.form.len() {
                let sum: [f64; 3] =
                    std::array::from_fn(|c| s.form[v][c] + s.wave[v][c] + s.rough[v][c]);
                assert_eq!(sum, s.mesh.positions[v]);
            }
        }
    }

    #[test]
    fn texture_is_along_the_unit_normal() {
        for surface in Surface::ALL {
            let s = generate(&small(surface, false));
            for v in 0..s.form.len() {
                let n = s.normals[v];
                assert!((norm(n) - 1.0).abs() < 1e-12);
                for t in [s.wave[v], s.rough[v]] {
                    let along = dot(t, n);
                    assert!(norm(sub(t, scale(n, along))) <= 1e-15 + 1e-12 * along.abs());
                }
            }
        }
    }

    #[test]
    fn normals_are_the_analytic_form_normals() {
        let s = generate(&small(Surface::Saddle, false));
        for (p, n) in s.form.iter().zip(&s.normals) {
            let want = normalize([-p[0], p[1], 1.0]);
            assert!(norm(sub(*n, want)) < 1e-15);
        }
        let s = generate(&small(Surface::Sphere, false));
        for (p, n) in s.form.iter().zip(&s.normals) {
            assert!((norm(*p) - RADIUS).abs() < 1e-15);
            assert!(norm(sub(scale(*p, 1.0 / RADIUS), *n)) < 1e-15);
        }
        let s = generate(&small(Surface::Plane, true));
        assert!(s.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]));
        assert!(s.form.iter().all(|p| p[2] == 0.0));
    }

    #[test]
    fn irregular_plane_is_a_valid_disc() {
        let regular = generate(&SynthConfig::new(Surface::Plane));
        let cfg = SynthConfig {
            irregular: true,
            ..SynthConfig::new(Surface::Plane)
        };
        let s = generate(&cfg);
        assert_eq!(s.mesh.positions.len(), 14641);
        assert_eq!(check_mesh(&s), 1);
        assert_ne!(s.mesh.faces, regular.mesh.faces);
        // Boundary points stay on the square's edge; interior ones move within 0.3 h.
        let h = 2.0 / 120.0;
        for (p, q) in s.form.iter().zip(&regular.form) {
            let on_edge = q[0].abs() == 1.0 || q[1].abs() == 1.0;
            let moved = norm(sub(*p, *q));
            if on_edge {
                assert_eq!(p, q);
            } else {
                assert!(moved <= JITTER * h * (1.0 + 1e-12));
            }
        }
        // Same seed, same roughness whether or not the grid is jittered.
        assert_eq!(s.rough, regular.rough);
    }

    #[test]
    fn irregular_grid_surfaces_evaluate_the_form_at_the_jittered_point() {
        let s = generate(&small(Surface::Eggbox, true));
        for p in &s.form {
            assert_eq!(p[2], height(Surface::Eggbox, p[0], p[1]).0);
        }
    }

    #[test]
    fn same_seed_same_mesh_other_seed_differs() {
        for irregular in [false, true] {
            let cfg = small(Surface::Saddle, irregular);
            assert_eq!(generate(&cfg), generate(&cfg));
            let other = generate(&SynthConfig {
                seed: 2,
                ..cfg.clone()
            });
            assert_ne!(other.rough, generate(&cfg).rough);
            if irregular {
                assert_ne!(other.form, generate(&cfg).form);
            }
        }
    }

    #[test]
    fn rng_stream_is_pinned() {
        // The first outputs for seed 1; if this fails, every synth mesh changed.
        let mut rng = Rng::new(1, STREAM_ROUGH);
        let got: Vec<u64> = (0..3).map(|_| rng.next_u64()).collect();
        assert_eq!(got, PINNED_STREAM);
    }

    const PINNED_STREAM: [u64; 3] = [
        12966619160104079557,
        9600361134598540522,
        10590380919521690900,
    ];

    #[test]
    fn generators_match_reference_vectors() {
        // splitmix64 from 0 (Vigna's splitmix64.c) and xoshiro256** from state
        // [1, 2, 3, 4] (xoshiro256starstar.c).
        let mut x = 0;
        assert_eq!(splitmix64(&mut x), 0xe220_a839_7b1d_cdaf);
        let mut rng = Rng {
            s: [1, 2, 3, 4],
            spare: None,
        };
        let got: Vec<u64> = (0..4).map(|_| rng.next_u64()).collect();
        assert_eq!(got, [11520, 0, 1509978240, 1215971899390074240]);
    }

    #[test]
    fn rough_has_the_requested_sigma() {
        let cfg = SynthConfig::new(Surface::Saddle);
        let s = generate(&cfg);
        let heights: Vec<f64> = s
            .rough
            .iter()
            .zip(&s.normals)
            .map(|(r, n)| dot(*r, *n))
            .collect();
        let n = heights.len() as f64;
        let mean = heights.iter().sum::<f64>() / n;
        let var = heights.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let ratio = var.sqrt() / cfg.rough_sigma;
        assert!((ratio - 1.0).abs() < 0.05, "std / sigma = {ratio}");
        assert!(mean.abs() < 0.05 * cfg.rough_sigma);
    }

    #[test]
    fn wave_has_the_requested_amplitude_and_vanishes_on_the_rim() {
        let cfg = SynthConfig::new(Surface::Saddle);
        let s = generate(&cfg);
        let peak = s.wave.iter().map(|w| norm(*w)).fold(0.0, f64::max);
        // The crests fall between grid points (a period is 15 spacings).
        let crest = (2.0 * PI * 4.0 / 15.0).sin().powi(2);
        assert!(
            (peak - crest * cfg.wave_amplitude).abs() < 1e-12,
            "peak {peak}"
        );
        for (p, w) in s.form.iter().zip(&s.wave) {
            if p[0].abs() == 1.0 || p[1].abs() == 1.0 {
                assert!(norm(*w) < 1e-15);
            }
        }
        // Sphere: a whole number of periods, so the wave vanishes at both poles
        // and matches across the seam φ = 0 = 2π.
        let s = generate(&SynthConfig::new(Surface::Sphere));
        assert!(norm(s.wave[0]) < 1e-15 && norm(*s.wave.last().unwrap()) < 1e-15);
        let wave_length = SynthConfig::new(Surface::Sphere).wave_length;
        let k = 2.0 * PI / wave_length;
        assert!(((k * 2.0 * PI * RADIUS).sin()).abs() < 1e-12);
    }

    #[test]
    fn builtin_is_the_default_saddle() {
        assert_eq!(builtin(), generate(&SynthConfig::new(Surface::Saddle)));
    }

    #[test]
    fn invalid_configs_are_rejected() {
        let bad = [
            SynthConfig {
                grid: 1,
                ..SynthConfig::new(Surface::Saddle)
            },
            SynthConfig {
                grid: GRID_MAX + 1,
                ..SynthConfig::new(Surface::Plane)
            },
            SynthConfig {
                segments: 2,
                ..SynthConfig::new(Surface::Sphere)
            },
            SynthConfig {
                rings: 1,
                ..SynthConfig::new(Surface::Sphere)
            },
            SynthConfig {
                segments: 2,
                ..SynthConfig::new(Surface::Cylinder)
            },
            SynthConfig {
                rings: 0,
                ..SynthConfig::new(Surface::Cylinder)
            },
            SynthConfig {
                rough_sigma: -1.0,
                ..SynthConfig::new(Surface::Saddle)
            },
            SynthConfig {
                wave_length: 0.0,
                ..SynthConfig::new(Surface::Saddle)
            },
            SynthConfig {
                wave_amplitude: f64::NAN,
                ..SynthConfig::new(Surface::Saddle)
            },
        ];
        for cfg in bad {
            assert!(cfg.validate().is_err(), "{cfg:?}");
        }
        for surface in Surface::ALL {
            assert_eq!(SynthConfig::new(surface).validate(), Ok(()));
            assert_eq!(Surface::from_name(surface.name()), Some(surface));
        }
    }

    /// Reads back exactly the layout `write` produces: header lines, then
    /// little-endian f64 rows, then `uchar`-counted `int` faces.
    fn read_back(path: &Path) -> (Vec<String>, Vec<f64>, Vec<Vec<u32>>) {
        let bytes = std::fs::read(path).unwrap();
        let end = b"end_header\n";
        let at = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header: Vec<String> = std::str::from_utf8(&bytes[..at])
            .unwrap()
            .lines()
            .map(str::to_string)
            .collect();
        let count = |elem: &str| -> usize {
            let line = header.iter().find(|l| l.starts_with(elem)).unwrap();
            line.rsplit(' ').next().unwrap().parse().unwrap()
        };
        let props: Vec<String> = header
            .iter()
            .filter_map(|l| l.strip_prefix("property double "))
            .map(str::to_string)
            .collect();
        let values_end = at + 8 * count("element vertex") * props.len();
        let values = bytes[at..values_end]
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect();
        let mut faces = Vec::new();
        let mut p = values_end;
        for _ in 0..count("element face") {
            let n = bytes[p] as usize;
            let face = bytes[p + 1..p + 1 + 4 * n]
                .chunks_exact(4)
                .map(|b| i32::from_le_bytes(b.try_into().unwrap()) as u32)
                .collect();
            faces.push(face);
            p += 1 + 4 * n;
        }
        assert_eq!(p, bytes.len());
        (props, values, faces)
    }

    #[test]
    fn write_then_read_back() {
        let dir = tempfile::tempdir().unwrap();
        for surface in [Surface::Saddle, Surface::Sphere] {
            let s = generate(&small(surface, false));
            let path = dir.path().join(format!("{}.ply", surface.name()));
            write(&s, &path).unwrap();
            let (props, values, faces) = read_back(&path);
            assert_eq!(props, PLY_PROPS);
            let mut want = Vec::new();
            for v in 0..s.form.len() {
                for a in [&s.mesh.positions, &s.form, &s.wave, &s.rough, &s.normals] {
                    want.extend_from_slice(&a[v]);
                }
            }
            assert_eq!(values, want);
            let want_faces: Vec<Vec<u32>> = (0..s.mesh.faces.len())
                .map(|f| s.mesh.faces.view().face(f).to_vec())
                .collect();
            assert_eq!(faces, want_faces);
        }
    }

    #[test]
    fn the_import_reader_reads_what_write_writes() {
        let dir = tempfile::tempdir().unwrap();
        let s = generate(&small(Surface::Eggbox, true));
        let path = dir.path().join("eggbox.ply");
        write(&s, &path).unwrap();
        let opts = crate::import::ReadOptions {
            field: Some("rough_z".to_string()),
            ..Default::default()
        };
        let mesh = crate::import::read_mesh(&path, &opts).unwrap();
        assert_eq!(mesh.positions, s.mesh.positions);
        assert_eq!(mesh.faces.view().corner_count(), s.mesh.faces.indices.len());
        assert_eq!(mesh.faces.indices, s.mesh.faces.indices);
        let rough_z: Vec<f64> = s.rough.iter().map(|r| r[2]).collect();
        assert_eq!(mesh.field, Some(("rough_z".to_string(), rough_z)));
    }
}
