//! Two real processes (plant-sim + controller over iceoryx2, lockstep, `--fast`) give results
//! bit-identical to the in-process `halc sim`: the IPC layer does not change the numerics.

use std::time::Duration;

use crate::support::*;
use halc::config::Config;
use halc::control::ControlOutput;
use halc::experiment::Experiment;
use halc::model::ArmState;
use halc::record::LogReader;
use halc::sim::{run_sim, SimCycle};

/// A sim cycle kept for comparison after the run.
struct Kept {
    k: u64,
    state: ArmState,
    output: ControlOutput,
}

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
    let mut cycles = Vec::new();
    let outcome = run_sim(experiment.sim_setup().unwrap(), &mut |c: &SimCycle<'_>| {
        cycles.push(Kept {
            k: c.k,
            state: c.state.clone(),
            output: c.output.clone(),
        })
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
    assert_eq!(records.len(), cycles.len());
    for (r, c) in records.iter().zip(&cycles) {
        assert_eq!(r.cycle, c.k);
        for j in 0..2 {
            assert_eq!(
                r.q[j].to_bits(),
                c.state.q[j].to_bits(),
                "q[{j}] at cycle {}",
                c.k
            );
            assert_eq!(
                r.qd[j].to_bits(),
                c.state.qd[j].to_bits(),
                "qd[{j}] at cycle {}",
                c.k
            );
            assert_eq!(
                r.tau[j].to_bits(),
                c.output.u[j].to_bits(),
                "tau[{j}] at cycle {}",
                c.k
            );
            assert_eq!(r.u_a[j].to_bits(), c.output.u_a[j].to_bits());
            assert_eq!(r.u_l[j].to_bits(), c.output.u_l[j].to_bits());
            assert_eq!(r.error[j].to_bits(), c.output.error[j].to_bits());
        }
        assert_eq!(r.state_seq, c.k, "state k answers command k - 1");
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
    for c in cycles.iter().skip(1) {
        let p = states
            .iter()
            .find(|p| p.seq == c.k)
            .unwrap_or_else(|| panic!("no plant record with seq {}", c.k));
        for j in 0..2 {
            assert_eq!(
                p.q[j].to_bits(),
                c.state.q[j].to_bits(),
                "plant q[{j}] at {}",
                c.k
            );
        }
    }
}
