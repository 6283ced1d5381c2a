//! The `halc` binary: a thin CLI edge over the libraries (`halc`, the core, and `halc_tools`).
//!
//! Parse the arguments, load the config, call the libraries, map the outcome to an exit code:
//! 0 success, 1 runtime failure or fault, 2 usage or config error (clap's usage errors exit 2 on
//! their own). Everything testable lives in the libraries; `src/cli/` only wires it.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::init_tracing();
    match cli::run() {
        Ok(code) => code,
        Err(err) => {
            // The context chain on one line, each cause once.
            eprintln!(
                "error: {}",
                halc::error_text::error_chain_text(err.as_ref())
            );
            cli::exit_code_for(&err)
        }
    }
}
