//! The hybrid and material ratio parameters of `bands` against their
//! definitions computed here, from the band files alone: the slopes of the
//! triangles (to round-off) and central differences on the grid (to their
//! stated discretisation error), and the material ratio curve of the
//! heights sorted exactly, which the histogram's curve must match within
//! its resolution, carried through each parameter's construction.

use std::path::Path;

use meshbands::bands::material::RESOLUTION;
use meshbands::bands::{BandSummary, BandsConfig, EndEffects, Summary, bands};
use meshbands::import::{ImportConfig, import};
use meshbands::mesh::Mesh;
use meshbands::progress::Silent;
use meshbands::vocab::{BoundaryPolicy, VertexOrder};

use crate::util::*;

/// A regular grid of spacing 1, point (i, j) at height `z(i, j)`.
fn grid(n: usize, z: impl Fn(usize, usize) -> f64) -> Mesh {
    grid_mesh(n, 1.0, z)
}

/// A band as its files give it: the surface it stands on, its faces, its
/// heights and which vertices count in its parameters (`edge` = 0).
struct BandOnSurface {
    surface: Vec<[f64; 3]>,
    faces: Vec<[usize; 3]>,
    heights: Vec<f64>,
    counted: Vec<bool>,
}

impl BandOnSurface {
    /// Band `name` of `out`, its heights in column `height`, on the surface
    /// of `surface_file`'s `x y z` (a detail band's file: the form).
    fn read(out: &Path, name: &str, height: &str, surface_file: &str) -> BandOnSurface {
        let band = read_ply_table(&out.join(format!("{name}.ply")));
        let surface = read_ply_table(&out.join(format!("{surface_file}.ply")));
        BandOnSurface {
            surface: surface.vec3("x", "y", "z"),
            faces: band
                .faces
                .iter()
                .map(|f| [f[0] as usize, f[1] as usize, f[2] as usize])
                .collect(),
            heights: band.col(height),
            counted: band.col("edge").iter().map(|&e| e == 0.0).collect(),
        }
    }

    fn corners(&self, f: &[usize; 3]) -> [[f64; 3]; 3] {
        f.map(|v| self.surface[v])
    }

    /// A third of the incident triangles' areas, per vertex.
    /// Mixed Voronoi areas (Meyer et al. 2003), a new store's kind, from
    /// each triangle laid out in its own plane: the corners' Voronoi
    /// regions, or half to an obtuse corner and a quarter to each other.
    fn vertex_areas(&self) -> Vec<f64> {
        let mut areas = vec![0.0; self.surface.len()];
        for f in &self.faces {
            let Some((a, (e1, q2))) = in_plane(self.corners(f)) else {
                continue;
            };
            let q = [[0.0, 0.0], [e1, 0.0], q2];
            let sub = |i: usize, j: usize| [q[j][0] - q[i][0], q[j][1] - q[i][1]];
            let dot = |u: [f64; 2], v: [f64; 2]| u[0] * v[0] + u[1] * v[1];
            // The angle at corner k, between its two edges.
            let angle = |k: usize| {
                let (u, v) = (sub(k, (k + 1) % 3), sub(k, (k + 2) % 3));
                (dot(u, v) / (dot(u, u) * dot(v, v)).sqrt())
                    .clamp(-1.0, 1.0)
                    .acos()
            };
            let theta = [0, 1, 2].map(angle);
            let shares = match (0..3).find(|&k| theta[k] > std::f64::consts::FRAC_PI_2) {
                Some(obtuse) => {
                    let mut s = [a / 4.0; 3];
                    s[obtuse] = a / 2.0;
                    s
                }
                None => [0, 1, 2].map(|k| {
                    let (j, l) = ((k + 1) % 3, (k + 2) % 3);
                    let (kj, kl) = (sub(k, j), sub(k, l));
                    (dot(kj, kj) / theta[l].tan() + dot(kl, kl) / theta[j].tan()) / 8.0
                }),
            };
            for (c, &v) in f.iter().enumerate() {
                areas[v] += shares[c];
            }
        }
        areas
    }

    /// The counted vertices' (height, area).
    fn counted_heights(&self) -> Vec<(f64, f64)> {
        let areas = self.vertex_areas();
        (0..self.heights.len())
            .filter(|&v| self.counted[v])
            .map(|v| (self.heights[v], areas[v]))
            .collect()
    }

    /// Sdq and Sdr over the triangles whose corners all count, each
    /// triangle's gradient solved in a frame of its own plane.
    fn slopes(&self) -> (f64, f64, u64) {
        let (mut area, mut g2, mut developed, mut count) = (0.0, 0.0, 0.0, 0);
        for f in self
            .faces
            .iter()
            .filter(|f| f.iter().all(|&v| self.counted[v]))
        {
            let Some((a, (e1, q2))) = in_plane(self.corners(f)) else {
                continue;
            };
            let h = f.map(|v| self.heights[v]);
            // Corners at (0, 0), (e1, 0), q2 in the plane: solve for the
            // gradient's two components.
            let gu = (h[1] - h[0]) / e1;
            let gv = (h[2] - h[0] - q2[0] * gu) / q2[1];
            let s = gu * gu + gv * gv;
            area += a;
            g2 += a * s;
            developed += a * ((1.0 + s).sqrt() - 1.0);
            count += 1;
        }
        ((g2 / area).sqrt(), 100.0 * developed / area, count)
    }
}

/// A triangle laid into its plane: its area, the length of its first edge
/// (along u) and its third corner in (u, v) coordinates; `None` without
/// area.
fn in_plane(p: [[f64; 3]; 3]) -> Option<(f64, (f64, [f64; 2]))> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let (e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]));
    let n = cross(e1, e2);
    let twice = dot(n, n).sqrt();
    if twice == 0.0 {
        return None;
    }
    let l1 = dot(e1, e1).sqrt();
    let u = e1.map(|x| x / l1);
    let w = cross(n, e1);
    let lw = dot(w, w).sqrt();
    let v = w.map(|x| x / lw);
    Some((0.5 * twice, (l1, [dot(e2, u), dot(e2, v)])))
}

/// The material ratio curve of heights sorted exactly: descending, each
/// with its share of the area; h(mr) is a step per vertex.
struct Sorted {
    h: Vec<f64>,
    /// The share of the area at or above each height.
    cum: Vec<f64>,
    /// Σ share · h down to each.
    moment: Vec<f64>,
}

impl Sorted {
    fn new(mut pairs: Vec<(f64, f64)>) -> Sorted {
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
        let total: f64 = pairs.iter().map(|p| p.1).sum();
        let (mut c, mut m) = (0.0, 0.0);
        let mut s = Sorted {
            h: Vec::new(),
            cum: Vec::new(),
            moment: Vec::new(),
        };
        for (h, a) in pairs {
            c += a / total;
            m += a / total * h;
            s.h.push(h);
            s.cum.push(c);
            s.moment.push(m);
        }
        s
    }

    /// h(mr): the height whose share of the area holds `mr`.
    fn step(&self, mr: f64) -> f64 {
        let i = self.cum.partition_point(|&c| c < mr);
        self.h[i.min(self.h.len() - 1)]
    }

    /// h just beyond `mr` and just before it: a step's two sides.
    fn sides(&self, mr: f64) -> (f64, f64) {
        let d = 1e-12;
        (self.step((mr + d).min(1.0)), self.step((mr - d).max(0.0)))
    }

    /// ∫₀^mr h.
    fn integral(&self, mr: f64) -> f64 {
        let i = self.cum.partition_point(|&c| c < mr).min(self.h.len() - 1);
        let (c0, m0) = if i == 0 {
            (0.0, 0.0)
        } else {
            (self.cum[i - 1], self.moment[i - 1])
        };
        m0 + (mr - c0) * self.h[i]
    }

    /// The share of the area at heights ≥ c.
    fn ratio(&self, c: f64) -> f64 {
        let k = self.h.partition_point(|&h| h >= c);
        if k == 0 { 0.0 } else { self.cum[k - 1] }
    }

    /// Σ share · (h − u)₊: the peaks' area above u on the curve.
    fn above(&self, u: f64) -> f64 {
        let k = self.h.partition_point(|&h| h > u);
        if k == 0 {
            0.0
        } else {
            self.moment[k - 1] - u * self.cum[k - 1]
        }
    }

    /// Σ share · (u − h)₊: the valleys' area below u.
    fn below(&self, u: f64) -> f64 {
        let k = self.h.partition_point(|&h| h >= u);
        let (c, m) = if k == 0 {
            (0.0, 0.0)
        } else {
            (self.cum[k - 1], self.moment[k - 1])
        };
        let all = *self.moment.last().unwrap();
        u * (1.0 - c) - (all - m)
    }
}

/// `(lo, hi)` of every material ratio parameter that the histogram's
/// curve may give for these heights: its h(mr) is within `e` of the sorted
/// heights' step (the bucket of the height that holds mr), and each
/// parameter's bounds follow from that through its construction.
fn material_bounds(s: &Sorted, e: f64) -> Vec<(&'static str, f64, f64)> {
    let mut b = Vec::new();
    let smc = |mr: f64| {
        let (lo, hi) = s.sides(mr);
        (lo - e, hi + e)
    };
    let (c10, c025, c50) = (smc(0.1), smc(0.025), smc(0.5));
    b.push(("Smc", c10.0, c10.1));
    b.push(("Sxp", c025.0 - c50.1, c025.1 - c50.0));
    // Smr at c = 0: the curve's heights are within e, so is c.
    b.push(("Smr", 100.0 * s.ratio(e), 100.0 * s.ratio(-e)));
    let vm = |p: f64| {
        let (lo, hi) = s.sides(p);
        let i = s.integral(p);
        (i - p * hi - 2.0 * p * e, i - p * lo + 2.0 * p * e)
    };
    let vv = |p: f64| {
        let (lo, hi) = s.sides(p);
        let rest = s.integral(1.0) - s.integral(p);
        (
            (1.0 - p) * (lo - 2.0 * e) - rest,
            (1.0 - p) * (hi + 2.0 * e) - rest,
        )
    };
    let (vm10, vm80, vv10, vv80) = (vm(0.1), vm(0.8), vv(0.1), vv(0.8));
    b.push(("Vmp", vm10.0, vm10.1));
    b.push(("Vm", vm10.0, vm10.1));
    b.push(("Vmc", vm80.0 - vm10.1, vm80.1 - vm10.0));
    b.push(("Vvv", vv80.0, vv80.1));
    b.push(("Vv", vv10.0, vv10.1));
    b.push(("Vvc", vv10.0 - vv80.1, vv10.1 - vv80.0));

    // The drop D(m) = h(m) − h(m + 40%) of the sorted heights is a step in
    // m, constant between the points where either end crosses a vertex's
    // share. The curve's least drop is within 2e of the least of these, and
    // the window it picks is one whose drop here is within 4e of it.
    let mut at: Vec<f64> = vec![0.0, 0.6];
    for &c in &s.cum {
        for x in [c, c - 0.4] {
            if (0.0..=0.6).contains(&x) {
                at.push(x);
            }
        }
    }
    at.sort_by(f64::total_cmp);
    at.dedup();
    let windows: Vec<(f64, f64, f64)> = at
        .windows(2)
        .filter(|w| w[1] > w[0])
        .map(|w| {
            let mid = 0.5 * (w[0] + w[1]);
            (w[0], w[1], s.step(mid) - s.step(mid + 0.4))
        })
        .collect();
    let least = windows.iter().map(|w| w.2).fold(f64::INFINITY, f64::min);
    let (sk_lo, sk_hi) = (2.5 * (least - 2.0 * e).max(0.0), 2.5 * (least + 2.0 * e));
    b.push(("Sk", sk_lo, sk_hi));
    // The line's height at 0%: h(m) + m · Sk, over the windows it may pick
    // (h there between its two sides, within e).
    let (mut yu_lo, mut yu_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(x0, x1, _) in windows.iter().filter(|w| w.2 <= least + 4.0 * e) {
        yu_lo = yu_lo.min(s.step((x1 + 1e-12).min(1.0)) - e + x0 * sk_lo);
        yu_hi = yu_hi.max(s.step((x0 - 1e-12).max(0.0)) + e + x1 * sk_hi);
    }
    let (yl_lo, yl_hi) = (yu_lo - sk_hi, yu_hi - sk_lo);
    let smr1 = (s.ratio(yu_hi + e), s.ratio(yu_lo - e));
    let smr2 = (s.ratio(yl_hi + e), s.ratio(yl_lo - e));
    b.push(("Smr1", 100.0 * smr1.0, 100.0 * smr1.1));
    b.push(("Smr2", 100.0 * smr2.0, 100.0 * smr2.1));
    let peaks = (s.above(yu_hi + e), s.above(yu_lo - e));
    let valleys = (s.below(yl_lo - e), s.below(yl_hi + e));
    b.push(("Spk", 2.0 * peaks.0 / smr1.1, 2.0 * peaks.1 / smr1.0));
    b.push((
        "Svk",
        2.0 * valleys.0 / (1.0 - smr2.0),
        2.0 * valleys.1 / (1.0 - smr2.1),
    ));
    b
}

fn material_value(band: &BandSummary, key: &str) -> f64 {
    let v = serde_json::to_value(band.material_ratio.expect("material ratio")).unwrap();
    v[key].as_f64().unwrap_or_else(|| panic!("{key}"))
}

fn band<'a>(s: &'a Summary, name: &str) -> &'a BandSummary {
    s.bands.iter().find(|b| b.name == name).unwrap()
}

/// A textured, slightly curved grid of 370 × 370 points (three frames of
/// store rows, three chunks of faces), in Hilbert order; the default bands
/// of eight relax levels.
#[test]
fn slopes_and_material_ratio_match_the_band_files_sorted_and_summed_here() {
    let dir = tempfile::tempdir().unwrap();
    let n = 370;
    let mut next = xorshift(0xbead);
    let noise: Vec<f64> = (0..n * n)
        .map(|_| (next() >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
        .collect();
    let mesh = grid(n, |i, j| {
        let (x, y) = (i as f64, j as f64);
        let tau = std::f64::consts::TAU;
        0.3 * (tau * x / 37.0).sin() * (tau * y / 53.0).cos()
            + 0.05 * noise[j * n + i]
            + 1e-3 * (x - 185.0).powi(2) / 185.0
    });
    let ply = dir.path().join("grid.ply");
    write_mesh(&ply, &mesh);
    let store = dir.path().join("grid.store");
    let icfg = ImportConfig {
        order: VertexOrder::Hilbert,
        boundary: BoundaryPolicy::Fixed,
        ..Default::default()
    };
    import(&ply, &store, &icfg, &Silent).unwrap();
    decompose_store(&store, 8, 2, 4096);
    let run = |name: &str, threads: usize, end_effects: EndEffects| {
        let out = dir.path().join(name);
        let cfg = BandsConfig {
            threads: Some(threads),
            end_effects,
            ..Default::default()
        };
        (bands(&store, &out, &cfg, &Silent).unwrap(), out)
    };
    let (summary, out) = run("one", 1, EndEffects::Exclude);

    for (name, height) in [
        ("roughness", "height"),
        ("waviness", "height"),
        ("form", "quality"),
    ] {
        let b = BandOnSurface::read(&out, name, height, "roughness");
        let got = band(&summary, name);
        // The same heights and weights as the height parameters.
        let pairs = b.counted_heights();
        let area: f64 = pairs.iter().map(|p| p.1).sum();
        let sq = (pairs.iter().map(|p| p.1 * p.0 * p.0).sum::<f64>() / area).sqrt();
        let p = got.parameters.unwrap();
        assert!((sq / p.sq - 1.0).abs() < 1e-10, "{name}: Sq {sq} {}", p.sq);

        // Slopes: to round-off.
        let (sdq, sdr, triangles) = b.slopes();
        let h = got.hybrid.unwrap();
        assert_eq!(h.triangles, triangles, "{name}");
        assert!(
            (h.sdq / sdq - 1.0).abs() < 1e-10,
            "{name}: Sdq {} {sdq}",
            h.sdq
        );
        assert!(
            (h.sdr / sdr - 1.0).abs() < 1e-9,
            "{name}: Sdr {} {sdr}",
            h.sdr
        );
        assert!(
            triangles > 0 && triangles < 2 * (n as u64 - 1).pow(2),
            "{name}"
        );

        // The material ratio curve: within its resolution of the sorted
        // heights', through every parameter's construction.
        let max = pairs.iter().map(|p| p.0.abs()).fold(0.0, f64::max);
        let e = RESOLUTION * max;
        let sorted = Sorted::new(pairs);
        for (key, lo, hi) in material_bounds(&sorted, e) {
            let v = material_value(got, key);
            let slack = 1e-9 * (lo.abs() + hi.abs());
            eprintln!("{name} {key}: {v:e} in [{lo:e}, {hi:e}]");
            assert!(
                lo - slack <= v && v <= hi + slack,
                "{name} {key}: {v:e} outside [{lo:e}, {hi:e}]"
            );
            // The bounds say something: each is narrow against its value,
            // those that hang on the window the line picks less so.
            let narrow = match key {
                "Smr1" | "Smr2" | "Spk" | "Svk" => 0.1,
                _ => 0.01,
            };
            assert!(
                hi - lo <= narrow * v.abs(),
                "{name} {key}: [{lo:e}, {hi:e}] is wide against {v:e}"
            );
        }
    }

    // The same bits on three threads (windows of six frames, not two), and
    // with every vertex kept, every triangle counts.
    let (three, _) = run("three", 3, EndEffects::Exclude);
    for (a, b) in summary.bands.iter().zip(&three.bands) {
        assert_eq!(a.hybrid, b.hybrid, "{}", a.name);
        assert_eq!(a.material_ratio, b.material_ratio, "{}", a.name);
    }
    let (all, _) = run("all", 2, EndEffects::Include);
    for b in &all.bands {
        assert_eq!(b.hybrid.unwrap().triangles, 2 * (n as u64 - 1).pow(2));
    }
}

/// A scalar field on a flat grid: the surface is the grid itself, so the
/// band's slopes can be taken by central differences. At the centre of a
/// cell, the central difference is the mean of the gradients of its two
/// triangles, so the triangles' mean square gradient is the central
/// differences' plus the mean square of half their difference, which on a
/// grid of spacing Δ is Δ² h_xy² / 2: for the band's wave of wavenumbers k,
/// l, a relative (kΔ lΔ)² / (2 ((kΔ)² + (lΔ)²)) of the mean square
/// (0.0123 here), taken twice over for what the filter bends near the rim
/// (every vertex is kept, so that the cells and the triangles are the same).
#[test]
fn slopes_on_a_grid_are_its_central_differences_within_their_discretisation() {
    let dir = tempfile::tempdir().unwrap();
    let n = 121;
    let (lx, ly) = (24.0, 32.0);
    let tau = std::f64::consts::TAU;
    let mesh = grid(n, |_, _| 0.0);
    let field: Vec<f64> = (0..n * n)
        .map(|v| {
            let (x, y) = ((v % n) as f64, (v / n) as f64);
            0.05 * (tau * x / lx + 0.3).sin() * (tau * y / ly).cos()
        })
        .collect();
    let ply = dir.path().join("field.ply");
    meshbands::export::write_mesh_ply(&ply, &mesh.positions, &[("f", &field)], mesh.faces.view())
        .unwrap();
    let store = dir.path().join("field.store");
    let icfg = ImportConfig {
        field: Some("f".into()),
        boundary: BoundaryPolicy::Free,
        ..Default::default()
    };
    import(&ply, &store, &icfg, &Silent).unwrap();
    decompose_store(&store, 8, 2, 4096);
    let run = |name: &str, end_effects: EndEffects| {
        let out = dir.path().join(name);
        let cfg = BandsConfig {
            bands: vec!["all=1-8".into()],
            end_effects,
            ..Default::default()
        };
        let s = bands(&store, &out, &cfg, &Silent).unwrap();
        (
            s.bands[0].hybrid.unwrap(),
            BandOnSurface::read(&out, "all", "f", "all"),
        )
    };
    let (h, b) = run("exclude", EndEffects::Exclude);
    let (sdq, sdr, _) = b.slopes();
    assert!((h.sdq / sdq - 1.0).abs() < 1e-10 && (h.sdr / sdr - 1.0).abs() < 1e-9);
    // Every vertex kept, so that the cells and the triangles cover the same.
    let (h, mut b) = run("include", EndEffects::Include);
    b.counted.fill(true);

    // Central differences at the centres of the cells.
    let at = |i: usize, j: usize| b.heights[j * n + i];
    let (mut cells, mut central, mut half_diff, mut developed) = (0.0, 0.0, 0.0, 0.0);
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let gx = 0.5 * (at(i + 1, j) + at(i + 1, j + 1) - at(i, j) - at(i, j + 1));
            let gy = 0.5 * (at(i, j + 1) + at(i + 1, j + 1) - at(i, j) - at(i + 1, j));
            let mixed = 0.5 * (at(i + 1, j + 1) - at(i + 1, j) - at(i, j + 1) + at(i, j));
            cells += 1.0;
            central += gx * gx + gy * gy;
            // Half the two triangles' difference has both components ±mixed.
            half_diff += 2.0 * mixed * mixed;
            developed += (1.0 + gx * gx + gy * gy).sqrt() - 1.0;
        }
    }
    let sdq_central = (central / cells).sqrt();
    let sdr_central = 100.0 * developed / cells;
    assert_eq!(2.0 * cells, h.triangles as f64, "the same cells");
    // The identity, to round-off.
    let identity = ((central + half_diff) / cells).sqrt();
    assert!(
        (h.sdq / identity - 1.0).abs() < 1e-10,
        "{} {identity}",
        h.sdq
    );
    // The discretisation error.
    let (k, l) = (tau / lx, tau / ly);
    let relative = (k * l).powi(2) / (2.0 * (k * k + l * l));
    let excess = (h.sdq / sdq_central).powi(2) - 1.0;
    eprintln!(
        "Sdq {} central {sdq_central}: excess {excess:e}, stated {relative:e}",
        h.sdq
    );
    assert!(
        excess >= 0.0 && excess <= 2.0 * relative,
        "Sdq {} against central differences {sdq_central}: {excess:e} beyond {relative:e}",
        h.sdq
    );
    // Sdr ≈ Sdq²/2 for slopes this small: the same excess, to first order.
    let sdr_excess = h.sdr / sdr_central - 1.0;
    assert!(
        sdr_excess >= 0.0 && sdr_excess <= 2.0 * relative,
        "Sdr {} against {sdr_central}: {sdr_excess:e}",
        h.sdr
    );
    // Nine hops and more from the rim the band is exactly the wave times
    // 1 − ρ⁸, ρ = (cos kΔ + cos lΔ)/2 the relaxation's factor for it on
    // this grid (four neighbours of weight 1/4), and over whole periods of
    // cells its central differences have a closed form: what the test's
    // differences see is the band.
    let rho: f64 = (k.cos() + l.cos()) / 2.0;
    let amp = 0.05 * (1.0 - rho.powi(8));
    let (s2, c2) = ((k / 2.0).sin(), (k / 2.0).cos());
    let (s3, c3) = ((l / 2.0).sin(), (l / 2.0).cos());
    let wave = amp * ((s2 * c3).powi(2) + (s3 * c2).powi(2)).sqrt();
    let (mut sum, mut count) = (0.0, 0.0);
    // 96 cells: four periods along x, three along y.
    for j in 12..108 {
        for i in 12..108 {
            let gx = 0.5 * (at(i + 1, j) + at(i + 1, j + 1) - at(i, j) - at(i, j + 1));
            let gy = 0.5 * (at(i, j + 1) + at(i + 1, j + 1) - at(i, j) - at(i + 1, j));
            sum += gx * gx + gy * gy;
            count += 1.0;
        }
    }
    let inner = (sum / count).sqrt();
    assert!((inner / wave - 1.0).abs() < 1e-9, "{inner} {wave}");
}

/// `--all-parameters` prints them, each row with its unit, within 100
/// columns; `--smr-c` and `--smc-mr` move where Smr and Smc are read.
#[test]
fn the_parameter_table_and_its_settings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, text, err) = run(&[
        "run",
        "-q",
        "-o",
        p(&out),
        "--all-parameters",
        "--smr-c",
        "-1um",
        "--smc-mr",
        "20%",
    ]);
    assert_eq!(code, 0, "{err}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let rough = &summary["bands"][0];
    assert_eq!(rough["material_ratio"]["Smr_c"].as_f64(), Some(-1e-3));
    assert_eq!(rough["material_ratio"]["Smc_mr"].as_f64(), Some(20.0));
    let table: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("parameter "))
        .collect();
    assert!(
        table[0].contains("roughness") && table[0].contains("form"),
        "{text}"
    );
    for (key, unit) in [("Sdq", "-"), ("Sdr", "%"), ("Sk", "mm"), ("Vvv", "mm")] {
        let row = table
            .iter()
            .find(|l| l.split_whitespace().next() == Some(key))
            .unwrap_or_else(|| panic!("{key}: {text}"));
        assert_eq!(row.split_whitespace().nth(1), Some(unit), "{row}");
        let shown: f64 = row.split_whitespace().nth(2).unwrap().parse().unwrap();
        let group = if key.starts_with("Sd") {
            "hybrid"
        } else {
            "material_ratio"
        };
        let json = rough[group][key].as_f64().unwrap();
        assert!((shown / json - 1.0).abs() < 1e-3, "{key}: {shown} {json}");
    }
    assert!(
        text.contains("c = -1 um") && text.contains("mr = 20%"),
        "{text}"
    );
    assert!(table.iter().all(|l| l.chars().count() <= 100), "{text}");
    // Without the flag, the table is as it was.
    let (_, plain, _) = run(&[
        "bands",
        "-q",
        p(&out.join("store")),
        "-o",
        p(&dir.path().join("b")),
    ]);
    assert!(!plain.contains("parameter "), "{plain}");
    let (code, _, err) = run(&[
        "bands",
        p(&out.join("store")),
        "-o",
        p(&dir.path().join("c")),
        "--smc-mr",
        "120",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--smc-mr"), "{err}");
}
