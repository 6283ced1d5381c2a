//! `halc sim`: the daemon's control cycle against the in-process simulated arm, lockstep, no
//! IPC, no sleeping ([`halc::sim::run_sim`]): the numbers of `halc launch --fast`, start-up
//! (move to the start or refuse) and stops included.
//!
//! Prints the [`RunSummary`]: a per-period table by default, or exactly one JSON object on
//! stdout with `--json`. A run that stops early (control fault, state beyond the safety limits,
//! not at the start with `safety.startup = "refuse"`) still prints its summary, names the fault
//! on stderr in one line and exits 1.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;
use halc::change::ChangeSchedule;
use halc::config::{Config, Overrides};
use halc::experiment::Experiment;
use halc::sim::{run_sim_with_changes, SimCycle};
use halc::summary::RunSummary;

use super::{ConfigArg, ControllerArg, EXIT_FAILURE};

/// Arguments of `halc sim`.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Controller to run, replacing the config's controller.kind
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Simulated duration [s], replacing the config's run.duration_s
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Print one JSON summary object on stdout instead of the per-period table
    #[arg(long)]
    pub json: bool,
    /// Apply the parameter changes of this schedule (TOML: `[[change]] at_s = 20.0`,
    /// `set = { "controller.k" = [3.5, 3.5] }`), each before the cycle at its trajectory time
    #[arg(long, value_name = "FILE")]
    pub changes: Option<std::path::PathBuf>,
}

impl SimArgs {
    /// The config values this command line replaces.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            controller: self.controller.map(Into::into),
            duration_s: self.duration,
        }
    }
}

/// Runs the simulation described by `config` (overrides already applied) and prints its summary.
///
/// Exit code 0 for a clean run, 1 when the run stopped early (the summary is still printed; the
/// fault is named on stderr).
pub fn run(config: &Config, args: &SimArgs) -> anyhow::Result<ExitCode> {
    let experiment = Experiment::new(config).context("cannot build the experiment")?;
    let schedule = match &args.changes {
        Some(path) => ChangeSchedule::load(path, experiment.dt_s())?,
        None => ChangeSchedule::default(),
    };
    let started = Instant::now();
    let outcome = run_sim_with_changes(&experiment, &schedule, &mut |_: &SimCycle<'_>| {})
        .context("cannot run the simulation")?;
    let wall = started.elapsed();
    let summary = &outcome.summary;

    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        serde_json::to_writer(&mut out, summary).context("cannot write the JSON summary")?;
        writeln!(out).context("cannot write the JSON summary")?;
    } else {
        write_table(&mut out, config, summary, wall).context("cannot write the summary table")?;
        for change in &outcome.changes {
            for e in &change.entries {
                writeln!(
                    out,
                    "change {} at t = {:.3} s: {} = {}{}",
                    change.id,
                    change.applied.t_s,
                    e.key,
                    e.new,
                    e.switch_at_s.map_or_else(String::new, |t| format!(
                        " (switch at {t:.3} s, q_d jump {:+.6} rad)",
                        e.jump_rad.unwrap_or(0.0)
                    ))
                )
                .context("cannot write the summary table")?;
            }
        }
    }
    out.flush().context("cannot write the summary")?;

    match &summary.fault {
        None => Ok(ExitCode::SUCCESS),
        Some(fault) => {
            eprintln!(
                "fault: {} at t = {:.3} s: {}",
                fault.kind, fault.t_s, fault.message
            );
            Ok(ExitCode::from(EXIT_FAILURE))
        }
    }
}

/// The readable per-period table: per joint one row per period window (errors in [mrad],
/// torques in [Nm]), then the parameter estimate, the fault line and the wall time.
fn write_table(
    out: &mut impl Write,
    config: &Config,
    s: &RunSummary,
    wall: Duration,
) -> std::io::Result<()> {
    writeln!(
        out,
        "halc sim: controller {}, learning filter {}, dt {} ms, {} s requested, {} cycles run",
        s.controller,
        config.controller.learning_filter,
        s.period_s * 1e3,
        s.duration_s,
        s.cycles
    )?;
    for joint in &s.joints {
        writeln!(out)?;
        writeln!(out, "{}", joint.name)?;
        writeln!(
            out,
            "  {:<17}  {:>13}  {:>12}  {:>12}  {:>12}  {:>13}",
            "period [s]",
            "max|e| [mrad]",
            "rms e [mrad]",
            "rms U_a [Nm]",
            "rms U_l [Nm]",
            "rms U_pd [Nm]"
        )?;
        for p in &joint.periods {
            writeln!(
                out,
                "  [{:>6.1}, {:>6.1})  {:>13.3}  {:>12.3}  {:>12.4}  {:>12.4}  {:>13.4}",
                p.start_s,
                p.end_s,
                p.max_abs_error * 1e3,
                p.rms_error * 1e3,
                p.rms_u_adaptive,
                p.rms_u_learning,
                p.rms_u_pd
            )?;
        }
    }
    writeln!(out)?;
    writeln!(out, "theta_hat   {}", vector(&s.theta_hat))?;
    writeln!(out, "theta_true  {}", vector(&s.theta_true))?;
    match &s.fault {
        None => writeln!(out, "fault       none")?,
        Some(f) => writeln!(
            out,
            "fault       {} at t = {:.3} s: {}",
            f.kind, f.t_s, f.message
        )?,
    }
    writeln!(out, "wall time   {:.3} s", wall.as_secs_f64())
}

/// `[a, b, ...]` with six significant-looking decimals, or `-` for an empty vector.
fn vector(v: &[f64]) -> String {
    if v.is_empty() {
        return "-".to_owned();
    }
    let items: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
    format!("[{}]", items.join(", "))
}
