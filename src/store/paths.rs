//! The names of a store directory's files.

use std::path::{Path, PathBuf};

use super::level;

/// File names inside a store directory.
#[derive(Debug, Clone)]
pub struct StorePaths {
    pub root: PathBuf,
}

impl StorePaths {
    pub fn new(root: &Path) -> Self {
        StorePaths {
            root: root.to_path_buf(),
        }
    }
    pub fn manifest(&self) -> PathBuf {
        self.root.join("manifest.mb")
    }
    pub fn csr(&self) -> PathBuf {
        self.root.join("csr.mb")
    }
    pub fn geom(&self) -> PathBuf {
        self.root.join("geom.mb")
    }
    pub fn values(&self) -> PathBuf {
        self.root.join("values.mb")
    }
    pub fn positions(&self) -> PathBuf {
        self.root.join("positions.mb")
    }
    pub fn order(&self) -> PathBuf {
        self.root.join("order.mb")
    }
    /// Foot points and normals on the reference surface (residual stores).
    pub fn reference(&self) -> PathBuf {
        self.root.join("reference.mb")
    }
    pub fn faces(&self) -> PathBuf {
        self.root.join("faces.mb")
    }
    /// Per-vertex distance to the rim (`rim.mb`; open surfaces only).
    pub fn rim(&self) -> PathBuf {
        self.root.join("rim.mb")
    }
    /// The measurement grid (`grid.mb`; stores imported from X3P only).
    pub fn grid(&self) -> PathBuf {
        self.root.join("grid.mb")
    }
    pub fn levels(&self) -> PathBuf {
        self.root.join("levels")
    }
    pub fn decomposition(&self) -> PathBuf {
        self.levels().join("decomp.mb")
    }
    pub fn approx(&self) -> PathBuf {
        self.levels().join("approx.mb")
    }
    /// Normals and vertex areas of the form surface (`levels/form.mb`).
    pub fn form(&self) -> PathBuf {
        self.levels().join("form.mb")
    }
    pub fn work(&self, which: usize) -> PathBuf {
        self.levels().join(format!("work-{which}.mb"))
    }
    /// Scratch buffers of a Gaussian level's Chebyshev terms.
    pub fn chebyshev(&self, which: usize) -> PathBuf {
        self.levels().join(format!("cheb-{which}.mb"))
    }
    /// The numbers of the detail files in `levels/`, ascending (whether
    /// or not the files are intact): each is a level of the decomposition
    /// or, in a `gaussian` store, what an interrupted re-band left
    /// (`Decomposition::level_of_file`).
    pub fn detail_files(&self) -> Vec<u32> {
        let Ok(rd) = std::fs::read_dir(self.levels()) else {
            return Vec::new();
        };
        let mut found: Vec<u32> = rd
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_prefix("detail-")?
                    .strip_suffix(".mbl")?
                    .parse()
                    .ok()
            })
            .collect();
        found.sort_unstable();
        found
    }

    /// Detail file number `file` (`Decomposition::file_of` says which
    /// file holds a level; level k is file k unless a re-band inserted one
    /// below it).
    pub fn level(&self, file: u32) -> PathBuf {
        level::level_path(&self.levels(), file)
    }
    pub fn lock(&self) -> PathBuf {
        self.root.join("lock")
    }
}
