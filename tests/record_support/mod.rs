//! Shared helpers of the `record_*` integration tests: deterministic sample records full of
//! awkward doubles, and a writer set-up.
#![allow(dead_code)]

use halc::contract::StatusWord;
use halc::record::{
    cycle_flags, ControllerCycleRecord, LogLayout, PlantCycleRecord, RecorderOptions, RunMetadata,
};
use rand::{Rng, SeedableRng};

pub const CONFIG_TOML: &str = "[run]\nperiod_us = 1000\n# résumé of the config\n";

/// A double that is hard to round-trip: random bits (NaN payloads, subnormals, -0.0, inf).
pub fn nasty(rng: &mut impl Rng) -> f64 {
    match rng.gen_range(0..6) {
        0 => f64::from_bits(rng.gen()),
        1 => -0.0,
        2 => f64::from_bits(rng.gen_range(1..(1u64 << 52))), // subnormal
        3 => [f64::INFINITY, f64::NEG_INFINITY, f64::NAN][rng.gen_range(0..3)],
        _ => rng.gen_range(-10.0..10.0),
    }
}

fn fill(rng: &mut impl Rng, a: &mut [f64]) {
    for x in a {
        *x = nasty(rng);
    }
}

/// Controller cycle `k` of a run with `dof` joints and `n_params` parameters, stamped around
/// `t0_ns + k ms`.
pub fn controller_record(
    rng: &mut impl Rng,
    k: u64,
    dof: usize,
    n_params: usize,
    t0_ns: u64,
) -> ControllerCycleRecord {
    let mut r = ControllerCycleRecord::zeroed(dof, n_params);
    r.cycle = k;
    r.state_seq = k + 1;
    r.state_stamp_ns = (t0_ns + k * 1_000_000).saturating_sub(20_000);
    r.state_status = StatusWord::from_bits(rng.gen());
    r.command_seq = k + 7;
    r.answers_seq = k + 1;
    r.mode = rng.gen();
    r.saturated_mask = rng.gen();
    r.slot_start_ns = t0_ns + k * 1_000_000;
    r.lateness_ns = rng.gen_range(-1000..100_000);
    r.wake_ns = r.slot_start_ns.wrapping_add_signed(r.lateness_ns);
    r.compute_ns = rng.gen_range(0..50_000);
    r.publish_ns = r.wake_ns + r.compute_ns;
    r.command_stamp_ns = r.publish_ns;
    r.flags = rng.gen::<u32>() & (cycle_flags::LATE | cycle_flags::STALE | cycle_flags::SATURATED);
    // Consecutive cycle numbers: no slots were skipped before them (a non-zero value would
    // tell the reader those cycle numbers were skipped on purpose).
    r.skipped_before = 0;
    fill(rng, &mut r.q[..dof]);
    fill(rng, &mut r.qd[..dof]);
    fill(rng, &mut r.tau[..dof]);
    fill(rng, &mut r.u_a[..dof]);
    fill(rng, &mut r.u_l[..dof]);
    fill(rng, &mut r.u_pd[..dof]);
    fill(rng, &mut r.q_d[..dof]);
    fill(rng, &mut r.qd_d[..dof]);
    fill(rng, &mut r.qdd_d[..dof]);
    fill(rng, &mut r.error[..dof]);
    fill(rng, &mut r.s[..dof]);
    fill(rng, &mut r.theta_hat[..n_params]);
    if r.flags & cycle_flags::STALE != 0 {
        // A stale cycle computed and sent nothing: its command and controller-state fields
        // are zero and not written to the log (as `ControlCycle::stale` makes them).
        let mut stale = ControllerCycleRecord::zeroed(dof, n_params);
        stale.cycle = r.cycle;
        stale.state_seq = r.state_seq;
        stale.state_stamp_ns = r.state_stamp_ns;
        stale.state_status = r.state_status;
        stale.q = r.q;
        stale.qd = r.qd;
        stale.slot_start_ns = r.slot_start_ns;
        stale.wake_ns = r.wake_ns;
        stale.publish_ns = r.publish_ns;
        stale.lateness_ns = r.lateness_ns;
        stale.compute_ns = r.compute_ns;
        stale.flags = r.flags;
        return stale;
    }
    r
}

/// Plant step `k`.
pub fn plant_record(rng: &mut impl Rng, k: u64, dof: usize, t0_ns: u64) -> PlantCycleRecord {
    let mut r = PlantCycleRecord::zeroed(dof);
    r.seq = k;
    r.stamp_ns = t0_ns + k * 1_000_000;
    r.wake_ns = r.stamp_ns.saturating_sub(3_000);
    r.lateness_ns = rng.gen_range(0..10_000);
    r.command_seq = k.saturating_sub(1);
    r.fresh_command = rng.gen();
    r.clock_mode = rng.gen_range(0..2);
    r.status = StatusWord::from_bits(rng.gen());
    fill(rng, &mut r.q[..dof]);
    fill(rng, &mut r.qd[..dof]);
    fill(rng, &mut r.tau_applied[..dof]);
    // A fieldbus drive's words on some periods (a log has them on every period or none; the
    // codec and the reader handle each period alike).
    r.has_fieldbus = rng.gen();
    if r.has_fieldbus {
        let f = &mut r.fieldbus;
        f.working_counter = rng.gen_range(0..=3 * dof as u32);
        f.expected_working_counter = 3 * dof as u32;
        f.round_trip_ns = rng.gen_range(0..1_000_000);
        for i in 0..dof {
            f.controlword[i] = rng.gen();
            f.target_torque[i] = rng.gen_range(-3000..=3000);
            f.statusword[i] = rng.gen();
            f.error_code[i] = rng.gen();
            f.position_counts[i] = rng.gen();
            f.velocity_counts_s[i] = rng.gen();
            f.torque_actual[i] = rng.gen_range(-3000..=3000);
            f.al_status[i] = rng.gen_range(1..=8);
        }
    }
    r
}

pub fn rng(seed: u64) -> rand::rngs::StdRng {
    rand::rngs::StdRng::seed_from_u64(seed)
}

pub fn meta(dof: usize, n_params: usize) -> RunMetadata {
    let mut m = RunMetadata::new(
        CONFIG_TOML.to_string(),
        LogLayout::new(dof, n_params).expect("valid layout"),
    );
    m.rt_obtained_json = r#"{"policy":"SCHED_FIFO","priority":80}"#.to_string();
    m.git_revision = Some("abc1234".to_string());
    m.extra.insert("run_id".to_string(), "test".to_string());
    m
}

pub fn options(ring_capacity: usize) -> RecorderOptions {
    RecorderOptions {
        ring_capacity,
        ..Default::default()
    }
}

/// Pushes until accepted (for tests that must not drop), yielding to the writer.
pub fn push_all<R: halc::record::CycleRecord>(rec: &mut halc::record::Recorder<R>, r: R) {
    while !rec.push(r) {
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
}
