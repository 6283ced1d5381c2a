//! Two real processes (plant-sim + controller over iceoryx2, lockstep, `--fast`) give results
//! bit-identical to the in-process `halc sim`, which runs the same control cycle against the
//! same simulated arm: the IPC layer changes neither the numerics nor the records.

use std::time::Duration;

use crate::support::*;
use halc::config::Config;
use halc::experiment::Experiment;
use halc::model::ArmState;
use halc::record::{ControllerCycleRecord, LogReader};
use halc::sim::{run_sim, SimCycle};

#[test]
fn a_two_process_lockstep_run_is_bit_identical_to_the_in_process_sim() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("lockstep");
    let duration_s = 10.0;
    let config_path = write_config(dir.path(), "cfg", &robot, |c| c.run.duration_s = duration_s);

    let mut cmd = halc();
    cmd.args(["launch", "--fast", "--json", "--log-name", "eq", "--config"])
        .arg(&config_path)
        .arg("--out-dir")
        .arg(dir.path());
    let out = output_within(cmd, Duration::from_secs(240));
    assert_exit(&out, 0);
    let launched = json_stdout(&out);

    // The same experiment in-process, keeping every cycle.
    let config = Config::load(&config_path).unwrap();
    let experiment = Experiment::new(&config).unwrap();
    let mut cycles: Vec<(ArmState, ControllerCycleRecord)> = Vec::new();
    let outcome = run_sim(&experiment, &mut |c: &SimCycle<'_>| {
        cycles.push((c.plant.clone(), *c.record()))
    })
    .unwrap();
    assert!(outcome.fault.is_none());
    assert_eq!(cycles.len(), 10_000);

    // Summary: every key of the sim summary equals the launched one.
    let sim_json = serde_json::to_value(&outcome.summary).unwrap();
    for (key, value) in sim_json.as_object().unwrap() {
        if key == "theta_true" {
            // Only the sim knows the plant's truth; a controller reports none.
            assert_eq!(launched[key], serde_json::json!([]));
            continue;
        }
        assert_eq!(&launched[key], value, "summary key `{key}` differs");
    }
    assert_eq!(launched["timing"]["cycles"], 10_000);
    assert_eq!(launched["record_drops"], 0);

    // Controller log: the state it received and the torque it sent, bit for bit.
    let log = LogReader::open(dir.path().join("eq-controller.mcap")).unwrap();
    assert!(log.report().complete, "{:?}", log.report().warnings);
    let records = log.controller_cycles().unwrap();
    // Every field but the loop timing, bit for bit: the state received, the torque sent, the
    // law's terms, the sequence numbers and the flags.
    let sim_records: Vec<ControllerCycleRecord> = cycles.iter().map(|(_, r)| *r).collect();
    assert_records_equal("launch --fast vs sim", &records, &sim_records);
    for (r, (state, _)) in records.iter().zip(&cycles) {
        assert_eq!(r.state_seq, r.cycle, "state k answers command k - 1");
        for j in 0..2 {
            assert_eq!(
                r.q[j].to_bits(),
                state.q[j].to_bits(),
                "q[{j}] at {}",
                r.cycle
            );
            assert_eq!(
                r.qd[j].to_bits(),
                state.qd[j].to_bits(),
                "qd[{j}] at {}",
                r.cycle
            );
        }
    }

    // Plant log: the true states it integrated are the sim's states (state 0, the initial one,
    // is announced before any command and has no cycle record).
    let plant = LogReader::open(dir.path().join("eq-plant.mcap")).unwrap();
    let states = plant.plant_cycles().unwrap();
    assert!(
        states.len() >= cycles.len(),
        "{} plant records",
        states.len()
    );
    for (k, (state, _)) in cycles.iter().enumerate().skip(1) {
        let p = states
            .iter()
            .find(|p| p.seq == k as u64)
            .unwrap_or_else(|| panic!("no plant record with seq {k}"));
        for j in 0..2 {
            assert_eq!(
                p.q[j].to_bits(),
                state.q[j].to_bits(),
                "plant q[{j}] at {k}"
            );
        }
    }
}
