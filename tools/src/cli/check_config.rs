//! `halc check-config`: validate a config and print it resolved.

use std::io::Write as _;
use std::process::ExitCode;

use super::LoadedConfig;

/// Prints the resolved config (every key explicit) as TOML on stdout; the output is itself a
/// valid config that loads to the same values.
pub fn run(loaded: &LoadedConfig) -> anyhow::Result<ExitCode> {
    let origin = loaded.origin();
    let text = loaded.config.to_toml_string()?;
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "# halc resolved config, from {origin}")?;
    stdout.write_all(text.as_bytes())?;
    stdout.flush()?;
    tracing::info!(origin = %origin, "config is valid");
    Ok(ExitCode::SUCCESS)
}
