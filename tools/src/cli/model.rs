//! `halc model inspect` and `halc model eval`: what halc makes of a URDF, to check it against
//! another library (docs/arms.md).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use halc_tools::model::{
    evaluate, inspect, load, parse_hold, parse_vector3, read_states, Evaluation, ModelError,
    ModelSpec,
};

use super::EXIT_USAGE;

const MODEL_AFTER_HELP: &str = "\
Exit codes: 0 success, 1 the output cannot be written, 2 usage error, or a URDF, joint list or \
states file that cannot be used.";

/// Arguments of `halc model`.
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Debug, Clone, Subcommand)]
enum ModelCommand {
    /// The chain read from a URDF: joints, lumped links, standard and base parameters.
    #[command(after_help = MODEL_AFTER_HELP)]
    Inspect(InspectArgs),
    /// The dynamics at given states: tau, M, g, C, the regressor Y and the Slotine-Li Y_ref.
    #[command(after_help = MODEL_AFTER_HELP)]
    Eval(EvalArgs),
}

/// The model options both subcommands take.
#[derive(Debug, Clone, Args)]
struct SpecArgs {
    /// The URDF file
    #[arg(long, value_name = "FILE")]
    urdf: PathBuf,
    /// The controlled joints, comma-separated (kept in the URDF's depth-first order); the other
    /// movable joints are held (fixed) [default: every movable joint]
    #[arg(long, value_name = "A,B,...", value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Positions of held joints [rad or m], comma-separated or repeated; unlisted ones are held
    /// at 0
    #[arg(long, value_name = "JOINT=POSITION", value_delimiter = ',', value_parser = parse_hold)]
    hold: Vec<(String, f64)>,
    /// Gravity in the root link's frame [m/s^2]
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vector3, allow_hyphen_values = true,
          default_value = "0,0,-9.81")]
    gravity: [f64; 3],
    /// Print one JSON object on stdout
    #[arg(long)]
    json: bool,
}

impl SpecArgs {
    fn spec(&self) -> ModelSpec {
        ModelSpec {
            urdf: self.urdf.clone(),
            joints: self.joints.clone(),
            held: self.hold.clone(),
            gravity: self.gravity,
        }
    }
}

#[derive(Debug, Clone, Args)]
struct InspectArgs {
    #[command(flatten)]
    spec: SpecArgs,
}

#[derive(Debug, Clone, Args)]
struct EvalArgs {
    #[command(flatten)]
    spec: SpecArgs,
    /// The states: {"states": [{"q": [...], "qd": [...], "qdd": [...], "v": [...], "a": [...]}]}
    /// (v and a optional: with both, Y_ref = Y(q, qd, v, a) is added)
    #[arg(long, value_name = "STATES.json")]
    states: PathBuf,
}

/// Runs `halc model ...`: exit 0, 2 for a URDF, joint list or states file that cannot be used
/// (one `error:` line), 1 when stdout cannot be written.
pub fn run(args: &ModelArgs) -> anyhow::Result<ExitCode> {
    let result = match &args.command {
        ModelCommand::Inspect(a) => inspect(&a.spec.spec()).map(|i| {
            if a.spec.json {
                serde_json::to_string_pretty(&i).context("cannot serialise the inspection")
            } else {
                Ok(i.to_string())
            }
        }),
        ModelCommand::Eval(a) => eval(a).map(|e| {
            if a.spec.json {
                serde_json::to_string(&e).context("cannot serialise the evaluation")
            } else {
                Ok(human(&e))
            }
        }),
    };
    match result {
        Ok(text) => {
            let text = text?;
            use std::io::Write as _;
            let mut out = std::io::stdout().lock();
            writeln!(out, "{}", text.trim_end()).context("cannot write to stdout")?;
            Ok(ExitCode::SUCCESS)
        }
        Err(err) => {
            eprintln!("error: {err}");
            Ok(ExitCode::from(EXIT_USAGE))
        }
    }
}

fn eval(args: &EvalArgs) -> Result<Evaluation, ModelError> {
    let arm = load(&args.spec.spec())?;
    let states = read_states(&args.states)?;
    evaluate(&arm.chain, &states, &args.states.display().to_string())
}

fn vector(v: &[f64]) -> String {
    let entries: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
    format!("[{}]", entries.join(", "))
}

/// tau, g and M per state (the regressors only in JSON).
fn human(e: &Evaluation) -> String {
    let mut s = format!(
        "joints: {}\n(tau and g [N m or N], M; --json adds C, Y and Y_ref)\n",
        e.joints.join(", ")
    );
    for (k, st) in e.states.iter().enumerate() {
        s += &format!(
            "\nstate {k}\n  tau = {}\n  g   = {}\n",
            vector(&st.tau),
            vector(&st.g)
        );
        for (i, row) in st.M.iter().enumerate() {
            let label = if i == 0 { "  M   = " } else { "        " };
            s += &format!("{label}{}\n", vector(row));
        }
    }
    s
}
