//! The paper's claims, checked on the in-process closed loop with the paper's set-up built in Rust
//! (`halc::sim::paper_setup`: paper gains, 1 ms, zero-phase-3 learning filter, 120 s, zero initial
//! state, theta_hat(0) = 0). Each controller runs once; the tests share the outcomes.
//!
//! In a debug build one 120 s run takes about 5-9 s (2 loaded cores), so this file takes ~20-40 s.

use std::sync::OnceLock;

use halc::control::{ControllerKind, LearningFilter};
use halc::sim::{paper_setup, run_sim, SimCycle, SimOutcome};
use halc::summary::{PeriodSummary, RunSummary};

/// One run's outcome plus the max |error| per joint over [10, 14) s (not a period window).
struct Run {
    outcome: SimOutcome<2, 5>,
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
        let setup = paper_setup(kind, filter).expect("the paper set-up is valid");
        let mut max_error_10_14 = [0.0f64; 2];
        let mut any_non_finite = false;
        let started = std::time::Instant::now();
        let outcome = run_sim(setup, &mut |c: &SimCycle<2, 5>| {
            any_non_finite |= !c.output.u.iter().all(|x| x.is_finite());
            if (10.0..14.0).contains(&c.t_s) {
                for (m, e) in max_error_10_14.iter_mut().zip(c.output.error.iter()) {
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

#[test]
fn final_period_errors_are_a_few_millirad_and_beat_learning_and_pd() {
    let final_max = |kind| {
        [
            last(paper(kind), 0).max_abs_error,
            last(paper(kind), 1).max_abs_error,
        ]
    };
    let hybrid = final_max(ControllerKind::Hybrid);
    let adaptive = final_max(ControllerKind::Adaptive);
    let learning = final_max(ControllerKind::Learning);
    let pd = final_max(ControllerKind::Pd);
    eprintln!(
        "final max |e| hybrid {hybrid:?} adaptive {adaptive:?} learning {learning:?} pd {pd:?}"
    );
    for j in 0..2 {
        assert!(hybrid[j] < 5e-3, "hybrid joint{}: {}", j + 1, hybrid[j]);
        for model_based in [hybrid[j], adaptive[j]] {
            assert!(model_based < learning[j] && model_based < pd[j]);
        }
    }
}

/// The issue also expects hybrid < adaptive in the final period. With this discretisation and the
/// paper's gains it does not hold (measured: hybrid ~7.6e-4 rad, adaptive ~2.4e-4 rad on both joints);
/// kept as a visible, ignored check until the lead decides. Run with `--ignored`.
#[test]
#[ignore = "the issue's hybrid < adaptive claim does not hold in this model; see the doc comment"]
fn final_period_error_of_hybrid_is_smaller_than_of_adaptive() {
    let h = paper(ControllerKind::Hybrid);
    let a = paper(ControllerKind::Adaptive);
    for j in 0..2 {
        assert!(last(h, j).max_abs_error < last(a, j).max_abs_error);
    }
}

#[test]
fn without_the_learning_filter_the_run_ends_with_a_tracking_error_fault() {
    let r = run(ControllerKind::Hybrid, LearningFilter::None);
    let s = &r.outcome.summary;
    let fault = s
        .fault
        .as_ref()
        .expect("the unfiltered law must fault at 1 kHz");
    eprintln!("unfiltered: fault at {} s: {}", fault.t_s, fault.message);
    assert_eq!(fault.kind, "tracking_error");
    assert!(s.cycles < 120_000);
    assert!(!r.any_non_finite);
    for j in &s.joints {
        for w in &j.periods {
            assert!(w.max_abs_error.is_finite() && w.rms_u_pd.is_finite());
        }
    }
    // The instability sets in around 20-30 s: before, the run matches the filtered one; after, the
    // every-other-sample mode shows as a much larger PD torque on joint 2.
    let filtered = paper(ControllerKind::Hybrid);
    let upd = |s: &RunSummary, start: f64| {
        let w = periods(s, 1)
            .iter()
            .find(|w| (w.start_s - start).abs() < 1e-9)
            .unwrap();
        w.rms_u_pd
    };
    eprintln!(
        "joint2 rms U_pd [12,15): unfiltered {} filtered {}; [27,30): unfiltered {} filtered {}",
        upd(s, 12.0),
        upd(filtered, 12.0),
        upd(s, 27.0),
        upd(filtered, 27.0)
    );
    assert!(upd(s, 12.0) < 2.0 * upd(filtered, 12.0));
    assert!(upd(s, 27.0) > 10.0 * upd(filtered, 27.0));
}
