//! The binary: parse, run, map errors to exit codes (1 failure, 2 usage,
//! 128 + the signal for a run interrupted by SIGINT/SIGTERM). The library
//! does the work.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        // As ripgrep does: a reader that stops reading (`| head`) ends the
        // output, and the command with success.
        Err(e) if e.downcast_ref::<cli::OutputClosed>().is_some() => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(i) = e.downcast_ref::<cli::Interrupted>() {
                use std::io::Write;
                let _ = writeln!(std::io::stderr(), "meshbands: {i}");
                return ExitCode::from(i.exit_code());
            }
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "meshbands: error: {e:#}");
            if e.downcast_ref::<cli::UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
