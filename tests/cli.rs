//! The `halc` command line through the real binary: usage errors, config discovery, exit codes.

use crate::support;

use std::path::Path;
use std::process::{Command, Output};

const REPO: &str = env!("CARGO_MANIFEST_DIR");

fn halc_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(support::halc_path())
        .args(args)
        .current_dir(dir)
        .env_remove("RUST_LOG")
        .output()
        .expect("run halc")
}

fn halc(args: &[&str]) -> Output {
    halc_in(Path::new(REPO), args)
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn assert_usage_error(args: &[&str]) {
    let out = halc(args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains("Usage:"), "{args:?} prints the usage: {err}");
}

#[test]
fn no_subcommand_is_a_usage_error() {
    assert_usage_error(&[]);
}

#[test]
fn an_unknown_subcommand_is_a_usage_error() {
    assert_usage_error(&["fly"]);
}

#[test]
fn an_unknown_flag_is_a_usage_error() {
    assert_usage_error(&["sim", "--turbo"]);
}

#[test]
fn an_unknown_controller_is_a_usage_error_listing_the_controllers() {
    let out = halc(&["sim", "--controller", "pid"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    for kind in ["pd", "adaptive", "learning", "hybrid"] {
        assert!(err.contains(kind), "lists {kind}: {err}");
    }
}

#[test]
fn a_duration_that_is_not_a_number_is_a_usage_error() {
    assert_usage_error(&["sim", "--duration", "long"]);
}

#[test]
fn a_missing_option_value_is_a_usage_error() {
    assert_usage_error(&["check-config", "--config"]);
}

#[test]
fn help_documents_the_default_config_and_the_exit_codes() {
    for args in [
        &["--help"][..],
        &["sim", "--help"],
        &["check-config", "--help"],
    ] {
        let out = halc(args);
        assert_eq!(out.status.code(), Some(0), "{args:?}");
        let help = stdout(&out);
        assert!(help.contains("config/paper.toml"), "{args:?}: {help}");
        assert!(help.contains("built-in paper default"), "{args:?}: {help}");
        assert!(help.contains("2 usage or config error"), "{args:?}: {help}");
    }
}

#[test]
fn check_config_accepts_config_paper_toml() {
    let out = halc(&["check-config", "--config", "config/paper.toml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.starts_with("# halc resolved config, from config/paper.toml\n"),
        "{text}"
    );
    assert!(text.contains("kind = \"hybrid\""), "{text}");
    assert!(
        text.contains("learning_filter = \"zero-phase-3\""),
        "{text}"
    );
}

#[test]
fn check_config_accepts_config_paper_unfiltered_toml() {
    let out = halc(&["check-config", "--config", "config/paper-unfiltered.toml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stdout(&out).contains("learning_filter = \"none\""));
}

#[test]
fn check_config_output_is_a_config_that_resolves_to_the_same_output() {
    let first = halc(&["check-config", "--config", "config/paper-unfiltered.toml"]);
    assert_eq!(first.status.code(), Some(0));
    let dir = tempfile::tempdir().unwrap();
    let resolved = dir.path().join("resolved.toml");
    std::fs::write(&resolved, &first.stdout).unwrap();
    let second = halc(&["check-config", "--config", resolved.to_str().unwrap()]);
    assert_eq!(second.status.code(), Some(0), "{}", stderr(&second));
    let body = |out: &Output| stdout(out).lines().skip(1).collect::<Vec<_>>().join("\n");
    assert_eq!(body(&second), body(&first));
}

#[test]
fn without_config_the_repository_paper_toml_is_used() {
    let out = halc(&["check-config"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stdout(&out).starts_with("# halc resolved config, from config/paper.toml\n"));
}

#[test]
fn without_config_outside_the_repository_the_built_in_default_is_used_and_equals_paper_toml() {
    let dir = tempfile::tempdir().unwrap();
    let built_in = halc_in(dir.path(), &["check-config"]);
    assert_eq!(built_in.status.code(), Some(0), "{}", stderr(&built_in));
    assert!(
        stdout(&built_in).starts_with("# halc resolved config, from <built-in paper default>\n")
    );
    let file = halc(&["check-config", "--config", "config/paper.toml"]);
    let body = |out: &Output| stdout(out).lines().skip(1).collect::<Vec<_>>().join("\n");
    assert_eq!(body(&built_in), body(&file));
}

#[test]
fn a_bad_config_for_sim_exits_2_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[controller]\nbeta = 1.5\n").unwrap();
    let out = halc(&["sim", "--config", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert_eq!(
        err.trim_end(),
        format!(
            "error: {}: controller.beta: must be in (0, 1), got 1.5",
            path.display()
        )
    );
}

#[test]
fn a_bad_duration_override_exits_2_naming_the_command_line() {
    let out = halc(&["sim", "--duration", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(
        stderr(&out).trim_end(),
        "error: command line: run.duration_s: must be > 0, got 0"
    );
}

#[test]
fn a_controller_override_is_validated_against_the_files_gains() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pd-only.toml");
    std::fs::write(&path, "[controller]\nkind = \"pd\"\nk_l = [2.9, 6.0]\n").unwrap();
    let ok = halc(&["check-config", "--config", path.to_str().unwrap()]);
    assert_eq!(ok.status.code(), Some(0), "{}", stderr(&ok));
    let out = halc(&[
        "sim",
        "--config",
        path.to_str().unwrap(),
        "--controller",
        "hybrid",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.starts_with("error: command line: controller.k_l[1]: "),
        "{err}"
    );
}

#[test]
fn wrong_arguments_to_run_launch_and_replay_are_usage_errors() {
    for args in [
        &["run", "--turbo"][..],
        &["run", "--duration", "long"],
        &["run", "--controller", "pid"],
        &["run", "--config"],
        &["run", "extra-positional"],
        &["launch", "--fast=yes"],
        &["launch", "--drive-timeout", "soon"],
        &["launch", "--out-dir"],
        &["replay"],
        &["replay", "a.mcap", "b.mcap"],
        &["replay", "a.mcap", "--what"],
    ] {
        assert_usage_error(args);
    }
}

#[test]
fn a_bad_config_or_bad_value_for_run_and_launch_exits_2_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[plant]\nwatchdog_ms = 0\n").unwrap();
    for sub in ["run", "launch"] {
        let out = halc(&[sub, "--config", path.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{sub}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("plant.watchdog_ms"),
            "{sub}: {}",
            stderr(&out)
        );
        let out = halc(&[sub, "--duration=-1"]);
        assert_eq!(out.status.code(), Some(2), "{sub}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("run.duration_s"),
            "{sub}: {}",
            stderr(&out)
        );
    }
}

#[test]
fn huge_durations_and_waits_on_the_command_line_are_usage_or_config_errors_not_hangs_or_panics() {
    // Waits and counts of the command line: clap usage errors naming the range (exit 2).
    for args in [
        &["launch", "--drive-timeout", "1e20"][..],
        &["run", "--drive-timeout", "0"],
        &["conformance", "--timeout", "1e300"],
        &["conformance", "--timeout", "inf"],
        &["conformance", "--cycles", "4294967295"],
    ] {
        assert_usage_error(args);
        let err = stderr(&halc(args));
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    let err = stderr(&halc(&["launch", "--drive-timeout", "1e20"]));
    assert!(err.contains("must be in (0, 3600] s, got 1e20"), "{err}");
    // Durations replace run.duration_s and are validated with it (exit 2, the key named),
    // before anything runs: `compare --duration 1e12` used to run for ever.
    for sub in ["compare", "sim", "launch", "run"] {
        let mut cmd = Command::new(support::halc_path());
        cmd.args([sub, "--duration", "1e12"])
            .current_dir(REPO)
            .env_remove("RUST_LOG");
        let out = support::output_within(cmd, std::time::Duration::from_secs(60));
        assert_eq!(out.status.code(), Some(2), "{sub}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(
                "command line: run.duration_s: must be <= 604800 (one week), got 1000000000000"
            ),
            "{sub}: {}",
            stderr(&out)
        );
    }
    let out = Command::new(support::plant_sim_path())
        .args(["--duration", "1e300"])
        .env_remove("RUST_LOG")
        .output()
        .expect("run plant-sim");
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("must be in (0, 604800] s"),
        "{}",
        stderr(&out)
    );
}
