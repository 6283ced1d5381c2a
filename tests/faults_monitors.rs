//! The safety monitors of issue 14 (`src/node/monitor.rs`, docs/fault-model.md "Safety
//! monitors"): the torque-rate limit stops the paper's unfiltered law long before the error limit
//! did (114.8 s), identically in `halc sim` and `halc launch --fast`, with torque off, a
//! `SAFETY_MONITOR` event and exit 1; sustained saturation and the parameter-norm bound stop a run
//! when their limits are passed; the filtered experiment is untouched (its bits are checked by
//! the paper tests).

use std::path::PathBuf;

use crate::faults_support::*;
use halc::config::Config;
use halc::experiment::Experiment;
use halc::fault::FaultKind;
use halc::record::EventCode;
use halc::sim::{run_sim, SimCycle};

fn repo_config(name: &str) -> Config {
    Config::load(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(name),
    )
    .unwrap()
}

#[test]
fn the_unfiltered_law_is_stopped_by_the_torque_rate_monitor_before_40_s_in_sim_and_launch_fast() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = repo_config("paper-unfiltered.toml");
    config.robot.name = unique_robot("rate");
    config.run.duration_s = 40.0;
    let cfg = write(dir.path(), "unfiltered-in", &config);
    // Summaries equal bit for bit (asserted inside), both stopped by the same monitor.
    let run = sim_and_launch_fast(dir.path(), &cfg, "unfiltered");
    assert_eq!(run.codes, (Some(1), Some(1)), "{}", run.launch.output());
    let fault = &run.json.1["fault"];
    assert_eq!(fault["kind"], "torque_rate", "{fault}");
    let t_s = fault["t_s"].as_f64().unwrap();
    assert!((5.0..40.0).contains(&t_s), "stopped at {t_s} s");
    let message = fault["message"].as_str().unwrap();
    assert!(
        message.contains("beyond its rate limit 5000 Nm/s (safety.torque_rate_limit_nm_s)"),
        "{message}"
    );
    let log = complete_log(&controller_log(dir.path(), "unfiltered"));
    find_event(&log, EventCode::SafetyMonitor, "torque changed at");
    // The run ended with torque off, sent after the tripped cycle.
    find_event(&log, EventCode::Other, "torque-off sent");
}

fn sim_fault(config: &Config) -> (FaultKind, f64, String) {
    let experiment = Experiment::new(config).unwrap();
    let out = run_sim(&experiment, &mut |_: &SimCycle<'_>| {}).unwrap();
    let fault = out.fault.expect("the run should be stopped");
    (fault.kind(), fault.t_s, fault.stop.to_string())
}

#[test]
fn a_torque_limit_below_what_the_arm_needs_trips_sustained_saturation_after_its_limit() {
    let mut config = Config::paper_default();
    config.run.duration_s = 10.0;
    // Joint 2 needs more than 0.2 Nm on the trajectory: clamped from early on.
    config.controller.torque_limit_nm = vec![50.0, 0.2];
    config.safety.saturation_limit_s = 0.25;
    let (kind, t_s, message) = sim_fault(&config);
    assert_eq!(kind, FaultKind::SustainedSaturation, "{message}");
    assert!(
        message.contains("joint 1's command has been clamped"),
        "{message}"
    );
    assert!(t_s >= 0.25, "{t_s}");
    // Relaxed, the same run is stopped by the error limit or not at all, later.
    config.safety.saturation_limit_s = 1e6;
    let experiment = Experiment::new(&config).unwrap();
    let out = run_sim(&experiment, &mut |_: &SimCycle<'_>| {}).unwrap();
    if let Some(f) = out.fault {
        assert_ne!(f.kind(), FaultKind::SustainedSaturation);
        assert!(f.t_s > t_s);
    }
}

#[test]
fn the_parameter_norm_bound_stops_the_run_once_the_estimate_passes_it() {
    let mut config = Config::paper_default();
    config.run.duration_s = 60.0;
    // |theta_hat| grows from 0.05 to about 0.12 over the paper run.
    config.safety.theta_norm_limit = Some(0.1);
    let (kind, t_s, message) = sim_fault(&config);
    assert_eq!(kind, FaultKind::ParameterNorm, "{message}");
    assert!((1.0..60.0).contains(&t_s), "{t_s}");
    assert!(
        message.contains("beyond its limit 0.1 (safety.theta_norm_limit)"),
        "{message}"
    );
}

#[test]
fn the_shipped_configs_run_to_their_end_with_the_default_monitors() {
    for name in ["paper.toml", "ur5.toml", "panda.toml"] {
        let mut config = repo_config(name);
        config.run.duration_s = config.run.duration_s.min(40.0);
        let experiment = Experiment::new(&config).unwrap();
        let out = run_sim(&experiment, &mut |_: &SimCycle<'_>| {}).unwrap();
        assert!(out.fault.is_none(), "{name}: {:?}", out.fault);
    }
}
