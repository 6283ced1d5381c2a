//! The paper's claims, checked on the in-process closed loop with the paper's set-up built in Rust
//! (`halc::sim::paper_experiment`: paper gains, 1 ms, zero-phase-3 learning filter, 120 s, zero initial
//! state, theta_hat(0) = 0). Each of the five runs (four controllers, plus hybrid unfiltered) happens
//! once per test binary, in a `OnceLock` cell; the tests share the outcomes.
//!
//! In a debug build one 120 s run takes about 7 s of CPU (up to ~17 s wall on 2 loaded cores), so
//! this file takes ~35-45 s. The figures are documented in docs/paper-experiment.md.

use std::sync::OnceLock;

use halc::control::{ControllerKind, LearningFilter};
use halc::sim::{paper_experiment, run_sim, SimCycle, SimOutcome};
use halc::summary::{PeriodSummary, RunSummary};

/// One run's outcome plus the max |error| per joint over [10, 14) s (not a period window).
struct Run {
    outcome: SimOutcome,
    max_error_10_14: [f64; 2],
    any_non_finite: bool,
}

fn run(kind: ControllerKind, filter: LearningFilter) -> &'static Run {
    // One cell per run: a second test asking for the same run waits for the first one's result,
    // different runs proceed in parallel test threads.
    static RUNS: [OnceLock<Run>; 5] = [const { OnceLock::new() }; 5];
    let cell = match (kind, filter) {
        (_, LearningFilter::None) => &RUNS[4],
        (ControllerKind::Pd, _) => &RUNS[0],
        (ControllerKind::Adaptive, _) => &RUNS[1],
        (ControllerKind::Learning, _) => &RUNS[2],
        (ControllerKind::Hybrid, _) => &RUNS[3],
    };
    assert!(filter == LearningFilter::ZeroPhase3 || kind == ControllerKind::Hybrid);
    cell.get_or_init(|| {
        let experiment = paper_experiment(kind, filter).expect("the paper set-up is valid");
        let mut max_error_10_14 = [0.0f64; 2];
        let mut any_non_finite = false;
        let started = std::time::Instant::now();
        let outcome = run_sim(&experiment, &mut |c: &SimCycle<'_>| {
            let r = c.record();
            any_non_finite |= !r.tau[..2].iter().all(|x| x.is_finite());
            if c.t_s().is_some_and(|t| (10.0..14.0).contains(&t)) {
                for (m, e) in max_error_10_14.iter_mut().zip(&r.error[..2]) {
                    *m = m.max(e.abs());
                }
            }
        })
        .expect("the paper set-up runs");
        eprintln!(
            "{kind} / {filter}: {} cycles in {:?}",
            outcome.cycles,
            started.elapsed()
        );
        Run {
            outcome,
            max_error_10_14,
            any_non_finite,
        }
    })
}

fn paper(kind: ControllerKind) -> &'static RunSummary {
    &run(kind, LearningFilter::ZeroPhase3).outcome.summary
}

fn periods(s: &RunSummary, joint: usize) -> &[PeriodSummary] {
    &s.joints[joint].periods
}

fn last(s: &RunSummary, joint: usize) -> &PeriodSummary {
    periods(s, joint).last().unwrap()
}

#[test]
fn the_hybrid_run_completes_with_each_joints_own_periods() {
    let r = run(ControllerKind::Hybrid, LearningFilter::ZeroPhase3);
    let s = &r.outcome.summary;
    assert!(s.fault.is_none() && !r.any_non_finite);
    assert_eq!(s.cycles, 120_000);
    assert_eq!(periods(s, 0).len(), 30);
    assert_eq!(periods(s, 1).len(), 35);
    eprintln!("hybrid theta_hat {:?}", s.theta_hat);
    eprintln!("theta_true       {:?}", s.theta_true);
}

#[test]
fn joint1_max_error_is_about_0_12_rad_in_the_first_period() {
    let e = periods(paper(ControllerKind::Hybrid), 0)[0].max_abs_error;
    eprintln!("joint1 [0,4) max |e| = {e} rad");
    assert!((0.08..0.16).contains(&e), "{e}");
}

#[test]
fn joint1_max_error_is_about_0_02_rad_between_10_and_14_s() {
    let e = run(ControllerKind::Hybrid, LearningFilter::ZeroPhase3).max_error_10_14[0];
    eprintln!("joint1 [10,14) max |e| = {e} rad");
    assert!((0.01..0.03).contains(&e), "{e}");
}

#[test]
fn joint2_error_rises_in_the_first_period_after_the_60_s_switch_then_falls() {
    let p = periods(paper(ControllerKind::Hybrid), 1);
    let switch = p
        .iter()
        .position(|w| (w.start_s - 60.0).abs() < 1e-9)
        .unwrap();
    let (before, after, later) = (&p[switch - 1], &p[switch], &p[switch + 2]);
    eprintln!(
        "joint2 max |e|: [57,60) {} [60,64) {} [68,72) {} final {}",
        before.max_abs_error,
        after.max_abs_error,
        later.max_abs_error,
        p.last().unwrap().max_abs_error
    );
    assert!(after.max_abs_error > before.max_abs_error);
    assert!(later.max_abs_error < after.max_abs_error);
    assert!(p.last().unwrap().max_abs_error < after.max_abs_error);
}

#[test]
fn learning_torque_peaks_in_an_early_period_and_decays() {
    let s = paper(ControllerKind::Hybrid);
    for joint in 0..2 {
        let p = periods(s, joint);
        assert_eq!(p[0].rms_u_learning, 0.0, "U_l is 0 in the first period");
        let (peak_i, peak) = p
            .iter()
            .map(|w| w.rms_u_learning)
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        let fin = last(s, joint).rms_u_learning;
        eprintln!(
            "joint{} U_l rms peak {peak} in period {peak_i}, final {fin}",
            joint + 1
        );
        assert!(peak_i <= 3, "peak in period {peak_i}");
        assert!(fin < 0.2 * peak);
    }
}

#[test]
fn adaptive_torque_dominates_learning_and_pd_in_the_final_periods() {
    let s = paper(ControllerKind::Hybrid);
    for joint in 0..2 {
        let p = periods(s, joint);
        for w in &p[p.len() - 3..] {
            eprintln!(
                "joint{} [{}, {}) rms U_a {} U_l {} U_pd {}",
                joint + 1,
                w.start_s,
                w.end_s,
                w.rms_u_adaptive,
                w.rms_u_learning,
                w.rms_u_pd
            );
            assert!(w.rms_u_adaptive > w.rms_u_learning);
            assert!(w.rms_u_adaptive > w.rms_u_pd);
        }
    }
}

fn final_max(kind: ControllerKind) -> [f64; 2] {
    [
        last(paper(kind), 0).max_abs_error,
        last(paper(kind), 1).max_abs_error,
    ]
}

#[test]
fn final_period_errors_are_a_few_millirad_and_order_hybrid_and_adaptive_before_learning_before_pd()
{
    let hybrid = final_max(ControllerKind::Hybrid);
    let adaptive = final_max(ControllerKind::Adaptive);
    let learning = final_max(ControllerKind::Learning);
    let pd = final_max(ControllerKind::Pd);
    eprintln!(
        "final max |e| hybrid {hybrid:?} adaptive {adaptive:?} learning {learning:?} pd {pd:?}"
    );
    for j in 0..2 {
        for (name, model_based) in [("hybrid", hybrid[j]), ("adaptive", adaptive[j])] {
            assert!(model_based < 3e-3, "{name} joint{}: {model_based}", j + 1);
            assert!(
                model_based < 0.1 * learning[j],
                "{name} joint{}: {model_based} vs learning {}",
                j + 1,
                learning[j]
            );
        }
        assert!(
            learning[j] < pd[j],
            "joint{}: learning {} pd {}",
            j + 1,
            learning[j],
            pd[j]
        );
    }
}

/// The issue expected hybrid < adaptive in the final period. Measured at 120 s it is the reverse
/// (hybrid ~0.76 mrad, adaptive ~0.24 mrad on both joints); the learning term takes over part of the
/// error that drives the adaptation, so the hybrid's estimate converges more slowly, and its error is
/// still falling at 120 s (it drops below the adaptive law's after ~330 s on joint 1 and ~450 s on
/// joint 2; see docs/paper-experiment.md). This pins the measured 120 s behaviour: if a change makes
/// hybrid win at 120 s, update the document and this test.
#[test]
fn at_120_s_the_hybrid_error_is_within_a_few_times_the_adaptive_error_and_still_falling() {
    let hybrid = final_max(ControllerKind::Hybrid);
    let adaptive = final_max(ControllerKind::Adaptive);
    let s = paper(ControllerKind::Hybrid);
    for j in 0..2 {
        let ratio = hybrid[j] / adaptive[j];
        eprintln!("joint{} final max |e| hybrid / adaptive = {ratio}", j + 1);
        assert!(
            (1.0..6.0).contains(&ratio),
            "joint{}: hybrid {} adaptive {}",
            j + 1,
            hybrid[j],
            adaptive[j]
        );
        // Still converging: each of the last five periods has a smaller max error than the one
        // before it.
        let p = periods(s, j);
        let tail = &p[p.len() - 6..];
        for w in tail.windows(2) {
            assert!(
                w[1].max_abs_error < w[0].max_abs_error,
                "joint{} [{}, {}) {} then [{}, {}) {}",
                j + 1,
                w[0].start_s,
                w[0].end_s,
                w[0].max_abs_error,
                w[1].start_s,
                w[1].end_s,
                w[1].max_abs_error
            );
        }
    }
}

#[test]
fn without_the_learning_filter_the_run_ends_with_a_torque_rate_fault_before_40_s() {
    let r = run(ControllerKind::Hybrid, LearningFilter::None);
    let s = &r.outcome.summary;
    let fault = s
        .fault
        .as_ref()
        .expect("the unfiltered law must fault at 1 kHz");
    eprintln!("unfiltered: fault at {} s: {}", fault.t_s, fault.message);
    // The torque-rate monitor (issue 14) stops it as the every-other-sample mode grows.
    assert_eq!(fault.kind, "torque_rate");
    assert!(fault.t_s < 40.0, "{}", fault.t_s);
    assert!(s.cycles < 40_000);
    assert!(!r.any_non_finite);
    for j in &s.joints {
        for w in &j.periods {
            assert!(w.max_abs_error.is_finite() && w.rms_u_pd.is_finite());
        }
    }
    // The instability sets in from about 15 s: before, the run matches the filtered one; in the
    // last period before the stop the every-other-sample mode shows as a larger PD torque on
    // joint 2 (docs/paper-experiment.md has the relaxed run that goes on to 114.8 s).
    let filtered = paper(ControllerKind::Hybrid);
    let upd = |s: &RunSummary, start: f64| {
        let w = periods(s, 1)
            .iter()
            .find(|w| (w.start_s - start).abs() < 1e-9)
            .unwrap();
        w.rms_u_pd
    };
    eprintln!(
        "joint2 rms U_pd [12,15): unfiltered {} filtered {}; [15,18): unfiltered {} filtered {}",
        upd(s, 12.0),
        upd(filtered, 12.0),
        upd(s, 15.0),
        upd(filtered, 15.0)
    );
    assert!(upd(s, 12.0) < 1.2 * upd(filtered, 12.0));
    assert!(upd(s, 15.0) > 1.5 * upd(filtered, 15.0));
}
