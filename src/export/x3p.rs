//! ISO 25178-72 X3P files out: a grid of heights in metres, NaN where no
//! point is (the standard's mark of an unmeasured point in floating-point
//! data), and the bands of a grid store written as such files, on the grid
//! the store was imported from.
//!
//! A file is a zip of `bindata/data.bin` (the heights, f64 little-endian, x
//! fastest, stored uncompressed), `main.xml` (incremental x and y axes with
//! the grid's spacing and offsets, an absolute z axis of type D, the data
//! file's MD5 checksum) and `md5checksum.hex` (the MD5 checksum of
//! `main.xml`, as `md5sum` writes it). There is no `Record2`: it is
//! optional, and its required date and instrument would be made up. The
//! bytes depend on the heights and the grid only.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use md5::{Digest, Md5};
use zip::ZipWriter;
use zip::write::SimpleFileOptions;

use super::ExportError;
use crate::import::ImportError;
use crate::store::{GridFile, GridLayout, Store, StoreError, temp_name};
use crate::vocab::Field;

/// Errors of writing a store's bands as X3P files.
#[derive(Debug, thiserror::Error)]
pub enum X3pError {
    #[error(transparent)]
    Export(#[from] ExportError),
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A band's PLY could not be read back.
    #[error(transparent)]
    Band(#[from] ImportError),
    #[error("{}: no grid.mb: X3P bands need a store imported from an X3P file (a grid); this one was imported from {format}", path.display())]
    NoGrid { path: PathBuf, format: String },
    #[error("{}: the store relaxes positions (xyz), and X3P bands are heights: import the X3P with --reference plane (the default of the command line)", path.display())]
    NotHeights { path: PathBuf },
    #[error("{}: {found} values in property `{property}`, the grid has {expected} vertices", path.display())]
    Count {
        path: PathBuf,
        property: &'static str,
        found: u64,
        expected: u64,
    },
}

/// The band PLY property an X3P band's heights come from: a residual
/// store's `height`, the band along the reference's normal, in metres.
const HEIGHT: &str = "height";

/// The store's grid, if its bands can be written as X3P files: imported
/// from a grid, and relaxing heights.
pub fn band_grid(store: &Store) -> Result<GridFile, X3pError> {
    let path = store.paths.grid();
    if !path.exists() {
        return Err(X3pError::NoGrid {
            path: store.paths.root.clone(),
            format: store.manifest.source_format.clone(),
        });
    }
    if !matches!(store.manifest.field, Field::Residual(_)) {
        return Err(X3pError::NotHeights {
            path: store.paths.root.clone(),
        });
    }
    store.verify(&["grid.mb"])?;
    Ok(GridFile::open(&path, store.vertex_count())?)
}

/// Writes `OUT/NAME.x3p` for each band `NAME` from its `OUT/NAME.ply`:
/// the band's `height` at each vertex's grid point, NaN at the others.
pub fn write_bands(grid: &GridFile, out: &Path, names: &[&str]) -> Result<(), X3pError> {
    for name in names {
        let ply = out.join(format!("{name}.ply"));
        let mut w = X3pWriter::create(&out.join(format!("{name}.x3p")), &grid.layout)?;
        let points = grid.layout.points();
        let mut k = 0u64;
        let found = crate::import::read_vertex_values(&ply, HEIGHT, &mut |values| {
            for &v in values {
                while k < points && !grid.is_vertex(k) {
                    w.push(f64::NAN);
                    k += 1;
                }
                w.push(v);
                k += 1;
            }
        })?;
        let expected = grid.bits().iter().map(|b| u64::from(b.count_ones())).sum();
        if found != expected || k > points {
            return Err(X3pError::Count {
                path: ply,
                property: HEIGHT,
                found,
                expected,
            });
        }
        for _ in k..points {
            w.push(f64::NAN);
        }
        w.finish()?;
    }
    Ok(())
}

/// An X3P file being written: the heights of its grid pushed in grid order
/// (x fastest), then [`X3pWriter::finish`]. Written under a temporary name
/// (`.NAME.tmp-PID`, locked while open) and renamed into place; dropped
/// unfinished, it is removed.
pub struct X3pWriter {
    /// Taken by `finish`.
    zip: Option<ZipWriter<BufWriter<File>>>,
    layout: GridLayout,
    tmp: PathBuf,
    dest: PathBuf,
    md5: Md5,
    buf: Vec<u8>,
    pushed: u64,
    /// The first write error; later pushes are dropped and `finish`
    /// reports it.
    error: Option<std::io::Error>,
    done: bool,
}

const DATA: &str = "bindata/data.bin";
const CHECKSUM: &str = "md5checksum.hex";

impl X3pWriter {
    pub fn create(dest: &Path, layout: &GridLayout) -> Result<X3pWriter, ExportError> {
        let tmp = temp_name(dest, "tmp");
        let io = |e| ExportError::Io {
            path: tmp.clone(),
            error: e,
        };
        let file = File::create(&tmp).map_err(io)?;
        crate::stale::claim(&file);
        let mut zip = ZipWriter::new(BufWriter::with_capacity(1 << 20, file));
        let bytes = layout.points() * 8;
        let stored = SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(bytes >= u32::MAX as u64);
        zip.start_file(DATA, stored)
            .map_err(|e| io(std::io::Error::other(e)))?;
        Ok(X3pWriter {
            zip: Some(zip),
            layout: *layout,
            tmp,
            dest: dest.to_path_buf(),
            md5: Md5::new(),
            buf: Vec::with_capacity(1 << 16),
            pushed: 0,
            error: None,
            done: false,
        })
    }

    /// The next grid point's height (NaN: not measured).
    pub fn push(&mut self, z: f64) {
        self.buf.extend_from_slice(&z.to_le_bytes());
        self.pushed += 1;
        if self.buf.len() >= 1 << 16 {
            self.flush();
        }
    }

    fn flush(&mut self) {
        self.md5.update(&self.buf);
        if self.error.is_none()
            && let Some(zip) = &mut self.zip
            && let Err(e) = zip.write_all(&self.buf)
        {
            self.error = Some(e);
        }
        self.buf.clear();
    }

    /// Writes `main.xml` and its checksum, syncs and renames into place.
    pub fn finish(mut self) -> Result<(), ExportError> {
        self.flush();
        let io = |e| ExportError::Io {
            path: self.tmp.clone(),
            error: e,
        };
        if let Some(e) = self.error.take() {
            return Err(io(e));
        }
        assert_eq!(
            self.pushed,
            self.layout.points(),
            "one height per grid point"
        );
        let data_md5: [u8; 16] = std::mem::take(&mut self.md5).finalize().into();
        let main = main_xml(&self.layout, &hex(&data_md5));
        let main_md5: [u8; 16] = Md5::digest(main.as_bytes()).into();
        let deflated = SimpleFileOptions::default();
        let mut zip = self.zip.take().expect("finished once");
        let mut zipped = |name: &str, bytes: &[u8]| {
            zip.start_file(name, deflated)
                .map_err(std::io::Error::other)
                .and_then(|_| zip.write_all(bytes))
        };
        zipped("main.xml", main.as_bytes()).map_err(io)?;
        let sum = format!("{} *main.xml\n", hex(&main_md5));
        zipped(CHECKSUM, sum.as_bytes()).map_err(io)?;
        let file = zip
            .finish()
            .map_err(std::io::Error::other)
            .and_then(|w| w.into_inner().map_err(|e| e.into_error()))
            .map_err(io)?;
        file.sync_data().map_err(io)?;
        drop(file);
        std::fs::rename(&self.tmp, &self.dest).map_err(|e| ExportError::Io {
            path: self.dest.clone(),
            error: e,
        })?;
        self.done = true;
        crate::store::sync_dir(&self.dest);
        Ok(())
    }
}

impl Drop for X3pWriter {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// `main.xml` of a surface on `g` with f64 heights in `bindata/data.bin`.
fn main_xml(g: &GridLayout, data_md5: &str) -> String {
    let axis = |name: &str, increment: f64, offset: f64| {
        format!(
            "      <{name}>\n        <AxisType>I</AxisType>\n        <DataType>D</DataType>\n        <Increment>{increment:e}</Increment>\n        <Offset>{offset:e}</Offset>\n      </{name}>\n"
        )
    };
    let ns = "http://www.opengps.eu/2008/ISO5436_2";
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\" standalone=\"no\"?>\n\
<p:ISO5436_2 xmlns:p=\"{ns}\" xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" xsi:schemaLocation=\"{ns} {ns}/ISO5436_2.xsd\">\n\
  <Record1>\n    <Revision>ISO5436 - 2000</Revision>\n    <FeatureType>SUR</FeatureType>\n    <Axes>\n\
{}{}      <CZ>\n        <AxisType>A</AxisType>\n        <DataType>D</DataType>\n        <Increment>1</Increment>\n        <Offset>0</Offset>\n      </CZ>\n\
    </Axes>\n  </Record1>\n\
  <Record3>\n    <MatrixDimension>\n      <SizeX>{}</SizeX>\n      <SizeY>{}</SizeY>\n      <SizeZ>1</SizeZ>\n    </MatrixDimension>\n\
    <DataLink>\n      <PointDataLink>{DATA}</PointDataLink>\n      <MD5ChecksumPointData>{data_md5}</MD5ChecksumPointData>\n    </DataLink>\n  </Record3>\n\
  <Record4>\n    <ChecksumFile>{CHECKSUM}</ChecksumFile>\n  </Record4>\n\
</p:ISO5436_2>\n",
        axis("CX", g.increment[0], g.offset[0]),
        axis("CY", g.increment[1], g.offset[1]),
        g.size[0],
        g.size[1],
    )
}
