//! Arms of 1 and 8 joints (issue 13: every n from 1 to `MAX_DOF` is an arm like any other)
//! through every tool, from the test-only fixtures `tests/fixtures/pendulum.toml` (one joint)
//! and `tests/fixtures/eight_joint_arm.toml` (eight, the contract's maximum): `check-config`,
//! `halc sim` against `launch --fast` record by record, a real-time `launch` with the same
//! summary, `halc run` against a separate free-running `plant-sim`, replay of both logs bit for
//! bit, `report`, `plot` (one panel per joint), `compare` and `conformance`. The runs are short
//! (2 s): what is checked is that nothing assumes a joint count, not the tracking.

use std::path::{Path, PathBuf};

use halc::config::{Config, PlantClock};
use halc::experiment::Experiment;
use halc::record::{ControllerCycleRecord, MAX_PARAMS};
use halc::sim::{run_sim, SimCycle};
use halc_tools::plot::joint_figure_size;

use crate::faults_support::{
    complete_log, controller_log, halc_cmd, halc_stdout, make_robust, plant_log,
    sim_and_launch_fast, spawn_launch, spawn_plant, spawn_run, unique_robot, write, Proc, SOON,
};
use crate::support::assert_records_equal;

/// Duration of every run [s].
const DURATION_S: f64 = 2.0;
const CYCLES: u64 = 2_000;

/// A test-only fixture of `tests/fixtures/`.
struct Arm {
    /// The config's file name.
    file: &'static str,
    /// The URDF's movable joints, in the chain's order.
    joints: Vec<String>,
    /// Its base parameters (`halc model inspect`).
    params: usize,
}

fn pendulum() -> Arm {
    Arm {
        file: "pendulum.toml",
        joints: vec!["swing".to_owned()],
        params: 3,
    }
}

fn eight_joint_arm() -> Arm {
    Arm {
        file: "eight_joint_arm.toml",
        joints: (1..=8).map(|i| format!("joint{i}")).collect(),
        params: 50,
    }
}

fn fixture_path(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(file)
}

/// The fixture, made robust for a loaded 2-core machine (normal scheduling, no memory locking,
/// no deadline-miss stop, timeouts far above any stall: none of it changes the numbers).
fn robust(file: &str, robot: &str) -> Config {
    let mut c = make_robust(Config::load(&fixture_path(file)).unwrap(), robot);
    c.run.duration_s = DURATION_S;
    c
}

fn run_to_end(mut proc: Proc) -> Proc {
    let status = proc.wait(SOON);
    assert!(
        status.success(),
        "{}: {status}\n{}",
        proc.name,
        proc.output()
    );
    proc
}

/// PNG width and height from the IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    assert_eq!(&bytes[12..16], b"IHDR", "{}", path.display());
    (be(16), be(20))
}

fn through_every_tool(arm: &Arm) {
    let dof = arm.joints.len();
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let stem = arm.file.trim_end_matches(".toml");

    // check-config of the fixture as shipped: its URDF path is relative to the config file.
    let resolved = halc_stdout(&["check-config", "--config"], &fixture_path(arm.file));
    assert!(resolved.contains("model = \"urdf\""), "{resolved}");
    for name in &arm.joints {
        assert!(resolved.contains(&format!("name = \"{name}\"")), "{name}");
    }

    // sim == launch --fast: the summaries (sim_and_launch_fast) and every record.
    let config = robust(arm.file, &unique_robot(stem));
    let cfg = write(dir, &format!("{stem}-in"), &config);
    let run = sim_and_launch_fast(dir, &cfg, stem);
    assert_eq!(
        run.codes,
        (Some(0), Some(0)),
        "{}\n{}",
        run.sim.output(),
        run.launch.output()
    );
    let sim_json = &run.json.0;
    assert_eq!(sim_json["cycles"], CYCLES);
    assert_eq!(sim_json["joints"].as_array().unwrap().len(), dof);
    let n_params = sim_json["theta_hat"].as_array().unwrap().len();
    assert_eq!(n_params, arm.params);
    assert!(n_params <= MAX_PARAMS);
    let experiment = Experiment::new(&Config::load(&cfg).unwrap()).unwrap();
    let mut sim_records: Vec<ControllerCycleRecord> = Vec::new();
    let outcome = run_sim(&experiment, &mut |c: &SimCycle<'_>| {
        sim_records.push(*c.record())
    })
    .unwrap();
    assert!(outcome.fault.is_none());
    let log_path = controller_log(dir, stem);
    let log = complete_log(&log_path);
    assert_eq!((log.layout().dof, log.layout().n_params), (dof, n_params));
    assert_records_equal(
        "launch --fast vs sim",
        &log.controller_cycles().unwrap(),
        &sim_records,
    );
    let plant_path = plant_log(dir, stem);
    assert_eq!(complete_log(&plant_path).layout().dof, dof);

    // Replay of both logs, bit for bit.
    let replayed = halc_stdout(&["replay"], &log_path);
    assert!(
        replayed.contains(&format!("{CYCLES} cycles identical")),
        "{replayed}"
    );
    let resimulated = halc_stdout(&["replay", "--plant"], &plant_path);
    assert!(
        resimulated.contains("re-simulated identically"),
        "{resimulated}"
    );

    // Report: one section per joint, by name.
    let report: serde_json::Value =
        serde_json::from_str(&halc_stdout(&["report", "--json"], &log_path)).unwrap();
    let names: Vec<&str> = report["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, arm.joints);
    let text = halc_stdout(&["report"], &log_path);
    for name in &arm.joints {
        assert!(text.contains(name.as_str()), "{name} in\n{text}");
    }

    // Plot: one panel per joint, titled with the joint's name; the figure grows with the rows.
    let plots = dir.join("plots");
    let mut cmd = halc_cmd(&["plot", "--out"]);
    cmd.arg(&plots).arg(&log_path);
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for stem in [
        "fig2_desired_trajectory",
        "fig3_position_error",
        "fig5_pd_input",
    ] {
        assert_eq!(
            png_size(&plots.join(format!("{stem}.png"))),
            joint_figure_size(dof),
            "{stem}"
        );
        let svg = std::fs::read_to_string(plots.join(format!("{stem}.svg"))).unwrap();
        for name in &arm.joints {
            // plotters writes a text element's content on a line of its own.
            let title = format!(">\n{name}\n</text>");
            assert_eq!(svg.matches(&title).count(), 1, "{stem}: {name}");
        }
    }

    // Compare: every controller, every joint.
    let compared = dir.join("compare");
    let mut cmd = halc_cmd(&["compare", "--json", "--out"]);
    cmd.arg(&compared).arg("--config").arg(&cfg);
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = table["controllers"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for row in rows {
        let names: Vec<&str> = row["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["name"].as_str().unwrap())
            .collect();
        assert_eq!(names, arm.joints, "{}", row["controller"]);
        // The model-free laws may hit the error limit on the heavy 8-joint arm (gravity alone
        // is 41 Nm at its shoulder); the model-based ones may not.
        if ["adaptive", "hybrid"].contains(&row["controller"].as_str().unwrap()) {
            assert!(row["fault"].is_null(), "{row}");
        }
    }
    assert_eq!(
        png_size(&compared.join("compare_error_envelope.png")),
        joint_figure_size(dof)
    );

    // A real-time launch (lockstep plant): the numbers of `halc sim`.
    let rt_stem = format!("{stem}-rt");
    let rt = run_to_end(spawn_launch(dir, &cfg, &rt_stem, &["--json"]));
    let rt_json: serde_json::Value = serde_json::from_str(&rt.stdout()).unwrap();
    for key in ["cycles", "fault", "joints", "theta_hat"] {
        assert_eq!(rt_json[key], sim_json[key], "real-time launch: `{key}`");
    }

    // Conformance of plant-sim serving the arm.
    let mut plant = spawn_plant(dir, &cfg, &format!("{stem}-conf"), &["--no-record"]);
    let mut cmd = halc_cmd(&[
        "conformance",
        "--cycles",
        "300",
        "--timeout",
        "60",
        "--robot",
    ]);
    cmd.arg(&config.robot.name);
    let out = cmd.output().unwrap();
    plant.signal(libc::SIGTERM);
    plant.wait(SOON);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{table}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(table.contains(&format!("dof {dof}")), "{table}");

    // `halc run` against a free-running plant-sim of its own.
    let mut free = config.clone();
    free.plant.clock = PlantClock::Realtime;
    let free_cfg = write(dir, &format!("{stem}-free"), &free);
    let free_stem = format!("{stem}-free");
    let mut plant = spawn_plant(dir, &free_cfg, &free_stem, &[]);
    let run = spawn_run(dir, &free_cfg, &free_stem, &[]);
    run_to_end(run);
    plant.signal(libc::SIGTERM);
    let status = plant.wait(SOON);
    assert!(status.success(), "{status}\n{}", plant.output());
    let log = complete_log(&controller_log(dir, &free_stem));
    assert_eq!(log.layout().dof, dof);
    assert!(log.controller_cycles().unwrap().len() as u64 >= CYCLES / 2);
    assert_eq!(complete_log(&plant_log(dir, &free_stem)).layout().dof, dof);
}

#[test]
fn the_one_joint_arm_runs_through_every_tool() {
    through_every_tool(&pendulum());
}

#[test]
fn the_eight_joint_arm_runs_through_every_tool() {
    through_every_tool(&eight_joint_arm());
}

/// Eight joints is the most a chain, the contract and the logs hold: a ninth is refused when
/// the config is loaded, naming the count.
#[test]
fn a_nine_joint_urdf_is_refused_at_config_time_naming_its_joint_count() {
    let dir = tempfile::tempdir().unwrap();
    let arms = fixture_path("arms");
    let urdf = std::fs::read_to_string(arms.join("eight_joint_arm.urdf"))
        .unwrap()
        .replace(
            r#"<joint name="tool_joint" type="fixed">"#,
            r#"<joint name="joint9" type="revolute">
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="5" velocity="3.5"/>"#,
        )
        .replace(
            r#"<link name="tool"/>"#,
            r#"<link name="tool">
    <inertial>
      <mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>"#,
        );
    let nine = dir.path().join("nine.urdf");
    std::fs::write(&nine, urdf).unwrap();
    let toml = std::fs::read_to_string(fixture_path("eight_joint_arm.toml"))
        .unwrap()
        .replace("arms/eight_joint_arm.urdf", &nine.display().to_string());
    let path = dir.path().join("nine.toml");
    std::fs::write(&path, toml).unwrap();
    let message = Config::load(&path).unwrap_err().to_string();
    assert!(
        message.contains("robot.urdf.file") && message.contains("1 to 8 joints, not 9"),
        "{message}"
    );
}
