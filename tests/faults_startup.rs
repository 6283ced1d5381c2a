//! Activation while the arm is not at `q_d(0)` (issue 7, row 8): with `safety.startup =
//! "refuse"` the run does not start and nothing but torque-off reaches the drive; with
//! `"move-to-start"` the arm is moved along a quintic under PD first, with no jump: the torque
//! stays bounded and changes smoothly, also into tracking. `halc sim` runs the same cycle, so
//! it takes either start-up path exactly as `halc launch --fast` does.

use crate::faults_support::*;
use crate::support::assert_records_equal;
use halc::config::{Config, StartupPolicy};
use halc::contract::StatusWord;
use halc::experiment::Experiment;
use halc::model::ArmDynamics as _;
use halc::record::{cycle_flags, ControllerCycleRecord, EventCode};
use halc::sim::{run_sim, SimCycle};

/// The plant starts here, 0.6 rad and 0.5 rad away from `q_d(0) = (0, 0)`.
const Q0: [f64; 2] = [0.6, -0.5];

fn away_from_start(robot: &str, startup: StartupPolicy) -> Config {
    let mut c = robust_config(robot);
    c.plant.q0_rad = Q0.to_vec();
    c.safety.startup = startup;
    c.safety.move_time_s = 2.0;
    c.run.duration_s = 2.0;
    c
}

#[test]
fn refuse_stops_before_enabling_with_a_message_and_only_torque_off_reaches_the_plant() {
    let dir = tempfile::tempdir().unwrap();
    let config = away_from_start(&unique_robot("refuse"), StartupPolicy::Refuse);
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, "rf", &["--fast"]);
    let status_code = launch.wait(SOON).code();
    assert_eq!(status_code, Some(1), "{}", launch.output());
    let err = launch.stderr();
    let expected = "error: the arm is not at the trajectory's start: joint 0 is at 0.6000 rad, \
                    q_d(0) = 0.0000 rad (tolerance 0.01 rad; set safety.startup = \
                    \"move-to-start\" to move there first)";
    assert!(err.contains(expected), "{err}");

    let controller = complete_log(&controller_log(dir.path(), "rf"));
    // Only the refused cycle 0 (its state, flag FAULT, no command), then the torque-off.
    let records = controller.controller_cycles().unwrap();
    assert_eq!(records.len(), 1);
    assert_ne!(records[0].flags & halc::record::cycle_flags::FAULT, 0);
    assert_eq!(records[0].command_seq, 0);
    let off = controller
        .final_command()
        .expect("the torque-off is recorded");
    assert_eq!(
        off.mode,
        halc::contract::CommandMode::TorqueOff.code() as u8
    );
    assert_eq!(off.command_seq, 1);
    find_event(
        &controller,
        EventCode::ControlFault,
        "the arm is not at the trajectory's start",
    );
    let plant = complete_log(&plant_log(dir.path(), "rf"));
    let summary = plant_summary(&plant);
    assert_eq!(summary["commands"], 1, "only the torque-off");
    for r in plant.plant_cycles().unwrap() {
        assert_eq!(&r.tau_applied[..2], &[0.0, 0.0], "seq {}", r.seq);
        assert!(
            r.status.intersects(StatusWord::DISABLED),
            "never enabled (seq {})",
            r.seq
        );
        assert_eq!(&r.q[..2], &Q0, "the braked arm did not move");
    }
}

/// Peak |tau| [Nm] and peak |tau(k) - tau(k-1)| [Nm] over `records`.
fn peaks(records: &[ControllerCycleRecord]) -> (f64, f64) {
    let peak = records
        .iter()
        .flat_map(|r| r.tau[..2].iter())
        .fold(0.0_f64, |m, t| m.max(t.abs()));
    let jump = records
        .windows(2)
        .flat_map(|w| (0..2).map(move |j| (w[1].tau[j] - w[0].tau[j]).abs()))
        .fold(0.0_f64, f64::max);
    (peak, jump)
}

/// Runs the move-to-start case and returns (approach records, first tracking records).
fn move_to_start(
    tag: &str,
    edit: impl FnOnce(&mut Config),
) -> (Vec<ControllerCycleRecord>, Vec<ControllerCycleRecord>) {
    let dir = tempfile::tempdir().unwrap();
    let mut config = away_from_start(&unique_robot(tag), StartupPolicy::MoveToStart);
    edit(&mut config);
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, tag, &["--fast", "--json"]);
    assert_eq!(launch.wait(SOON).code(), Some(0), "{}", launch.output());
    let json: serde_json::Value = serde_json::from_str(&launch.stdout()).unwrap();
    assert_eq!(json["stop"]["kind"], "completed");
    assert_eq!(
        json["cycles"], 2_000,
        "the whole duration is tracked after the move"
    );

    let log = complete_log(&controller_log(dir.path(), tag));
    let records = log.controller_cycles().unwrap();
    let (approach, tracking): (Vec<&ControllerCycleRecord>, Vec<&ControllerCycleRecord>) = records
        .iter()
        .partition(|r| r.flags & cycle_flags::APPROACH != 0);
    assert_eq!(approach.len(), 2_000, "move_time_s = 2 s at 1 kHz");
    assert_eq!(tracking.len(), 2_000);
    assert_eq!(
        approach.last().unwrap().cycle + 1,
        tracking[0].cycle,
        "tracking follows at once"
    );
    assert_eq!(&approach[0].q[..2], &Q0);
    assert_eq!(
        &approach[0].q_d[..2],
        &Q0,
        "the move starts where the arm is"
    );
    let end = approach.last().unwrap();
    assert!(
        end.qd_d[..2].iter().all(|v| v.abs() < 1e-4),
        "the reference ends at rest: {:?}",
        &end.qd_d[..2]
    );
    assert!(end.q_d[..2].iter().all(|v| v.abs() < 1e-6), "at q_d(0)");
    (
        approach.into_iter().copied().collect(),
        tracking.into_iter().copied().collect(),
    )
}

// Bounds: the arm's gravity torque is at most (m1 lc1 + m2 l1 + m2 lc2) g = 1.57 Nm on joint 1;
// a quintic move of 0.6 rad in 2 s needs at most 0.6 * 5.77 / 4 = 0.87 rad/s^2, well under 0.1 Nm
// on this light arm. Measured with the paper gains and theta_hat0 = 0 (pure PD): peak |tau|
// 1.61 Nm, largest change between two cycles 0.057 Nm (at activation, while the released arm
// starts to sag and the PD torque builds up over some 30 ms); with theta_hat0 = theta 1.62 Nm and
// 0.0004 Nm. The bounds leave a margin and still catch a jump: a step to the PD torque of the
// full 0.6 rad offset would be K alpha 0.6 = 5.4 Nm.
const PEAK_TAU_NM: f64 = 3.0;
const MAX_STEP_NM: f64 = 0.15;

#[test]
fn move_to_start_approaches_along_a_quintic_with_bounded_torque_and_no_jump_into_tracking() {
    let (approach, tracking) = move_to_start("mts", |_| {});
    let (peak, jump) = peaks(&approach);
    let end_error = approach.last().unwrap().error[..2]
        .iter()
        .fold(0.0_f64, |m, e| m.max(e.abs()));
    println!(
        "approach (PD, theta_hat0 = 0): peak |tau| {peak:.3} Nm, largest step {jump:.4} Nm, \
         |q - q_d| at the end {end_error:.3} rad"
    );
    assert!(
        peak < PEAK_TAU_NM,
        "peak |tau| {peak} Nm during the approach"
    );
    assert!(
        jump < MAX_STEP_NM,
        "torque step {jump} Nm between two approach cycles"
    );
    assert_eq!(
        approach[0].tau[..2]
            .iter()
            .fold(0.0_f64, |m, t| m.max(t.abs())),
        0.0,
        "no torque at activation: the arm is on the reference at rest"
    );
    // Into tracking: the last approach cycle and the first 100 tracking cycles, no jump either.
    let mut joined = vec![*approach.last().unwrap()];
    joined.extend_from_slice(&tracking[..100]);
    let (peak_t, jump_t) = peaks(&joined);
    println!("first 100 tracking cycles: peak |tau| {peak_t:.3} Nm, largest step {jump_t:.4} Nm");
    assert!(peak_t < PEAK_TAU_NM);
    assert!(
        jump_t < MAX_STEP_NM,
        "torque step {jump_t} Nm into tracking"
    );
    // PD alone sags under gravity but ends near the start.
    assert!(
        end_error < 0.3,
        "|q - q_d| = {end_error} rad after the move"
    );
}

#[test]
fn move_to_start_with_a_model_estimate_compensates_gravity_during_the_approach() {
    let mut pd_end = 0.0;
    let (pd, _) = move_to_start("mts-pd", |_| {});
    for r in &pd[pd.len() - 100..] {
        pd_end = r.error[..2].iter().fold(pd_end, |m: f64, e| m.max(e.abs()));
    }
    let (model, _) = move_to_start("mts-th", |c: &mut Config| {
        // theta_hat0 = the true parameters: the approach's model term is then exact gravity.
        let theta = Experiment::new(c).unwrap().plant_model().true_parameters();
        c.controller.theta_hat0.copy_from_slice(&theta);
    });
    let mut model_end = 0.0;
    for r in &model[model.len() - 100..] {
        model_end = r.error[..2]
            .iter()
            .fold(model_end, |m: f64, e| m.max(e.abs()));
    }
    let (peak, jump) = peaks(&model);
    println!(
        "end-of-approach |q - q_d|: PD only {pd_end:.4} rad, with theta_hat0 = theta \
         {model_end:.5} rad; peak |tau| {peak:.3} Nm, largest step {jump:.4} Nm"
    );
    assert!(peak < PEAK_TAU_NM && jump < MAX_STEP_NM);
    assert!(
        model_end < pd_end / 10.0,
        "the model term removes the gravity sag: {model_end} vs {pd_end} rad"
    );
    assert!(
        model.iter().any(|r| r.u_a[0] != 0.0),
        "the model term is recorded as u_a"
    );
}

#[test]
fn halc_sim_moves_to_the_start_exactly_as_launch_fast_does_cycle_by_cycle() {
    let dir = tempfile::tempdir().unwrap();
    let config = away_from_start(&unique_robot("sim-mts"), StartupPolicy::MoveToStart);
    let cfg = write(dir.path(), "cfg", &config);
    let run = sim_and_launch_fast(dir.path(), &cfg, "mts");
    assert_eq!(
        run.codes,
        (Some(0), Some(0)),
        "{}\n{}",
        run.sim.output(),
        run.launch.output()
    );
    assert_eq!(run.json.0["cycles"], 2_000);
    assert!(run.json.0["fault"].is_null());

    // Record by record: the controller log against what the in-process run's observer sees.
    let mut sim = Vec::new();
    let out = run_sim(&Experiment::new(&config).unwrap(), &mut |c: &SimCycle<
        '_,
    >| {
        sim.push(*c.record())
    })
    .unwrap();
    assert!(out.fault.is_none());
    let approach = sim
        .iter()
        .filter(|r| r.flags & cycle_flags::APPROACH != 0)
        .count();
    assert_eq!((approach, sim.len()), (2_000, 4_000));
    let log = complete_log(&controller_log(dir.path(), "mts"));
    assert_records_equal(
        "launch --fast vs sim, move to start",
        &log.controller_cycles().unwrap(),
        &sim,
    );
}

#[test]
fn with_refuse_halc_sim_refuses_with_the_message_and_exit_code_of_launch_fast() {
    let dir = tempfile::tempdir().unwrap();
    let config = away_from_start(&unique_robot("sim-refuse"), StartupPolicy::Refuse);
    let cfg = write(dir.path(), "cfg", &config);
    let run = sim_and_launch_fast(dir.path(), &cfg, "rf");
    assert_eq!(
        run.codes,
        (Some(1), Some(1)),
        "{}\n{}",
        run.sim.output(),
        run.launch.output()
    );
    let fault = &run.json.0["fault"];
    assert_eq!(fault["kind"], "not_at_start");
    assert_eq!(
        (fault["t_s"].as_f64(), run.json.0["cycles"].as_u64()),
        (Some(0.0), Some(0))
    );
    let message = fault["message"].as_str().unwrap();
    assert_eq!(run.json.1["stop"]["message"], message);
    assert!(
        message.starts_with("the arm is not at the trajectory's start: joint 0 is at 0.6000 rad"),
        "{message}"
    );
    let (sim_err, launch_err) = (run.sim.stderr(), run.launch.stderr());
    assert!(
        launch_err.contains(&format!("error: {message}")),
        "{launch_err}"
    );
    assert!(
        sim_err.contains(&format!("fault: not_at_start at t = 0.000 s: {message}")),
        "{sim_err}"
    );
}
