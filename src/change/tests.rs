//! The change model end to end in the in-process closed loop: what is refused, when an accepted
//! change takes effect, and that a trajectory switch is the paper's own segment switch.

use super::*;
use crate::config::Config;
use crate::experiment::Experiment;
use crate::node::ControlCycle;
use crate::sim::{run_sim, run_sim_with_changes, SimCycle, SimOutcome};
use crate::summary::SummaryBuilder;
use crate::trajectory::{SegmentSpec, ShapeSpec, SwitchTime};

fn paper(duration_s: f64) -> Experiment {
    let mut config = Config::paper_default();
    config.run.duration_s = duration_s;
    Experiment::new(&config).unwrap()
}

fn schedule(text: &str) -> ChangeSchedule {
    ChangeSchedule::parse(text, "changes.toml", 1e-3).unwrap()
}

fn request(assignments: &[&str]) -> ChangeRequest {
    ChangeRequest::from_assignments(
        ChangeSource::Ctl,
        assignments,
        SwitchTime::NextPeriodBoundary,
    )
    .unwrap()
}

fn same_run(a: &SimOutcome, b: &SimOutcome) {
    assert_eq!(a.summary, b.summary);
    assert_eq!(a.theta_hat, b.theta_hat);
    assert_eq!(a.final_state, b.final_state);
}

#[test]
fn a_switch_just_before_the_papers_60_s_switch_is_the_paper_run_bit_for_bit() {
    let run_s = 66.0;
    let reference = run_sim(&paper(run_s), &mut |_: &SimCycle<'_>| {}).unwrap();
    // Joint 2 without the paper's switch in the run (its q3 comes only at 100 s, so the memory
    // is sized alike); at 58.5 s a change switches it to q3 at its next 3 s boundary, 60 s.
    let mut config = Config::paper_default();
    config.run.duration_s = run_s;
    config.trajectory.joints[1].segments[1].start_s = 100.0;
    let late = Experiment::new(&config).unwrap();
    let changes = schedule(
        r#"
[[change]]
at_s = 58.5
set = { "trajectory.joint[1].segment" = [{ start_s = 0.0, period_s = 4.0, shape = "paper-q3" }] }
"#,
    );
    let switched = run_sim_with_changes(&late, &changes, &mut |_: &SimCycle<'_>| {}).unwrap();
    same_run(&switched, &reference);
    let applied = &switched.changes[0];
    assert_eq!(
        (applied.applied.t_s, applied.entries[0].switch_at_s),
        (58.5, Some(60.0))
    );
    assert_eq!(applied.source, ChangeSource::ChangesFile);
    let without = run_sim(&late, &mut |_: &SimCycle<'_>| {}).unwrap();
    assert_ne!(
        without.summary, reference.summary,
        "the test can tell the runs apart"
    );
}

#[test]
fn a_gain_change_takes_effect_at_its_cycle_and_not_before() {
    let experiment = paper(8.0);
    let mut plain = Vec::new();
    run_sim(&experiment, &mut |c: &SimCycle<'_>| plain.push(*c.record())).unwrap();
    let mut changed = Vec::new();
    let out = run_sim_with_changes(
        &experiment,
        &schedule("[[change]]\nat_s = 5.0\nset = { \"controller.k\" = [3.5, 3.5] }\n"),
        &mut |c: &SimCycle<'_>| changed.push(*c.record()),
    )
    .unwrap();
    assert_eq!(plain[..5000], changed[..5000]);
    let (before, at) = (&changed[4999], &changed[5000]);
    assert_eq!(before.u_pd[0], -(3.0 * before.s[0]));
    assert_eq!(at.u_pd[0], -(3.5 * at.s[0]));
    assert_ne!(plain[5000].tau, at.tau);
    let entry = &out.changes[0].entries[0];
    assert_eq!(
        (entry.key.as_str(), entry.old.as_str(), entry.new.as_str()),
        ("controller.k", "[3.0, 3.0]", "[3.5, 3.5]")
    );
    assert_eq!(out.changes[0].applied.t_s, 5.0);
}

#[test]
fn every_key_of_a_change_takes_effect_in_the_same_cycle() {
    let experiment = paper(6.0);
    let mut records = Vec::new();
    run_sim_with_changes(
        &experiment,
        &schedule(
            "[[change]]\nat_s = 3.0\nset = { \"controller.k\" = [3.5, 3.5], \"controller.alpha\" \
             = [2.5, 2.5] }\n",
        ),
        &mut |c: &SimCycle<'_>| records.push(*c.record()),
    )
    .unwrap();
    // s = (qd - qd_d) + alpha (q - q_d) and U_pd = -K s, with both old or both new gains.
    for (k, (alpha, gain)) in [(2999, (3.0, 3.0)), (3000, (2.5, 3.5)), (3001, (2.5, 3.5))] {
        let r = &records[k];
        for j in 0..2 {
            assert_eq!(
                r.s[j],
                (r.qd[j] - r.qd_d[j]) + alpha * r.error[j],
                "cycle {k}"
            );
            assert_eq!(r.u_pd[j], -(gain * r.s[j]), "cycle {k}");
        }
    }
}

#[test]
fn a_change_to_the_values_in_use_changes_nothing() {
    let experiment = paper(6.0);
    let plain = run_sim(&experiment, &mut |_: &SimCycle<'_>| {}).unwrap();
    let same = run_sim_with_changes(
        &experiment,
        &schedule(
            "[[change]]\nat_s = 2.0\nset = { \"controller.k\" = [3.0, 3.0], \"controller.beta\" \
             = 0.5, \"safety.qd_limit_rad_s\" = [30.0, 30.0] }\n",
        ),
        &mut |_: &SimCycle<'_>| {},
    )
    .unwrap();
    same_run(&same, &plain);
    assert_eq!(same.changes.len(), 1);
}

#[test]
fn a_switch_at_a_stated_time_waits_for_it() {
    let experiment = paper(12.0);
    let mut periods = Vec::new();
    run_sim_with_changes(
        &experiment,
        &schedule(
            r#"
[[change]]
at_s = 5.0
switch_at_s = 10.0
set = { "trajectory.joint[0].segment" = [{ start_s = 0.0, period_s = 2.0, shape = "fourier", sin = [-1.0] }] }
"#,
        ),
        &mut |c: &SimCycle<'_>| {
            if let Some(t) = c.t_s() {
                periods.push((t, c.record().q_d[0]));
            }
        },
    )
    .unwrap();
    // At 10 s joint 1's q1 has q = 0, qd = -pi, qdd = 0, as the new segment at phase 0: a
    // smooth switch, at a time that is not one of q1's period boundaries (4 s).
    let at = |t: f64| periods[(t * 1000.0).round() as usize];
    assert_eq!(
        at(10.0),
        (10.0, 0.0),
        "the Fourier segment starts at phase 0"
    );
    assert_eq!(at(10.5).1, -1.0, "and follows -sin(pi tau)");
    let old =
        crate::trajectory::Trajectory::new(&crate::trajectory::Trajectory::paper_segments(), 1e-3)
            .unwrap()
            .sample(9.999);
    assert_eq!(at(9.999).1, old.q[0]);
}

#[test]
fn refused_requests_name_the_key_and_the_reason_and_change_nothing() {
    let experiment = paper(10.0);
    let mut builder = ChangeBuilder::new(&experiment);
    let refusals: [(&[&str], &str); 7] = [
        (&["controller.k_l=[3.5, 3.5]"], "controller.k_l[0]"),
        (&["controller.k=\"fast\""], "controller.k: wrong type"),
        (&["controller.gain=1.0"], "controller.gain: unknown key"),
        (&["loop.rate_hz=500.0"], "loop.rate_hz: cannot change while the loop runs"),
        (&["controller.kind=\"pd\""], "controller.kind: cannot change"),
        (&["controller.beta=0.6", "controller.beta=0.7"], "controller.beta: given twice"),
        (
            &["trajectory.joint[0].segment=[{start_s = 0.0, period_s = 5.0, shape = \"fourier\", sin = [0.1]}]"],
            "does not fit joint 0's learning memory of 4000 samples",
        ),
    ];
    for (assignments, expected) in refusals {
        let err = builder
            .prepare(&request(assignments))
            .unwrap_err()
            .to_string();
        assert!(err.contains(expected), "{assignments:?}: {err}");
        assert_eq!(builder.pending(), None);
        assert_eq!(*builder.config(), experiment.config);
    }
    let err = builder
        .prepare(&request(&["controller.k_l=[3.5, 3.5]"]))
        .unwrap_err();
    assert!(err.to_string().contains("(26)"), "{err}");
}

#[test]
fn a_change_builds_on_the_committed_ones() {
    let experiment = paper(10.0);
    let mut builder = ChangeBuilder::new(&experiment);
    let mut cycle = ControlCycle::new(&experiment).unwrap();
    let mut summary = SummaryBuilder::for_trajectory(
        &experiment.trajectory,
        &experiment.joint_names(),
        experiment.config.controller.kind,
        10.0,
    );
    // K_l = 3.5 violates (26) with K = 3, not with K = 4.
    assert!(builder
        .prepare(&request(&["controller.k_l=[3.5, 3.5]"]))
        .is_err());
    let mut first = builder
        .prepare(&request(&["controller.k=[4.0, 4.0]"]))
        .unwrap();
    assert!(matches!(
        builder.prepare(&request(&["controller.beta=0.6"])),
        Err(ChangeError::Busy { id: 1 })
    ));
    let ack = cycle.apply_change(0, &mut first, &mut summary);
    assert_eq!(cycle.law_config().k.as_slice(), [4.0, 4.0]);
    assert_eq!(
        first.law.as_ref().unwrap().k.as_slice(),
        [3.0, 3.0],
        "the old gains came back"
    );
    assert!(builder.commit(&first.ack().unwrap()));
    assert_eq!(first.ack(), Some(ack));
    let second = builder
        .prepare(&request(&["controller.k_l=[3.5, 3.5]"]))
        .unwrap();
    assert_eq!(second.id(), 2);
    assert_eq!(second.entries()[0].old, "[2.9, 2.9]");
    assert_eq!(builder.config().controller.k, [4.0, 4.0]);
}

#[test]
fn a_recorded_change_replays_as_the_same_request() {
    let experiment = paper(10.0);
    let mut builder = ChangeBuilder::new(&experiment);
    let mut cycle = ControlCycle::new(&experiment).unwrap();
    let mut summary = SummaryBuilder::for_trajectory(
        &experiment.trajectory,
        &experiment.joint_names(),
        experiment.config.controller.kind,
        10.0,
    );
    let mut change = builder
        .prepare(&request(&[
            "controller.beta=0.55",
            "trajectory.joint[1].segment=[{start_s = 0.0, period_s = 4.0, shape = \"paper-q3\"}]",
        ]))
        .unwrap();
    cycle.apply_change(0, &mut change, &mut summary);
    let applied = change.applied_change().unwrap();
    let replay = applied.replay_request().unwrap();
    assert_eq!(replay.edits[0].edit.key, "controller.beta");
    // Before tracking starts a switch is never at 0 s: joint 2 switches at its first boundary.
    assert_eq!(applied.entries[1].switch_at_s, Some(3.0));
    assert_eq!(replay.edits[1].switch, SwitchTime::At(3.0));
    assert_eq!(
        cycle.trajectory().sample(3.0).period_s,
        [4.0, 4.0],
        "the trajectory in use switched"
    );
    let expected = SegmentSpec::new(3.0, 4.0, ShapeSpec::PaperQ3);
    builder.commit(&change.ack().unwrap());
    assert_eq!(builder.config().trajectory.joints[1].segments[1], expected);
    assert_eq!(builder.trajectory(), cycle.trajectory());
}

#[test]
fn a_bad_schedule_entry_is_refused_before_the_first_cycle() {
    // The bad entry comes late in the run, after a good one it builds on.
    let changes = schedule(
        r#"
[[change]]
at_s = 1.0
set = { "controller.beta" = 0.6 }

[[change]]
at_s = 9.0
set = { "controller.k_l" = [3.7, 3.7] }
"#,
    );
    let mut cycles = 0u64;
    let err = run_sim_with_changes(&paper(10.0), &changes, &mut |_: &SimCycle<'_>| {
        cycles += 1;
    })
    .unwrap_err();
    assert!(
        matches!(err, crate::sim::SimError::Change { index: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("controller.k_l"), "{err}");
    assert_eq!(cycles, 0, "no cycle ran before the schedule was checked");
    assert!(crate::sim::check_schedule(&paper(10.0), &schedule("")).is_ok());
}

fn switch_request(joint: usize, at: SwitchTime) -> ChangeRequest {
    let text = format!(
        "trajectory.joint[{joint}].segment=[{{start_s = 0.0, period_s = 4.0, shape = \"paper-q3\"}}]"
    );
    ChangeRequest::from_assignments(ChangeSource::Ctl, &[text.as_str()], at).unwrap()
}

#[test]
fn a_stated_switch_time_must_lie_a_margin_ahead_of_the_run() {
    let mut builder = ChangeBuilder::new(&paper(20.0));
    builder.set_trajectory_time(4.0);
    for at_s in [3.0, 4.0, 4.0 + SWITCH_MARGIN_S - 0.001] {
        let err = builder
            .prepare(&switch_request(0, SwitchTime::At(at_s)))
            .unwrap_err();
        assert!(
            matches!(&err, ChangeError::SwitchTooSoon { key, .. } if key == "trajectory.joint[0].segment"),
            "{at_s}: {err}"
        );
        assert_eq!(builder.pending(), None);
    }
    // 8 s is joint 1's period boundary (q1 at 0): accepted.
    assert!(builder
        .prepare(&switch_request(0, SwitchTime::At(8.0)))
        .is_ok());
}

#[test]
fn a_switch_that_makes_the_desired_position_jump_is_refused_unless_allowed() {
    let experiment = paper(20.0);
    let mut builder = ChangeBuilder::new(&experiment);
    // Mid-period of joint 1's q1 (4 s): q_d would jump from q1(5 s) to q3(0) = 0.
    let err = builder
        .prepare(&switch_request(0, SwitchTime::At(5.0)))
        .unwrap_err();
    let ChangeError::Jump {
        key,
        joint,
        jump_rad,
        ..
    } = &err
    else {
        panic!("{err}");
    };
    assert_eq!((key.as_str(), *joint), ("trajectory.joint[0].segment", 0));
    let old = experiment.trajectory.sample(5.0).q[0];
    assert_eq!(*jump_rad, 0.0 - old);
    assert!(
        err.to_string().contains("safety.allow_trajectory_jump"),
        "{err}"
    );
    // At the next period boundary it does not jump; nor with the jump allowed.
    assert!(builder
        .prepare(&switch_request(0, SwitchTime::NextPeriodBoundary))
        .is_ok());
    let mut config = experiment.config.clone();
    config.safety.allow_trajectory_jump = true;
    let mut allowed = ChangeBuilder::new(&Experiment::new(&config).unwrap());
    assert!(allowed
        .prepare(&switch_request(0, SwitchTime::At(5.0)))
        .is_ok());
}
