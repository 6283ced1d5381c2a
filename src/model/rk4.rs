//! Classical fourth-order Runge-Kutta integration of an [`ArmModel`] under zero-order-hold torque.

use std::num::NonZeroU32;

use nalgebra::SVector;

use super::ArmModel;

/// Joint positions and velocities of an `N`-joint arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState<const N: usize> {
    /// Joint positions [rad].
    pub q: SVector<f64, N>,
    /// Joint velocities [rad/s].
    pub qd: SVector<f64, N>,
}

impl<const N: usize> ArmState<N> {
    /// The arm at rest at `q = 0`.
    pub fn zero() -> Self {
        Self {
            q: SVector::zeros(),
            qd: SVector::zeros(),
        }
    }
}

/// Classical RK4 with the torque held constant over the step (zero-order hold).
#[derive(Debug, Clone, Copy, Default)]
pub struct Rk4;

impl Rk4 {
    /// Advance `state` by `dt` [s] with torque `tau` [Nm] held, split into `substeps` equal RK4 steps.
    pub fn step<M: ArmModel<N, P>, const N: usize, const P: usize>(
        model: &M,
        state: &mut ArmState<N>,
        tau: &SVector<f64, N>,
        dt: f64,
        substeps: NonZeroU32,
    ) {
        let n = substeps.get();
        let h = dt / f64::from(n);
        for _ in 0..n {
            let (q, qd) = (state.q, state.qd);
            let a1 = model.forward_dynamics(&q, &qd, tau);
            let (q2, qd2) = (q + qd * (h / 2.0), qd + a1 * (h / 2.0));
            let a2 = model.forward_dynamics(&q2, &qd2, tau);
            let (q3, qd3) = (q + qd2 * (h / 2.0), qd + a2 * (h / 2.0));
            let a3 = model.forward_dynamics(&q3, &qd3, tau);
            let (q4, qd4) = (q + qd3 * h, qd + a3 * h);
            let a4 = model.forward_dynamics(&q4, &qd4, tau);
            state.q = q + (qd + qd2 * 2.0 + qd3 * 2.0 + qd4) * (h / 6.0);
            state.qd = qd + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (h / 6.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{TwoLinkArm, TwoLinkParams};
    use nalgebra::Vector2;

    #[test]
    fn substeps_converge_towards_the_same_trajectory() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let start = ArmState {
            q: Vector2::new(0.5, 0.5),
            qd: Vector2::zeros(),
        };
        let tau = Vector2::new(0.1, -0.05);
        let run = |sub: u32, dt: f64, steps: usize| {
            let mut s = start;
            for _ in 0..steps {
                Rk4::step(&arm, &mut s, &tau, dt, NonZeroU32::new(sub).unwrap());
            }
            s
        };
        let coarse = run(1, 0.02, 50);
        let fine = run(4, 0.02, 50);
        let finest = run(1, 0.0025, 400);
        // Four sub-steps of 5 ms are the same arithmetic as 5 ms steps with the torque held.
        assert!((fine.q - run(1, 0.005, 200).q).amax() < 1e-12);
        assert!((fine.q - finest.q).amax() < (coarse.q - finest.q).amax());
    }

    #[test]
    fn a_held_torque_balancing_gravity_keeps_the_arm_still() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let q = Vector2::new(0.4, -0.3);
        let mut s = ArmState {
            q,
            qd: Vector2::zeros(),
        };
        let tau = arm.gravity(&q);
        for _ in 0..1000 {
            Rk4::step(&arm, &mut s, &tau, 1e-3, NonZeroU32::MIN);
        }
        assert!((s.q - q).amax() < 1e-12 && s.qd.amax() < 1e-12);
    }
}
