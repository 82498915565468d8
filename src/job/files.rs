//! What the band files are asked to be (format, precision, one file or one
//! per band, X3Ps, or none at all), checked before any work: an option
//! about files is refused where no band file is written.

use crate::bands::{BandsConfig, Layout};
use crate::export::{Format, Precision};

use super::JobError;

/// The band file options as given; `None` and `false` are "not given".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FilesAsk {
    pub format: Option<Format>,
    pub precision: Option<Precision>,
    pub one_file: bool,
    /// Also each band as an X3P on the store's grid.
    pub x3p: bool,
    /// No band file at all: the parameters only.
    pub no_mesh: bool,
}

impl FilesAsk {
    /// The files' part of a [`BandsConfig`] (its other fields default).
    /// With `no_mesh`, the options that would change only band files are
    /// refused, naming them: they would be silently ignored.
    pub fn config(&self) -> Result<BandsConfig, JobError> {
        if self.no_mesh {
            let inert = given(&[
                (self.one_file, "--one-file"),
                (self.format.is_some(), "--format"),
                (self.precision.is_some(), "--precision"),
                (self.x3p, "--x3p"),
            ]);
            if !inert.is_empty() {
                return Err(JobError::Usage(format!(
                    "--no-mesh writes no band file, so {} would change nothing; leave out {} or --no-mesh",
                    inert.join(", "),
                    if inert.len() == 1 { "it" } else { "them" }
                )));
            }
        }
        // The X3Ps are made from the per-band PLYs' `height` columns.
        let without_plys = given(&[
            (self.one_file, "--one-file"),
            (self.format == Some(Format::Vtp), "--format vtp"),
        ]);
        if self.x3p && !without_plys.is_empty() {
            return Err(JobError::Usage(format!(
                "--x3p writes each band's X3P from its NAME.ply, which {} does not write; band the store again for the X3Ps (bands STORE -o OUT --x3p), or leave out --x3p",
                without_plys.join(" with ")
            )));
        }
        Ok(BandsConfig {
            format: self.format.unwrap_or_default(),
            precision: self.precision.unwrap_or_default(),
            layout: match (self.no_mesh, self.one_file) {
                (true, _) => Layout::NoFiles,
                (false, true) => Layout::OneFile,
                (false, false) => Layout::PerBand,
            },
            x3p: self.x3p,
            ..BandsConfig::default()
        })
    }
}

/// The names of the options given, of (given, name) pairs.
fn given<'a>(options: &[(bool, &'a str)]) -> Vec<&'a str> {
    options
        .iter()
        .filter_map(|&(given, name)| given.then_some(name))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_mesh_refuses_every_option_about_files_naming_them() {
        let bare = FilesAsk {
            no_mesh: true,
            ..FilesAsk::default()
        };
        assert_eq!(bare.config().unwrap().layout, Layout::NoFiles);
        for (ask, name) in [
            (
                FilesAsk {
                    one_file: true,
                    ..bare
                },
                "--one-file",
            ),
            (
                FilesAsk {
                    format: Some(Format::Ply),
                    ..bare
                },
                "--format",
            ),
            (
                FilesAsk {
                    precision: Some(Precision::Double),
                    ..bare
                },
                "--precision",
            ),
            (FilesAsk { x3p: true, ..bare }, "--x3p"),
        ] {
            let e = ask.config().unwrap_err();
            assert!(e.is_usage(), "{e}");
            let e = e.to_string();
            assert!(e.contains("--no-mesh") && e.contains(name), "{e}");
        }
        let both = FilesAsk {
            one_file: true,
            x3p: true,
            ..bare
        };
        let e = both.config().unwrap_err().to_string();
        assert!(e.contains("--one-file, --x3p would change nothing"), "{e}");
    }

    #[test]
    fn x3p_is_refused_where_no_band_ply_is_written() {
        for (ask, name) in [
            (
                FilesAsk {
                    one_file: true,
                    x3p: true,
                    ..FilesAsk::default()
                },
                "which --one-file does not write",
            ),
            (
                FilesAsk {
                    format: Some(Format::Vtp),
                    x3p: true,
                    ..FilesAsk::default()
                },
                "which --format vtp does not write",
            ),
        ] {
            let e = ask.config().unwrap_err();
            assert!(e.is_usage(), "{e}");
            assert!(e.to_string().contains(name), "{e}");
        }
        let ply = FilesAsk {
            format: Some(Format::Ply),
            precision: Some(Precision::Float),
            x3p: true,
            ..FilesAsk::default()
        };
        assert!(ply.config().unwrap().x3p);
    }

    #[test]
    fn without_no_mesh_the_options_are_the_config() {
        let c = FilesAsk {
            format: Some(Format::Vtp),
            precision: Some(Precision::Float),
            one_file: true,
            x3p: false,
            no_mesh: false,
        }
        .config()
        .unwrap();
        assert_eq!(
            (c.format, c.precision, c.layout, c.x3p),
            (Format::Vtp, Precision::Float, Layout::OneFile, false)
        );
        let d = FilesAsk::default().config().unwrap();
        assert_eq!(
            (d.format, d.precision, d.layout),
            (Format::Ply, Precision::Double, Layout::PerBand)
        );
    }
}
