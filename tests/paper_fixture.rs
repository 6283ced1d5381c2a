//! The paper's experiment, pinned to the last bit: `halc sim --json` and `halc launch --fast
//! --json` of `config/paper.toml` for the four controllers must reproduce the per-period
//! figures, cycle counts, fault and final estimate recorded in `tests/fixtures/paper/` before
//! the structure was made generic over the arm (issue 12). serde_json reads and writes `f64`
//! with round-trip precision, so JSON equality is bit equality.

use std::path::Path;
use std::time::Duration;

use crate::support;

const CONTROLLERS: [&str; 4] = ["pd", "adaptive", "learning", "hybrid"];

/// The summary keys both commands print and the fixture pins. `theta_true` is the sim's view of
/// the plant's parameters; the controller does not know them, so only `sim` is held to it.
const SHARED_KEYS: [&str; 7] = [
    "controller",
    "period_s",
    "duration_s",
    "cycles",
    "fault",
    "joints",
    "theta_hat",
];

fn fixture(controller: &str) -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/paper")
        .join(format!("{controller}.json"));
    serde_json::from_str(&std::fs::read_to_string(&path).expect("fixture is readable"))
        .expect("fixture is JSON")
}

fn paper_config() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/paper.toml")
        .display()
        .to_string()
}

fn assert_keys_equal(what: &str, got: &serde_json::Value, want: &serde_json::Value, keys: &[&str]) {
    for key in keys {
        assert_eq!(
            got.get(key),
            want.get(key),
            "{what}: `{key}` differs from tests/fixtures/paper"
        );
    }
}

#[test]
fn halc_sim_reproduces_the_pinned_paper_figures_for_the_four_controllers() {
    for controller in CONTROLLERS {
        let mut cmd = support::halc();
        cmd.args(["sim", "--config", &paper_config(), "--json"])
            .args(["--controller", controller]);
        let out = support::output_within(cmd, Duration::from_secs(120));
        support::assert_exit(&out, 0);
        let got = support::json_stdout(&out);
        let want = fixture(controller);
        assert_keys_equal(&format!("sim {controller}"), &got, &want, &SHARED_KEYS);
        assert_keys_equal(&format!("sim {controller}"), &got, &want, &["theta_true"]);
    }
}

#[test]
fn halc_launch_fast_reproduces_the_pinned_paper_figures_for_the_four_controllers() {
    for controller in CONTROLLERS {
        // The paper config under a robot name of its own, so parallel tests share no services.
        let dir = tempfile::tempdir().unwrap();
        let robot = support::unique_robot(&format!("fixture-{controller}"));
        let config = support::write_config(dir.path(), "paper", &robot, |_| {});
        let mut cmd = support::halc();
        cmd.args(["launch", "--config"]).arg(&config).args([
            "--fast",
            "--no-record",
            "--json",
            "--controller",
            controller,
        ]);
        let out = support::output_within(cmd, Duration::from_secs(300));
        support::assert_exit(&out, 0);
        let got = support::json_stdout(&out);
        assert_keys_equal(
            &format!("launch --fast {controller}"),
            &got,
            &fixture(controller),
            &SHARED_KEYS,
        );
    }
}
