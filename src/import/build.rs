//! `import`: read a mesh, build the operator, write a store under a temporary
//! name and rename it into place.

use std::path::{Path, PathBuf};

use super::read::{ReadOptions, Weld, read_mesh};
use super::weights::{build_operator, half_edges, sort_half_edges};
use super::{ImportError, Place};
use crate::mesh::Mesh;
use crate::progress::Progress;
use crate::store::{
    self, BoundaryPolicy, Field, Manifest, MeshStats, StorePaths, VertexOrder, WeightScheme,
};

#[derive(Debug, Clone, Default)]
pub struct ImportConfig {
    /// `None` relaxes positions; `Some(name)` relaxes that vertex property.
    pub field: Option<String>,
    pub weights: WeightScheme,
    pub boundary: BoundaryPolicy,
    pub weld: Weld,
    /// Replace an existing store (only once the new one is complete).
    pub force: bool,
}

/// Removes a directory being built unless it was committed.
struct TempDir {
    path: PathBuf,
    keep: bool,
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Reads `mesh_path` and writes a store at `store_path`.
pub fn import(
    mesh_path: &Path,
    store_path: &Path,
    cfg: &ImportConfig,
    progress: &dyn Progress,
) -> Result<Manifest, ImportError> {
    if store_path.exists() && !cfg.force {
        return Err(ImportError::StoreExists {
            path: store_path.to_path_buf(),
        });
    }
    progress.stage("read");
    let opts = ReadOptions {
        field: cfg.field.clone(),
        weld: cfg.weld,
    };
    let mesh = read_mesh(mesh_path, &opts)?;
    let source_bytes = std::fs::metadata(mesh_path).map(|m| m.len()).unwrap_or(0);
    let format = mesh_path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    import_mesh(
        &mesh,
        mesh_path,
        &format,
        source_bytes,
        store_path,
        cfg,
        progress,
    )
}

/// Writes a store for an already-read mesh.
pub fn import_mesh(
    mesh: &Mesh,
    source: &Path,
    source_format: &str,
    source_bytes: u64,
    store_path: &Path,
    cfg: &ImportConfig,
    progress: &dyn Progress,
) -> Result<Manifest, ImportError> {
    let n = mesh.positions.len();
    if n > u32::MAX as usize {
        return Err(ImportError::invalid(
            source,
            Place::File,
            format!("{n} vertices: more than the 2^32 - 1 a store indexes"),
        ));
    }
    let field = match (&cfg.field, &mesh.field) {
        (None, _) => Field::Xyz,
        (Some(name), Some((got, _))) if got == name => Field::Scalar(name.clone()),
        (Some(name), _) => {
            return Err(ImportError::invalid(
                source,
                Place::File,
                format!("no vertex property `{name}`"),
            ));
        }
    };

    progress.stage("weights");
    let mut stats = MeshStats {
        bbox_min: [f64::INFINITY; 3],
        bbox_max: [f64::NEG_INFINITY; 3],
        ..Default::default()
    };
    for p in &mesh.positions {
        for (k, &c) in p.iter().enumerate() {
            stats.bbox_min[k] = stats.bbox_min[k].min(c);
            stats.bbox_max[k] = stats.bbox_max[k].max(c);
        }
    }
    let origin: [f64; 3] = std::array::from_fn(|k| 0.5 * (stats.bbox_min[k] + stats.bbox_max[k]));
    // Store order is the input order for now; the order file already maps
    // between them so a locality order can slot in without a format change.
    let store_to_input: Vec<u32> = (0..n as u32).collect();
    let input_to_store = store_to_input.clone();
    let rel: Vec<[f64; 3]> = store_to_input
        .iter()
        .map(|&i| {
            let p = mesh.positions[i as usize];
            [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]]
        })
        .collect();
    let faces = mesh.faces.view();
    let mut triangles = Vec::with_capacity(faces.corner_count().saturating_sub(2 * faces.len()));
    faces.for_each_triangle(|_, t| triangles.push(t.map(|v| input_to_store[v as usize])));
    let mut area = vec![0.0; n];
    let (mut records, degenerate) = half_edges(&rel, &triangles, &mut area);
    stats.degenerate_faces = degenerate;
    sort_half_edges(&mut records);
    let op = build_operator(&rel, &records, area, cfg.weights, cfg.boundary, &mut stats);
    drop(records);

    progress.stage("write store");
    let name = store_path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "store".into());
    let tmp = TempDir {
        path: store_path.with_file_name(format!(".{name}.tmp-{}", std::process::id())),
        keep: false,
    };
    let _ = std::fs::remove_dir_all(&tmp.path);
    std::fs::create_dir_all(tmp.path.join("levels")).map_err(|e| ImportError::io(&tmp.path, e))?;
    let paths = StorePaths::new(&tmp.path);
    store::write_csr(
        &paths.csr(),
        &store::CsrParts {
            row_ptr: &op.row_ptr,
            cols: &op.cols,
            weights: &op.weights,
        },
    )?;
    store::write_geom(&paths.geom(), &op.vertex_area, &op.cot_row_sum)?;
    let flat_positions: &[f64] = bytemuck::cast_slice(&rel);
    match &mesh.field {
        Some((_, vals)) if matches!(field, Field::Scalar(_)) => {
            let v: Vec<f64> = store_to_input.iter().map(|&i| vals[i as usize]).collect();
            store::write_values(&paths.values(), 1, 0, &v)?;
            store::write_values(&paths.positions(), 3, 0, flat_positions)?;
        }
        _ => store::write_values(&paths.values(), 3, 0, flat_positions)?,
    }
    store::write_order(&paths.order(), &store_to_input, &input_to_store)?;
    store::write_faces(&paths.faces(), faces)?;
    let manifest = Manifest {
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        source_path: source.to_string_lossy().into_owned(),
        source_format: source_format.to_string(),
        source_bytes,
        vertex_count: n as u64,
        face_count: faces.len() as u64,
        triangle_count: triangles.len() as u64,
        field,
        origin,
        weights: cfg.weights,
        boundary: cfg.boundary,
        order: VertexOrder::Input,
        stats,
    };
    // The manifest is written last: a directory without one is not a store.
    store::write_manifest(&paths.manifest(), &manifest)?;
    if store_path.exists() {
        // --force: the new store is complete; only now does the old one move
        // aside, and it is removed once the new one is in place.
        let old = store_path.with_file_name(format!(".{name}.old-{}", std::process::id()));
        std::fs::rename(store_path, &old).map_err(|e| ImportError::io(store_path, e))?;
        std::fs::rename(&tmp.path, store_path).map_err(|e| ImportError::io(store_path, e))?;
        let _ = std::fs::remove_dir_all(&old).or_else(|_| std::fs::remove_file(&old));
    } else {
        std::fs::rename(&tmp.path, store_path).map_err(|e| ImportError::io(store_path, e))?;
    }
    let mut tmp = tmp;
    tmp.keep = true;
    store::sync_dir(store_path);
    Ok(manifest)
}
