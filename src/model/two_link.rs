//! The paper's two-link planar revolute arm in a vertical plane.
//!
//! Conventions: gravity along -Y, `q1` measured from the X axis, `q2` relative to link 1. Link `i` has
//! mass `m_i`, length `l_i`, centre of mass at `lc_i` from its joint and inertia `I_i` about its centre of
//! mass.
//!
//! Parameter vector (the paper's `theta`, with its 3rd and 4th entries read as first moments):
//! `theta = [I1 + m1 lc1^2, I2 + m2 lc2^2, m1 lc1, m2 lc2, m2]`. The paper prints `m1 lc1^2, m2 lc2^2`
//! for entries 3 and 4; those cannot make the gravity and coupling terms linear in `theta`
//! (they appear as `m1 lc1 g cos q1` and `m2 l1 lc2 cos q2`), so they are a typo for the first moments.
//! The regressor uses only the known `l1` and `g`.

use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

use super::ArmModel;

/// Physical parameters of the two-link arm (index 0 = link 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkParams {
    /// Link masses [kg].
    pub m_kg: [f64; 2],
    /// Link lengths [m].
    pub l_m: [f64; 2],
    /// Distance of each link's centre of mass from its joint [m].
    pub lc_m: [f64; 2],
    /// Link inertias about their centres of mass [kg m^2].
    pub inertia_kgm2: [f64; 2],
    /// Gravitational acceleration, acting along -Y [m/s^2].
    pub gravity_m_s2: f64,
}

impl TwoLinkParams {
    /// The paper's simulation arm: `m1 = 0.2 kg`, `l1 = l2 = 0.4 m`, `lc1 = lc2 = 0.2 m`, `g = 9.81 m/s^2`.
    ///
    /// The paper gives neither `m2` nor `I1`, `I2`. We take `m2 = m1 = 0.2 kg` and thin uniform rods about
    /// their centres, `I_i = m_i l_i^2 / 12` (= 2.667e-3 kg m^2), which is consistent with `lc = l / 2`.
    pub fn paper() -> Self {
        let m = 0.2;
        let l = 0.4;
        Self {
            m_kg: [m, m],
            l_m: [l, l],
            lc_m: [0.2, 0.2],
            inertia_kgm2: [m * l * l / 12.0, m * l * l / 12.0],
            gravity_m_s2: 9.81,
        }
    }
}

/// The two-link planar arm (`N = 2` joints, `P = 5` parameters).
///
/// `M`, `C` and `G` are computed from the physical parameters; the regressor from `l1` and `g` only, so
/// the identity `Y theta = M a + C v + G` is a real check of both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkArm {
    params: TwoLinkParams,
}

impl TwoLinkArm {
    /// An arm with the given physical parameters.
    pub fn new(params: TwoLinkParams) -> Self {
        Self { params }
    }

    /// The physical parameters.
    pub fn params(&self) -> &TwoLinkParams {
        &self.params
    }

    /// The true parameter vector `[I1 + m1 lc1^2, I2 + m2 lc2^2, m1 lc1, m2 lc2, m2]`
    /// ([kg m^2, kg m^2, kg m, kg m, kg]).
    pub fn theta(&self) -> SVector<f64, 5> {
        let p = &self.params;
        SVector::<f64, 5>::new(
            p.inertia_kgm2[0] + p.m_kg[0] * p.lc_m[0] * p.lc_m[0],
            p.inertia_kgm2[1] + p.m_kg[1] * p.lc_m[1] * p.lc_m[1],
            p.m_kg[0] * p.lc_m[0],
            p.m_kg[1] * p.lc_m[1],
            p.m_kg[1],
        )
    }

    /// Potential energy of both links, zero at `y = 0` [J].
    pub fn potential_energy(&self, q: &Vector2<f64>) -> f64 {
        let p = &self.params;
        let y1 = p.lc_m[0] * q[0].sin();
        let y2 = p.l_m[0] * q[0].sin() + p.lc_m[1] * (q[0] + q[1]).sin();
        p.gravity_m_s2 * (p.m_kg[0] * y1 + p.m_kg[1] * y2)
    }
}

impl ArmModel<2, 5> for TwoLinkArm {
    fn mass_matrix(&self, q: &Vector2<f64>) -> Matrix2<f64> {
        let p = &self.params;
        let (m1, m2) = (p.m_kg[0], p.m_kg[1]);
        let (l1, lc1, lc2) = (p.l_m[0], p.lc_m[0], p.lc_m[1]);
        let (i1, i2) = (p.inertia_kgm2[0], p.inertia_kgm2[1]);
        let c2 = q[1].cos();
        let m11 = i1 + m1 * lc1 * lc1 + i2 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2);
        let m12 = i2 + m2 * (lc2 * lc2 + l1 * lc2 * c2);
        let m22 = i2 + m2 * lc2 * lc2;
        Matrix2::new(m11, m12, m12, m22)
    }

    fn coriolis(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Matrix2<f64> {
        let p = &self.params;
        // h = dM12/dq2 = -m2 l1 lc2 sin q2; Christoffel symbols of M give this C.
        let h = -p.m_kg[1] * p.l_m[0] * p.lc_m[1] * q[1].sin();
        Matrix2::new(h * qd[1], h * (qd[0] + qd[1]), -h * qd[0], 0.0)
    }

    fn gravity(&self, q: &Vector2<f64>) -> Vector2<f64> {
        let p = &self.params;
        let g = p.gravity_m_s2;
        let c1 = q[0].cos();
        let c12 = (q[0] + q[1]).cos();
        let g2 = p.m_kg[1] * p.lc_m[1] * g * c12;
        let g1 = (p.m_kg[0] * p.lc_m[0] + p.m_kg[1] * p.l_m[0]) * g * c1 + g2;
        Vector2::new(g1, g2)
    }

    fn regressor(
        &self,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        qd_r: &Vector2<f64>,
        qdd_r: &Vector2<f64>,
    ) -> SMatrix<f64, 2, 5> {
        let l1 = self.params.l_m[0];
        let g = self.params.gravity_m_s2;
        let (s2, c2) = q[1].sin_cos();
        let c1 = q[0].cos();
        let c12 = (q[0] + q[1]).cos();
        let (a1, a2) = (qdd_r[0], qdd_r[1]);
        let (v1, v2) = (qd_r[0], qd_r[1]);
        let y14 =
            l1 * c2 * (2.0 * a1 + a2) - l1 * s2 * (qd[1] * v1 + (qd[0] + qd[1]) * v2) + g * c12;
        let y24 = l1 * c2 * a1 + l1 * s2 * qd[0] * v1 + g * c12;
        #[rustfmt::skip]
        let y = SMatrix::<f64, 2, 5>::new(
            a1, a1 + a2, g * c1, y14, l1 * l1 * a1 + l1 * g * c1,
            0.0, a1 + a2, 0.0, y24, 0.0,
        );
        y
    }

    fn theta(&self) -> SVector<f64, 5> {
        TwoLinkArm::theta(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ArmState, Rk4};
    use rand::{Rng, SeedableRng};
    use std::num::NonZeroU32;

    fn random_vec(rng: &mut impl Rng, scale: f64) -> Vector2<f64> {
        Vector2::new(rng.gen_range(-scale..scale), rng.gen_range(-scale..scale))
    }

    #[test]
    fn regressor_times_theta_equals_the_dynamics_on_random_states() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let theta = arm.theta();
        let mut rng = rand::rngs::StdRng::seed_from_u64(0x4841_4c43);
        for _ in 0..1000 {
            let q = random_vec(&mut rng, 4.0);
            let qd = random_vec(&mut rng, 5.0);
            let qdd = random_vec(&mut rng, 20.0);
            let lhs = arm.regressor(&q, &qd, &qd, &qdd) * theta;
            let rhs = arm.mass_matrix(&q) * qdd + arm.coriolis(&q, &qd) * qd + arm.gravity(&q);
            assert!((lhs - rhs).amax() < 1e-12, "{lhs} vs {rhs}");
        }
    }

    #[test]
    fn regressor_with_distinct_reference_signals_matches_the_dynamics() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for _ in 0..1000 {
            let (q, qd) = (random_vec(&mut rng, 4.0), random_vec(&mut rng, 5.0));
            let (v, a) = (random_vec(&mut rng, 5.0), random_vec(&mut rng, 20.0));
            let lhs = arm.regressor(&q, &qd, &v, &a) * arm.theta();
            let rhs = arm.mass_matrix(&q) * a + arm.coriolis(&q, &qd) * v + arm.gravity(&q);
            assert!((lhs - rhs).amax() < 1e-12);
        }
    }

    #[test]
    fn mdot_minus_two_c_is_skew_symmetric() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let h = 1e-6;
        for _ in 0..200 {
            let q = random_vec(&mut rng, 4.0);
            let qd = random_vec(&mut rng, 5.0);
            let mdot =
                (arm.mass_matrix(&(q + qd * h)) - arm.mass_matrix(&(q - qd * h))) / (2.0 * h);
            let n = mdot - 2.0 * arm.coriolis(&q, &qd);
            assert!((n + n.transpose()).amax() < 1e-8, "{n}");
            // And it is not trivially zero: the check has something to test.
            assert!(n.amax() > 0.0 || qd.amax() == 0.0);
        }
    }

    #[test]
    fn paper_theta_has_the_documented_values() {
        let theta = TwoLinkArm::new(TwoLinkParams::paper()).theta();
        let i = 0.2 * 0.16 / 12.0;
        let expected = SVector::<f64, 5>::new(i + 0.008, i + 0.008, 0.04, 0.04, 0.2);
        assert!((theta - expected).amax() < 1e-15);
    }

    #[test]
    fn forward_dynamics_inverts_the_equation_of_motion() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for _ in 0..200 {
            let (q, qd) = (random_vec(&mut rng, 4.0), random_vec(&mut rng, 5.0));
            let tau = random_vec(&mut rng, 2.0);
            let qdd = arm.forward_dynamics(&q, &qd, &tau);
            let back = arm.mass_matrix(&q) * qdd + arm.coriolis(&q, &qd) * qd + arm.gravity(&q);
            assert!((back - tau).amax() < 1e-12);
        }
    }

    #[test]
    fn energy_is_conserved_with_zero_torque_over_ten_seconds() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut state = ArmState::<2> {
            q: Vector2::new(0.3, -0.8),
            qd: Vector2::new(1.0, -2.0),
        };
        let energy = |s: &ArmState<2>| arm.kinetic_energy(&s.q, &s.qd) + arm.potential_energy(&s.q);
        let e0 = energy(&state);
        let tau = Vector2::zeros();
        let one = NonZeroU32::new(1).unwrap();
        let mut max_drift: f64 = 0.0;
        for _ in 0..10_000 {
            Rk4::step(&arm, &mut state, &tau, 1e-3, one);
            max_drift = max_drift.max((energy(&state) - e0).abs());
        }
        // Measured: 8.0e-8 J over 10 s at 1 ms for this swing (E0 = 0.175 J); bound with margin.
        assert!(max_drift < 5e-7, "energy drift {max_drift} J");
        // The arm really moved through the swing.
        assert!(state.q.amax() > 0.1);
    }
}
