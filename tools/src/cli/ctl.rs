//! `halc ctl --robot NAME set KEY=VALUE ... | status`: talks to a running controller over its
//! `halc/<robot>/ctl` request-response service.
//!
//! `set` sends one change (every assignment is applied, or the change is refused whole) and
//! prints the reply: `applied change N at cycle K ...` (exit 0), or the refusal naming the key
//! and the reason (exit 2). `status` prints the loop's state. No controller, no reply, or a
//! change the loop did not apply in time: exit 1.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use halc::contract::{ctl_call, CtlCommand, CtlOutcome, CtlRequest, CtlSource, CTL_TEXT_CAPACITY};

use super::{ConfigArg, EXIT_FAILURE, EXIT_USAGE};

/// Arguments of `halc ctl`.
#[derive(Debug, Clone, Args)]
pub struct CtlArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Robot whose controller to talk to [default: the config's robot.name]
    #[arg(long, value_name = "NAME")]
    pub robot: Option<String>,
    /// How long to wait for the reply [s]
    #[arg(long, value_name = "S", default_value_t = 5.0, value_parser = super::launch::wait_seconds)]
    pub timeout: f64,
    #[command(subcommand)]
    pub command: CtlCommandArg,
}

/// What to ask.
#[derive(Debug, Clone, Subcommand)]
pub enum CtlCommandArg {
    /// Change parameters of the running loop: KEY=VALUE with config keys and TOML values, e.g.
    /// controller.k=[3.5,3.5] or 'trajectory.joint[1].segment=[{start_s = 0.0, period_s = 4.0,
    /// shape = "paper-q3"}]'
    Set {
        /// Trajectory switches take effect at this trajectory time [s] instead of each joint's
        /// next period boundary
        #[arg(long, value_name = "S")]
        at: Option<f64>,
        /// The assignments (one change: all are applied or none)
        #[arg(value_name = "KEY=VALUE", required = true)]
        assignments: Vec<String>,
    },
    /// Print the loop's cycle, timing so far, parameters in use and faults
    Status,
}

/// Runs `halc ctl`.
pub fn run(args: &CtlArgs) -> anyhow::Result<ExitCode> {
    let robot = match &args.robot {
        Some(robot) => robot.clone(),
        None => args.config.load()?.config.robot.name.clone(),
    };
    let request = match &args.command {
        CtlCommandArg::Set { at, assignments } => {
            let text = assignments.join("\n");
            match CtlRequest::new(CtlCommand::Set, CtlSource::Ctl, *at, &text) {
                Some(request) => request,
                None => {
                    eprintln!(
                        "error: the assignments are {} bytes, more than the {CTL_TEXT_CAPACITY} a \
                         request carries",
                        text.len()
                    );
                    return Ok(ExitCode::from(EXIT_USAGE));
                }
            }
        }
        CtlCommandArg::Status => CtlRequest::new(CtlCommand::Status, CtlSource::Ctl, None, "")
            .expect("an empty text fits"),
    };
    let timeout = Duration::try_from_secs_f64(args.timeout).unwrap_or(Duration::MAX);
    let response = ctl_call(&robot, &request, timeout)?;
    let (outcome, text) = response
        .decode()
        .context("the controller's reply is malformed")?;
    match outcome {
        Some(CtlOutcome::Ok) => {
            println!("{}", text.trim_end());
            Ok(ExitCode::SUCCESS)
        }
        Some(CtlOutcome::Refused) => {
            eprintln!("refused: {text}");
            Ok(ExitCode::from(EXIT_USAGE))
        }
        Some(CtlOutcome::Malformed) => {
            eprintln!("error: {text}");
            Ok(ExitCode::from(EXIT_USAGE))
        }
        Some(CtlOutcome::NotApplied) | None => {
            eprintln!("error: not applied: {text}");
            Ok(ExitCode::from(EXIT_FAILURE))
        }
    }
}
