//! `halc model inspect` and `halc model eval` through the real binary, against the Pinocchio
//! golden data of `tests/fixtures/arms/` for the URDFs of `config/arms/`
//! (scripts/golden/README.md), and their errors.

use crate::arm_support::{arms_dir, close, flat, golden, repo_dir, Golden};
use crate::support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde::Deserialize;

const REPO: &str = env!("CARGO_MANIFEST_DIR");

#[derive(Deserialize)]
struct Evaluation {
    joints: Vec<String>,
    parameters: Vec<f64>,
    states: Vec<StateOutput>,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
#[serde(deny_unknown_fields)]
struct StateOutput {
    tau: Vec<f64>,
    M: Vec<Vec<f64>>,
    g: Vec<f64>,
    C: Vec<Vec<f64>>,
    Y: Vec<Vec<f64>>,
    Y_ref: Option<Vec<Vec<f64>>>,
}

fn urdf(stem: &str) -> String {
    arms_dir()
        .join(format!("{stem}.urdf"))
        .to_string_lossy()
        .into_owned()
}

fn halc(args: &[&str]) -> Output {
    Command::new(support::halc_path())
        .args(args)
        .current_dir(REPO)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run halc")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn times(m: &[Vec<f64>], x: &[f64]) -> Vec<f64> {
    m.iter()
        .map(|row| {
            assert_eq!(row.len(), x.len());
            row.iter().zip(x).map(|(a, b)| a * b).sum()
        })
        .collect()
}

/// The golden states as a states file; state 1 without `v` and `a`.
fn write_states(dir: &Path, g: &Golden) -> PathBuf {
    let states: Vec<serde_json::Value> = g
        .states
        .iter()
        .enumerate()
        .map(|(k, s)| {
            if k == 1 {
                serde_json::json!({"q": s.q, "qd": s.qd, "qdd": s.qdd})
            } else {
                serde_json::json!({"q": s.q, "qd": s.qd, "qdd": s.qdd, "v": s.v, "a": s.a})
            }
        })
        .collect();
    let path = dir.join("states.json");
    std::fs::write(&path, serde_json::json!({ "states": states }).to_string()).unwrap();
    path
}

fn eval_reproduces_the_golden_dynamics(stem: &str) {
    let g = golden(stem);
    assert_eq!(urdf(stem), repo_dir().join(&g.urdf).to_string_lossy());
    let dir = tempfile::tempdir().unwrap();
    let states = write_states(dir.path(), &g);
    let out = halc(&[
        "model",
        "eval",
        "--urdf",
        &urdf(stem),
        "--states",
        states.to_str().unwrap(),
        "--json",
    ]);
    support::assert_exit(&out, 0);
    let e: Evaluation = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(e.joints, g.joints);
    close(&format!("{stem} pi"), &e.parameters, &g.parameters, 1e-12);
    assert_eq!(e.states.len(), g.states.len());
    for (k, (s, want)) in e.states.iter().zip(&g.states).enumerate() {
        let at = |what: &str| format!("{stem} state {k} {what}");
        close(&at("tau"), &s.tau, &want.tau, 1e-9);
        close(&at("M"), &flat(&s.M), &flat(&want.M), 1e-9);
        close(&at("g"), &s.g, &want.g, 1e-9);
        close(&at("C"), &flat(&s.C), &flat(&want.C), 1e-9);
        close(&at("Y"), &flat(&s.Y), &flat(&want.Y), 1e-9);
        match &s.Y_ref {
            None => assert_eq!(k, 1, "{}: Y_ref only without v, a", at("")),
            Some(y_ref) => {
                assert_ne!(k, 1, "state 1 has no v, a");
                close(
                    &at("Y_ref pi"),
                    &times(y_ref, &e.parameters),
                    &want.Y_ref_times_pi,
                    1e-9,
                );
            }
        }
    }
}

#[test]
fn eval_reproduces_pinocchio_on_the_ur5() {
    eval_reproduces_the_golden_dynamics("ur5_robot");
}

#[test]
fn eval_reproduces_pinocchio_on_the_panda() {
    eval_reproduces_the_golden_dynamics("panda_arm");
}

#[test]
fn inspect_gives_the_joints_and_the_standard_and_base_parameters() {
    for (stem, dof, base) in [("ur5_robot", 6, 36), ("panda_arm", 7, 43)] {
        let g = golden(stem);
        let out = halc(&["model", "inspect", "--urdf", &urdf(stem), "--json"]);
        support::assert_exit(&out, 0);
        let v = support::json_stdout(&out);
        assert_eq!(v["dof"], dof, "{stem}");
        let joints: Vec<String> = serde_json::from_value(v["joints"].clone()).unwrap();
        assert_eq!(joints, g.joints, "{stem}");
        let names: Vec<String> =
            serde_json::from_value(v["standard_parameters"]["names"].clone()).unwrap();
        let values: Vec<f64> =
            serde_json::from_value(v["standard_parameters"]["values"].clone()).unwrap();
        assert_eq!(names.len(), 10 * dof);
        assert_eq!((names[0].as_str(), names[15].as_str()), ("m[1]", "I_xy[2]"));
        close(stem, &values, &g.parameters, 1e-12);
        assert_eq!(v["base_parameters"]["count"], base, "{stem}");
        assert_eq!(base, g.base_parameter_count.count);
        let combos: Vec<String> =
            serde_json::from_value(v["base_parameters"]["names"].clone()).unwrap();
        assert_eq!(combos.len(), base);
        assert!(combos.iter().all(|c| !c.is_empty()));

        let out = halc(&["model", "inspect", "--urdf", &urdf(stem)]);
        support::assert_exit(&out, 0);
        let text = String::from_utf8_lossy(&out.stdout);
        for j in &g.joints {
            assert!(text.contains(j.as_str()), "{stem}: {j} in\n{text}");
        }
        let count = format!("base parameters: {base} of {}", 10 * dof);
        assert!(text.contains(&count), "{count:?} in\n{text}");
    }
}

#[test]
fn a_joint_subset_keeps_the_urdf_order_and_lumps_the_rest() {
    let out = halc(&[
        "model",
        "inspect",
        "--urdf",
        &urdf("ur5_robot"),
        "--joints",
        "elbow_joint,shoulder_pan_joint",
        "--json",
    ]);
    support::assert_exit(&out, 0);
    let v = support::json_stdout(&out);
    assert_eq!(v["dof"], 2);
    assert_eq!(
        v["joints"],
        serde_json::json!(["shoulder_pan_joint", "elbow_joint"])
    );
    let lumped = v["lumped"].as_array().unwrap();
    assert!(lumped
        .iter()
        .any(|l| l["link"] == "upper_arm_link" && l["body"] == "shoulder_pan_joint"));
}

/// Through the CLI: the UR5's first three joints with the wrist held equal the full arm with the
/// wrist at those positions and at rest.
#[test]
fn eval_of_a_subset_with_held_joints_equals_the_full_arm_at_rest() {
    let g = golden("ur5_robot");
    let dir = tempfile::tempdir().unwrap();
    let wrist = [0.4, -1.1, 2.5];
    let (mut full, mut sub) = (Vec::new(), Vec::new());
    for s in g.states.iter().take(5) {
        let ext = |x: &[f64], tail: [f64; 3]| [&x[..3], &tail[..]].concat();
        full.push(serde_json::json!({
            "q": ext(&s.q, wrist), "qd": ext(&s.qd, [0.0; 3]), "qdd": ext(&s.qdd, [0.0; 3])
        }));
        sub.push(serde_json::json!({"q": s.q[..3], "qd": s.qd[..3], "qdd": s.qdd[..3]}));
    }
    let run = |name: &str, states: &[serde_json::Value], extra: &[&str]| -> Evaluation {
        let path = dir.path().join(name);
        std::fs::write(&path, serde_json::json!({ "states": states }).to_string()).unwrap();
        let ur5 = urdf("ur5_robot");
        let mut args = vec!["model", "eval", "--urdf", &ur5, "--json", "--states"];
        args.push(path.to_str().unwrap());
        args.extend(extra);
        let out = halc(&args);
        support::assert_exit(&out, 0);
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let full = run("full.json", &full, &[]);
    let sub = run(
        "sub.json",
        &sub,
        &[
            "--joints",
            "elbow_joint,shoulder_pan_joint,shoulder_lift_joint",
            "--hold",
            "wrist_1_joint=0.4,wrist_2_joint=-1.1",
            "--hold",
            "wrist_3_joint=2.5",
        ],
    );
    assert_eq!(sub.joints, g.joints[..3]);
    for (k, (f, s)) in full.states.iter().zip(&sub.states).enumerate() {
        close(&format!("state {k} tau"), &s.tau, &f.tau[..3], 1e-12);
        let block: Vec<f64> = f.M[..3].iter().flat_map(|r| r[..3].to_vec()).collect();
        close(&format!("state {k} M"), &flat(&s.M), &block, 1e-12);
    }
}

fn assert_usage_error(args: &[&str], expected: &str) {
    let out = halc(args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(expected), "{args:?}: {expected:?} in {err:?}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.stdout.is_empty(), "nothing on stdout");
}

#[test]
fn bad_input_is_one_error_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let ur5 = urdf("ur5_robot");
    let write = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path.to_string_lossy().into_owned()
    };
    let six = "[0, 0, 0, 0, 0, 0]";
    let good = format!(r#"{{"q": {six}, "qd": {six}, "qdd": {six}}}"#);
    let short = write(
        "short.json",
        &format!(r#"{{"states": [{good}, {{"q": {six}, "qd": [0, 0, 0, 0, 0], "qdd": {six}}}]}}"#),
    );
    let half = write(
        "half.json",
        &format!(r#"{{"states": [{{"q": {six}, "qd": {six}, "qdd": {six}, "v": {six}}}]}}"#),
    );
    let missing_field = write(
        "missing.json",
        &format!(r#"{{"states": [{good}, {{"q": {six}, "qd": {six}}}]}}"#),
    );
    let not_json = write("bad.json", "{\"states\": [");
    let good_states = write("good.json", &format!(r#"{{"states": [{good}]}}"#));
    let eval = |urdf: &str, states: &str, extra: &[&str]| -> Vec<String> {
        let mut args: Vec<String> = [
            "model", "eval", "--urdf", urdf, "--states", states, "--json",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    let cases: Vec<(Vec<String>, String)> = vec![
        (
            eval(&ur5, &short, &[]),
            "state 1: `qd` has 5 entries, the arm has 6 joints".into(),
        ),
        (
            eval(&ur5, &half, &[]),
            "state 0: `v` is given without `a`".into(),
        ),
        (
            eval(&ur5, &missing_field, &[]),
            "states[1]: missing field `qdd`".into(),
        ),
        (eval(&ur5, &not_json, &[]), "not a states file".into()),
        (
            eval(&ur5, "/nonexistent/states.json", &[]),
            "/nonexistent/states.json: cannot read the states".into(),
        ),
        (
            eval("/nonexistent/arm.urdf", &good_states, &[]),
            "/nonexistent/arm.urdf: cannot read the URDF".into(),
        ),
        (
            eval(&ur5, &good_states, &["--joints", "shoulder_pan_joint,nope"]),
            "`nope` is not a movable joint of the URDF (movable joints: shoulder_pan_joint, \
             shoulder_lift_joint"
                .into(),
        ),
        (
            eval(&ur5, &good_states, &["--joints", "elbow_joint,elbow_joint"]),
            "`elbow_joint` is selected twice".into(),
        ),
        (
            eval(
                &urdf("panda_arm"),
                &good_states,
                &["--joints", "panda_joint1,panda_joint2"],
            ),
            "held position 0 (the default) of `panda_joint4` is outside its limits \
             [-3.0718, -0.0698]"
                .into(),
        ),
        (
            eval(
                &ur5,
                &good_states,
                &["--joints", "elbow_joint", "--hold", "elbow_joint=1"],
            ),
            "held position for `elbow_joint`: the joint is selected".into(),
        ),
        (
            eval(
                &ur5,
                &good_states,
                &["--joints", "elbow_joint", "--hold", "wrist_1_joint=7"],
            ),
            "held position 7 of `wrist_1_joint` is outside its limits".into(),
        ),
        (
            eval(&ur5, &good_states, &["--gravity", "0,-9.81"]),
            "expected three comma-separated numbers x,y,z, got 2 value(s)".into(),
        ),
        (
            eval(&ur5, &good_states, &["--gravity", "0,0,down"]),
            "`down` is not a finite number".into(),
        ),
        (
            vec![
                "model".into(),
                "inspect".into(),
                "--urdf".into(),
                not_json.clone(),
            ],
            "not a valid URDF".into(),
        ),
    ];
    for (args, expected) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_usage_error(&args, &expected);
        let err = stderr(&halc(&args));
        // Ours are one line; clap's (--gravity) add the usage.
        if !args.contains(&"--gravity") {
            assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
            assert!(err.starts_with("error: "), "{err}");
        }
    }
    // Negative gravity components parse (allow_hyphen_values), and the good file evaluates.
    let out = halc(
        &eval(&ur5, &good_states, &["--gravity", "-9.81,0,0"])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    support::assert_exit(&out, 0);
    let e: Evaluation = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(e.states.len(), 1);
    assert!(e.states[0].Y_ref.is_none());
    assert!(
        e.states[0].g.iter().any(|g| g.abs() > 1e-3),
        "gravity along x loads the arm at q = 0"
    );
}
