//! Our z-buffer rasteriser (`meshbands::render::raster`) against
//! tiny-skia's path filler on the same triangles: per mesh and view, how
//! many pixels each covers, how many only one of them does, and, where both
//! do, how many show another triangle. tiny-skia has no depth test, so its
//! triangles are filled far to near by their centroids' depth (the
//! painter's algorithm), each in a colour that is its number; without
//! anti-aliasing a pixel is its last triangle's. Counts only, no timing:
//!
//!     cargo run --release --example raster_check [-- WIDTH HEIGHT]

use meshbands::render::raster::{Camera, Coverage};
use meshbands::synth::{self, Surface, SynthConfig};
use tiny_skia::{FillRule, Paint, PathBuilder, Pixmap, Transform};

fn main() {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (w, h) = (
        args.first().copied().unwrap_or(800),
        args.get(1).copied().unwrap_or(600),
    );
    println!(
        "{:<26} {:>9} {:>9} {:>9} {:>10} {:>10} {:>12}",
        "mesh, view", "triangles", "ours", "skia", "ours only", "skia only", "other tri."
    );
    let meshes = [
        ("saddle 121", SynthConfig::new(Surface::Saddle)),
        ("saddle 121 irregular", {
            let mut c = SynthConfig::new(Surface::Saddle);
            c.irregular = true;
            c
        }),
        ("sphere 48×49", SynthConfig::new(Surface::Sphere)),
        ("eggbox 121", SynthConfig::new(Surface::Eggbox)),
    ];
    let views: [(&str, [f64; 3]); 3] = [
        ("+z", [0.0, 0.0, 1.0]),
        ("iso", [1.0, -1.0, 1.0]),
        ("+x", [1.0, 0.0, 0.0]),
    ];
    for (name, cfg) in &meshes {
        let s = synth::generate(cfg);
        let points = &s.mesh.positions;
        let mut triangles = Vec::new();
        s.mesh
            .faces
            .view()
            .for_each_triangle(|_, c| triangles.push(c));
        for (vname, toward) in views {
            let basis = basis(toward);
            let mut e = [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ];
            for p in points {
                let (r, u) = (dot(basis[0], *p), dot(basis[1], *p));
                e = [e[0].min(r), e[1].max(r), e[2].min(u), e[3].max(u)];
            }
            let cam = Camera::fit(basis, e, w, h, 10);
            let screen: Vec<[f64; 3]> = points.iter().map(|&p| cam.project(p)).collect();
            let ours = ours(&cam, &screen, &triangles);
            let theirs = skia(w, h, &screen, &triangles);
            let (mut n_ours, mut n_skia, mut only_ours, mut only_skia, mut other) = (0, 0, 0, 0, 0);
            for (a, b) in ours.iter().zip(&theirs) {
                n_ours += usize::from(a.is_some());
                n_skia += usize::from(b.is_some());
                match (a, b) {
                    (Some(_), None) => only_ours += 1,
                    (None, Some(_)) => only_skia += 1,
                    (Some(x), Some(y)) if x != y => other += 1,
                    _ => {}
                }
            }
            println!(
                "{:<26} {:>9} {:>9} {:>9} {:>10} {:>10} {:>12}",
                format!("{name}, {vname}"),
                triangles.len(),
                n_ours,
                n_skia,
                only_ours,
                only_skia,
                other
            );
        }
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn basis(toward: [f64; 3]) -> [[f64; 3]; 3] {
    meshbands::render::view::basis(
        meshbands::render::View::From({
            let n = dot(toward, toward).sqrt();
            toward.map(|t| t / n)
        }),
        &meshbands::render::view::FormShape {
            field: &meshbands::vocab::Field::Xyz,
            surface: &[],
            form: &[],
            open: true,
        },
    )
}

/// Per pixel, the number of the triangle our depth test kept.
fn ours(cam: &Camera, screen: &[[f64; 3]], triangles: &[[u32; 3]]) -> Vec<Option<u32>> {
    let mut cov = Coverage::new(cam.width, cam.height);
    // The triangle's number rides in its first corner, the others unused.
    for (k, t) in triangles.iter().enumerate() {
        cov.triangle(
            t.map(|v| screen[v as usize]),
            [k as u32, u32::MAX - 1, u32::MAX - 1],
        );
    }
    (0..cov.pixel_count())
        .map(|px| {
            cov.covered(px)
                .then(|| *cov.corners(px).iter().min().expect("three corners"))
        })
        .collect()
}

/// Per pixel, the number of the triangle tiny-skia painted last, far to near.
fn skia(w: u32, h: u32, screen: &[[f64; 3]], triangles: &[[u32; 3]]) -> Vec<Option<u32>> {
    let mut pix = Pixmap::new(w, h).expect("a canvas");
    let mut order: Vec<usize> = (0..triangles.len()).collect();
    let depth = |t: &[u32; 3]| t.iter().map(|&v| screen[v as usize][2]).sum::<f64>();
    order.sort_by(|&a, &b| depth(&triangles[a]).total_cmp(&depth(&triangles[b])));
    for k in order {
        let t = triangles[k];
        let mut pb = PathBuilder::new();
        let p = |v: u32| (screen[v as usize][0] as f32, screen[v as usize][1] as f32);
        pb.move_to(p(t[0]).0, p(t[0]).1);
        pb.line_to(p(t[1]).0, p(t[1]).1);
        pb.line_to(p(t[2]).0, p(t[2]).1);
        pb.close();
        let Some(path) = pb.finish() else { continue };
        let id = k as u32 + 1;
        let mut paint = Paint::default();
        paint.set_color_rgba8((id >> 16) as u8, (id >> 8) as u8, id as u8, 255);
        paint.anti_alias = false;
        pix.fill_path(
            &path,
            &paint,
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
    pix.data()
        .chunks_exact(4)
        .map(|c| {
            (c[3] == 255).then(|| ((c[0] as u32) << 16 | (c[1] as u32) << 8 | c[2] as u32) - 1)
        })
        .collect()
}
