//! Nothing in a control step (nor in a closed-loop sim cycle) allocates: a counting global allocator
//! counts the allocations each test thread makes while its counting is switched on.

use halc::config::Config;
use halc::control::{ControllerKind, LearningFilter};
use halc::experiment::{ArmLaw, Experiment};
use halc::model::{ArmState, Rk4};
use halc::sim::{paper_experiment, run_sim, SimCycle};
use halc::trajectory::Desired;

use crate::alloc_support::count;

#[test]
fn the_counting_allocator_sees_an_allocation() {
    let (allocs, deallocs, _) = count(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert_eq!((allocs, deallocs), (1, 1));
}

#[test]
fn ten_thousand_hybrid_steps_after_warm_up_make_no_allocation() {
    // The paper's hybrid law and arm (hybrid, zero-phase-3 filter are the paper defaults).
    let experiment = Experiment::new(&Config::paper_default()).unwrap();
    let arm = experiment.plant_model();
    let trajectory = experiment.trajectory.clone();
    let mut law = experiment.law().unwrap();
    let mut state = ArmState::zero(2);
    let mut desired = Desired::zeros(2);
    let mut rk4 = Rk4::new(2);
    // Joint 2 switches period at 60 s; start just before so the resize happens inside the count.
    let start_k = 55_000u64;
    let mut cycle = |k: u64, law: &mut ArmLaw, state: &mut ArmState| {
        trajectory.sample_into(k as f64 * 1e-3, &mut desired);
        // Track the trajectory exactly so the law sees a realistic, bounded state.
        for (j, offset) in [1e-3, -1e-3].into_iter().enumerate() {
            state.q[j] = desired.q[j] + offset;
            state.qd[j] = desired.qd[j];
        }
        let out = law
            .step(state.q.as_slice(), state.qd.as_slice(), &desired)
            .unwrap();
        let u = [out.u[0], out.u[1]];
        rk4.step(&arm, state, &u, 1e-3, std::num::NonZeroU32::MIN);
        u[0]
    };
    for k in start_k..start_k + 1000 {
        cycle(k, &mut law, &mut state);
    }
    let (allocs, deallocs, _) = count(|| {
        let mut acc = 0.0;
        for k in start_k + 1000..start_k + 11_000 {
            acc += cycle(k, &mut law, &mut state);
        }
        law.skip_slots(7);
        std::hint::black_box(acc)
    });
    assert_eq!((allocs, deallocs), (0, 0));
}

#[test]
fn sim_cycles_make_no_allocation() {
    // Allocation happens only in set-up and at the end: a run twice as long allocates the same.
    let allocs_for = |duration_s: f64| {
        let mut experiment =
            paper_experiment(ControllerKind::Hybrid, LearningFilter::ZeroPhase3).unwrap();
        experiment.config.run.duration_s = duration_s;
        let (allocs, _, out) = count(|| run_sim(&experiment, &mut |_: &SimCycle<'_>| {}));
        assert!(out.unwrap().fault.is_none());
        allocs
    };
    assert_eq!(allocs_for(2.0), allocs_for(4.0));
}
