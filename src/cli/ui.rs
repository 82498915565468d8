//! Progress bars and log lines (the library's `Progress`), and the
//! SIGINT/SIGTERM flag it hands to the library.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use indicatif::{
    BinaryBytes, HumanCount, ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle,
};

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
/// otherwise (cluster logs, read the next morning: each line carries the
/// wall-clock time and the time since the start), nothing with --quiet.
/// Results go to standard output whatever the mode.
pub struct Ui {
    mode: Mode,
    start: Instant,
    bar: Mutex<Option<Bar>>,
}

/// The bar on screen and what it shows.
struct Bar {
    bar: ProgressBar,
    what: BarKind,
}

#[derive(Clone, Copy, PartialEq)]
enum BarKind {
    /// A stage of unknown length.
    Spinner,
    /// A stage of known size, in items of `unit` ("bytes": shown as sizes).
    Measured { unit: &'static str },
    /// The levels of a decompose: position in thousandths of a level.
    Levels {
        first: u32,
        last: u32,
        /// Position at which the current level started, and per frame.
        level_at: u64,
        per_frame: u64,
    },
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Quiet,
    Lines,
    Bars,
}

/// Per level, the bar's length (levels take different numbers of frames).
const LEVEL_TICKS: u64 = 1000;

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
        if self.mode == Mode::Quiet {
            return;
        }
        let secs = self.start.elapsed().as_secs_f64();
        let now = humantime::format_rfc3339_seconds(std::time::SystemTime::now());
        let text = format!("[{now} {secs:>8.2}s] {msg}");
        match self.bar.lock().expect("progress lock").as_ref() {
            // Above the bar, which stays where it is.
            Some(b) => b.bar.println(text),
            None => {
                // A closed stderr loses the line, not the work.
                use std::io::Write;
                let _ = writeln!(std::io::stderr(), "{text}");
            }
        }
    }

    /// Leaves the bar on screen as it ended.
    pub(super) fn finish(&self) {
        if let Some(b) = self.bar.lock().expect("progress lock").take() {
            finish(b);
        }
    }

    /// Replaces the bar on screen by `bar`, ticking every `tick`; the old
    /// one stays on screen above it, as it ended.
    fn show(&self, bar: ProgressBar, what: BarKind, tick: Duration) {
        let mut slot = self.bar.lock().expect("progress lock");
        if let Some(old) = slot.take() {
            finish(old);
        }
        // Made hidden and drawn only once the old one is finished, so that
        // the two do not share a line.
        bar.set_draw_target(ProgressDrawTarget::stderr());
        bar.enable_steady_tick(tick);
        *slot = Some(Bar { bar, what });
    }
}

/// Draws `b` as it ended and leaves it on its line.
fn finish(b: Bar) {
    match b.what {
        BarKind::Spinner => {
            b.bar.set_style(
                ProgressStyle::with_template("  {msg} done in {elapsed}").expect("valid template"),
            );
            b.bar.finish();
        }
        BarKind::Measured { unit } => {
            if let Some(len) = b.bar.length() {
                b.bar.set_position(len);
            }
            let done = match unit {
                "bytes" => "  {prefix} done: {binary_total_bytes} in {elapsed}{mean}".to_string(),
                unit => format!("  {{prefix}} done: {{human_len}} {unit} in {{elapsed}}{{mean}}"),
            };
            b.bar.set_style(with_rates(
                ProgressStyle::with_template(&done).expect("valid template"),
                unit,
            ));
            b.bar.finish();
        }
        BarKind::Levels { .. } => b.bar.finish(),
    }
    // A finished bar leaves the cursor at its end: what comes next (a bar,
    // a log line, an error) starts on the line below.
    use std::io::Write;
    let _ = writeln!(std::io::stderr());
}

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template)
        .expect("valid template")
        .progress_chars("=> ")
}

/// `style` with `{rate}`, the current items of `unit` per second, and
/// `{mean}`, the stage's mean rate so far (`, 1,234/s`; nothing within its
/// first tenth of a second), in whole items or as sizes for bytes.
fn with_rates(style: ProgressStyle, unit: &'static str) -> ProgressStyle {
    let show = move |per_sec: f64| match unit {
        "bytes" => BinaryBytes(per_sec as u64).to_string(),
        _ => HumanCount(per_sec as u64).to_string(),
    };
    style
        .with_key(
            "rate",
            move |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = write!(w, "{}/s", show(s.per_sec()));
            },
        )
        .with_key(
            "mean",
            move |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let secs = s.elapsed().as_secs_f64();
                if secs >= 0.1 {
                    let _ = write!(w, ", {}/s", show(s.pos() as f64 / secs));
                }
            },
        )
}

impl Progress for Ui {
    fn stage(&self, name: &str) {
        match self.mode {
            Mode::Quiet => {}
            Mode::Lines => self.line(name),
            Mode::Bars => {
                let b = ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
                b.set_style(
                    ProgressStyle::with_template("{spinner} {msg} ({elapsed})")
                        .expect("valid template"),
                );
                b.set_message(name.to_string());
                self.show(b, BarKind::Spinner, Duration::from_millis(120));
            }
        }
    }

    fn measured(&self, name: &str, total: u64, unit: &'static str) {
        match self.mode {
            Mode::Quiet => {}
            Mode::Lines => self.line(&format!("{name}: {total} {unit}")),
            Mode::Bars => {
                let b = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
                // The bar takes what the terminal's width leaves, so the
                // line does not wrap.
                let counts = match unit {
                    "bytes" => "{binary_bytes}/{binary_total_bytes}".to_string(),
                    unit => format!("{{human_pos}}/{{human_len}} {unit}"),
                };
                b.set_style(with_rates(
                    style(&format!(
                        "{{prefix}} [{{wide_bar}}] {counts}, {{rate}}, {{elapsed}} elapsed, ETA {{eta}}"
                    )),
                    unit,
                ));
                b.set_prefix(name.to_string());
                self.show(b, BarKind::Measured { unit }, Duration::from_millis(250));
            }
        }
    }

    fn advance(&self, n: u64) {
        if let Some(b) = self.bar.lock().expect("progress lock").as_ref() {
            b.bar.inc(n);
        }
    }

    fn level_start(&self, level: u32, last: u32, frames: usize) {
        if self.mode != Mode::Bars {
            return;
        }
        let per_frame = LEVEL_TICKS / frames.max(1) as u64;
        let mut slot = self.bar.lock().expect("progress lock");
        // One bar for the levels of one decompose, with an ETA over them all.
        if let Some(Bar {
            bar,
            what: BarKind::Levels { first, last: l, .. },
        }) = slot.as_ref()
            && *l == last
        {
            let (bar, first) = (bar.clone(), *first);
            let level_at = (level - first) as u64 * LEVEL_TICKS;
            bar.set_position(level_at);
            bar.set_prefix(format!("level {level}/{last}"));
            let secs = bar.elapsed().as_secs_f64();
            let done = level - first;
            if done > 0 && secs > 0.0 {
                bar.set_message(format!("{:.2} levels/s", done as f64 / secs));
            }
            *slot = Some(Bar {
                bar,
                what: BarKind::Levels {
                    first,
                    last,
                    level_at,
                    per_frame,
                },
            });
            return;
        }
        drop(slot);
        let b = ProgressBar::with_draw_target(
            Some((last - level + 1) as u64 * LEVEL_TICKS),
            ProgressDrawTarget::hidden(),
        );
        b.set_style(style(
            "{prefix:>13} [{wide_bar}] {percent:>3}% {msg} {elapsed} elapsed, ETA {eta}",
        ));
        b.set_prefix(format!("level {level}/{last}"));
        self.show(
            b,
            BarKind::Levels {
                first: level,
                last,
                level_at: 0,
                per_frame,
            },
            Duration::from_millis(250),
        );
    }

    fn frame_done(&self) {
        if let Some(b) = self.bar.lock().expect("progress lock").as_ref() {
            match b.what {
                BarKind::Levels {
                    level_at,
                    per_frame,
                    ..
                } => b
                    .bar
                    .set_position((b.bar.position() + per_frame).min(level_at + LEVEL_TICKS - 1)),
                _ => b.bar.inc(1),
            }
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
