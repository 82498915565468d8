//! The clap definitions of every command and option; they become the
//! library's typed configs in `cli` and go no further.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

use meshbands::bands;
use meshbands::import::{self, ImportConfig, Weld};
use meshbands::reference::ReferenceKind;
use meshbands::relax::DEFAULT_CHUNK_ROWS;
use meshbands::vocab::{BoundaryPolicy, LengthUnit, WeightScheme};

#[derive(Parser, Debug)]
#[command(
    name = "meshbands",
    version,
    about = "Split freeform surface meshes into roughness, waviness and form by multi-scale mesh relaxation"
)]
pub struct Cli {
    /// No progress bars or log lines.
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
    /// Write one PLY per band and summary.json from a decomposed store.
    Bands(BandsArgs),
    /// Describe a store.
    Info(InfoArgs),
    /// Check every byte of a store against its checksums (a full scrub, for
    /// archives): one line per file; exit 1 naming every damaged file.
    Verify(VerifyArgs),
    /// Write one of the paper's test surfaces (section 6.1), a plane or a cylinder as PLY.
    Synth(SynthArgs),
    /// Measure a scheme's amplitude transmission on flat meshes: table, OUT/transmission.{csv,svg}.
    Transmission(TransmissionArgs),
}

#[derive(Args, Debug)]
pub struct ImportOpts {
    /// Value relaxed per vertex: `xyz` (positions) or the name of a vertex property.
    #[arg(long, default_value = "xyz")]
    pub field: String,
    /// Fit a nominal form (least squares, orthogonal distances) and relax each
    /// vertex's height over it instead of its position, so the form does not
    /// shrink: plane, sphere, cylinder or quadric.
    #[arg(long, value_name = "SURFACE", value_parser = parse_reference, conflicts_with = "field")]
    pub reference: Option<ReferenceKind>,
    /// Boundary vertices: fixed (keep their value), free (eq. 6 as written), or rim (relaxed along the boundary curve). Default: fixed for positions (measured to distort the form least), free for heights over a --reference and for a --field, which have no rim pull to stop.
    #[arg(long, value_enum)]
    pub boundary: Option<BoundaryArg>,
    #[arg(long, value_enum, default_value_t = WeightsArg::Cotan)]
    pub weights: WeightsArg,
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
}

#[derive(Args, Debug)]
pub struct RunArgs {
    pub mesh: Option<PathBuf>,
    /// Output directory: the store goes to OUT/store, bands beside it.
    #[arg(short, long, default_value = "meshbands-out")]
    pub out: PathBuf,
    /// Levels (relax; default 32). gaussian has one level per cut-off.
    #[arg(long)]
    pub levels: Option<u32>,
    /// A band to write, NAME=SPEC (repeatable; default roughness=1-2, waviness=3-(n-2), form=approx).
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
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Edge vertices in the areal parameters: exclude or include (see `bands`).
    #[arg(long, value_enum, default_value_t = EndEffectsArg::Exclude)]
    pub end_effects: EndEffectsArg,
    /// Quantise details within T (see `decompose --tolerance`).
    #[arg(long, value_name = "T")]
    pub tolerance: Option<f64>,
    #[command(flatten)]
    pub scheme: SchemeOpts,
    #[command(flatten)]
    pub import: ImportOpts,
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    pub mesh: PathBuf,
    #[arg(short, long, value_name = "STORE")]
    pub out: PathBuf,
    /// Replace an existing store: only a store (a directory with a valid manifest.mb) that no decompose holds, and only once the new one is complete.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub import: ImportOpts,
}

/// The level operator and its schedule.
#[derive(Args, Debug)]
pub struct SchemeOpts {
    /// relax: the paper's eq. (5)-(6), one pass per level; gaussian: each
    /// level a heat-kernel Gaussian of the Laplace-Beltrami operator with a
    /// cut-off in length units (see --cutoffs). Default relax; on a store
    /// already decomposed, given none of --scheme, --step, --cutoffs and
    /// --units, the recorded scheme.
    #[arg(long, value_enum)]
    pub scheme: Option<SchemeArg>,
    /// Damped relaxation M_k = M_{k-1} + s (R M_{k-1} - M_{k-1}), 0 < s <= 1;
    /// 1 (the default) is the paper's eq. (5); s <= 1/2 has a monotone
    /// transmission (2/3 for waves longer than about 2.1 edges:
    /// `meshbands transmission`).
    #[arg(long, value_name = "S")]
    pub step: Option<f64>,
    /// gaussian: the levels' 50% cut-off wavelengths in millimetres,
    /// increasing, e.g. 0.025,0.08,0.25,0.8,2.5,8 (default: the ISO series
    /// from ten edge lengths up to the mesh size).
    #[arg(long, value_name = "MM,...", value_delimiter = ',')]
    pub cutoffs: Vec<f64>,
    /// What one mesh unit is: m, mm (the default) or um.
    #[arg(long, value_name = "m|mm|um", value_parser = parse_units)]
    pub units: Option<LengthUnit>,
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum SchemeArg {
    Relax,
    Gaussian,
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
    LengthUnit::parse(s).ok_or_else(|| format!("unknown unit `{s}`: use m, mm or um"))
}

#[derive(Args, Debug)]
pub struct DecomposeArgs {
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
    pub store: PathBuf,
    /// A band to write, NAME=SPEC (repeatable; default roughness=1-2, waviness=3-(n-2), form=approx).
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
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    pub store: PathBuf,
    /// Print the description as JSON (the same fields as the text)
    #[arg(long)]
    pub json: bool,
    /// Also measure each level's 50% cut-off wavelength on a regular grid
    /// of the store's mean edge length (takes about a second)
    #[arg(long)]
    pub measure: bool,
}

#[derive(Args, Debug)]
pub struct VerifyArgs {
    pub store: PathBuf,
    /// Print the report as JSON
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    #[arg(value_enum)]
    pub surface: SurfaceArg,
    #[arg(short, long)]
    pub out: PathBuf,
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
    #[arg(long)]
    pub wave_amplitude: Option<f64>,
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
    /// Directory for transmission.csv and transmission.svg.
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
pub enum SurfaceArg {
    Saddle,
    Sphere,
    Eggbox,
    Plane,
    Cylinder,
}

impl ImportOpts {
    pub(super) fn config(&self, force: bool) -> ImportConfig {
        ImportConfig {
            field: (self.field != "xyz").then(|| self.field.clone()),
            reference: self.reference,
            weights: match self.weights {
                WeightsArg::Cotan => WeightScheme::Cotan,
                WeightsArg::Uniform => WeightScheme::Uniform,
            },
            boundary: match self.boundary {
                Some(BoundaryArg::Free) => BoundaryPolicy::Free,
                Some(BoundaryArg::Fixed) => BoundaryPolicy::Fixed,
                Some(BoundaryArg::Rim) => BoundaryPolicy::Rim,
                // A fixed rim keeps its roughness in every band; for
                // positions that is the lesser evil (free pulls the rim
                // inward), for a scalar height it is the only one.
                None if self.reference.is_some() || self.field != "xyz" => BoundaryPolicy::Free,
                None => BoundaryPolicy::Fixed,
            },
            weld: if self.weld { Weld::Always } else { Weld::Auto },
            force,
            memory: self.memory,
            order: self.order,
            tmp: self.tmp.clone(),
        }
    }
}
