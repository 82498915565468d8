//! `faces.mb`: the input's faces in input numbering (triangles, or polygons
//! as offsets and corners), opened mapped and written face by face.

use std::path::{Path, PathBuf};

use super::StoreError;
use super::header::{HEADER_LEN, Header, MAGIC_FACES, sync_dir, temp_name};
use super::mapped::{MappedFile, section_offsets};
#[cfg(test)]
use super::sections::write_sections;
use super::sections::{SectionsFile, TempPath, WRITE_BUF, create_rw};
use crate::mesh::FaceView;

/// `faces.mb` opened while a store is being built (or any time).
pub struct FacesFile {
    file: SectionsFile,
    triangles: bool,
}

impl FacesFile {
    pub fn open(path: &Path) -> Result<FacesFile, StoreError> {
        let map = MappedFile::open(path)?;
        let h = map.header(MAGIC_FACES)?;
        let (faces, corners) = (h.params[0] as usize, h.params[1] as usize);
        let triangles = h.flags == 1;
        let lengths = if triangles {
            vec![4 * corners]
        } else {
            vec![8 * (faces + 1), 4 * corners]
        };
        drop(map);
        Ok(FacesFile {
            file: SectionsFile::open(path, MAGIC_FACES, &lengths)?,
            triangles,
        })
    }

    pub fn view(&self) -> FaceView<'_> {
        if self.triangles {
            FaceView::Triangles(self.file.section(0))
        } else {
            FaceView::Polygons {
                offsets: self.file.section(0),
                indices: self.file.section(1),
            }
        }
    }

    pub fn advise_sequential(&self) {
        self.file.advise_sequential();
    }
}

/// Writes `faces.mb` face by face, front to back: the bytes of
/// `write_faces` of the same faces. Corners go straight to their place in
/// the file; face offsets (kept only once a face is not a triangle) go to a
/// side file in `scratch`, and a polygon file is assembled at the end.
pub struct FacesWriter {
    dest: PathBuf,
    tmp: TempPath,
    corners: std::io::BufWriter<std::fs::File>,
    offsets: Option<(TempPath, std::io::BufWriter<std::fs::File>)>,
    scratch: PathBuf,
    faces: u64,
    corner_count: u64,
}

impl FacesWriter {
    pub fn create(dest: &Path, scratch: &Path) -> Result<FacesWriter, StoreError> {
        use std::io::{Seek, SeekFrom};
        let tmp = TempPath::new(temp_name(dest, "tmp"));
        let mut file = create_rw(&tmp.path)?;
        file.seek(SeekFrom::Start(HEADER_LEN as u64))
            .map_err(|e| StoreError::io(&tmp.path, e))?;
        Ok(FacesWriter {
            dest: dest.to_path_buf(),
            corners: std::io::BufWriter::with_capacity(WRITE_BUF, file),
            tmp,
            offsets: None,
            scratch: scratch.to_path_buf(),
            faces: 0,
            corner_count: 0,
        })
    }

    pub fn face_count(&self) -> u64 {
        self.faces
    }

    pub fn corner_count(&self) -> u64 {
        self.corner_count
    }

    /// Appends faces: face `k` has corners `indices[offsets[k]..offsets[k + 1]]`.
    pub fn push(&mut self, offsets: &[u64], indices: &[u32]) -> Result<(), StoreError> {
        use std::io::Write;
        let io = |p: &Path, e| StoreError::io(p, e);
        if self.offsets.is_none() && offsets.windows(2).any(|w| w[1] - w[0] != 3) {
            // The first polygon: offsets from here on, the triangles' so far.
            let side = TempPath::new(
                self.scratch
                    .join(format!("face-offsets-{}", std::process::id())),
            );
            let file = create_rw(&side.path)?;
            let mut w = std::io::BufWriter::with_capacity(WRITE_BUF, file);
            for f in 0..=self.faces {
                w.write_all(&(3 * f).to_le_bytes())
                    .map_err(|e| io(&side.path, e))?;
            }
            self.offsets = Some((side, w));
        }
        if let Some((side, w)) = &mut self.offsets {
            for o in &offsets[1..] {
                w.write_all(&(self.corner_count + o).to_le_bytes())
                    .map_err(|e| io(&side.path, e))?;
            }
        }
        self.corners
            .write_all(bytemuck::cast_slice(indices))
            .map_err(|e| io(&self.tmp.path, e))?;
        self.faces += (offsets.len() - 1) as u64;
        self.corner_count += indices.len() as u64;
        Ok(())
    }

    /// Writes the header (and for polygons assembles the file), syncs and
    /// renames into place.
    pub fn commit(self) -> Result<(), StoreError> {
        use std::io::{Seek, SeekFrom, Write};
        let FacesWriter {
            dest,
            tmp,
            corners,
            offsets,
            faces,
            corner_count,
            ..
        } = self;
        let io = |p: &Path, e| StoreError::io(p, e);
        let mut file = corners
            .into_inner()
            .map_err(|e| io(&tmp.path, e.into_error()))?;
        let flags = if offsets.is_none() { 1 } else { 0 };
        let header = Header::new(MAGIC_FACES, flags, [faces, corner_count, 0, 0, 0]);
        let mut done = match offsets {
            None => {
                file.seek(SeekFrom::Start(0))
                    .map_err(|e| io(&tmp.path, e))?;
                file.write_all(&header.encode())
                    .map_err(|e| io(&tmp.path, e))?;
                file.sync_data().map_err(|e| io(&tmp.path, e))?;
                tmp
            }
            Some((side, w)) => {
                let mut side_file = w.into_inner().map_err(|e| io(&side.path, e.into_error()))?;
                let poly = TempPath::new(temp_name(&dest, "poly"));
                let mut out = create_rw(&poly.path)?;
                let (off, _) =
                    section_offsets(&[8 * (faces as usize + 1), 4 * corner_count as usize]);
                out.write_all(&header.encode())
                    .map_err(|e| io(&poly.path, e))?;
                side_file
                    .seek(SeekFrom::Start(0))
                    .map_err(|e| io(&side.path, e))?;
                std::io::copy(&mut side_file, &mut out).map_err(|e| io(&poly.path, e))?;
                let at = HEADER_LEN + 8 * (faces as usize + 1);
                out.write_all(&vec![0u8; off[1] - at])
                    .map_err(|e| io(&poly.path, e))?;
                file.seek(SeekFrom::Start(HEADER_LEN as u64))
                    .map_err(|e| io(&tmp.path, e))?;
                std::io::copy(&mut file, &mut out).map_err(|e| io(&poly.path, e))?;
                out.sync_data().map_err(|e| io(&poly.path, e))?;
                drop((side, tmp));
                poly
            }
        };
        std::fs::rename(&done.path, &dest).map_err(|e| io(&dest, e))?;
        done.keep = true;
        sync_dir(&dest);
        Ok(())
    }
}

#[cfg(test)]
pub fn write_faces(path: &Path, faces: FaceView<'_>) -> Result<(), StoreError> {
    match faces {
        FaceView::Triangles(ix) => {
            let h = Header::new(
                MAGIC_FACES,
                1,
                [faces.len() as u64, ix.len() as u64, 0, 0, 0],
            );
            write_sections(path, h, &[bytemuck::cast_slice(ix)])
        }
        FaceView::Polygons { offsets, indices } => {
            let h = Header::new(
                MAGIC_FACES,
                0,
                [faces.len() as u64, indices.len() as u64, 0, 0, 0],
            );
            write_sections(
                path,
                h,
                &[bytemuck::cast_slice(offsets), bytemuck::cast_slice(indices)],
            )
        }
    }
}
