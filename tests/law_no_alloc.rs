//! Nothing in a control step (nor in a closed-loop sim cycle) allocates: a counting global allocator
//! counts the allocations each test thread makes while its counting is switched on.

use halc::control::{ControllerKind, HybridLaw, LearningFilter};
use halc::model::{ArmState, Rk4, TwoLinkArm, TwoLinkParams};
use halc::sim::{paper_law_config, paper_setup, run_sim, SimCycle};
use halc::trajectory::Trajectory;

use crate::alloc_support::count;

#[test]
fn the_counting_allocator_sees_an_allocation() {
    let (allocs, deallocs, _) = count(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert_eq!((allocs, deallocs), (1, 1));
}

#[test]
fn ten_thousand_hybrid_steps_after_warm_up_make_no_allocation() {
    let arm = TwoLinkArm::new(TwoLinkParams::paper());
    // Joint 2 switches period at 60 s; start just before so the resize happens inside the count.
    let trajectory = Trajectory::new(&Trajectory::<2>::paper_segments(), 1e-3).unwrap();
    let cfg = paper_law_config(
        ControllerKind::Hybrid,
        LearningFilter::ZeroPhase3,
        &trajectory,
    );
    let mut law = HybridLaw::new(arm, cfg).unwrap();
    let mut state = ArmState::<2>::zero();
    let start_k = 55_000u64;
    let cycle = |k: u64, law: &mut HybridLaw<TwoLinkArm, 2, 5>, state: &mut ArmState<2>| {
        let d = trajectory.sample(k as f64 * 1e-3);
        // Track the trajectory exactly so the law sees a realistic, bounded state.
        state.q = d.q + nalgebra::Vector2::new(1e-3, -1e-3);
        state.qd = d.qd;
        let out = law.step(&state.q, &state.qd, &d).unwrap();
        Rk4::step(&arm, state, &out.u, 1e-3, std::num::NonZeroU32::MIN);
        out.u[0]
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
        let mut setup = paper_setup(ControllerKind::Hybrid, LearningFilter::ZeroPhase3).unwrap();
        setup.duration_s = duration_s;
        let (allocs, _, out) = count(move || run_sim(setup, &mut |_: &SimCycle<2, 5>| {}));
        assert!(out.unwrap().fault.is_none());
        allocs
    };
    assert_eq!(allocs_for(2.0), allocs_for(4.0));
}
