//! The stores of one `bands` call and where each one's outputs go: one
//! store into `OUT` itself, several each into `OUT/NAME`, every one of
//! them checked before the first is banded.

use std::path::{Path, PathBuf};

use crate::bands::{self, BandsError, Nesting, Reading};
use crate::store;

use super::JobError;

/// A store and the directory its outputs go to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BandTarget {
    pub store: PathBuf,
    pub out: PathBuf,
}

/// Where the outputs of `stores` go, banded into `out` with the bands
/// `specs` (or the ISO chain of `nesting`) for `reading`. One store: `out`, as ever (its checks are the
/// bands step's own). Several: `out/NAME`, NAME each store directory's
/// name; before any work, two stores of one name are refused (naming
/// both), as is a store whose outputs would go into itself, and every store
/// is checked as [`bands::check`] does, so that one that would fail does so
/// before the first is banded, naming it.
pub fn band_targets(
    stores: &[PathBuf],
    out: &Path,
    specs: &[String],
    nesting: &Nesting,
    reading: Reading,
) -> Result<Vec<BandTarget>, JobError> {
    if let [store] = stores {
        return Ok(vec![BandTarget {
            store: store.clone(),
            out: out.to_path_buf(),
        }]);
    }
    let mut targets: Vec<(String, BandTarget)> = Vec::with_capacity(stores.len());
    for store in stores {
        let name = store_name(store)?;
        if let Some((_, first)) = targets.iter().find(|(n, _)| *n == name) {
            return Err(JobError::Usage(format!(
                "{} and {} are both named `{name}`: their outputs would both go to {}; band them in two calls, or give one another name",
                first.store.display(),
                store.display(),
                out.join(&name).display()
            )));
        }
        let target = BandTarget {
            store: store.clone(),
            out: out.join(&name),
        };
        if same_directory(&target.out, store) {
            return Err(JobError::Usage(format!(
                "{}: its outputs would go to {}, the store itself; give another -o",
                store.display(),
                target.out.display()
            )));
        }
        targets.push((name, target));
    }
    for (_, t) in &targets {
        check_store(&t.store, specs, nesting, reading)?;
    }
    Ok(targets.into_iter().map(|(_, t)| t).collect())
}

/// A store's directory name (of the path as given, else of its canonical
/// form: `.`, `..`).
fn store_name(store: &Path) -> Result<String, JobError> {
    let named = match store.file_name() {
        Some(n) => Some(n.to_os_string()),
        None => std::fs::canonicalize(store)
            .map_err(|e| JobError::io(store, e))?
            .file_name()
            .map(|n| n.to_os_string()),
    };
    named
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| JobError::Usage(format!("{}: a store needs a name", store.display())))
}

/// Whether `a` and `b` are one existing directory.
fn same_directory(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// [`bands::check`] of one store, its errors about the store.
fn check_store(
    store: &Path,
    specs: &[String],
    nesting: &Nesting,
    reading: Reading,
) -> Result<(), JobError> {
    if let Some(why) = store::not_a_store(store)? {
        return Err(JobError::Unfit {
            path: store.to_path_buf(),
            msg: format!("not a meshbands store ({why})"),
        });
    }
    bands::check(store, specs, nesting, reading).map_err(|e| match e {
        BandsError::Spec(s) => JobError::spec(store, s),
        other => JobError::Bands(other),
    })
}
