//! What commands print to standard output: the band table, and the writer
//! that ends quietly when its reader goes away.

use anyhow::{Context, Result};

use meshbands::bands::{self, Summary};

/// Standard output was closed by its reader (`meshbands info S | head -1`):
/// the output ends there, and the command with success, without a message.
#[derive(Debug, thiserror::Error)]
#[error("standard output closed")]
pub struct OutputClosed;

/// Writes a command's result to standard output.
pub(super) fn print_out(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(OutputClosed.into()),
        r => r.context("standard output"),
    }
}

/// The table of the bands' parameters `bands` and `run` print, with the
/// unit of every length, and the summary's warnings; `all`: with the table
/// of the hybrid and material ratio parameters.
pub(super) fn band_table(s: &Summary, all: bool) -> Result<String, std::fmt::Error> {
    use std::fmt::Write;
    let mut t = String::new();
    let show = |v: f64| s.provenance.show(v);
    // On a store with a cut-off schedule each band also shows the
    // wavelengths its levels pass, in the spec's own notation.
    let wl = s.bands.iter().any(|b| b.wavelengths.is_some());
    let wavelengths = |b: &bands::BandSummary| match b.wavelengths {
        Some(w) => match (w.from, w.to) {
            (lo, None) => format!("{}..", show(lo)).replace(' ', ""),
            (0.0, Some(hi)) => format!("..{}", show(hi)).replace(' ', ""),
            (lo, Some(hi)) => format!("{}..{}", show(lo), show(hi)).replace(' ', ""),
        },
        None => "-".into(),
    };
    let head = if wl {
        format!(" {:<18}", "wavelengths")
    } else {
        String::new()
    };
    let unit = s.units.map_or("mesh units", |u| u.symbol());
    writeln!(
        t,
        "{:<12} {:<14}{head} {:>12} {:>12} {:>12} {:>12} {:>8} {:>8} {:>10}",
        "band", "levels", "Sa", "Sq", "Sp", "Sv", "Ssk", "Sku", "edge"
    )?;
    for b in &s.bands {
        let w = if wl {
            format!(" {:<18}", wavelengths(b))
        } else {
            String::new()
        };
        let edge = b.end_effects.edge_vertices;
        match &b.parameters {
            Some(p) => writeln!(
                t,
                "{:<12} {:<14}{w} {:>12.4e} {:>12.4e} {:>12.4e} {:>12.4e} {:>8.3} {:>8.3} {:>10}",
                b.name, b.spec, p.sa, p.sq, p.sp, p.sv, p.ssk, p.sku, edge
            )?,
            None => {
                let what = if b.levels.is_empty() {
                    "(surface)"
                } else if b.end_effects.excluded_vertices == s.vertices {
                    "(all edge)"
                } else {
                    "(no vertex)"
                };
                writeln!(
                    t,
                    "{:<12} {:<14}{w} {:>12} {:>67}",
                    b.name, b.spec, what, edge
                )?
            }
        }
    }
    writeln!(t, "Sa, Sq, Sp, Sv in {unit}; Ssk, Sku without unit")?;
    if let Some(chain) = &s.filter_chain {
        writeln!(t, "{chain}")?;
    }
    if s.bands.iter().any(|b| b.end_effects.edge_vertices > 0) {
        writeln!(
            t,
            "edge: vertices closer to the rim than the band's end-effect distance; {}",
            match s.end_effects {
                bands::EndEffects::Exclude => {
                    "left out of its parameters (--end-effects include keeps them)"
                }
                bands::EndEffects::Include => "kept in its parameters (--end-effects include)",
            }
        )?;
    }
    if all {
        t += &parameter_table(s)?;
    }
    for w in &s.warnings {
        writeln!(t, "warning: {w}")?;
    }
    Ok(t)
}

/// Bands side by side per block of the parameter table, so that a block
/// stays within 100 columns.
const BANDS_PER_BLOCK: usize = 6;

/// The hybrid and material ratio parameters, one row per parameter and a
/// column per band (blocks of [`BANDS_PER_BLOCK`] bands), each row with its
/// unit.
fn parameter_table(s: &Summary) -> Result<String, std::fmt::Error> {
    use std::fmt::Write;
    type Get = fn(&bands::BandSummary) -> Option<f64>;
    let unit = s.units.map_or("mesh", |u| u.symbol());
    let rows: [(&str, &str, Get); 16] = [
        ("Sdq", "-", |b| b.hybrid.map(|h| h.sdq)),
        ("Sdr", "%", |b| b.hybrid.map(|h| h.sdr)),
        ("Sk", unit, |b| b.material_ratio.map(|m| m.sk)),
        ("Spk", unit, |b| b.material_ratio.map(|m| m.spk)),
        ("Svk", unit, |b| b.material_ratio.map(|m| m.svk)),
        ("Smr1", "%", |b| b.material_ratio.map(|m| m.smr1)),
        ("Smr2", "%", |b| b.material_ratio.map(|m| m.smr2)),
        ("Smr(c)", "%", |b| b.material_ratio.map(|m| m.smr)),
        ("Smc(mr)", unit, |b| b.material_ratio.map(|m| m.smc)),
        ("Sxp", unit, |b| b.material_ratio.map(|m| m.sxp)),
        ("Vm(mr)", unit, |b| b.material_ratio.map(|m| m.vm)),
        ("Vv(mr)", unit, |b| b.material_ratio.map(|m| m.vv)),
        ("Vmp", unit, |b| b.material_ratio.map(|m| m.vmp)),
        ("Vmc", unit, |b| b.material_ratio.map(|m| m.vmc)),
        ("Vvc", unit, |b| b.material_ratio.map(|m| m.vvc)),
        ("Vvv", unit, |b| b.material_ratio.map(|m| m.vvv)),
    ];
    let mut t = String::new();
    for block in s.bands.chunks(BANDS_PER_BLOCK) {
        let widths: Vec<usize> = block.iter().map(|b| b.name.len().max(12)).collect();
        write!(t, "\n{:<10} {:<5}", "parameter", "unit")?;
        for (b, w) in block.iter().zip(&widths) {
            write!(t, " {:>w$}", b.name)?;
        }
        writeln!(t)?;
        for (name, unit, get) in rows {
            write!(t, "{name:<10} {unit:<5}")?;
            for (b, w) in block.iter().zip(&widths) {
                match get(b) {
                    // Per cents as people read them, unless too small to.
                    Some(v) if unit == "%" && (v == 0.0 || v >= 1e-3) => write!(t, " {v:>w$.3}")?,
                    Some(v) => write!(t, " {v:>w$.4e}")?,
                    None => write!(t, " {:>w$}", "-")?,
                }
            }
            writeln!(t)?;
        }
    }
    let show = |v: f64| s.provenance.show(v);
    if let Some(m) = s.bands.iter().find_map(|b| b.material_ratio) {
        writeln!(
            t,
            "Smr(c) at c = {} (0: the band's reference); Smc, Vm, Vv at mr = {}%",
            show(m.smr_c),
            m.smc_mr
        )?;
        writeln!(
            t,
            "volumes per unit area (1 ml/m2 = 1 um); the curve's heights resolved to {:.1e} of their size",
            m.resolution
        )?;
    }
    Ok(t)
}
