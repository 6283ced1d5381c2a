//! A URDF arm through the whole product (issue 13, first slice): `config/ur5.toml` (6 joints, a
//! payload only the plant knows) runs in `halc sim` and across two processes in
//! `halc launch --fast` with bit-equal summaries, its controller log replays bit-exactly, its
//! cycles allocate nothing, and bad URDF configs are refused naming the key.

use std::path::{Path, PathBuf};

use halc::config::Config;
use halc::experiment::Experiment;
use halc::sim::{run_sim, SimCycle};

use crate::faults_support::{
    complete_log, controller_log, sim_and_launch_fast, unique_robot, write,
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
    let cfg = write(dir.path(), "ur5", &config);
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
    let out = std::process::Command::new(halc_path())
        .arg("replay")
        .arg(&log)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("4000 cycles identical"),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/arms");
    let ur5 = fixtures.join("ur5_robot.urdf");
    let text =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/ur5.toml"))
            .unwrap()
            .replace(
                "../tests/fixtures/arms/ur5_robot.urdf",
                &ur5.display().to_string(),
            );
    let cases: Vec<(String, &str)> =
        vec![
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
            text.replace("k_a = 0.01", "k_a = [0.01, 0.01]"),
            "controller.k_a: must have 36 entries (one per base parameter of ur5_robot.urdf)",
        ),
        (
            // Elbow centred at 1.2 rad with amplitude 0.3 + 0.1: +-3.0 reaches past its +-pi limit.
            text.replace("offset = 1.2\nsin = [0.3, 0.1]", "offset = 2.9\nsin = [0.3, 0.1]"),
            "trajectory.joint[2]: reaches q_d = 3.2",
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
