//! A joint subset of a URDF (`UrdfOptions`): the UR5 restricted to its first three joints, the
//! wrist held, has the full UR5's dynamics with the wrist at the held position and at rest
//! (both chains are checked against Pinocchio in `urdf_dynamics.rs`).

use crate::arm_support::{arms_dir, close, golden};
use halc::model::urdf::{load_urdf, load_urdf_with, UrdfOptions};
use nalgebra::{DMatrix, DVector, Vector3};

const ARM: [&str; 3] = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"];
const WRIST: [&str; 3] = ["wrist_1_joint", "wrist_2_joint", "wrist_3_joint"];

/// Both chains are halc's: only rounding may differ.
fn same(what: &str, x: &[f64], y: &[f64]) {
    close(what, x, y, 1e-12);
}

fn block(m: &DMatrix<f64>, n: usize) -> Vec<f64> {
    (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|ij| m[ij])
        .collect()
}

/// The first three joints, then the same state with the wrist at `wrist` and at rest.
#[test]
fn the_ur5s_first_three_joints_equal_the_full_arm_with_the_wrist_held_at_rest() {
    let dir = arms_dir();
    let golden = golden("ur5_robot");
    let urdf = dir.join("ur5_robot.urdf");
    let gravity = Vector3::from(golden.gravity);
    let full = load_urdf(&urdf, gravity).unwrap().chain;
    // Held at 0 (the default) and at positions within the limits.
    for wrist in [[0.0; 3], [0.4, -1.1, 2.5]] {
        let options = UrdfOptions {
            joints: Some(ARM.iter().map(|s| s.to_string()).collect()),
            held: if wrist == [0.0; 3] {
                vec![]
            } else {
                WRIST.iter().map(|s| s.to_string()).zip(wrist).collect()
            },
        };
        let arm = load_urdf_with(&urdf, gravity, &options).unwrap();
        let sub = &arm.chain;
        let names: Vec<&str> = sub.joints().iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ARM);
        // The wrist links and the tool are lumped into the elbow's body.
        assert!(arm
            .lumped
            .iter()
            .any(|(link, joint)| link == "wrist_3_link" && joint == "elbow_joint"));
        let total: f64 = (0..6).map(|i| full.parameters()[10 * i]).sum();
        let sub_total: f64 = (0..3).map(|i| sub.parameters()[10 * i]).sum();
        assert!((total - sub_total).abs() < 1e-12, "{total} vs {sub_total}");

        let ext = |x: &[f64], tail: [f64; 3]| [&x[..3], &tail[..]].concat();
        let rest = [0.0; 3];
        let (mut m6, mut m3) = (DMatrix::zeros(6, 6), DMatrix::zeros(3, 3));
        let (mut c6, mut c3) = (DMatrix::zeros(6, 6), DMatrix::zeros(3, 3));
        let (mut y3, mut t6, mut t3) = (DMatrix::zeros(3, 30), vec![0.0; 6], vec![0.0; 3]);
        let pi3 = DVector::from_vec(sub.parameters());
        for (k, s) in golden.states.iter().enumerate() {
            let at = |what: &str| format!("wrist {wrist:?}, state {k}: {what}");
            let (q6, qd6) = (ext(&s.q, wrist), ext(&s.qd, rest));
            let (q3, qd3, qdd3) = (&s.q[..3], &s.qd[..3], &s.qdd[..3]);
            full.inverse_dynamics_into(&q6, &qd6, &ext(&s.qdd, rest), &mut t6);
            sub.inverse_dynamics_into(q3, qd3, qdd3, &mut t3);
            same(&at("tau"), &t3, &t6[..3]);
            full.mass_matrix_into(&q6, &mut m6);
            sub.mass_matrix_into(q3, &mut m3);
            same(&at("M"), &block(&m3, 3), &block(&m6, 3));
            full.gravity_into(&q6, &mut t6);
            sub.gravity_into(q3, &mut t3);
            same(&at("g"), &t3, &t6[..3]);
            full.coriolis_into(&q6, &qd6, &mut c6);
            sub.coriolis_into(q3, qd3, &mut c3);
            same(&at("C"), &block(&c3, 3), &block(&c6, 3));
            let (v6, a6) = (ext(&s.v, rest), ext(&s.a, rest));
            full.reference_torque_into(&q6, &qd6, &v6, &a6, true, &mut t6);
            sub.regressor_into(q3, qd3, &s.v[..3], &s.a[..3], &mut y3);
            same(&at("Y_ref pi"), (&y3 * &pi3).as_slice(), &t6[..3]);
        }
    }
}
