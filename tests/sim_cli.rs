//! `halc sim` through the real binary: the JSON summary's shape, that it is exactly the library's
//! summary, the overrides, the fault exit of the unfiltered paper law, the table, and a bad duration.
//!
//! The unfiltered run is a full 120 s simulation (its fault comes ~30 s in); in a debug build this
//! file takes about 10 s.

use crate::support;

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output};

use halc::config::{Config, Overrides};
use halc::control::ControllerKind;
use halc::experiment::Experiment;
use halc::sim::{run_sim, SimCycle};
use halc::summary::RunSummary;
use serde_json::Value;

const REPO: &str = env!("CARGO_MANIFEST_DIR");

fn halc(args: &[&str]) -> Output {
    Command::new(support::halc_path())
        .args(args)
        .current_dir(REPO)
        .env_remove("RUST_LOG")
        .output()
        .expect("run halc")
}

fn stdout(out: &Output) -> String {
    String::from_utf8(out.stdout.clone()).expect("stdout is UTF-8")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Stdout holds exactly one JSON object (one line) and nothing else.
fn single_json_object(out: &Output) -> Value {
    let text = stdout(out);
    assert_eq!(text.lines().count(), 1, "one line on stdout: {text}");
    let value: Value = serde_json::from_str(&text).expect("stdout is one JSON value");
    assert!(value.is_object(), "{text}");
    value
}

fn keys(v: &Value) -> BTreeSet<&str> {
    v.as_object()
        .expect("a JSON object")
        .keys()
        .map(String::as_str)
        .collect()
}

fn set<'a>(names: &[&'a str]) -> BTreeSet<&'a str> {
    names.iter().copied().collect()
}

/// The library's summary of `config/paper.toml` with `overrides`.
fn library_summary(overrides: &Overrides) -> RunSummary {
    let config = Config::load(&Path::new(REPO).join("config/paper.toml"))
        .unwrap()
        .with_overrides(overrides)
        .unwrap();
    let experiment = Experiment::new(&config).unwrap();
    run_sim(&experiment, &mut |_: &SimCycle<'_>| {})
        .unwrap()
        .summary
}

/// The summary as `halc sim --json` prints it: one line.
fn exact_json(summary: &RunSummary) -> String {
    serde_json::to_string(summary).unwrap() + "\n"
}

fn assert_no_nan_or_null_number(v: &Value, path: &str) {
    match v {
        Value::Number(n) => assert!(n.as_f64().is_some_and(f64::is_finite), "{path}: {n}"),
        Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                assert_no_nan_or_null_number(item, &format!("{path}[{i}]"));
            }
        }
        Value::Object(map) => {
            for (k, item) in map {
                assert!(!item.is_null() || k == "fault", "{path}.{k} is null");
                assert_no_nan_or_null_number(item, &format!("{path}.{k}"));
            }
        }
        Value::String(_) | Value::Bool(_) | Value::Null => {}
    }
}

#[test]
fn sim_json_is_one_run_summary_object_equal_to_the_librarys_summary() {
    let out = halc(&["sim", "--json", "--duration", "12"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let value = single_json_object(&out);
    assert_eq!(
        keys(&value),
        set(&[
            "controller",
            "period_s",
            "duration_s",
            "cycles",
            "fault",
            "joints",
            "theta_hat",
            "theta_true"
        ])
    );
    assert_eq!(value["controller"], "hybrid");
    assert!(value["fault"].is_null());
    let joints = value["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 2);
    for joint in joints {
        assert_eq!(keys(joint), set(&["name", "periods"]));
        for period in joint["periods"].as_array().unwrap() {
            assert_eq!(
                keys(period),
                set(&[
                    "start_s",
                    "end_s",
                    "max_abs_error",
                    "rms_error",
                    "rms_u_adaptive",
                    "rms_u_learning",
                    "rms_u_pd"
                ])
            );
        }
    }
    assert_no_nan_or_null_number(&value, "$");

    let from_lib = library_summary(&Overrides {
        controller: None,
        duration_s: Some(12.0),
    });
    // Exactly: the same bytes as the library's summary serialised (serde_json prints the shortest
    // round-trip form of each f64; its default parser may read a value back one ulp off).
    assert_eq!(stdout(&out), exact_json(&from_lib));
    let from_cli: RunSummary = serde_json::from_value(value).expect("a RunSummary");
    assert_eq!(from_cli.cycles, 12_000);
    assert_eq!(from_cli.joints[0].periods.len(), 3);
    assert_eq!(from_cli.joints[1].periods.len(), 4);
}

#[test]
fn the_controller_option_replaces_the_controller_in_the_summary() {
    let out = halc(&["sim", "--json", "--duration", "2", "--controller", "pd"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let summary: RunSummary = serde_json::from_value(single_json_object(&out)).unwrap();
    assert_eq!(summary.controller, ControllerKind::Pd);
    assert_eq!(
        stdout(&out),
        exact_json(&library_summary(&Overrides {
            controller: Some(ControllerKind::Pd),
            duration_s: Some(2.0),
        }))
    );
    assert_eq!(summary.cycles, 2_000);
    for joint in &summary.joints {
        for p in &joint.periods {
            assert_eq!((p.rms_u_adaptive, p.rms_u_learning), (0.0, 0.0));
            assert!(p.rms_u_pd > 0.0);
        }
    }
}

#[test]
fn the_unfiltered_paper_law_is_stopped_by_the_torque_rate_monitor_before_40_s_with_no_nan() {
    let out = halc(&["sim", "--config", "config/paper-unfiltered.toml", "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let value = single_json_object(&out);
    let text = stdout(&out);
    assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
    assert_no_nan_or_null_number(&value, "$");
    assert_eq!(value["fault"]["kind"], "torque_rate");
    let t_s = value["fault"]["t_s"].as_f64().unwrap();
    assert!((5.0..40.0).contains(&t_s), "fault at {t_s} s");
    let summary: RunSummary = serde_json::from_value(value).unwrap();
    assert!(summary.cycles < 120_000);
    let err = stderr(&out);
    let fault_lines: Vec<&str> = err.lines().filter(|l| l.starts_with("fault: ")).collect();
    assert_eq!(fault_lines.len(), 1, "{err}");
    assert!(
        fault_lines[0].starts_with("fault: torque_rate at t = "),
        "{err}"
    );
}

#[test]
fn without_json_sim_prints_a_per_period_table_with_theta_and_wall_time() {
    let out = halc(&["sim", "--duration", "4"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(serde_json::from_str::<Value>(&text).is_err(), "not JSON");
    for needle in [
        "controller hybrid",
        "learning filter zero-phase-3",
        "joint1",
        "joint2",
        "max|e| [mrad]",
        "rms U_a [Nm]",
        "rms U_l [Nm]",
        "rms U_pd [Nm]",
        "[   0.0,    4.0)",
        "[   0.0,    3.0)",
        "[   3.0,    4.0)",
        "theta_hat   [",
        "theta_true  [",
        "fault       none",
        "wall time   ",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    // joint 1's first-period max error, in mrad, as in the JSON summary.
    let summary = library_summary(&Overrides {
        controller: None,
        duration_s: Some(4.0),
    });
    let e = format!("{:.3}", summary.joints[0].periods[0].max_abs_error * 1e3);
    assert!(text.contains(&e), "missing {e} in\n{text}");
}

#[test]
fn a_bad_duration_exits_2_and_prints_nothing_on_stdout() {
    for bad in ["-3", "0", "nan", "inf", "soon"] {
        let out = halc(&["sim", "--json", "--duration", bad]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "--duration {bad}: {}",
            stderr(&out)
        );
        assert!(out.stdout.is_empty(), "--duration {bad}: {}", stdout(&out));
        assert!(
            stderr(&out).contains("duration") || stderr(&out).contains("Usage:"),
            "--duration {bad}: {}",
            stderr(&out)
        );
    }
}

#[test]
fn a_changes_file_applies_its_changes_and_a_refused_entry_is_named_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.toml");
    std::fs::write(
        &good,
        "[[change]]\nat_s = 2.0\nset = { \"controller.k\" = [3.5, 3.5] }\n",
    )
    .unwrap();
    let good = good.to_str().unwrap();
    let plain = single_json_object(&halc(&["sim", "--json", "--duration", "4"]));
    let out = halc(&["sim", "--json", "--duration", "4", "--changes", good]);
    assert!(out.status.success(), "{}", stderr(&out));
    let changed = single_json_object(&out);
    assert_eq!(plain["joints"][0]["periods"].as_array().unwrap().len(), 1);
    assert_ne!(
        plain["joints"], changed["joints"],
        "the change changed the run"
    );
    let table = stdout(&halc(&["sim", "--duration", "4", "--changes", good]));
    assert!(
        table.contains("change 1 at t = 2.000 s: controller.k = [3.5, 3.5]"),
        "{table}"
    );

    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[[change]]\nat_s = 1.0\nset = { \"controller.beta\" = 0.6 }\n\
         [[change]]\nat_s = 2.0\nset = { \"controller.k_l\" = [3.7, 3.7] }\n",
    )
    .unwrap();
    let out = halc(&["sim", "--duration", "4", "--changes", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("change[1] (at_s = 2 s)") && err.contains("(26)"),
        "{err}"
    );
    let out = halc(&["sim", "--changes", "no/such/changes.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("no/such/changes.toml: cannot read the changes file"));
}
