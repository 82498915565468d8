//! Where a decomposition's levels are: the file that holds each level's
//! detail, and the level that `approx.mb`, `form.mb` and the work buffers
//! hold. A re-band inserts a level by writing new files and rewriting
//! `decomp.mb` alone, so the levels above it are renumbered without a
//! file being renamed or touched (FORMAT.md, "Decomposition").

use std::path::Path;

use super::StoreError;
use super::meta::Decomposition;
use crate::vocab::Scheme;

/// The level map of `decomp.mb` version 2. The default, the identity,
/// is every store never re-banded: level k's detail is file k, and the
/// values files hold the level in their header.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LevelLayout {
    /// `files[k − 1]`: the number in the name (and the header's p0) of
    /// level k's detail file; one per cut-off of the schedule, or empty
    /// for the identity.
    pub files: Vec<u32>,
    /// Levels re-banding inserted below the last: `approx.mb`, `form.mb`
    /// and the work buffers hold level `label + inserted`, where `label`
    /// is their header's p2.
    pub inserted: u32,
}

impl LevelLayout {
    pub fn is_identity(&self) -> bool {
        self.files.is_empty() && self.inserted == 0
    }
}

impl Decomposition {
    /// The levels the schedule names (`gaussian`: one per cut-off); a
    /// `relax` decomposition has no bound.
    pub fn scheduled_levels(&self) -> Option<u32> {
        match &self.scheme {
            Scheme::Gaussian { cutoffs, .. } => Some(cutoffs.len() as u32),
            Scheme::Relax { .. } => None,
        }
    }

    /// The number of level `level`'s detail file; `None` past the schedule.
    pub fn file_of(&self, level: u32) -> Option<u32> {
        if level == 0 || self.scheduled_levels().is_some_and(|n| level > n) {
            return None;
        }
        Some(match self.layout.files.get(level as usize - 1) {
            Some(&f) => f,
            None => level,
        })
    }

    /// The level whose detail file is number `file`, if any: a file of a
    /// `gaussian` store that the schedule does not name is what an
    /// interrupted re-band left.
    pub fn level_of_file(&self, file: u32) -> Option<u32> {
        if self.layout.files.is_empty() {
            return self.file_of(file).map(|_| file);
        }
        self.layout
            .files
            .iter()
            .position(|&f| f == file)
            .map(|k| k as u32 + 1)
    }

    /// The level a values file labelled `label` (its p2) holds.
    pub fn level_of_label(&self, label: u32) -> u32 {
        label + self.layout.inserted
    }

    /// The label a values file holding level `level` carries.
    pub fn label_of(&self, level: u32) -> u32 {
        level.saturating_sub(self.layout.inserted)
    }

    /// This decomposition with `cutoff` inserted as level `at + 1` of a
    /// `gaussian` schedule, its detail in file `files[0]`, and the level
    /// it goes below (the old level `at + 1`) given a new detail in file
    /// `files[1]`. Returns it and the file that detail replaces.
    pub fn with_inserted(&self, cutoff: f64, at: usize, files: [u32; 2]) -> (Decomposition, u32) {
        let Scheme::Gaussian { cutoffs, units } = &self.scheme else {
            panic!("only a gaussian schedule has cut-offs to insert");
        };
        let n = cutoffs.len();
        assert!(at < n, "an insertion goes below a stored level");
        let mut map: Vec<u32> = (1..=n as u32)
            .map(|l| self.file_of(l).expect("in the schedule"))
            .collect();
        let replaced = map[at];
        map.splice(at..=at, files);
        let mut c = cutoffs.clone();
        c.insert(at, cutoff);
        let d = Decomposition {
            scheme: Scheme::Gaussian {
                cutoffs: c,
                units: *units,
            },
            layout: LevelLayout {
                files: map,
                inserted: self.layout.inserted + 1,
            },
            ..self.clone()
        };
        (d, replaced)
    }

    /// Gives the levels of a longer schedule their own new files (numbers
    /// from `next_free` on); the identity needs none.
    pub fn extend_layout(&mut self, next_free: u32) {
        let Some(n) = self.scheduled_levels() else {
            return;
        };
        let files = &mut self.layout.files;
        if files.is_empty() {
            return;
        }
        let mut next = next_free;
        while files.len() < n as usize {
            files.push(next);
            next += 1;
        }
    }

    /// The first file number that no level of this decomposition and no
    /// file among `on_disk` has.
    pub fn next_free_file(&self, on_disk: &[u32]) -> u32 {
        let named = self.layout.files.iter().copied().max().unwrap_or(0);
        let scheduled = self.scheduled_levels().unwrap_or(0);
        let found = on_disk.iter().copied().max().unwrap_or(0);
        named.max(scheduled).max(found) + 1
    }

    /// Refuses a version 2 layout that does not fit its schedule.
    pub(super) fn check_layout(&self, path: &Path) -> Result<(), StoreError> {
        let l = &self.layout;
        if l.is_identity() {
            return Ok(());
        }
        let bad = |msg: String| Err(StoreError::corrupt(path, format!("level map: {msg}")));
        let Some(n) = self.scheduled_levels() else {
            return bad("a relax decomposition has no map".into());
        };
        if l.files.len() != n as usize {
            return bad(format!("{} files for {n} cut-offs", l.files.len()));
        }
        let mut seen = l.files.clone();
        seen.sort_unstable();
        if seen.first() == Some(&0) || seen.windows(2).any(|w| w[0] == w[1]) {
            return bad("file numbers must be distinct and positive".into());
        }
        if l.inserted >= n {
            return bad(format!("{} levels inserted of {n}", l.inserted));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vocab::LengthUnit;

    fn gaussian(cutoffs: &[f64]) -> Decomposition {
        Decomposition {
            scheme: Scheme::Gaussian {
                cutoffs: cutoffs.to_vec(),
                units: LengthUnit::Mm,
            },
            frame_rows: 64,
            tolerance: None,
            layout: LevelLayout::default(),
        }
    }

    #[test]
    fn an_insertion_renumbers_the_levels_above_it_without_touching_their_files() {
        let d = gaussian(&[1.0, 2.0, 4.0, 8.0]);
        assert_eq!(d.file_of(4), Some(4));
        assert_eq!(d.file_of(5), None);
        assert_eq!(d.level_of_file(5), None, "beyond the schedule: a leftover");
        let free = d.next_free_file(&[1, 2, 3, 4, 9]);
        assert_eq!(free, 10);
        let (e, replaced) = d.with_inserted(3.0, 2, [free, free + 1]);
        assert_eq!(replaced, 3, "level 3's detail is rewritten");
        assert_eq!(e.layout.files, vec![1, 2, 10, 11, 4]);
        assert_eq!(e.level_of_file(4), Some(5));
        assert_eq!(e.level_of_file(3), None);
        // approx.mb, labelled 4, now holds level 5.
        assert_eq!(e.level_of_label(4), 5);
        assert_eq!(e.label_of(5), 4);
        assert!(e.check_layout(Path::new("decomp.mb")).is_ok());
        let mut longer = e.clone();
        if let Scheme::Gaussian { cutoffs, .. } = &mut longer.scheme {
            cutoffs.push(16.0);
        }
        longer.extend_layout(longer.next_free_file(&[]));
        assert_eq!(longer.layout.files, vec![1, 2, 10, 11, 4, 12]);
        let mut broken = e;
        broken.layout.files[0] = 4;
        assert!(broken.check_layout(Path::new("decomp.mb")).is_err());
    }
}
