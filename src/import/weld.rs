//! Welding within a memory budget: vertices with equal coordinates become
//! one, numbered in order of first appearance (as `read.rs`'s in-memory
//! weld), by an external sort of (coordinate bits, vertex) records: in each
//! run of equal coordinates the first vertex is the representative.

use std::path::Path;

use super::ImportError;
use super::budget::Budget;
use super::build::report_every;
use super::read::index_out_of_range;
use super::scratch::{ExternalSorter, Scratch, ScratchArray, SpillWriter, Spilled};
use crate::progress::Progress;
use crate::store::{FacesFile, FacesWriter};

/// The welded vertices (input order of first appearance) and field.
pub(super) struct Welded {
    pub(super) positions: Spilled<[f64; 3]>,
    pub(super) field: Option<Spilled<f64>>,
    pub(super) n: u64,
}

/// A vertex keyed by its coordinates' bits (`-0.0` as `0.0`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct WeldKey {
    bits: [u64; 3],
    vertex: u32,
    pad: u32,
}

/// The faces a weld renumbers: read from `input`, written to `output`.
pub(super) struct FacesTo<'a> {
    pub(super) input: &'a Path,
    pub(super) output: &'a Path,
}

/// Welds `positions` (and `field`), renumbering the faces of `faces.input`
/// into `faces.output`. Face indices are checked against the vertex count
/// here (errors name `source`). The vertices sorted are reported to
/// `progress`.
pub(super) fn weld(
    source: &Path,
    positions: Spilled<[f64; 3]>,
    field: Option<Spilled<f64>>,
    faces: FacesTo,
    scratch: &Scratch,
    budget: &Budget,
    progress: &dyn Progress,
) -> Result<Welded, ImportError> {
    let FacesTo {
        input: faces_in,
        output: faces_out,
    } = faces;
    let n0 = positions.len() as usize;
    let pos_map = positions.map()?;
    let pos = pos_map.as_slice();

    // Each vertex's representative: the first vertex with its coordinates.
    let mut sorter = ExternalSorter::new(scratch, "weld", budget, n0);
    for (v, p) in pos.iter().enumerate() {
        // Adding +0.0 turns -0.0 into +0.0 and leaves every other value alone.
        sorter.push(WeldKey {
            bits: p.map(|c| (c + 0.0).to_bits()),
            vertex: v as u32,
            pad: 0,
        })?;
    }
    let mut map = ScratchArray::<u32>::zeroed(n0, budget, scratch, "weld-map")?;
    let m = map.as_mut_slice();
    let mut group: Option<([u64; 3], u32)> = None;
    let mut sorted = 0;
    sorter.for_each(|k| {
        sorted += 1;
        report_every(progress, sorted);
        let rep = match group {
            Some((bits, rep)) if bits == k.bits => rep,
            _ => {
                group = Some((k.bits, k.vertex));
                k.vertex
            }
        };
        m[k.vertex as usize] = rep;
        Ok(())
    })?;

    // Numbering in order of first appearance, in place: a representative
    // comes before the vertices it stands for, so theirs is already a number.
    let buffer = budget.file_buffer(2);
    let mut out_pos = SpillWriter::create(scratch.path("positions-welded"), buffer)?;
    let field_map = field.as_ref().map(|f| f.map()).transpose()?;
    let mut out_field = match &field {
        Some(_) => Some(SpillWriter::create(scratch.path("field-welded"), buffer)?),
        None => None,
    };
    let mut next = 0u32;
    for v in 0..n0 {
        let rep = m[v];
        if rep as usize == v {
            m[v] = next;
            next += 1;
            out_pos.push(&pos[v])?;
            if let (Some(w), Some(f)) = (&mut out_field, &field_map) {
                w.push(&f.as_slice()[v])?;
            }
        } else {
            m[v] = m[rep as usize];
        }
    }
    drop((pos_map, field_map));
    positions.remove();
    if let Some(f) = field {
        f.remove();
    }

    // The faces, renumbered.
    let faces = FacesFile::open(faces_in)?;
    faces.advise_sequential();
    let view = faces.view();
    let mut w = FacesWriter::create(faces_out, scratch.dir())?;
    let (mut offsets, mut indices) = (vec![0u64], Vec::new());
    for f in 0..view.len() {
        for &ix in view.face(f) {
            let Some(&id) = m.get(ix as usize) else {
                return Err(index_out_of_range(source, f as u64, ix.into(), n0 as u64));
            };
            indices.push(id);
        }
        offsets.push(indices.len() as u64);
        if offsets.len() > 1 << 16 {
            w.push(&offsets, &indices)?;
            offsets.truncate(1);
            indices.clear();
        }
    }
    w.push(&offsets, &indices)?;
    w.commit()?;
    drop(faces);
    let _ = std::fs::remove_file(faces_in);
    Ok(Welded {
        positions: out_pos.finish()?,
        field: out_field.map(SpillWriter::finish).transpose()?,
        n: u64::from(next),
    })
}
