//! A URDF arm through the whole product (issue 13, first slice): `config/ur5.toml` (6 joints, a
//! payload only the plant knows) runs in `halc sim` and across two processes in
//! `halc launch --fast` with bit-equal summaries, its controller log replays bit-exactly, its
//! cycles allocate nothing, and bad URDF configs are refused naming the key; a joint subset
//! (`[robot] joints`, `held`) runs the same way; the limits default to the URDF's `<limit>`s, and
//! the position check is an interval per joint; a log carries its URDFs, so it replays after the
//! files are edited or deleted.

use std::path::{Path, PathBuf};

use halc::config::raw::{RawConfig, RawThetaHat0};
use halc::config::{Config, UrdfFile};
use halc::experiment::Experiment;
use halc::model::chain::UrdfRegressor;
use halc::model::urdf::{load_urdf_with, UrdfOptions};
use halc::model::RegressorModel as _;
use halc::record::{
    ControllerCycleRecord, CycleRecord as _, LogConfigError, LogLayout, LogReader, RecordWriter,
    RecorderOptions, RunMetadata,
};
use halc::sim::{run_sim, SimCycle};
use nalgebra::Vector3;

use crate::faults_support::{
    complete_log, controller_log, halc_stdout, sim_and_launch_fast, unique_robot, write,
};
use crate::support::halc_path;

fn shipped(name: &str) -> Config {
    Config::load(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(name),
    )
    .unwrap()
}

fn ur5_config() -> Config {
    shipped("ur5.toml")
}

#[test]
fn the_ur5_config_runs_in_sim_and_launch_fast_bit_equal_and_replays_bit_exact() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ur5_config();
    config.robot.name = unique_robot("ur5");
    config.run.duration_s = 4.0;
    // Written resolved: the URDF path in the copy is absolute, so it loads from anywhere.
    let cfg = write(dir.path(), "ur5-in", &config);
    let run = sim_and_launch_fast(dir.path(), &cfg, "ur5");
    assert_eq!(
        run.codes,
        (Some(0), Some(0)),
        "{}\n{}",
        run.sim.output(),
        run.launch.output()
    );
    assert_eq!(run.json.0["cycles"], 4_000);
    assert_eq!(run.json.0["joints"].as_array().unwrap().len(), 6);
    assert_eq!(run.json.0["theta_hat"].as_array().unwrap().len(), 36);
    let log = controller_log(dir.path(), "ur5");
    let reader = complete_log(&log);
    assert_eq!((reader.layout().dof, reader.layout().n_params), (6, 36));
    let stdout = halc_stdout(&["replay"], &log);
    assert!(stdout.contains("4000 cycles identical"), "{stdout}");
}

/// The daemon's cycle, the in-process drive and the URDF plant allocate only at set-up: a run
/// twice as long allocates the same, for the 6- and the 7-joint arm and the tests' 1- and
/// 8-joint arms (`tests/fixtures/`).
#[test]
fn sim_cycles_of_the_one_six_seven_and_eight_joint_arms_make_no_allocation() {
    use crate::alloc_support::count;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let configs = [
        "tests/fixtures/pendulum.toml",
        "config/ur5.toml",
        "config/panda.toml",
        "tests/fixtures/eight_joint_arm.toml",
    ]
    .map(|file| root.join(file));
    for path in configs {
        let name = path.display();
        let allocs_for = |duration_s: f64| {
            let mut config = Config::load(&path).unwrap();
            config.run.duration_s = duration_s;
            let experiment = Experiment::new(&config).unwrap();
            let (allocs, _, out) = count(|| run_sim(&experiment, &mut |_: &SimCycle<'_>| {}));
            assert!(out.unwrap().fault.is_none(), "{name}");
            allocs
        };
        assert_eq!(allocs_for(1.0), allocs_for(2.0), "{name}");
    }
}

/// The shipped 7-joint config's hybrid (normalised adaptation gains, the payload unknown to the
/// controller) is below 1 mrad on every joint in the tenth period, and PD alone is far from it.
/// (`docs/arms.md` has the 120 s table.)
#[test]
fn the_seven_joint_hybrid_converges_below_one_milliradian_where_pd_does_not() {
    let final_max = |kind: halc::control::ControllerKind| {
        let mut config = shipped("panda.toml");
        config.run.duration_s = 40.0;
        config.controller.kind = kind;
        let experiment = Experiment::new(&config).unwrap();
        let out = run_sim(&experiment, &mut |_: &SimCycle<'_>| {}).unwrap();
        assert!(out.fault.is_none(), "{kind:?}: {:?}", out.fault);
        out.summary
            .joints
            .iter()
            .map(|j| {
                let last = j.periods.last().unwrap();
                assert_eq!((last.start_s, last.end_s), (36.0, 40.0));
                last.max_abs_error
            })
            .collect::<Vec<_>>()
    };
    let hybrid = final_max(halc::control::ControllerKind::Hybrid);
    assert!(hybrid.iter().all(|e| *e < 1e-3), "hybrid {hybrid:?}");
    let pd = final_max(halc::control::ControllerKind::Pd);
    let worst_pd = pd.iter().copied().fold(0.0, f64::max);
    let worst_hybrid = hybrid.iter().copied().fold(0.0, f64::max);
    assert!(
        worst_pd > 20.0 * worst_hybrid,
        "pd {pd:?} hybrid {hybrid:?}"
    );
}

fn refused(dir: &Path, toml: &str) -> String {
    let path = dir.join("bad.toml");
    std::fs::write(&path, toml).unwrap();
    match Config::load(&path) {
        Ok(_) => panic!("accepted:\n{toml}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_urdf_configs_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let ur5 = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/arms/ur5_robot.urdf");
    let text =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/ur5.toml"))
            .unwrap()
            .replace("arms/ur5_robot.urdf", &ur5.display().to_string());
    let cases: Vec<(String, &str)> = vec![
        (
            "[robot]\nmodel = \"urdf\"\n".to_owned(),
            "robot.urdf.file: missing required key",
        ),
        (
            text.replace(&ur5.display().to_string(), "/nonexistent/arm.urdf"),
            "robot.urdf.file: /nonexistent/arm.urdf: cannot read the URDF",
        ),
        (
            text.replace("name = \"elbow_joint\"", "name = \"elbow\""),
            "trajectory.joint[2].name: must be the URDF's joint 2, \"elbow_joint\"",
        ),
        (
            text.replace("link = \"tool0\"", "link = \"gripper\""),
            "plant.urdf.payload: payload: the URDF has no link `gripper`",
        ),
        (
            text.replace("theta_hat0 = \"nominal\"", "theta_hat0 = \"guess\""),
            "controller.theta_hat0: must be a list of numbers, \"zero\" or \"nominal\"",
        ),
        (
            text.replace("k_a = { normalized = 1000.0 }", "k_a = [0.01, 0.01]"),
            "controller.k_a: must have 36 entries (one per base parameter of ur5_robot.urdf)",
        ),
        (
            text.replace("normalized = 1000.0", "normalized = -1.0"),
            "controller.k_a.normalized: must be > 0, got -1",
        ),
        (
            text.replace("normalized = 1000.0", "rate = 1000.0"),
            "a list of numbers, one number or a table { normalized = RATE }",
        ),
        (
            // Elbow centred at 1.2 rad with amplitude 0.4 + 0.1: at 2.9 it passes its +-pi limit.
            text.replace(
                "offset = 1.2\ncos = [-0.4, 0.0, 0.1]",
                "offset = 2.9\ncos = [-0.4, 0.0, 0.1]",
            ),
            "trajectory.joint[2]: reaches q_d = 3.",
        ),
        (
            "[controller]\ntheta_hat0 = \"nominal\"\n".to_owned(),
            "controller.theta_hat0: \"nominal\" is the base parameters of the controller's URDF",
        ),
    ];
    for (toml, expected) in cases {
        let message = refused(dir.path(), &toml);
        assert!(
            message.contains(expected),
            "{message:?} should contain {expected:?}"
        );
    }
}

const UR5_ARM: [&str; 3] = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"];

fn arm_urdf(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config/arms")
        .join(name)
}

/// `config` with every limit left to its default (a URDF arm's `<limit>`s).
fn without_limits(config: &Config) -> RawConfig {
    let mut raw = RawConfig::from(config);
    raw.origin = "t.toml".to_owned();
    raw.controller.torque_limit_nm = None;
    raw.safety.q_limit_rad = None;
    raw.safety.q_min_rad = None;
    raw.safety.q_max_rad = None;
    raw.safety.qd_limit_rad_s = None;
    raw.safety.torque_rate_limit_nm_s = None;
    raw.plant.torque_limit_nm = None;
    raw
}

/// `config/ur5.toml` with only its first three joints controlled (`[robot] joints`), the first
/// two wrist joints held at -1.5 rad and the third at its default 0 (`[robot] held`): every
/// per-joint vector cut to the three joints, the limits left to the URDF's, the estimate
/// started at the subset's own nominal parameters.
fn ur5_subset() -> RawConfig {
    let ur5 = ur5_config();
    let mut raw = without_limits(&ur5);
    raw.robot.joints = Some(UR5_ARM.map(str::to_owned).to_vec());
    raw.robot.held = Some(
        [("wrist_1_joint", -1.5), ("wrist_2_joint", -1.5)]
            .into_iter()
            .map(|(j, q)| (j.to_owned(), q))
            .collect(),
    );
    let c = &mut raw.controller;
    for v in [&mut c.alpha, &mut c.k, &mut c.k_l, &mut c.error_limit_rad] {
        v.truncate(3);
    }
    // k_a stays `{ normalized = ... }`: it fits any parameter count.
    c.theta_hat0 = RawThetaHat0::Named("nominal".to_owned());
    raw.trajectory.joint.truncate(3);
    raw.plant.q0_rad.truncate(3);
    raw.plant.qd0_rad_s.truncate(3);
    raw
}

#[test]
fn the_ur5_with_three_joints_controlled_and_the_wrist_held_runs_in_sim_and_launch_fast_and_replays()
{
    let dir = tempfile::tempdir().unwrap();
    let mut raw = ur5_subset();
    raw.robot.name = unique_robot("ur5sub");
    raw.run.duration_s = 2.0;
    let config = Config::try_from(raw).unwrap();
    assert_eq!(config.dof(), 3);
    let (robot, plant) = (
        config.robot.urdf.as_ref().unwrap(),
        config.plant.urdf.as_ref().unwrap(),
    );
    assert_eq!(
        plant.selection, robot.selection,
        "the plant is the same arm"
    );
    let options = UrdfOptions {
        joints: Some(UR5_ARM.map(str::to_owned).to_vec()),
        held: vec![
            ("wrist_1_joint".to_owned(), -1.5),
            ("wrist_2_joint".to_owned(), -1.5),
        ],
    };
    assert_eq!(robot.selection, options);
    let sub = load_urdf_with(
        &arm_urdf("ur5_robot.urdf"),
        Vector3::new(0.0, 0.0, -9.81),
        &options,
    )
    .unwrap();
    let n_params = UrdfRegressor::new(sub.chain).parameter_count();
    assert_eq!(config.robot.parameter_count, n_params);
    // The stored config (written resolved, as in a log) names the selection.
    let text = config.to_toml_string().unwrap();
    assert!(
        text.contains(
            "joints = [\"shoulder_pan_joint\", \"shoulder_lift_joint\", \"elbow_joint\"]"
        ),
        "{text}"
    );
    assert!(
        text.contains("[robot.held]\nwrist_1_joint = -1.5\nwrist_2_joint = -1.5\n"),
        "{text}"
    );
    let cfg = write(dir.path(), "ur5sub-in", &config);
    let run = sim_and_launch_fast(dir.path(), &cfg, "ur5sub");
    assert_eq!(
        run.codes,
        (Some(0), Some(0)),
        "{}\n{}",
        run.sim.output(),
        run.launch.output()
    );
    assert_eq!(run.json.0["cycles"], 2_000);
    let joints: Vec<&str> = run.json.0["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["name"].as_str().unwrap())
        .collect();
    assert_eq!(joints, UR5_ARM);
    assert_eq!(run.json.0["theta_hat"].as_array().unwrap().len(), n_params);
    // The log's stored config rebuilds the same experiment: the replay is bit-exact.
    let log = controller_log(dir.path(), "ur5sub");
    let reader = complete_log(&log);
    assert_eq!(
        (reader.layout().dof, reader.layout().n_params),
        (3, n_params)
    );
    let stored = reader.stored_config().unwrap();
    assert_eq!(stored.robot, config.robot);
    assert_eq!(stored.plant.urdf, config.plant.urdf);
    assert_eq!(stored.safety, config.safety);
    assert_eq!(reader.experiment(None).unwrap().dof(), 3);
    let stdout = halc_stdout(&["replay"], &log);
    assert!(stdout.contains("2000 cycles identical"), "{stdout}");
}

/// With no limit keys, a URDF arm's safety and torque limits are its `<limit>`s: the Panda's
/// asymmetric position ranges as intervals (stored as `q_min_rad` / `q_max_rad`), the UR5's
/// symmetric ones (stored as `q_limit_rad`), for the subset the selected joints' only.
#[test]
fn safety_and_torque_limits_default_to_the_urdfs_limits() {
    let g = Vector3::new(0.0, 0.0, -9.81);
    let cases = [
        (
            without_limits(&shipped("panda.toml")),
            "panda_arm.urdf",
            None,
        ),
        (without_limits(&ur5_config()), "ur5_robot.urdf", None),
        (
            ur5_subset(),
            "ur5_robot.urdf",
            Some(UrdfOptions {
                joints: Some(UR5_ARM.map(str::to_owned).to_vec()),
                held: vec![
                    ("wrist_1_joint".to_owned(), -1.5),
                    ("wrist_2_joint".to_owned(), -1.5),
                ],
            }),
        ),
    ];
    for (raw, urdf, options) in cases {
        let arm = load_urdf_with(&arm_urdf(urdf), g, &options.unwrap_or_default()).unwrap();
        let config = Config::try_from(raw).unwrap();
        let (lower, upper): (Vec<f64>, Vec<f64>) =
            arm.limits.iter().map(|l| l.position.unwrap()).unzip();
        let velocity: Vec<f64> = arm.limits.iter().map(|l| l.velocity.unwrap()).collect();
        let effort: Vec<f64> = arm.limits.iter().map(|l| l.effort.unwrap()).collect();
        assert_eq!(config.safety.q_min_rad, lower, "{urdf}");
        assert_eq!(config.safety.q_max_rad, upper, "{urdf}");
        assert_eq!(config.safety.qd_limit_rad_s, velocity, "{urdf}");
        assert_eq!(config.controller.torque_limit_nm, effort, "{urdf}");
        assert_eq!(config.plant.torque_limit_nm, effort, "{urdf}");
        let text = config.to_toml_string().unwrap();
        let symmetric = lower.iter().zip(&upper).all(|(lo, hi)| *lo == -hi);
        assert_eq!(text.contains("q_limit_rad = "), symmetric, "{urdf}: {text}");
        assert_eq!(text.contains("q_min_rad = "), !symmetric, "{urdf}: {text}");
        let again = Config::from_toml_str(&text, "stored.toml").unwrap();
        assert_eq!(
            again, config,
            "{urdf}: the stored config reproduces the run"
        );
    }
    let panda = Config::try_from(without_limits(&shipped("panda.toml"))).unwrap();
    assert_eq!(
        (panda.safety.q_min_rad[3], panda.safety.q_max_rad[3]),
        (-3.0718, -0.0698)
    );
}

/// The Panda's joint 4 ranges over [-3.0718, -0.0698] (its URDF): a plant started at -0.05 rad
/// is inside the symmetric |q| <= 3.0718 but beyond the interval's upper bound, so the first
/// state stops the run, naming the bound; the symmetric form lets the same start run.
#[test]
fn a_panda_started_beyond_joint_4s_upper_bound_stops_at_once_naming_the_bound() {
    let dir = tempfile::tempdir().unwrap();
    let mut raw = without_limits(&shipped("panda.toml"));
    raw.robot.name = unique_robot("panda-q4");
    raw.run.duration_s = 1.0;
    raw.plant.q0_rad[3] = -0.05;
    let config = Config::try_from(raw.clone()).unwrap();
    let cfg = write(dir.path(), "panda-q4", &config);
    let out = std::process::Command::new(halc_path())
        .args(["sim", "--json", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["fault"]["kind"], "state_out_of_range", "{json}");
    let message = json["fault"]["message"].as_str().unwrap();
    assert!(
        message.starts_with(
            "joint 3 q [rad] = -0.0500 is beyond the safety limit -0.0698 (upper bound) at cycle 0"
        ),
        "{message}"
    );
    // The symmetric form of the same magnitudes does not see it.
    raw.safety.q_limit_rad = Some(vec![2.8973, 1.7628, 2.8973, 3.0718, 2.8973, 3.7525, 2.8973]);
    let symmetric = Experiment::new(&Config::try_from(raw).unwrap()).unwrap();
    let summary = run_sim(&symmetric, &mut |_: &SimCycle<'_>| {}).unwrap();
    assert!(summary.fault.is_none(), "{:?}", summary.fault);
}

/// The UR5's URDF with `edit` applied, written to `dir`.
fn edited_ur5_urdf(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(arm_urdf("ur5_robot.urdf")).unwrap();
    assert!(text.contains(from), "{from}");
    let path = dir.join(name);
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path
}

const ELBOW_LIMIT: &str =
    r#"<limit effort="150.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.15"/>"#;

#[test]
fn bad_joint_selections_and_limits_without_a_default_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let refused = |raw: RawConfig| match Config::try_from(raw) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    let held = |raw: &mut RawConfig, joint: &str, q: f64| {
        raw.robot
            .held
            .get_or_insert_with(Default::default)
            .insert(joint.to_owned(), q);
    };
    let no_velocity = edited_ur5_urdf(
        dir.path(),
        "no-velocity.urdf",
        ELBOW_LIMIT,
        &ELBOW_LIMIT.replace("velocity=\"3.15\"", "velocity=\"0\""),
    );
    let no_effort = edited_ur5_urdf(
        dir.path(),
        "no-effort.urdf",
        ELBOW_LIMIT,
        &ELBOW_LIMIT.replace("effort=\"150.0\"", "effort=\"0\""),
    );
    let mut cases: Vec<(RawConfig, [&str; 2])> = Vec::new();
    let mut raw = ur5_subset();
    raw.robot.joints.as_mut().unwrap()[2] = "elbow".to_owned();
    cases.push((
        raw,
        [
            "t.toml: robot.joints: ",
            "joints: `elbow` is not a movable joint of the URDF",
        ],
    ));
    let mut raw = ur5_subset();
    raw.robot.joints.as_mut().unwrap()[1] = "shoulder_pan_joint".to_owned();
    cases.push((
        raw,
        [
            "t.toml: robot.joints: ",
            "`shoulder_pan_joint` is selected twice",
        ],
    ));
    let mut raw = ur5_subset();
    held(&mut raw, "wrist_3_joint", 7.0);
    cases.push((
        raw,
        [
            "t.toml: robot.held: ",
            "held position 7 of `wrist_3_joint` is outside its limits",
        ],
    ));
    let mut raw = ur5_subset();
    held(&mut raw, "elbow_joint", 0.5);
    cases.push((
        raw,
        [
            "t.toml: robot.held: ",
            "held position for `elbow_joint`: the joint is selected",
        ],
    ));
    let mut raw = without_limits(&ur5_config());
    raw.robot.urdf.as_mut().unwrap().file = no_velocity.display().to_string();
    raw.plant.urdf = None;
    cases.push((
        raw,
        [
            "t.toml: safety.qd_limit_rad_s: is required: ",
            "the URDF gives joint \"elbow_joint\" no velocity limit",
        ],
    ));
    let mut raw = without_limits(&ur5_config());
    raw.robot.urdf.as_mut().unwrap().file = no_effort.display().to_string();
    raw.plant.urdf = None;
    cases.push((
        raw,
        [
            "t.toml: controller.torque_limit_nm: is required: ",
            "the URDF gives joint \"elbow_joint\" no effort limit",
        ],
    ));
    // The plant's default comes from the plant's URDF.
    let mut raw = without_limits(&ur5_config());
    raw.controller.torque_limit_nm = Some(vec![150.0, 150.0, 150.0, 28.0, 28.0, 28.0]);
    raw.plant.urdf.as_mut().unwrap().file = Some(no_effort.display().to_string());
    cases.push((
        raw,
        [
            "t.toml: plant.torque_limit_nm: is required: ",
            "the URDF gives joint \"elbow_joint\" no effort limit",
        ],
    ));
    // The plant's URDF is loaded with the controller's selection.
    let mut raw = ur5_subset();
    raw.plant.urdf.as_mut().unwrap().file = Some(arm_urdf("panda_arm.urdf").display().to_string());
    cases.push((
        raw,
        [
            "t.toml: plant.urdf.file: ",
            "(loaded with robot.joints and robot.held)",
        ],
    ));
    for (raw, expected) in cases {
        let message = refused(raw);
        for part in expected {
            assert!(
                message.contains(part),
                "{message:?} should contain {part:?}"
            );
        }
    }
}

/// A continuous joint has no position check unless one is configured: its interval is
/// `(-inf, inf)`, stored as such.
#[test]
fn a_continuous_joint_has_no_default_position_limit() {
    let dir = tempfile::tempdir().unwrap();
    let continuous = edited_ur5_urdf(
        dir.path(),
        "continuous-elbow.urdf",
        r#"<joint name="elbow_joint" type="revolute">"#,
        r#"<joint name="elbow_joint" type="continuous">"#,
    );
    let mut raw = without_limits(&ur5_config());
    raw.robot.urdf.as_mut().unwrap().file = continuous.display().to_string();
    raw.plant.urdf = None;
    let config = Config::try_from(raw).unwrap();
    assert_eq!(config.safety.q_min_rad[2], f64::NEG_INFINITY);
    assert_eq!(config.safety.q_max_rad[2], f64::INFINITY);
    // The URDF's literal, not 2 pi.
    assert_eq!(config.safety.q_max_rad[1].to_string(), "6.28318530718");
    let text = config.to_toml_string().unwrap();
    assert!(text.contains("q_min_rad = ["), "{text}");
    assert_eq!(Config::from_toml_str(&text, "stored.toml").unwrap(), config);
}

/// What happens to a run's URDF files after the run.
#[derive(Clone, Copy)]
enum AfterTheRun {
    Deleted,
    Edited,
}

/// A UR5 run (`launch --fast`, 2 s) whose controller reads a copy of the UR5's URDF in `dir`
/// and whose plant reads another copy with a heavier upper arm (so the logs carry two files);
/// after the run both copies are deleted or edited, and the controller log still replays
/// bit-exactly, the plant log re-simulates bit-exactly and `halc report` reads the log: the
/// logs carry the URDFs' exact bytes and their stored config is built from those.
fn a_ur5_log_outlives_its_urdfs(after: AfterTheRun) {
    let dir = tempfile::tempdir().unwrap();
    let original = std::fs::read(arm_urdf("ur5_robot.urdf")).unwrap();
    let robot_urdf = dir.path().join("ur5_copy.urdf");
    std::fs::write(&robot_urdf, &original).unwrap();
    let plant_urdf = edited_ur5_urdf(
        dir.path(),
        "ur5_heavy.urdf",
        r#"<mass value="8.393"/>"#,
        r#"<mass value="8.9"/>"#,
    );
    let plant_original = std::fs::read(&plant_urdf).unwrap();
    let mut raw = RawConfig::from(&ur5_config());
    raw.robot.name = unique_robot("ur5copy");
    raw.run.duration_s = 2.0;
    raw.robot.urdf.as_mut().unwrap().file = robot_urdf.display().to_string();
    raw.plant.urdf.as_mut().unwrap().file = Some(plant_urdf.display().to_string());
    let config = Config::try_from(raw).unwrap();
    let cfg = write(dir.path(), "ur5copy-in", &config);
    let run = sim_and_launch_fast(dir.path(), &cfg, "ur5copy");
    assert_eq!(
        run.codes,
        (Some(0), Some(0)),
        "{}\n{}",
        run.sim.output(),
        run.launch.output()
    );
    let robot_path = std::path::absolute(&robot_urdf).unwrap();
    let plant_path = std::path::absolute(&plant_urdf).unwrap();
    match after {
        AfterTheRun::Deleted => {
            std::fs::remove_file(&robot_urdf).unwrap();
            std::fs::remove_file(&plant_urdf).unwrap();
        }
        AfterTheRun::Edited => {
            for path in [&robot_urdf, &plant_urdf] {
                let text = std::fs::read_to_string(path).unwrap();
                // The forearm: a moving link, so the edit changes both arms' dynamics.
                assert!(text.contains(r#"<mass value="2.275"/>"#));
                let edited = text.replacen(r#"<mass value="2.275"/>"#, r#"<mass value="3.5"/>"#, 1);
                std::fs::write(path, edited).unwrap();
            }
        }
    }

    let controller = controller_log(dir.path(), "ur5copy");
    let plant = crate::faults_support::plant_log(dir.path(), "ur5copy");
    for log in [&controller, &plant] {
        let reader = complete_log(log);
        let embedded = reader.embedded_urdfs();
        assert_eq!(
            embedded.keys().collect::<Vec<_>>(),
            [&robot_path, &plant_path],
            "{}",
            log.display()
        );
        assert!(
            embedded[&robot_path] == original,
            "the controller's URDF, byte for byte"
        );
        assert!(
            embedded[&plant_path] == plant_original,
            "the plant's URDF, byte for byte"
        );
        let stored = reader.stored_config().unwrap();
        assert_eq!(stored.robot.urdf.unwrap().file.text().as_bytes(), original);
        assert_eq!(
            stored.plant.urdf.unwrap().file.text().as_bytes(),
            plant_original
        );
    }
    let replayed = halc_stdout(&["replay"], &controller);
    assert!(replayed.contains("2000 cycles identical"), "{replayed}");
    let resimulated = halc_stdout(&["replay", "--plant"], &plant);
    assert!(
        resimulated.contains("plant states re-simulated identically"),
        "{resimulated}"
    );
    let report = halc_stdout(&["report", "--json"], &controller);
    let report: serde_json::Value = serde_json::from_str(&report).unwrap();
    assert_eq!(report["cycles"], 2_000, "{report}");
}

#[test]
fn a_ur5_log_replays_bit_exact_after_its_urdf_files_are_deleted() {
    a_ur5_log_outlives_its_urdfs(AfterTheRun::Deleted);
}

#[test]
fn a_ur5_log_replays_bit_exact_after_its_urdf_files_are_edited() {
    a_ur5_log_outlives_its_urdfs(AfterTheRun::Edited);
}

/// A controller log of `config` written by the library with the given URDF copies (none: a
/// log from before logs carried them).
fn log_with_urdfs(path: &Path, config: &Config, urdfs: Vec<UrdfFile>) -> LogReader {
    let layout = LogLayout::new(config.dof(), config.robot.parameter_count).unwrap();
    let mut meta = RunMetadata::new(config.to_toml_string().unwrap(), layout);
    meta.urdfs = urdfs;
    let (rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(path, RecorderOptions::default(), meta)
            .unwrap();
    let mut record = ControllerCycleRecord::blank(layout);
    record.cycle = 0;
    let mut rec = rec;
    assert!(rec.push_waiting(record));
    drop(rec);
    handle.finish(None).unwrap();
    LogReader::open(path).unwrap()
}

/// A log without URDF copies (older halc) reads its URDF from the path the config names; a log
/// whose copy is not a URDF is refused naming the log and the URDF.
#[test]
fn a_log_without_urdf_copies_falls_back_to_the_file_and_a_bad_copy_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("ur5_copy.urdf");
    std::fs::copy(arm_urdf("ur5_robot.urdf"), &urdf).unwrap();
    let mut raw = RawConfig::from(&ur5_config());
    raw.robot.urdf.as_mut().unwrap().file = urdf.display().to_string();
    raw.plant.urdf.as_mut().unwrap().file = None;
    let config = Config::try_from(raw).unwrap();

    let old = log_with_urdfs(&dir.path().join("old.mcap"), &config, Vec::new());
    assert!(old.embedded_urdfs().is_empty());
    assert_eq!(old.stored_config().unwrap(), config);
    std::fs::remove_file(&urdf).unwrap();
    let message = old.stored_config().unwrap_err().to_string();
    assert!(
        message.contains("cannot read the URDF") && message.contains("ur5_copy.urdf"),
        "{message}"
    );

    let path = std::path::absolute(&urdf).unwrap();
    let bad = log_with_urdfs(
        &dir.path().join("bad.mcap"),
        &config,
        vec![UrdfFile::new(path.clone(), "<robot name=\"ur5\"><link")],
    );
    match bad.stored_config().unwrap_err() {
        LogConfigError::Urdf {
            path: log, urdf, ..
        } => {
            assert_eq!(log, dir.path().join("bad.mcap"));
            assert_eq!(urdf, path);
        }
        other => panic!("{other}"),
    }
    let message = bad.stored_config().unwrap_err().to_string();
    assert!(
        message.contains("bad.mcap") && message.contains("ur5_copy.urdf"),
        "{message}"
    );
}
