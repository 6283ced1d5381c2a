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

/// `halc launch --fast` of a short run of a unique robot, logs to `out` as `stem`, run in `dir`.
fn short_launch(dir: &Path, out: &Path, stem: &str) -> Output {
    let robot = support::unique_robot("name");
    let cfg = support::write_config(dir, &format!("cfg-{robot}"), &robot, |c| {
        c.run.duration_s = 0.2;
    });
    let cfg = cfg.to_str().unwrap().to_owned();
    let out = out.to_str().unwrap().to_owned();
    let args = [
        "launch",
        "--fast",
        "--config",
        &cfg,
        "--out-dir",
        &out,
        "--log-name",
        stem,
    ];
    support::output_within(
        {
            let mut cmd = Command::new(support::halc_path());
            cmd.args(args).current_dir(dir).env("RUST_LOG", "warn");
            cmd
        },
        std::time::Duration::from_secs(120),
    )
}

/// The names of the entries of `dir`, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn a_log_name_that_is_empty_hidden_or_a_path_is_a_usage_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    for bad in ["", "../escaped", "sub/x", ".hidden", "..", "a\tb", "a\nb"] {
        let run = short_launch(dir.path(), &out, bad);
        let err = stderr(&run);
        assert_eq!(run.status.code(), Some(2), "{bad:?}: {err}");
        assert!(err.contains("invalid log name"), "{bad:?}: {err}");
        assert!(err.contains("Usage:"), "{bad:?} prints the usage: {err}");
        // Same check in plant-sim and `halc run`.
        for exe in [support::plant_sim_path(), support::halc_path()] {
            let mut cmd = Command::new(&exe);
            if exe == support::halc_path() {
                cmd.arg("run");
            }
            let run = cmd
                .args(["--no-record", "--log-name", bad])
                .current_dir(dir.path())
                .output()
                .unwrap();
            let err = stderr(&run);
            assert_eq!(run.status.code(), Some(2), "{exe:?} {bad:?}: {err}");
            assert!(err.contains("invalid log name"), "{exe:?} {bad:?}: {err}");
        }
    }
    assert_eq!(entries(&out), Vec::<String>::new(), "nothing in --out-dir");
    let outside: Vec<_> = entries(dir.path())
        .into_iter()
        .filter(|n| !n.starts_with("cfg-") && n != "out")
        .collect();
    assert_eq!(outside, Vec::<String>::new(), "nothing next to --out-dir");
}

#[test]
fn a_reused_log_name_is_refused_naming_the_file_and_the_first_runs_files_stay() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let first = short_launch(dir.path(), &out, "exp1");
    assert_eq!(first.status.code(), Some(0), "{}", stderr(&first));
    let files = entries(&out);
    assert_eq!(
        files,
        ["exp1-controller.mcap", "exp1-plant.mcap", "exp1.toml"],
        "the first run's files"
    );
    let before: Vec<Vec<u8>> = files
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();

    let again = short_launch(dir.path(), &out, "exp1");
    let err = stderr(&again);
    assert_eq!(again.status.code(), Some(2), "{err}");
    assert!(err.contains("already exists"), "{err}");
    assert!(
        err.contains(&out.join("exp1.toml").display().to_string()),
        "names the file: {err}"
    );
    // `halc run` and plant-sim refuse an existing log of theirs before they start.
    let cfg = support::write_config(dir.path(), "cfg-run", "t-run-reuse", |_| {});
    for (exe, sub, file) in [
        (support::halc_path(), Some("run"), "exp1-controller.mcap"),
        (support::plant_sim_path(), None, "exp1-plant.mcap"),
    ] {
        let mut cmd = Command::new(&exe);
        cmd.args(sub)
            .arg("--config")
            .arg(&cfg)
            .arg("--out-dir")
            .arg(&out)
            .args(["--log-name", "exp1"])
            .current_dir(dir.path());
        let run = support::output_within(cmd, std::time::Duration::from_secs(30));
        let err = stderr(&run);
        assert_eq!(run.status.code(), Some(2), "{exe:?}: {err}");
        assert!(
            err.contains(&out.join(file).display().to_string()) && err.contains("already exists"),
            "{exe:?} names the file: {err}"
        );
    }
    // `halc replay --out` onto an existing file.
    let log = out.join("exp1-controller.mcap");
    let target = out.join("exp1-plant.mcap");
    let replay = halc_in(
        dir.path(),
        &[
            "replay",
            log.to_str().unwrap(),
            "--out",
            target.to_str().unwrap(),
        ],
    );
    let err = stderr(&replay);
    assert_ne!(replay.status.code(), Some(0), "{err}");
    assert!(
        err.contains(&target.display().to_string()) && err.contains("already exists"),
        "replay names the file: {err}"
    );

    assert_eq!(entries(&out), files, "no file added");
    for (file, bytes) in files.iter().zip(&before) {
        assert_eq!(
            &std::fs::read(out.join(file)).unwrap(),
            bytes,
            "{file} unchanged"
        );
    }
}

#[test]
fn an_os_error_is_said_once_in_the_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "").unwrap();
    let out = file.join("runs");
    let run = short_launch(dir.path(), &out, "x");
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&out.display().to_string()),
        "names the directory: {err}"
    );
    assert_eq!(err.matches("(os error").count(), 1, "the cause once: {err}");
    let cfg = support::write_config(dir.path(), "cfg-plant", "t-os-error-once", |_| {});
    let mut cmd = Command::new(support::plant_sim_path());
    cmd.arg("--config")
        .arg(&cfg)
        .arg("--out-dir")
        .arg(&out)
        .args(["--log-name", "x", "--duration", "0.01"])
        .current_dir(dir.path());
    let run = support::output_within(cmd, std::time::Duration::from_secs(60));
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    assert_eq!(err.matches("(os error").count(), 1, "the cause once: {err}");
}
