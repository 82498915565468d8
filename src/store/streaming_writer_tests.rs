//! The streaming writers write the bytes of the in-memory writers.

use super::arrays::{geom_mapped, open_order, order_mapped, write_geom, write_order};
use super::csr::{CsrParts, CsrWriter, write_csr};
use super::faces::{FacesFile, FacesWriter, write_faces};
use super::values::{values_writer, write_values};
use crate::mesh::FaceBuf;

fn faces_of(lists: &[&[u32]]) -> FaceBuf {
    let mut f = FaceBuf::new();
    for l in lists {
        f.push(l);
    }
    f
}

#[test]
fn streaming_writers_write_the_in_memory_writers_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // CSR, including empty rows and no nonzeros at all.
    for (row_ptr, cols, weights) in [
        (vec![0u64, 2, 2, 3], vec![1u32, 2, 0], vec![0.5, 0.5, 1.0]),
        (vec![0, 0, 0], vec![], vec![]),
    ] {
        let csr = CsrParts::new(&row_ptr, &cols, &weights).unwrap();
        write_csr(&d.join("a.mb"), &csr).unwrap();
        let rows = row_ptr.len() - 1;
        for side in [Some(d), None] {
            let mut w = CsrWriter::create(&d.join("b.mb"), rows, side, 0).unwrap();
            for r in 0..rows {
                let (s, e) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
                w.push_row(&cols[s..e], &weights[s..e]).unwrap();
            }
            assert_eq!(w.commit().unwrap(), cols.len() as u64);
            assert_eq!(
                std::fs::read(d.join("a.mb")).unwrap(),
                std::fs::read(d.join("b.mb")).unwrap()
            );
        }
    }
    // Faces: triangles only, and polygons appearing after triangles.
    for lists in [
        vec![&[0u32, 1, 2][..], &[2, 1, 3]],
        vec![&[0, 1, 2][..], &[2, 1, 3], &[0, 3, 4, 5], &[1, 2, 3]],
    ] {
        let f = faces_of(&lists);
        write_faces(&d.join("fa.mb"), f.view()).unwrap();
        let mut w = FacesWriter::create(&d.join("fb.mb"), d).unwrap();
        for l in &lists {
            w.push(&[0, l.len() as u64], l).unwrap();
        }
        w.commit().unwrap();
        assert_eq!(
            std::fs::read(d.join("fa.mb")).unwrap(),
            std::fs::read(d.join("fb.mb")).unwrap()
        );
        let back = FacesFile::open(&d.join("fb.mb")).unwrap();
        let v = back.view();
        assert_eq!(v.len(), lists.len());
        for (k, l) in lists.iter().enumerate() {
            assert_eq!(v.face(k), *l);
        }
    }
    // Values, geometry and order, front to back and mapped.
    let vals = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    write_values(&d.join("va.mb"), 3, 0, &vals).unwrap();
    let mut w = values_writer(&d.join("vb.mb"), 2, 3, 0).unwrap();
    w.write_pod(&vals[..1]).unwrap();
    w.write_pod(&vals[1..]).unwrap();
    w.commit().unwrap();
    assert_eq!(
        std::fs::read(d.join("va.mb")).unwrap(),
        std::fs::read(d.join("vb.mb")).unwrap()
    );
    let short = values_writer(&d.join("vc.mb"), 2, 3, 0).unwrap();
    assert!(short.commit().is_err());
    assert!(!d.join("vc.mb").exists());
    write_geom(&d.join("ga.mb"), &[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]).unwrap();
    let mut g = geom_mapped(&d.join("gb.mb"), 3).unwrap();
    {
        let [a, s]: [&mut [f64]; 2] = g.sections_mut::<f64>().try_into().unwrap();
        a.copy_from_slice(&[1.0, 2.0, 3.0]);
        s.copy_from_slice(&[4.0, 5.0, 6.0]);
    }
    g.commit().unwrap();
    assert_eq!(
        std::fs::read(d.join("ga.mb")).unwrap(),
        std::fs::read(d.join("gb.mb")).unwrap()
    );
    write_order(&d.join("oa.mb"), &[2, 0, 1], &[1, 2, 0]).unwrap();
    let mut o = order_mapped(&d.join("ob.mb"), 3).unwrap();
    {
        let [s2i, i2s]: [&mut [u32]; 2] = o.sections_mut::<u32>().try_into().unwrap();
        s2i.copy_from_slice(&[2, 0, 1]);
        i2s.copy_from_slice(&[1, 2, 0]);
    }
    o.commit().unwrap();
    assert_eq!(
        std::fs::read(d.join("oa.mb")).unwrap(),
        std::fs::read(d.join("ob.mb")).unwrap()
    );
    assert_eq!(
        open_order(&d.join("ob.mb"), 3).unwrap().section::<u32>(1),
        &[1, 2, 0]
    );
    // Nothing temporary is left.
    let left: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
