//! Plant-side algorithms over an [`ArmDynamics`]: forward dynamics and classical RK4 under a
//! zero-order-hold torque. The work buffers ([`DynamicsWorkspace`], [`Rk4`]) are allocated once
//! for a joint count; the algorithms write into them and never allocate.

// Numeric kernels over several same-length vectors read best indexed by joint.
#![allow(clippy::needless_range_loop)]

use std::num::NonZeroU32;

use nalgebra::{Cholesky, DMatrix, DVector};

use super::{mat_vec_into, ArmDynamics};

/// Joint positions and velocities of an arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmState {
    /// Joint positions [rad].
    pub q: DVector<f64>,
    /// Joint velocities [rad/s].
    pub qd: DVector<f64>,
}

impl ArmState {
    /// The arm at rest at `q = 0`, with `dof` joints.
    pub fn zero(dof: usize) -> Self {
        Self {
            q: DVector::zeros(dof),
            qd: DVector::zeros(dof),
        }
    }

    /// A state from position and velocity slices of equal length.
    pub fn from_slices(q: &[f64], qd: &[f64]) -> Self {
        debug_assert_eq!(q.len(), qd.len());
        Self {
            q: DVector::from_column_slice(q),
            qd: DVector::from_column_slice(qd),
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.q.len()
    }
}

/// Buffers for [`ArmDynamics::accelerating_torque_into`]'s default: `C`, `G` and `C qd`.
#[derive(Debug, Clone)]
pub struct BiasScratch {
    /// `C(q, qd)`.
    pub c: DMatrix<f64>,
    /// `G(q)`.
    pub g: Vec<f64>,
    /// `C(q, qd) qd`.
    pub c_qd: Vec<f64>,
}

impl BiasScratch {
    /// Buffers for `dof` joints.
    pub fn new(dof: usize) -> Self {
        Self {
            c: DMatrix::zeros(dof, dof),
            g: vec![0.0; dof],
            c_qd: vec![0.0; dof],
        }
    }
}

/// Buffers of one forward-dynamics evaluation for a `dof`-joint arm.
#[derive(Debug, Clone)]
pub struct DynamicsWorkspace {
    /// `M(q)`, then its Cholesky factor.
    m: DMatrix<f64>,
    bias: BiasScratch,
    rhs: DVector<f64>,
}

impl DynamicsWorkspace {
    /// Buffers for `dof` joints.
    pub fn new(dof: usize) -> Self {
        Self {
            m: DMatrix::zeros(dof, dof),
            bias: BiasScratch::new(dof),
            rhs: DVector::zeros(dof),
        }
    }

    /// Number of joints the buffers are sized for.
    pub fn dof(&self) -> usize {
        self.rhs.len()
    }
}

/// Joint accelerations `qdd = M^-1 (tau - C qd - G)` [rad/s^2] for torques `tau` [Nm].
///
/// Solved with a Cholesky factorisation of `M` in the workspace (symmetric positive definite for
/// any physical arm). Should `M` not be positive definite (a broken model or a non-finite state)
/// `qdd` is NaN, which callers detect as non-finite; only then is the factor buffer reallocated.
pub fn forward_dynamics(
    model: &impl ArmDynamics,
    ws: &mut DynamicsWorkspace,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
    qdd: &mut [f64],
) {
    let n = ws.dof();
    model.mass_matrix_into(q, &mut ws.m);
    model.accelerating_torque_into(q, qd, tau, &mut ws.bias, ws.rhs.as_mut_slice());
    // Cholesky takes the matrix by value and hands it back through `unpack`: the buffer is reused.
    let m = std::mem::replace(&mut ws.m, DMatrix::zeros(0, 0));
    match Cholesky::new(m) {
        Some(chol) => {
            chol.solve_mut(&mut ws.rhs);
            ws.m = chol.unpack();
            qdd.copy_from_slice(ws.rhs.as_slice());
        }
        None => {
            ws.m = DMatrix::zeros(n, n);
            qdd.fill(f64::NAN);
        }
    }
}

/// Kinetic energy `qd^T M(q) qd / 2` [J].
pub fn kinetic_energy(
    model: &impl ArmDynamics,
    ws: &mut DynamicsWorkspace,
    q: &[f64],
    qd: &[f64],
) -> f64 {
    model.mass_matrix_into(q, &mut ws.m);
    let m_qd = &mut ws.bias.c_qd;
    mat_vec_into(&ws.m, qd, m_qd);
    let mut acc = 0.0;
    for (i, (v, m_qd)) in qd.iter().zip(m_qd.iter()).enumerate() {
        acc = if i == 0 { v * m_qd } else { acc + v * m_qd };
    }
    0.5 * acc
}

/// Classical RK4 with the torque held constant over the step (zero-order hold), with its
/// stage buffers for one joint count.
#[derive(Debug, Clone)]
pub struct Rk4 {
    ws: DynamicsWorkspace,
    /// Stage positions and velocities `q1..q4`, `qd1..qd4` (stage 1 is the step's start) and
    /// accelerations `a1..a4`.
    q: [Vec<f64>; 4],
    qd: [Vec<f64>; 4],
    a: [Vec<f64>; 4],
}

impl Rk4 {
    /// An integrator for `dof` joints.
    pub fn new(dof: usize) -> Self {
        Self {
            ws: DynamicsWorkspace::new(dof),
            q: std::array::from_fn(|_| vec![0.0; dof]),
            qd: std::array::from_fn(|_| vec![0.0; dof]),
            a: std::array::from_fn(|_| vec![0.0; dof]),
        }
    }

    /// Number of joints the integrator is sized for.
    pub fn dof(&self) -> usize {
        self.ws.dof()
    }

    /// Advance `state` by `dt` [s] with torque `tau` [Nm] held, split into `substeps` equal RK4
    /// steps. Allocation-free.
    pub fn step(
        &mut self,
        model: &impl ArmDynamics,
        state: &mut ArmState,
        tau: &[f64],
        dt: f64,
        substeps: NonZeroU32,
    ) {
        let count = substeps.get();
        let h = dt / f64::from(count);
        let n = self.dof();
        let Self {
            ws,
            q: [q1, q2, q3, q4],
            qd: [qd1, qd2, qd3, qd4],
            a: [a1, a2, a3, a4],
        } = self;
        for _ in 0..count {
            q1.copy_from_slice(state.q.as_slice());
            qd1.copy_from_slice(state.qd.as_slice());
            forward_dynamics(model, ws, q1, qd1, tau, a1);
            for i in 0..n {
                q2[i] = q1[i] + qd1[i] * (h / 2.0);
                qd2[i] = qd1[i] + a1[i] * (h / 2.0);
            }
            forward_dynamics(model, ws, q2, qd2, tau, a2);
            for i in 0..n {
                q3[i] = q1[i] + qd2[i] * (h / 2.0);
                qd3[i] = qd1[i] + a2[i] * (h / 2.0);
            }
            forward_dynamics(model, ws, q3, qd3, tau, a3);
            for i in 0..n {
                q4[i] = q1[i] + qd3[i] * h;
                qd4[i] = qd1[i] + a3[i] * h;
            }
            forward_dynamics(model, ws, q4, qd4, tau, a4);
            for i in 0..n {
                state.q[i] = q1[i] + (qd1[i] + qd2[i] * 2.0 + qd3[i] * 2.0 + qd4[i]) * (h / 6.0);
                state.qd[i] = qd1[i] + (a1[i] + a2[i] * 2.0 + a3[i] * 2.0 + a4[i]) * (h / 6.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{TwoLinkArm, TwoLinkParams};

    #[test]
    fn substeps_converge_towards_the_same_trajectory() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let start = ArmState::from_slices(&[0.5, 0.5], &[0.0, 0.0]);
        let tau = [0.1, -0.05];
        let run = |sub: u32, dt: f64, steps: usize| {
            let mut rk4 = Rk4::new(2);
            let mut s = start.clone();
            for _ in 0..steps {
                rk4.step(&arm, &mut s, &tau, dt, NonZeroU32::new(sub).unwrap());
            }
            s
        };
        let coarse = run(1, 0.02, 50);
        let fine = run(4, 0.02, 50);
        let finest = run(1, 0.0025, 400);
        // Four sub-steps of 5 ms are the same arithmetic as 5 ms steps with the torque held.
        assert!((&fine.q - run(1, 0.005, 200).q).amax() < 1e-12);
        assert!((&fine.q - &finest.q).amax() < (&coarse.q - &finest.q).amax());
    }

    #[test]
    fn a_held_torque_balancing_gravity_keeps_the_arm_still() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let q = [0.4, -0.3];
        let mut s = ArmState::from_slices(&q, &[0.0, 0.0]);
        let mut tau = [0.0; 2];
        arm.gravity_into(&q, &mut tau);
        let mut rk4 = Rk4::new(2);
        for _ in 0..1000 {
            rk4.step(&arm, &mut s, &tau, 1e-3, NonZeroU32::MIN);
        }
        let q_err = (s.q - DVector::from_column_slice(&q)).amax();
        assert!(q_err < 1e-12 && s.qd.amax() < 1e-12);
    }

    #[test]
    fn a_mass_matrix_that_is_not_positive_definite_gives_nan_and_the_workspace_recovers() {
        #[derive(Debug)]
        struct Broken;
        impl ArmDynamics for Broken {
            fn dof(&self) -> usize {
                1
            }
            fn mass_matrix_into(&self, q: &[f64], m: &mut DMatrix<f64>) {
                m[(0, 0)] = q[0];
            }
            fn coriolis_into(&self, _: &[f64], _: &[f64], c: &mut DMatrix<f64>) {
                c.fill(0.0);
            }
            fn gravity_into(&self, _: &[f64], g: &mut [f64]) {
                g.fill(0.0);
            }
            fn true_parameters(&self) -> Vec<f64> {
                Vec::new()
            }
        }
        let mut ws = DynamicsWorkspace::new(1);
        let mut qdd = [0.0];
        forward_dynamics(&Broken, &mut ws, &[-1.0], &[0.0], &[1.0], &mut qdd);
        assert!(qdd[0].is_nan());
        forward_dynamics(&Broken, &mut ws, &[4.0], &[0.0], &[1.0], &mut qdd);
        assert_eq!(qdd[0], 0.25);
    }
}
