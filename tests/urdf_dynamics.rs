//! URDF chains against golden values from Pinocchio 4.1.0 (`scripts/golden/make_arm_golden.py`,
//! `tests/fixtures/arms/*.golden.json`, of `config/arms/*.urdf`): the parameters Pinocchio
//! lumps, inverse dynamics, `M`, `g`, the Christoffel `C`, the regressor, and the Slotine-Li
//! regressor with independent `v`, `a`; plus the identities that hold whatever the data
//! (`Mdot - 2C` skew).

use halc::model::urdf::load_urdf;
use halc::model::ArmDynamics as _;
use halc::model::{chain::Chain, RegressorModel as _};
use nalgebra::{DMatrix, Vector3};

use crate::arm_support::{arms_dir, close, flat, repo_dir, Golden};

fn golden(stem: &str) -> (Golden, Chain) {
    let g = crate::arm_support::golden(stem);
    let arm = load_urdf(&repo_dir().join(&g.urdf), Vector3::from(g.gravity)).unwrap();
    (g, arm.chain)
}

fn rows(m: &DMatrix<f64>) -> Vec<f64> {
    m.row_iter()
        .flat_map(|r| r.iter().copied().collect::<Vec<_>>())
        .collect()
}

fn check_arm(stem: &str) {
    let (g, chain) = golden(stem);
    let n = chain.dof();
    let names: Vec<&str> = chain.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, g.joints, "{stem}: joint order");
    close(
        &format!("{stem} pi"),
        &chain.parameters(),
        &g.parameters,
        1e-12,
    );
    let mut tau = vec![0.0; n];
    let mut m = DMatrix::zeros(n, n);
    let mut c = DMatrix::zeros(n, n);
    let mut gr = vec![0.0; n];
    let mut y = DMatrix::zeros(n, 10 * n);
    let mut y_ref_pi = vec![0.0; n];
    for (k, s) in g.states.iter().enumerate() {
        let at = |what: &str| format!("{stem} state {k} {what}");
        chain.inverse_dynamics_into(&s.q, &s.qd, &s.qdd, &mut tau);
        close(&at("tau"), &tau, &s.tau, 1e-9);
        chain.mass_matrix_into(&s.q, &mut m);
        close(&at("M"), &rows(&m), &flat(&s.M), 1e-9);
        chain.gravity_into(&s.q, &mut gr);
        close(&at("g"), &gr, &s.g, 1e-9);
        chain.coriolis_into(&s.q, &s.qd, &mut c);
        close(&at("C"), &rows(&c), &flat(&s.C), 1e-9);
        chain.regressor_into(&s.q, &s.qd, &s.qd, &s.qdd, &mut y);
        close(&at("Y"), &rows(&y), &flat(&s.Y), 1e-9);
        chain.regressor_into(&s.q, &s.qd, &s.v, &s.a, &mut y);
        close(&at("Y_sl"), &rows(&y), &flat(&s.Y_sl), 1e-9);
        let pi = nalgebra::DVector::from_column_slice(&chain.parameters());
        close(
            &at("Y_sl pi"),
            (&y * pi).as_slice(),
            &s.Y_ref_times_pi,
            1e-9,
        );
        chain.reference_torque_into(&s.q, &s.qd, &s.v, &s.a, true, &mut y_ref_pi);
        close(&at("M a + C v + g"), &y_ref_pi, &s.Y_ref_times_pi, 1e-9);
    }
}

#[test]
fn ur5_dynamics_and_regressors_equal_pinocchio() {
    check_arm("ur5_robot");
}

#[test]
fn panda_dynamics_and_regressors_equal_pinocchio() {
    check_arm("panda_arm");
}

#[test]
fn the_two_link_urdf_equals_pinocchio_and_the_analytic_paper_arm() {
    check_arm("two_link_paper");
    let (g, chain) = golden("two_link_paper");
    let config = halc::config::Config::paper_default();
    let Ok(halc::model::PlantModel::TwoLink(analytic)) = halc::experiment::plant_model(&config)
    else {
        panic!("the paper config's plant is the two-link arm");
    };
    let mut m = DMatrix::zeros(2, 2);
    let mut c = DMatrix::zeros(2, 2);
    let mut gr = vec![0.0; 2];
    for s in &g.states {
        chain.mass_matrix_into(&s.q, &mut m);
        close("M", &rows(&m), &rows(&analytic.mass_matrix(&s.q)), 1e-12);
        chain.coriolis_into(&s.q, &s.qd, &mut c);
        close(
            "C",
            &rows(&c),
            &rows(&analytic.coriolis(&s.q, &s.qd)),
            1e-12,
        );
        chain.gravity_into(&s.q, &mut gr);
        close("g", &gr, analytic.gravity(&s.q).as_slice(), 1e-12);
        let y5 = analytic.regressor(&s.q, &s.qd, &s.v, &s.a);
        let theta = nalgebra::DVector::from_vec(analytic.true_parameters());
        let mut t = vec![0.0; 2];
        chain.reference_torque_into(&s.q, &s.qd, &s.v, &s.a, true, &mut t);
        close("Y theta", (&y5 * theta).as_slice(), &t, 1e-12);
    }
}

/// `Mdot - 2 C` is skew-symmetric (Mdot by central differences along qd).
#[test]
fn mdot_minus_two_c_is_skew_on_the_seven_joint_arm() {
    let (g, chain) = golden("panda_arm");
    let n = chain.dof();
    let h = 1e-6;
    for s in g.states.iter().take(5) {
        let qp: Vec<f64> = s.q.iter().zip(&s.qd).map(|(q, v)| q + h * v).collect();
        let qm: Vec<f64> = s.q.iter().zip(&s.qd).map(|(q, v)| q - h * v).collect();
        let (mut mp, mut mm, mut c) = (
            DMatrix::zeros(n, n),
            DMatrix::zeros(n, n),
            DMatrix::zeros(n, n),
        );
        chain.mass_matrix_into(&qp, &mut mp);
        chain.mass_matrix_into(&qm, &mut mm);
        chain.coriolis_into(&s.q, &s.qd, &mut c);
        let n_mat = (mp - mm) / (2.0 * h) - &c * 2.0;
        let skew = &n_mat + n_mat.transpose();
        assert!(
            skew.amax() < 1e-6,
            "Mdot - 2C + its transpose: {}",
            skew.amax()
        );
    }
}

/// Every per-cycle function of a chain runs without allocating, for 1 to 7 joints.
#[test]
fn chain_dynamics_and_regressor_make_no_allocation_for_every_arm_size() {
    for stem in ["two_link_paper", "ur5_robot", "panda_arm"] {
        let (g, chain) = golden(stem);
        let n = chain.dof();
        let s = &g.states[0];
        let (mut m, mut c, mut y) = (
            DMatrix::zeros(n, n),
            DMatrix::zeros(n, n),
            DMatrix::zeros(n, 10 * n),
        );
        let (mut tau, mut gr) = (vec![0.0; n], vec![0.0; n]);
        let (allocs, deallocs, ()) = crate::alloc_support::count(|| {
            for _ in 0..100 {
                chain.inverse_dynamics_into(&s.q, &s.qd, &s.qdd, &mut tau);
                chain.mass_matrix_into(&s.q, &mut m);
                chain.coriolis_into(&s.q, &s.qd, &mut c);
                chain.gravity_into(&s.q, &mut gr);
                chain.regressor_into(&s.q, &s.qd, &s.v, &s.a, &mut y);
                chain.reference_torque_into(&s.q, &s.qd, &s.v, &s.a, true, &mut tau);
            }
        });
        assert_eq!((allocs, deallocs), (0, 0), "{stem}");
    }
}

/// The numerically found base parameters: as many as Pinocchio's regressor has rank, and the
/// base regressor (the independent columns) times `beta` reproduces `M a + C v + g`.
#[test]
fn base_parameters_have_pinocchios_rank_and_reproduce_the_torques() {
    use halc::model::chain::BaseParameters;
    for stem in ["two_link_paper", "ur5_robot", "panda_arm"] {
        let (g, chain) = golden(stem);
        let base = BaseParameters::of(&chain);
        assert_eq!(base.count(), g.base_parameter_count.count, "{stem}");
        let beta = nalgebra::DVector::from_vec(base.from_standard(&chain.parameters()));
        let n = chain.dof();
        let mut y = DMatrix::zeros(n, 10 * n);
        for s in &g.states {
            chain.regressor_into(&s.q, &s.qd, &s.v, &s.a, &mut y);
            let y_base = y.select_columns(&base.independent);
            close(stem, (y_base * &beta).as_slice(), &s.Y_ref_times_pi, 1e-9);
        }
        let names = base.describe(&chain.parameter_names());
        assert_eq!(names.len(), base.count());
    }
}

/// The controller's URDF model: `Y_base(q, qd, v, a) beta_nominal = M a + C v + g`.
#[test]
fn the_base_regressor_model_reproduces_the_torques_with_its_nominal_parameters() {
    use halc::model::chain::UrdfRegressor;
    for stem in ["ur5_robot", "panda_arm"] {
        let (g, chain) = golden(stem);
        let n = chain.dof();
        let model = UrdfRegressor::new(chain);
        let beta = nalgebra::DVector::from_vec(model.nominal_parameters());
        assert_eq!(model.parameter_names().len(), model.parameter_count());
        let mut y = DMatrix::zeros(n, model.parameter_count());
        let (allocs, _, ()) = crate::alloc_support::count(|| {
            model.regressor_into(
                &g.states[0].q,
                &g.states[0].qd,
                &g.states[0].v,
                &g.states[0].a,
                &mut y,
            )
        });
        assert_eq!(allocs, 0, "{stem}: the base regressor allocates");
        for s in &g.states {
            model.regressor_into(&s.q, &s.qd, &s.v, &s.a, &mut y);
            close(stem, (&y * &beta).as_slice(), &s.Y_ref_times_pi, 1e-9);
        }
    }
}

/// In process, on the UR5 with a 2 kg payload only the plant knows: the hybrid law (adaptation
/// through the base regressor + learning + PD) tracks a per-joint periodic trajectory better in
/// its last period than PD alone, and its cycles allocate nothing.
#[test]
fn on_the_ur5_with_an_unknown_payload_the_hybrid_law_beats_pd_and_allocates_nothing() {
    use halc::control::{ControllerKind, HybridLaw, LawConfig};
    use halc::model::chain::{UrdfPlant, UrdfRegressor};
    use halc::model::{ArmState, Rk4};
    use halc::trajectory::{Desired, SegmentSpec, ShapeSpec, Trajectory};
    use nalgebra::{DVector, Matrix3};
    use std::num::NonZeroU32;

    let path = arms_dir().join("ur5_robot.urdf");
    let gravity = Vector3::new(0.0, 0.0, -9.81);
    let nominal = load_urdf(&path, gravity).unwrap();
    let mut truth = load_urdf(&path, gravity).unwrap();
    truth
        .add_payload(
            "tool0",
            2.0,
            Vector3::new(0.0, 0.0, 0.05),
            Matrix3::from_diagonal_element(0.004),
        )
        .unwrap();
    let controller = UrdfRegressor::new(nominal.chain);
    let plant = UrdfPlant::new(truth.chain, &controller);
    let n = 6;
    let dt = 1e-3;
    let period = 4.0;
    let centre = [0.0, -1.2, 1.2, -1.5, -1.5, 0.0];
    let segments: Vec<Vec<SegmentSpec>> = (0..n)
        .map(|j| {
            vec![SegmentSpec::new(
                0.0,
                period,
                ShapeSpec::Fourier {
                    offset: centre[j],
                    cos: vec![],
                    sin: vec![0.3, 0.1],
                },
            )]
        })
        .collect();
    let trajectory = Trajectory::new(&segments, dt).unwrap();
    let paper = halc::config::Config::paper_default();
    let k = DVector::from_vec(vec![60.0, 60.0, 30.0, 10.0, 10.0, 5.0]);
    let run = |kind: ControllerKind| -> (f64, u64) {
        let p = controller.parameter_count();
        let cfg = LawConfig {
            kind,
            dt_s: dt,
            alpha: DVector::from_element(n, 5.0),
            k: k.clone(),
            k_l: &k * 0.95,
            k_a: DVector::from_element(p, 0.01),
            beta: paper.controller.beta,
            filter: paper.controller.learning_filter,
            torque_limit_nm: DVector::from_element(n, f64::INFINITY),
            error_limit_rad: DVector::from_element(n, f64::INFINITY),
            theta_hat0: DVector::from_vec(controller.nominal_parameters()),
            memory_capacity: trajectory.memory_capacity(),
        };
        let mut law = HybridLaw::new(controller.clone(), cfg).unwrap();
        let mut desired = Desired::zeros(n);
        trajectory.sample_into(0.0, &mut desired);
        let mut state = ArmState::from_slices(desired.q.as_slice(), desired.qd.as_slice());
        let mut rk4 = Rk4::new(n);
        let substeps = NonZeroU32::new(1).unwrap();
        let cycles = (3.0 * period / dt) as u64;
        let mut last_period_max = 0.0f64;
        let mut allocs_after_warm_up = 0;
        for k in 0..cycles {
            let mut step = || {
                trajectory.sample_into(k as f64 * dt, &mut desired);
                let out = law
                    .step(state.q.as_slice(), state.qd.as_slice(), &desired)
                    .unwrap();
                rk4.step(&plant, &mut state, out.u.as_slice(), dt, substeps);
            };
            if k > 10 {
                allocs_after_warm_up += crate::alloc_support::count(&mut step).0;
            } else {
                step();
            }
            if k as f64 * dt >= 2.0 * period {
                for j in 0..n {
                    last_period_max = last_period_max.max((state.q[j] - desired.q[j]).abs());
                }
            }
        }
        (last_period_max, allocs_after_warm_up)
    };
    let (pd, pd_allocs) = run(ControllerKind::Pd);
    let (hybrid, hybrid_allocs) = run(ControllerKind::Hybrid);
    println!("UR5 + 2 kg payload, third period max |e|: pd {pd:.2e} rad, hybrid {hybrid:.2e} rad");
    assert_eq!((pd_allocs, hybrid_allocs), (0, 0));
    assert!(
        hybrid.is_finite() && hybrid < 0.5 * pd,
        "hybrid {hybrid} vs pd {pd}"
    );
}

/// Kinetic and potential energy equal Pinocchio's, and the simulated arm under zero torque
/// conserves their sum: RK4 over 2 s at 1 kHz on the 6- and 7-joint arms.
#[test]
fn energies_equal_pinocchio_and_the_unactuated_plant_conserves_them() {
    use halc::model::{kinetic_energy, ArmState, DynamicsWorkspace, Rk4};
    use std::num::NonZeroU32;
    for stem in ["ur5_robot", "panda_arm", "two_link_paper"] {
        let (golden, chain) = golden(stem);
        let n = chain.dof();
        let mut m = DMatrix::zeros(n, n);
        for e in &golden.energy {
            chain.mass_matrix_into(&e.q, &mut m);
            let qd = nalgebra::DVector::from_column_slice(&e.qd);
            let kinetic = 0.5 * qd.dot(&(&m * &qd));
            close(&format!("{stem} kinetic"), &[kinetic], &[e.kinetic], 1e-9);
            close(
                &format!("{stem} potential"),
                &[chain.potential_energy(&e.q)],
                &[e.potential],
                1e-9,
            );
        }
        let plant = halc::model::chain::UrdfPlant::new(
            chain.clone(),
            &halc::model::chain::UrdfRegressor::new(chain.clone()),
        );
        let start = &golden.energy[0];
        let mut state = ArmState::from_slices(&start.q, &start.qd);
        let mut ws = DynamicsWorkspace::new(n);
        let mut energy = |s: &ArmState| {
            kinetic_energy(&plant, &mut ws, s.q.as_slice(), s.qd.as_slice())
                + chain.potential_energy(s.q.as_slice())
        };
        let e0 = energy(&state);
        let mut rk4 = Rk4::new(n);
        let zero = vec![0.0; n];
        let mut worst = 0.0f64;
        for _ in 0..2000 {
            rk4.step(&plant, &mut state, &zero, 1e-3, NonZeroU32::new(1).unwrap());
            worst = worst.max((energy(&state) - e0).abs());
        }
        println!("{stem}: energy {e0:.6} J, worst drift over 2 s {worst:.2e} J");
        assert!(
            worst < 1e-6 * e0.abs().max(1.0),
            "{stem}: drift {worst} J of {e0} J"
        );
    }
}
