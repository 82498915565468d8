//! The clap definitions of every command and option; they become the
//! library's typed configs in `cli` and go no further.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

use meshbands::bands;
use meshbands::export::{Format, Precision};
use meshbands::import::{self, ImportConfig, Weld};
use meshbands::job::{FilesAsk, Length, SchemeAsk, SchemeKind};
use meshbands::reference::ReferenceKind;
use meshbands::relax::DEFAULT_CHUNK_ROWS;
use meshbands::render::{self, ColourRange, View};
use meshbands::vocab::{BoundaryPolicy, LengthUnit, VertexAreas, WeightScheme};

#[derive(Parser, Debug)]
#[command(
    name = "meshbands",
    version,
    about = "Split freeform surface meshes into roughness, waviness and form by multi-scale mesh relaxation"
)]
pub struct Cli {
    /// No progress bars or log lines on standard error; results (tables,
    /// reports, JSON) still go to standard output.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Import, decompose and band in one go (the built-in textured saddle if no MESH).
    Run(RunArgs),
    /// Read a mesh file into a new store.
    Import(ImportArgs),
    /// Compute (or resume, or extend) the detail levels of a store.
    Decompose(DecomposeArgs),
    /// Write one PLY (or VTP) per band, or one for all, and summary.json from a decomposed store (or several, each into OUT/NAME).
    Bands(BandsArgs),
    /// Write one PNG picture per band of a decomposed store.
    Render(RenderArgs),
    /// Describe a store.
    Info(InfoArgs),
    /// Check every byte of a store against its checksums (a full scrub, for
    /// archives): one line per file; exit 1 naming every damaged file.
    Verify(VerifyArgs),
    /// Write one of the paper's test surfaces (section 6.1), a plane or a cylinder as PLY.
    Synth(SynthArgs),
    /// Measure a scheme's amplitude transmission on flat meshes: table, OUT/transmission.{csv,svg,png}.
    Transmission(TransmissionArgs),
    /// Run a manifest of meshes (and stores) as one `run` each: one slice per
    /// array task of the cluster's scheduler, or all on this machine.
    Batch(Box<BatchArgs>),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell).
    Completions(CompletionsArgs),
    /// Write the manual pages (meshbands.1 and one per command) into a directory.
    Man(ManArgs),
}

#[derive(Args, Debug)]
pub struct CompletionsArgs {
    /// The shell: bash, zsh, fish, elvish or powershell. For bash, e.g.
    /// `meshbands completions bash > ~/.local/share/bash-completion/completions/meshbands`.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

#[derive(Args, Debug)]
pub struct ManArgs {
    /// Directory for the pages (created if needed), e.g. ~/.local/share/man/man1.
    #[arg(short, long, default_value = ".")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct ImportOpts {
    /// Value relaxed per vertex: `xyz` (positions) or the name of a vertex property.
    #[arg(long, default_value = "xyz")]
    pub field: String,
    /// Fit a nominal form (least squares, orthogonal distances) and relax each
    /// vertex's height over it instead of its position, so the form does not
    /// shrink: plane, sphere, cylinder or quadric. Default for an X3P file:
    /// plane (its heights over the least-squares plane, in metres).
    #[arg(long, value_name = "SURFACE", value_parser = parse_reference, conflicts_with = "field")]
    pub reference: Option<ReferenceKind>,
    /// Boundary vertices: fixed (keep their value), free (relaxed over their
    /// neighbours, as the relaxation of "Multi-Scale Freeform Surface Texture
    /// Filtering using a Mesh Relaxation Scheme" is written), or rim (relaxed
    /// along the boundary curve). Default: fixed for positions (measured to
    /// distort the form least), free for heights over a --reference and for a
    /// --field, which have no rim pull to stop.
    #[arg(long, value_enum)]
    pub boundary: Option<BoundaryArg>,
    /// Edge weights of the relaxation operator: cotan (from the angles
    /// opposite each edge, as in "Multi-Scale Freeform Surface Texture
    /// Filtering using a Mesh Relaxation Scheme"; they follow the surface's
    /// metric) or uniform (every neighbour alike: the scale is in hops).
    #[arg(long, value_enum, default_value_t = WeightsArg::Cotan)]
    pub weights: WeightsArg,
    /// Vertex areas, the mass of the gaussian scheme's Laplace–Beltrami
    /// operator and the weights of the areal parameters: mixed (each
    /// vertex's Voronoi region of its triangles, half or a quarter of an
    /// obtuse one: the surface's own metric whatever the triangulation) or
    /// barycentric (a third of each triangle, as stores imported before the
    /// choice existed have; earlier releases can read such stores).
    #[arg(long, value_enum, default_value_t = AreasArg::Mixed)]
    pub areas: AreasArg,
    /// Weld exactly coincident vertices (always done for STL).
    #[arg(long)]
    pub weld: bool,
    /// Memory for import's sorts, e.g. 512M, 4G, 1.5G or bytes (default: half the RAM or cgroup limit, 256M to 16G); larger meshes are sorted through temporary files.
    #[arg(long, value_name = "SIZE", value_parser = import::parse_size)]
    pub memory: Option<u64>,
    /// Vertex order inside the store: hilbert (a space-filling curve, for locality) or input. Outputs are in input order either way.
    #[arg(long, value_name = "input|hilbert", default_value = "hilbert", value_parser = import::parse_order)]
    pub order: meshbands::vocab::VertexOrder,
    /// Directory for import's temporary files (default: beside the store).
    #[arg(long, value_name = "DIR")]
    pub tmp: Option<PathBuf>,
    /// What one mesh unit is: m, mm (the default), um or nm. The store
    /// records it; lengths are printed and written with it. An X3P file's
    /// unit is m (the format fixes it): another is refused.
    #[arg(long, value_name = "m|mm|um|nm", value_parser = parse_units)]
    pub units: Option<LengthUnit>,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// The mesh to filter: PLY, STL, OBJ or OFF (default: the built-in textured saddle).
    pub mesh: Option<PathBuf>,
    /// Output directory: the store goes to OUT/store, bands beside it.
    #[arg(short, long, default_value = "meshbands-out")]
    pub out: PathBuf,
    /// Levels (relax; default 32). gaussian has one level per cut-off.
    #[arg(long)]
    pub levels: Option<u32>,
    /// A band to write, NAME=SPEC (repeatable). Default: roughness=1-2,
    /// waviness=3-(n-2), form=(n-1)-n+approx, which sum to the input; on a
    /// store with a cut-off schedule, the ISO chain's (see --lambda-s).
    ///
    /// The ISO 25178 split of a surface is roughness (the S-L surface: the
    /// shortest wavelengths), waviness and form (the longest, with the
    /// approximation). SPEC is levels: 1-2, 3-30, 5, approx, or a +-joined
    /// list (31-32+approx). On a gaussian store also wavelengths: ..0.8mm
    /// (below 0.8 mm), 0.8mm..8mm (between), 8mm.. (above, with the
    /// approximation), each limit with a unit (um, mm, m) or a point (0.8 is
    /// mm); a limit that is not one of the store's cut-offs is added to its
    /// schedule first (as decompose --add-cutoffs). These need no shell
    /// quoting; the older forms '<0.8', 0.8-8 and '>8' are still read, quoted.
    /// Example: --band roughness=..0.8mm --band waviness=0.8mm..8mm --band form=8mm..
    #[arg(long = "band", value_name = "NAME=SPEC")]
    pub bands: Vec<String>,
    #[command(flatten)]
    pub nesting: NestingOpts,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Edge vertices in the areal parameters: exclude or include (see `bands`).
    #[arg(long, value_enum, default_value_t = EndEffectsArg::Exclude)]
    pub end_effects: EndEffectsArg,
    /// Print summary.json's document on standard output instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write each band as OUT/NAME.x3p on the grid of an X3P input (see `bands --x3p`).
    #[arg(long)]
    pub x3p: bool,
    /// Quantise details within T (see `decompose --tolerance`).
    #[arg(long, value_name = "T")]
    pub tolerance: Option<f64>,
    /// Replace OUT/store if it holds a store of another mesh or other
    /// settings (only a store, and only once the new one is complete). A
    /// store of the same mesh and settings is kept either way, so a killed
    /// run goes on where it stopped.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub output: OutputOpts,
    #[command(flatten)]
    pub parameters: ParameterOpts,
    #[command(flatten)]
    pub outputs: PictureOutputs,
    #[command(flatten)]
    pub scheme: SchemeOpts,
    #[command(flatten)]
    pub import: ImportOpts,
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// The mesh to read: PLY (ASCII or binary), STL, OBJ or OFF.
    pub mesh: PathBuf,
    /// The store directory to create (it must not exist, unless --force).
    #[arg(short, long, value_name = "STORE")]
    pub out: PathBuf,
    /// Replace an existing store: only a store (a directory with a valid manifest.mb) that no decompose holds, and only once the new one is complete.
    #[arg(long)]
    pub force: bool,
    /// Worker threads (default: one per core; at most 4 per core). The
    /// store is the same for any count.
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub import: ImportOpts,
}

/// The ISO filter chain by its nesting indices (a gaussian store).
#[derive(Args, Debug)]
pub struct NestingOpts {
    /// The S-filter's nesting index: the bands are then the ISO chain's,
    /// s-residue (below λs), roughness (λs..λc, the S-L surface), waviness
    /// (λc..λf) and form (above λf), which sum to the input. A length as
    /// --cutoffs reads it (2.5um; a bare number is mm). Default: paired
    /// with λc as ISO 25178-3 pairs them (λc 0.08, 0.25, 0.8 mm: 2.5um; 2.5
    /// mm: 8um; 8 mm: 25um); shorter than ten mean edge lengths, no
    /// S-filter beyond the sampling. Preferred values: the series 2.5um,
    /// 8um, 25um, 80um, 0.25mm ...; another is used as given, with a
    /// warning. Needs a gaussian scheme; not with --band.
    #[arg(long, value_name = "L", value_parser = parse_length)]
    pub lambda_s: Option<Length>,
    /// The L-filter's nesting index, the top of roughness (0.08mm, 0.25mm,
    /// 0.8mm, 2.5mm, 8mm are preferred). Default: as the default bands of
    /// a gaussian store choose it, the longest cut-off at most λf/5. A
    /// limit not in the store's schedule is added to it. See --lambda-s.
    #[arg(long, value_name = "L", value_parser = parse_length)]
    pub lambda_c: Option<Length>,
    /// The top of waviness, above which is form (with the F-operator, the
    /// fitted --reference, beneath). Default: the longest cut-off whose
    /// end effects leave half the vertices. See --lambda-s.
    #[arg(long, value_name = "L", value_parser = parse_length)]
    pub lambda_f: Option<Length>,
}

impl NestingOpts {
    pub(super) fn nesting(&self) -> bands::Nesting {
        bands::Nesting {
            lambda_s: self.lambda_s.as_ref().map(Length::mm),
            lambda_c: self.lambda_c.as_ref().map(Length::mm),
            lambda_f: self.lambda_f.as_ref().map(Length::mm),
        }
    }
}

/// The level operator and its schedule.
#[derive(Args, Debug)]
pub struct SchemeOpts {
    /// relax: the mesh relaxation of "Multi-Scale Freeform Surface Texture
    /// Filtering using a Mesh Relaxation Scheme", one pass per level;
    /// gaussian: each
    /// level a heat-kernel Gaussian of the Laplace-Beltrami operator with a
    /// cut-off in length units (see --cutoffs). Default relax; on a store
    /// already decomposed, given none of --scheme, --step and --cutoffs,
    /// the recorded scheme.
    #[arg(long, value_enum)]
    pub scheme: Option<SchemeArg>,
    /// Damped relaxation M_k = M_{k-1} + s (R M_{k-1} - M_{k-1}), 0 < s <= 1;
    /// 1 (the default) is the paper's relaxation; s <= 1/2 has a monotone
    /// transmission (2/3 for waves longer than about 2.1 edges:
    /// `meshbands transmission`).
    #[arg(long, value_name = "S")]
    pub step: Option<f64>,
    /// gaussian: the levels' 50% cut-off wavelengths, increasing, each with
    /// its unit (2.5um, 0.8mm, 8e-3m, 500nm) or a bare number of
    /// millimetres, e.g. 25um,80um,0.25mm or 0.025,0.08,0.25 (default: the
    /// ISO series from ten edge lengths up to the mesh size, with the ISO
    /// wavelength limits the bands name).
    #[arg(long, value_name = "L,...", value_delimiter = ',', value_parser = parse_length)]
    pub cutoffs: Vec<Length>,
}

pub(super) fn parse_length(s: &str) -> Result<Length, String> {
    Length::parse(s)
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum SchemeArg {
    Relax,
    Gaussian,
}

impl SchemeOpts {
    /// The library's view of these options and `levels`.
    pub(super) fn ask(&self, levels: Option<u32>) -> SchemeAsk {
        SchemeAsk {
            scheme: self.scheme.map(|s| match s {
                SchemeArg::Relax => SchemeKind::Relax,
                SchemeArg::Gaussian => SchemeKind::Gaussian,
            }),
            step: self.step,
            cutoffs: self.cutoffs.clone(),
            levels,
        }
    }
}

pub(super) fn parse_reference(s: &str) -> Result<ReferenceKind, String> {
    ReferenceKind::parse(s)
        .ok_or_else(|| format!("`{s}`: expected plane, sphere, cylinder or quadric"))
}

pub(super) fn parse_threads(s: &str) -> Result<usize, String> {
    let n: usize = s.parse().map_err(|e| format!("`{s}`: {e}"))?;
    meshbands::check_threads(n)?;
    Ok(n)
}

/// A cut-off of `--add-cutoffs`, in millimetres.
pub(super) fn parse_cutoff(s: &str) -> Result<f64, String> {
    meshbands::bands::parse_wavelength(s)
        .filter(|&mm| mm > 0.0)
        .ok_or_else(|| {
            format!("`{s}` is not a cut-off (a positive length in um, mm or m, or millimetres)")
        })
}

pub(super) fn parse_units(s: &str) -> Result<LengthUnit, String> {
    LengthUnit::parse(s).ok_or_else(|| format!("unknown unit `{s}`: use m, mm, um or nm"))
}

#[derive(Args, Debug)]
pub struct DecomposeArgs {
    /// The store to decompose (made by `import`).
    pub store: PathBuf,
    /// Levels (relax; default 32). gaussian has one level per cut-off.
    #[arg(long)]
    pub levels: Option<u32>,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Rows per parallel task (results do not depend on it).
    #[arg(long, default_value_t = DEFAULT_CHUNK_ROWS)]
    pub chunk_rows: usize,
    /// Store details quantised so every band stays within T (absolute, mesh
    /// units, per component) of the lossless result. Default: lossless.
    #[arg(long, value_name = "T")]
    pub tolerance: Option<f64>,
    /// What one mesh unit is, for a store imported before stores recorded
    /// it (a store that records one refuses another).
    #[arg(long, value_name = "m|mm|um|nm", value_parser = parse_units)]
    pub units: Option<LengthUnit>,
    #[command(flatten)]
    pub scheme: SchemeOpts,
    /// Add cut-offs to a gaussian store's schedule, each with a unit (um,
    /// mm, m) or in millimetres, e.g. 0.3mm,2.5mm. One between two of its
    /// cut-offs becomes a level of its own, computed from the level below
    /// it (the levels above it move up by one); one above the last extends
    /// the schedule. `bands` adds the wavelength limits its bands name.
    #[arg(long, value_name = "L,...", value_delimiter = ',', value_parser = parse_cutoff)]
    pub add_cutoffs: Vec<f64>,
}

#[derive(Args, Debug)]
pub struct BandsArgs {
    /// The decomposed store to band, or several: each one's outputs then go
    /// to OUT/NAME, NAME its directory's name.
    #[arg(required = true, value_name = "STORE")]
    pub stores: Vec<PathBuf>,
    /// A band to write, NAME=SPEC (repeatable). Default: roughness=1-2,
    /// waviness=3-(n-2), form=(n-1)-n+approx, which sum to the input; on a
    /// store with a cut-off schedule, the ISO chain's (see --lambda-s).
    ///
    /// The ISO 25178 split of a surface is roughness (the S-L surface: the
    /// shortest wavelengths), waviness and form (the longest, with the
    /// approximation). SPEC is levels: 1-2, 3-30, 5, approx, or a +-joined
    /// list (31-32+approx). On a gaussian store also wavelengths: ..0.8mm
    /// (below 0.8 mm), 0.8mm..8mm (between), 8mm.. (above, with the
    /// approximation), each limit with a unit (um, mm, m) or a point (0.8 is
    /// mm); a limit that is not one of the store's cut-offs is added to its
    /// schedule first (as decompose --add-cutoffs). These need no shell
    /// quoting; the older forms '<0.8', 0.8-8 and '>8' are still read, quoted.
    /// Example: --band roughness=..0.8mm --band waviness=0.8mm..8mm --band form=8mm..
    #[arg(long = "band", value_name = "NAME=SPEC")]
    pub bands: Vec<String>,
    #[command(flatten)]
    pub nesting: NestingOpts,
    /// Output directory for the band files and summary.json (created if
    /// needed); with several stores, for a directory per store.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Vertices closer to the rim than a band's end-effect distance (half
    /// the cut-off of its longest level), flagged `edge` in its PLY: left out
    /// of its areal parameters (exclude, as ISO does with end effects) or kept.
    #[arg(long, value_enum, default_value_t = EndEffectsArg::Exclude)]
    pub end_effects: EndEffectsArg,
    /// Print summary.json's document on standard output instead of the
    /// table (with several stores, a JSON array of them, in their order).
    #[arg(long)]
    pub json: bool,
    /// Also write each band as OUT/NAME.x3p (ISO 25178-72) on the grid the
    /// store was imported from: its heights in metres, NaN (not measured)
    /// where the input had no valid point. Needs a store imported from X3P.
    #[arg(long)]
    pub x3p: bool,
    #[command(flatten)]
    pub output: OutputOpts,
    #[command(flatten)]
    pub parameters: ParameterOpts,
    /// Instead of the bands, the spectrum: each level's RMS and areal
    /// parameters beside its cut-off wavelength, printed and written to
    /// OUT/levels.csv, OUT/levels.json and OUT/spectrum.png (with the
    /// bands' limits); no PLY is written.
    #[arg(long, conflicts_with_all = ["png", "report", "lambda_s", "lambda_c", "lambda_f"])]
    pub per_level: bool,
    #[command(flatten)]
    pub outputs: PictureOutputs,
}

/// The pictures and the report `bands` and `run` may write beside the bands.
#[derive(Args, Debug)]
pub struct PictureOutputs {
    /// Also write OUT/NAME.png for each band: its height in colour on the
    /// form surface, edge vertices grey, with its limits and Sq.
    #[arg(long)]
    pub png: bool,
    /// Also write OUT/report.html (with --png's pictures and the spectrum
    /// of levels): provenance, parameter table, pictures, spectrum; for a
    /// browser, offline, printable to PDF.
    #[arg(long)]
    pub report: bool,
    #[command(flatten)]
    pub pictures: PictureOpts,
}

/// How band pictures look.
#[derive(Args, Debug)]
pub struct PictureOpts {
    /// The side pictures are seen from: auto (along a plane reference's
    /// normal, else the form's axis of least spread), iso (oblique, from
    /// +x, -y, +z), x, -x, y, -y, z, -z, or a direction DX,DY,DZ.
    #[arg(long, value_name = "VIEW", default_value = "auto", allow_hyphen_values = true, value_parser = View::parse)]
    pub view: View,
    /// Picture width, pixels.
    #[arg(long, value_name = "PIXELS", default_value_t = render::DEFAULT_WIDTH)]
    pub image_width: u32,
    /// Colour limits: ± a multiple of each band's Sq (3sq) or ± a height
    /// in mesh units (0.005).
    #[arg(long, value_name = "RANGE", default_value = "3sq", value_parser = ColourRange::parse)]
    pub colour_range: ColourRange,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// The decomposed store to picture.
    pub store: PathBuf,
    /// The bands to picture, NAME=SPEC (repeatable; default: the default
    /// split, as `bands`).
    #[arg(long = "band", value_name = "NAME=SPEC")]
    pub bands: Vec<String>,
    /// Directory for the pictures.
    #[arg(short, long, default_value = ".")]
    pub out: PathBuf,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Whether edge vertices count in the captions' Sq (as in `bands`).
    #[arg(long, value_enum, default_value_t = EndEffectsArg::Exclude)]
    pub end_effects: EndEffectsArg,
    #[command(flatten)]
    pub pictures: PictureOpts,
}

impl PictureOpts {
    pub(super) fn config(
        &self,
        bands: &[String],
        threads: Option<usize>,
        end_effects: EndEffectsArg,
    ) -> render::RenderConfig {
        render::RenderConfig {
            bands: bands.to_vec(),
            view: self.view,
            width: self.image_width,
            style: render::Style::Figure,
            colour_range: self.colour_range,
            end_effects: end_effects.policy(),
            threads,
        }
    }
}

/// The band files' format, precision and layout, or none.
#[derive(Args, Debug)]
pub struct OutputOpts {
    /// Band file format: ply (binary PLY, the default; MeshLab,
    /// CloudCompare, Open3D, trimesh) or vtp (VTK XML PolyData: ParaView
    /// and VTK see every array).
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Type of the real-valued properties: double (exact, the default) or
    /// float (about 7 significant digits, half the size; what most viewers use).
    #[arg(long, value_enum)]
    pub precision: Option<PrecisionArg>,
    /// Write one file, OUT/bands.ply (or .vtp), holding every band as a
    /// field of the form surface, instead of a file per band.
    #[arg(long)]
    pub one_file: bool,
    /// Write no band file (no PLY, VTP or X3P): only the parameters, in
    /// summary.json and the table (or --json). Not with --format,
    /// --precision, --one-file or --x3p.
    #[arg(long)]
    pub no_mesh: bool,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum FormatArg {
    Ply,
    Vtp,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum PrecisionArg {
    Double,
    Float,
}

/// Where the material ratio parameters are read, and whether the table
/// shows them.
#[derive(Args, Debug)]
pub struct ParameterOpts {
    /// The height c of Smr(c), on the band's height scale (0 is the
    /// surface the band stands on, as for Sp and Sv), with its unit (0.5um,
    /// -2e-4mm) or in millimetres. Default 0.
    #[arg(long, value_name = "HEIGHT", allow_hyphen_values = true, value_parser = parse_height)]
    pub smr_c: Option<Length>,
    /// The material ratio of Smc(mr), Vm(mr) and Vv(mr), per cent (0 to
    /// 100). Default 10, as ISO 25178-3.
    #[arg(long, value_name = "PERCENT", value_parser = parse_percent)]
    pub smc_mr: Option<f64>,
    /// Also print the hybrid and material ratio parameters (Sdq, Sdr, the
    /// Sk family, Smr, Smc, Sxp, the volumes), one row per parameter below
    /// the band table; summary.json and --json always have them.
    #[arg(long)]
    pub all_parameters: bool,
}

impl ParameterOpts {
    /// Sets `cfg`'s parameter settings.
    pub(super) fn apply(&self, cfg: &mut bands::BandsConfig) {
        cfg.smr_c = self.smr_c.clone();
        cfg.smc_mr = self.smc_mr;
    }
}

fn parse_height(s: &str) -> Result<Length, String> {
    Length::parse_height(s)
}

fn parse_percent(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let v: f64 = t
        .strip_suffix('%')
        .unwrap_or(t)
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a per cent (a number from 0 to 100)"))?;
    bands::material::check_mr_percent(v)
}

impl OutputOpts {
    /// The library's view of these options and `x3p`.
    pub(super) fn ask(&self, x3p: bool) -> FilesAsk {
        FilesAsk {
            format: self.format.map(|f| match f {
                FormatArg::Ply => Format::Ply,
                FormatArg::Vtp => Format::Vtp,
            }),
            precision: self.precision.map(|p| match p {
                PrecisionArg::Double => Precision::Double,
                PrecisionArg::Float => Precision::Float,
            }),
            one_file: self.one_file,
            x3p,
            no_mesh: self.no_mesh,
        }
    }
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// The store to describe.
    pub store: PathBuf,
    /// Print the description as JSON (the same fields as the text).
    #[arg(long)]
    pub json: bool,
    /// Also measure each level's 50% cut-off wavelength on a regular grid
    /// of the store's mean edge length (takes about a second).
    #[arg(long)]
    pub measure: bool,
}

#[derive(Args, Debug)]
pub struct VerifyArgs {
    /// The store to check.
    pub store: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// The test surface: saddle, sphere, eggbox, plane or cylinder.
    #[arg(value_enum)]
    pub surface: SurfaceArg,
    /// The PLY file to write.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Seed of the roughness and jitter (the same seed gives the same mesh).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Grid side (saddle, egg-box, plane).
    #[arg(long)]
    pub grid: Option<usize>,
    /// Sphere and cylinder: segments around the axis.
    #[arg(long)]
    pub segments: Option<usize>,
    /// Sphere: latitude bands; cylinder: bands along the axis.
    #[arg(long)]
    pub rings: Option<usize>,
    /// Standard deviation of the Gaussian roughness.
    #[arg(long)]
    pub rough_sigma: Option<f64>,
    /// Amplitude of the waviness.
    #[arg(long)]
    pub wave_amplitude: Option<f64>,
    /// Wavelength of the waviness.
    #[arg(long)]
    pub wave_length: Option<f64>,
    /// Jitter the vertices and re-triangulate (Delaunay).
    #[arg(long)]
    pub irregular: bool,
    /// Write x y z only, without the true components (for benchmark meshes).
    #[arg(long)]
    pub positions_only: bool,
}

/// Lengths are in h, the point spacing of the test plane (one vertex per h²;
/// the regular grid's mean edge length is 1.138 h).
#[derive(Args, Debug)]
pub struct TransmissionArgs {
    /// The level operator to measure: relax or gaussian.
    #[arg(long, value_enum, default_value_t = SchemeArg::Relax)]
    pub scheme: SchemeArg,
    /// relax: M_k = M_{k-1} + s (R M_{k-1} - M_{k-1}), 0 < s <= 1.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub step: f64,
    /// relax: level counts 1..N measured (default 32).
    #[arg(long)]
    pub levels: Option<u32>,
    /// gaussian: the levels' cut-offs in h, increasing (default 10,20).
    #[arg(long, value_name = "H,...", value_delimiter = ',')]
    pub cutoffs: Vec<f64>,
    /// regular grid, irregular (jittered, Delaunay), or graded (spacing h for x < 0, 2h for x > 0).
    #[arg(long, value_enum, default_value_t = PlaneArg::Regular)]
    pub mesh: PlaneArg,
    /// Jitter seed of irregular and graded planes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stretch the regular grid along y: spacing h along x and A·h along y
    /// (an areal instrument's grid, such as 0.128 × 0.315 um, is 2.46), to
    /// measure the transmission per direction on an anisotropic sampling.
    #[arg(long, value_name = "A", default_value_t = 1.0)]
    pub aspect: f64,
    /// gaussian: the vertex areas of its mass, mixed or barycentric (as
    /// `import --areas`).
    #[arg(long, value_enum, default_value_t = AreasArg::Mixed)]
    pub areas: AreasArg,
    /// Directory for transmission.csv, transmission.svg and transmission.png.
    #[arg(short, long, default_value = "meshbands-out")]
    pub out: PathBuf,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum PlaneArg {
    Regular,
    Irregular,
    Graded,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum BoundaryArg {
    Free,
    Fixed,
    Rim,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum EndEffectsArg {
    Exclude,
    Include,
}

impl EndEffectsArg {
    pub(super) fn policy(self) -> bands::EndEffects {
        match self {
            EndEffectsArg::Exclude => bands::EndEffects::Exclude,
            EndEffectsArg::Include => bands::EndEffects::Include,
        }
    }
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum WeightsArg {
    Cotan,
    Uniform,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum AreasArg {
    Mixed,
    Barycentric,
}

impl AreasArg {
    pub(super) fn areas(self) -> VertexAreas {
        match self {
            AreasArg::Mixed => VertexAreas::Mixed,
            AreasArg::Barycentric => VertexAreas::Barycentric,
        }
    }
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum SurfaceArg {
    Saddle,
    Sphere,
    Eggbox,
    Plane,
    Cylinder,
}

impl ImportOpts {
    /// The import of `mesh` (`None`: the built-in surface) these options ask
    /// for. An X3P grid is heights: without --reference or --field its
    /// heights over the fitted plane are relaxed.
    pub(super) fn config(&self, mesh: Option<&std::path::Path>, force: bool) -> ImportConfig {
        let x3p = mesh.is_some_and(import::is_x3p) && self.field == "xyz";
        let reference = self.reference.or(x3p.then_some(ReferenceKind::Plane));
        ImportConfig {
            field: (self.field != "xyz").then(|| self.field.clone()),
            reference,
            weights: match self.weights {
                WeightsArg::Cotan => WeightScheme::Cotan,
                WeightsArg::Uniform => WeightScheme::Uniform,
            },
            areas: self.areas.areas(),
            boundary: match self.boundary {
                Some(BoundaryArg::Free) => BoundaryPolicy::Free,
                Some(BoundaryArg::Fixed) => BoundaryPolicy::Fixed,
                Some(BoundaryArg::Rim) => BoundaryPolicy::Rim,
                None => meshbands::job::default_boundary(self.field != "xyz", reference.is_some()),
            },
            weld: if self.weld { Weld::Always } else { Weld::Auto },
            force,
            memory: self.memory,
            order: self.order,
            tmp: self.tmp.clone(),
            units: self.units,
            threads: None,
        }
    }
}

/// `batch MANIFEST` and its subcommands.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct BatchArgs {
    #[command(subcommand)]
    pub action: Option<BatchAction>,
    #[command(flatten)]
    pub run: BatchRunArgs,
}

#[derive(Subcommand, Debug)]
pub enum BatchAction {
    /// Count the entries done, failed, pending and running; print the failures.
    Status(BatchStatusArgs),
    /// Write ROOT/collect.csv, ROOT/collect.json and ROOT/collect.html: every entry's bands and their parameters, the page with a picture of each band.
    Collect(BatchCollectArgs),
    /// Write a SLURM array script for the batch, to review and submit.
    Sbatch(Box<BatchSbatchArgs>),
}

/// The manifest and the batch root.
#[derive(Args, Debug)]
pub struct BatchWhere {
    /// A table of entries (TSV, or CSV), one a line: see README, "Many scans and clusters".
    #[arg(value_name = "MANIFEST")]
    pub manifest: Option<PathBuf>,
    /// The batch root: each entry's outputs go to ROOT/NAME.
    #[arg(short, long, value_name = "ROOT", default_value = "meshbands-batch")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct BatchRunArgs {
    #[command(flatten)]
    pub place: BatchWhere,
    /// Run this array task (1-based) of the manifest; default: the
    /// scheduler's (SLURM_ARRAY_TASK_ID, PBS_ARRAY_INDEX, PBS_ARRAYID,
    /// SGE_TASK_ID, LSB_JOBINDEX), else every entry on this machine.
    #[arg(long, value_name = "N")]
    pub task: Option<usize>,
    /// Entries per array task.
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub per_task: u64,
    /// Entries run at once on this machine (without a task); default: as
    /// many as the cores and the memory take.
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Worker threads of each entry (default: the cores over the entries run at once).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Import's memory of each entry (see `import --memory`).
    #[arg(long, value_name = "SIZE", value_parser = import::parse_size)]
    pub memory: Option<u64>,
    /// Directory for import's temporary files (default: beside each store).
    #[arg(long, value_name = "DIR")]
    pub tmp: Option<PathBuf>,
    #[command(flatten)]
    pub settings: BatchSettingsArgs,
}

#[derive(Args, Debug)]
pub struct BatchStatusArgs {
    #[command(flatten)]
    pub place: BatchWhere,
}

#[derive(Args, Debug)]
pub struct BatchCollectArgs {
    #[command(flatten)]
    pub place: BatchWhere,
    /// Write no ROOT/collect.html (nor its pictures): the tables only.
    #[arg(long)]
    pub no_html: bool,
    /// Write ROOT/collect.html without pictures (drawing them reads the
    /// levels of every done entry's bands; pictures of an unchanged entry
    /// are kept from the last collect).
    #[arg(long, conflicts_with = "no_html")]
    pub no_thumbnails: bool,
    /// Width of the pictures on the page, pixels.
    #[arg(long, value_name = "PX", default_value_t = meshbands::batch::page::THUMBNAIL_WIDTH,
          value_parser = clap::value_parser!(u32).range(64..=1000), conflicts_with_all = ["no_html", "no_thumbnails"])]
    pub thumbnail_width: u32,
    /// Worker threads for drawing the pictures (default: every core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
}

#[derive(Args, Debug)]
pub struct BatchSbatchArgs {
    #[command(flatten)]
    pub place: BatchWhere,
    /// Where to write the script (default: ROOT/MANIFEST-STEM.sbatch).
    #[arg(long, value_name = "FILE")]
    pub script: Option<PathBuf>,
    /// Entries per array task (default 1, or as many as keep the array
    /// within SLURM's default limit of 1000 tasks).
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..))]
    pub per_task: Option<u64>,
    /// Tasks running at once (the array's %M).
    #[arg(long, value_name = "M", default_value_t = 32)]
    pub max_running: usize,
    /// Cores per task (sbatch --cpus-per-task; each task's --threads).
    #[arg(long, value_name = "C", default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Memory per task (default: estimated from the largest entry).
    #[arg(long, value_name = "SIZE", value_parser = import::parse_size)]
    pub mem_per_task: Option<u64>,
    /// The tasks' time limit, as sbatch --time reads it.
    #[arg(long)]
    pub time: Option<String>,
    /// The partition to submit to, as sbatch --partition reads it.
    #[arg(long)]
    pub partition: Option<String>,
    #[command(flatten)]
    pub settings: BatchSettingsArgs,
}

/// The settings of every entry that the manifest does not give (the
/// options of `run` of the same names).
#[derive(Args, Debug, Default)]
pub struct BatchSettingsArgs {
    /// Value relaxed: xyz or a vertex property (as `run --field`).
    #[arg(long, value_name = "xyz|PROPERTY")]
    pub field: Option<String>,
    /// Fitted nominal form, the F-operator: plane, sphere, cylinder or quadric (as `run --reference`).
    #[arg(long, value_name = "SURFACE")]
    pub reference: Option<String>,
    /// Boundary vertices: fixed, free or rim (as `run --boundary`).
    #[arg(long, value_name = "fixed|free|rim")]
    pub boundary: Option<String>,
    /// Edge weights: cotan or uniform (as `run --weights`).
    #[arg(long, value_name = "cotan|uniform")]
    pub weights: Option<String>,
    /// Vertex areas: mixed or barycentric (as `run --areas`).
    #[arg(long, value_name = "mixed|barycentric")]
    pub areas: Option<String>,
    /// Vertex order in the store: hilbert or input (as `run --order`).
    #[arg(long, value_name = "hilbert|input")]
    pub order: Option<String>,
    /// What one mesh unit is: m, mm, um or nm (as `run --units`).
    #[arg(long, value_name = "m|mm|um|nm")]
    pub units: Option<String>,
    /// Level operator: relax or gaussian (as `run --scheme`).
    #[arg(long, value_name = "relax|gaussian")]
    pub scheme: Option<String>,
    /// relax's damping step (as `run --step`).
    #[arg(long, value_name = "S")]
    pub step: Option<String>,
    /// gaussian's cut-off wavelengths, with units (as `run --cutoffs`).
    #[arg(long, value_name = "L,...")]
    pub cutoffs: Option<String>,
    /// Levels of relax (as `run --levels`).
    #[arg(long, value_name = "N")]
    pub levels: Option<String>,
    /// Quantise details within T (as `run --tolerance`).
    #[arg(long, value_name = "T")]
    pub tolerance: Option<String>,
    /// A band, NAME=SPEC (repeatable), as `run --band`.
    #[arg(long = "band", value_name = "NAME=SPEC")]
    pub bands: Vec<String>,
    /// Edge vertices in the parameters: exclude or include (as `run --end-effects`).
    #[arg(long, value_name = "exclude|include")]
    pub end_effects: Option<String>,
    /// The ISO chain's S-filter nesting index (as `run --lambda-s`).
    #[arg(long, value_name = "L")]
    pub lambda_s: Option<String>,
    /// The ISO chain's L-filter nesting index (as `run --lambda-c`).
    #[arg(long, value_name = "L")]
    pub lambda_c: Option<String>,
    /// The top of the ISO chain's waviness (as `run --lambda-f`).
    #[arg(long, value_name = "L")]
    pub lambda_f: Option<String>,
    /// The height c of Smr(c) (as `run --smr-c`).
    #[arg(long, value_name = "HEIGHT", allow_hyphen_values = true)]
    pub smr_c: Option<String>,
    /// The material ratio of Smc(mr), Vm and Vv, per cent (as `run --smc-mr`).
    #[arg(long, value_name = "PERCENT")]
    pub smc_mr: Option<String>,
}

impl BatchSettingsArgs {
    /// (setting, value, option) of every option given.
    fn given(&self) -> Vec<(&'static str, String, &'static str)> {
        let mut out = Vec::new();
        for (key, flag, v) in [
            ("field", "--field", &self.field),
            ("reference", "--reference", &self.reference),
            ("boundary", "--boundary", &self.boundary),
            ("weights", "--weights", &self.weights),
            ("areas", "--areas", &self.areas),
            ("order", "--order", &self.order),
            ("units", "--units", &self.units),
            ("scheme", "--scheme", &self.scheme),
            ("step", "--step", &self.step),
            ("cutoffs", "--cutoffs", &self.cutoffs),
            ("levels", "--levels", &self.levels),
            ("tolerance", "--tolerance", &self.tolerance),
            ("end_effects", "--end-effects", &self.end_effects),
            ("lambda_s", "--lambda-s", &self.lambda_s),
            ("lambda_c", "--lambda-c", &self.lambda_c),
            ("lambda_f", "--lambda-f", &self.lambda_f),
            ("smr_c", "--smr-c", &self.smr_c),
            ("smc_mr", "--smc-mr", &self.smc_mr),
        ] {
            if let Some(v) = v {
                out.push((key, v.clone(), flag));
            }
        }
        if !self.bands.is_empty() {
            out.push(("bands", self.bands.join(";"), "--band"));
        }
        out
    }

    pub(super) fn settings(&self) -> Result<meshbands::batch::Settings, String> {
        let mut s = meshbands::batch::Settings::default();
        for (key, v, _) in self.given() {
            s.set(key, &v)?;
        }
        Ok(s)
    }

    /// The options as given, to pass on to the tasks.
    pub(super) fn args(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (_, v, flag) in self.given() {
            if flag == "--band" {
                for b in &self.bands {
                    out.extend([flag.to_string(), b.clone()]);
                }
            } else {
                out.extend([flag.to_string(), v]);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every option, argument and command of every command says what it is.
    #[test]
    fn everything_has_help() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            let path = format!("{path} {}", cmd.get_name());
            if cmd.get_about().is_none() && path.contains(' ') {
                missing.push(path.clone());
            }
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if ["help", "version"].contains(&id) {
                    continue;
                }
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{path} {id}"));
                }
            }
            for sub in cmd.get_subcommands() {
                walk(sub, &path, missing);
            }
        }
        let mut missing = Vec::new();
        walk(&super::Cli::command(), "", &mut missing);
        assert!(missing.is_empty(), "no help text: {missing:#?}");
    }
}
