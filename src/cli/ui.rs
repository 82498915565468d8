//! Progress bars and log lines (the library's `Progress`), and the
//! SIGINT/SIGTERM flag it hands to the library.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use meshbands::import;
use meshbands::progress::Progress;

/// The signal (SIGINT or SIGTERM) that asked this run to stop; 0 if none.
static STOP_SIGNAL: AtomicUsize = AtomicUsize::new(0);
/// Set by the first SIGINT/SIGTERM; a second one then ends the process at
/// once, for a user who will not wait for the safe point.
static STOPPING: AtomicBool = AtomicBool::new(false);

/// Makes SIGINT and SIGTERM set [`STOPPING`], which [`Ui`] hands to the
/// library as `Progress::interrupted`.
pub(super) fn catch_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use signal_hook::flag;
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so that it sees the flag as the previous
        // signal left it.
        flag::register_conditional_shutdown(sig, 128 + sig, &STOPPING)?;
        flag::register_usize(sig, &STOP_SIGNAL, sig as usize)?;
        flag::register(sig, &STOPPING)?;
    }
    Ok(())
}

/// A run stopped by SIGINT/SIGTERM at a safe point; `kept` says what of
/// its work is kept and how to go on.
#[derive(Debug, thiserror::Error)]
#[error("interrupted; {kept}")]
pub struct Interrupted {
    pub kept: String,
}

impl Interrupted {
    /// The exit status: 128 + the signal's number (130 for SIGINT, 143
    /// for SIGTERM).
    pub fn exit_code(&self) -> u8 {
        match STOP_SIGNAL.load(Ordering::SeqCst) {
            0 => 130,
            sig => (128 + sig).min(255) as u8,
        }
    }
}

pub(super) fn interrupted_import(e: import::ImportError) -> anyhow::Error {
    match e {
        import::ImportError::Interrupted { path } => Interrupted {
            kept: format!("no store was written to {}", path.display()),
        }
        .into(),
        other => other.into(),
    }
}

/// Shows progress: bars on a terminal, one plain line per stage or level
/// otherwise (cluster logs), nothing with --quiet.
pub struct Ui {
    mode: Mode,
    start: Instant,
    bar: Mutex<Option<ProgressBar>>,
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Quiet,
    Lines,
    Bars,
}

impl Ui {
    pub fn new(quiet: bool) -> Ui {
        let mode = if quiet {
            Mode::Quiet
        } else if std::io::stderr().is_terminal() {
            Mode::Bars
        } else {
            Mode::Lines
        };
        Ui {
            mode,
            start: Instant::now(),
            bar: Mutex::new(None),
        }
    }

    pub(super) fn line(&self, msg: &str) {
        if self.mode != Mode::Quiet {
            // A closed stderr loses the line, not the work.
            use std::io::Write;
            let secs = self.start.elapsed().as_secs_f64();
            let _ = writeln!(std::io::stderr(), "[{secs:>8.2}s] {msg}");
        }
    }

    pub(super) fn finish(&self) {
        if let Some(b) = self.bar.lock().expect("progress lock").take() {
            b.finish_and_clear();
        }
    }
}

impl Progress for Ui {
    fn stage(&self, name: &str) {
        match self.mode {
            Mode::Quiet => {}
            Mode::Lines => self.line(name),
            Mode::Bars => {
                let mut bar = self.bar.lock().expect("progress lock");
                if let Some(b) = bar.take() {
                    b.finish_and_clear();
                }
                let b = ProgressBar::new_spinner();
                b.set_message(name.to_string());
                b.enable_steady_tick(std::time::Duration::from_millis(120));
                *bar = Some(b);
            }
        }
    }

    fn level_start(&self, level: u32, last: u32, frames: usize) {
        if self.mode != Mode::Bars {
            return;
        }
        let mut bar = self.bar.lock().expect("progress lock");
        if let Some(b) = bar.take() {
            b.finish_and_clear();
        }
        let b = ProgressBar::new(frames as u64);
        b.set_style(
            ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} frames {elapsed}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        b.set_prefix(format!("level {level}/{last}"));
        *bar = Some(b);
    }

    fn frame_done(&self) {
        if let Some(b) = self.bar.lock().expect("progress lock").as_ref() {
            b.inc(1);
        }
    }

    fn level_done(&self, level: u32, last: u32, secs: f64, bytes: u64) {
        if self.mode == Mode::Lines {
            self.line(&format!(
                "level {level}/{last} done in {secs:.3} s ({bytes} bytes)"
            ));
        }
    }

    fn note(&self, msg: &str) {
        // A bar left on screen would run into the line.
        self.finish();
        self.line(msg);
    }

    fn interrupted(&self) -> bool {
        STOPPING.load(Ordering::Relaxed)
    }
}
