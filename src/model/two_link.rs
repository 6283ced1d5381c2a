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

use nalgebra::DMatrix;

use super::{ArmDynamics, RegressorModel};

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
    pub fn theta(&self) -> [f64; 5] {
        let p = &self.params;
        [
            p.inertia_kgm2[0] + p.m_kg[0] * p.lc_m[0] * p.lc_m[0],
            p.inertia_kgm2[1] + p.m_kg[1] * p.lc_m[1] * p.lc_m[1],
            p.m_kg[0] * p.lc_m[0],
            p.m_kg[1] * p.lc_m[1],
            p.m_kg[1],
        ]
    }

    /// Potential energy of both links, zero at `y = 0` [J].
    pub fn potential_energy(&self, q: &[f64]) -> f64 {
        let p = &self.params;
        let y1 = p.lc_m[0] * q[0].sin();
        let y2 = p.l_m[0] * q[0].sin() + p.lc_m[1] * (q[0] + q[1]).sin();
        p.gravity_m_s2 * (p.m_kg[0] * y1 + p.m_kg[1] * y2)
    }
}

/// The names of `theta`'s entries, with units.
const PARAMETER_NAMES: [&str; 5] = [
    "I1 + m1 lc1^2 [kg m^2]",
    "I2 + m2 lc2^2 [kg m^2]",
    "m1 lc1 [kg m]",
    "m2 lc2 [kg m]",
    "m2 [kg]",
];

impl RegressorModel for TwoLinkArm {
    fn dof(&self) -> usize {
        2
    }

    fn parameter_count(&self) -> usize {
        5
    }

    fn parameter_names(&self) -> Vec<String> {
        PARAMETER_NAMES.iter().map(|n| (*n).to_owned()).collect()
    }

    fn regressor_into(&self, q: &[f64], qd: &[f64], v: &[f64], a: &[f64], y: &mut DMatrix<f64>) {
        let l1 = self.params.l_m[0];
        let g = self.params.gravity_m_s2;
        let (s2, c2) = q[1].sin_cos();
        let c1 = q[0].cos();
        let c12 = (q[0] + q[1]).cos();
        let (a1, a2) = (a[0], a[1]);
        let (v1, v2) = (v[0], v[1]);
        let y14 =
            l1 * c2 * (2.0 * a1 + a2) - l1 * s2 * (qd[1] * v1 + (qd[0] + qd[1]) * v2) + g * c12;
        let y24 = l1 * c2 * a1 + l1 * s2 * qd[0] * v1 + g * c12;
        let rows = [
            [a1, a1 + a2, g * c1, y14, l1 * l1 * a1 + l1 * g * c1],
            [0.0, a1 + a2, 0.0, y24, 0.0],
        ];
        for (i, row) in rows.iter().enumerate() {
            for (j, value) in row.iter().enumerate() {
                y[(i, j)] = *value;
            }
        }
    }
}

impl ArmDynamics for TwoLinkArm {
    fn dof(&self) -> usize {
        2
    }

    fn mass_matrix_into(&self, q: &[f64], m: &mut DMatrix<f64>) {
        let p = &self.params;
        let (m1, m2) = (p.m_kg[0], p.m_kg[1]);
        let (l1, lc1, lc2) = (p.l_m[0], p.lc_m[0], p.lc_m[1]);
        let (i1, i2) = (p.inertia_kgm2[0], p.inertia_kgm2[1]);
        let c2 = q[1].cos();
        let m11 = i1 + m1 * lc1 * lc1 + i2 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2);
        let m12 = i2 + m2 * (lc2 * lc2 + l1 * lc2 * c2);
        let m22 = i2 + m2 * lc2 * lc2;
        m[(0, 0)] = m11;
        m[(0, 1)] = m12;
        m[(1, 0)] = m12;
        m[(1, 1)] = m22;
    }

    fn coriolis_into(&self, q: &[f64], qd: &[f64], c: &mut DMatrix<f64>) {
        let p = &self.params;
        // h = dM12/dq2 = -m2 l1 lc2 sin q2; Christoffel symbols of M give this C.
        let h = -p.m_kg[1] * p.l_m[0] * p.lc_m[1] * q[1].sin();
        c[(0, 0)] = h * qd[1];
        c[(0, 1)] = h * (qd[0] + qd[1]);
        c[(1, 0)] = -h * qd[0];
        c[(1, 1)] = 0.0;
    }

    fn gravity_into(&self, q: &[f64], g_out: &mut [f64]) {
        let p = &self.params;
        let g = p.gravity_m_s2;
        let c1 = q[0].cos();
        let c12 = (q[0] + q[1]).cos();
        let g2 = p.m_kg[1] * p.lc_m[1] * g * c12;
        let g1 = (p.m_kg[0] * p.lc_m[0] + p.m_kg[1] * p.l_m[0]) * g * c1 + g2;
        g_out[0] = g1;
        g_out[1] = g2;
    }

    fn true_parameters(&self) -> Vec<f64> {
        self.theta().to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{forward_dynamics, kinetic_energy, ArmState, DynamicsWorkspace, Rk4};
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use std::num::NonZeroU32;

    fn random_vec(rng: &mut impl Rng, scale: f64) -> DVector<f64> {
        DVector::from_fn(2, |_, _| rng.gen_range(-scale..scale))
    }

    // The trait's allocating forms on nalgebra vectors, for readable identities below.
    fn mass(arm: &TwoLinkArm, q: &DVector<f64>) -> DMatrix<f64> {
        arm.mass_matrix(q.as_slice())
    }

    fn coriolis(arm: &TwoLinkArm, q: &DVector<f64>, qd: &DVector<f64>) -> DMatrix<f64> {
        arm.coriolis(q.as_slice(), qd.as_slice())
    }

    fn gravity(arm: &TwoLinkArm, q: &DVector<f64>) -> DVector<f64> {
        arm.gravity(q.as_slice())
    }

    fn regressor(
        arm: &TwoLinkArm,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        v: &DVector<f64>,
        a: &DVector<f64>,
    ) -> DMatrix<f64> {
        arm.regressor(q.as_slice(), qd.as_slice(), v.as_slice(), a.as_slice())
    }

    fn theta(arm: &TwoLinkArm) -> DVector<f64> {
        DVector::from_vec(arm.true_parameters())
    }

    #[test]
    fn regressor_times_theta_equals_the_dynamics_on_random_states() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let theta = theta(&arm);
        let mut rng = rand::rngs::StdRng::seed_from_u64(0x4841_4c43);
        for _ in 0..1000 {
            let q = random_vec(&mut rng, 4.0);
            let qd = random_vec(&mut rng, 5.0);
            let qdd = random_vec(&mut rng, 20.0);
            let lhs = regressor(&arm, &q, &qd, &qd, &qdd) * &theta;
            let rhs = mass(&arm, &q) * &qdd + coriolis(&arm, &q, &qd) * &qd + gravity(&arm, &q);
            assert!((&lhs - &rhs).amax() < 1e-12, "{lhs} vs {rhs}");
        }
    }

    #[test]
    fn regressor_with_distinct_reference_signals_matches_the_dynamics() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for _ in 0..1000 {
            let (q, qd) = (random_vec(&mut rng, 4.0), random_vec(&mut rng, 5.0));
            let (v, a) = (random_vec(&mut rng, 5.0), random_vec(&mut rng, 20.0));
            let lhs = regressor(&arm, &q, &qd, &v, &a) * theta(&arm);
            let rhs = mass(&arm, &q) * &a + coriolis(&arm, &q, &qd) * &v + gravity(&arm, &q);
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
            let mdot = (mass(&arm, &(&q + &qd * h)) - mass(&arm, &(&q - &qd * h))) / (2.0 * h);
            let n = mdot - 2.0 * coriolis(&arm, &q, &qd);
            assert!((&n + n.transpose()).amax() < 1e-8, "{n}");
            // And it is not trivially zero: the check has something to test.
            assert!(n.amax() > 0.0 || qd.amax() == 0.0);
        }
    }

    #[test]
    fn paper_theta_has_the_documented_values() {
        let theta = theta(&TwoLinkArm::new(TwoLinkParams::paper()));
        let i = 0.2 * 0.16 / 12.0;
        let expected = DVector::from_vec(vec![i + 0.008, i + 0.008, 0.04, 0.04, 0.2]);
        assert!((theta - expected).amax() < 1e-15);
    }

    #[test]
    fn forward_dynamics_inverts_the_equation_of_motion() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut ws = DynamicsWorkspace::new(2);
        for _ in 0..200 {
            let (q, qd) = (random_vec(&mut rng, 4.0), random_vec(&mut rng, 5.0));
            let tau = random_vec(&mut rng, 2.0);
            let mut qdd = DVector::zeros(2);
            forward_dynamics(
                &arm,
                &mut ws,
                q.as_slice(),
                qd.as_slice(),
                tau.as_slice(),
                qdd.as_mut_slice(),
            );
            let back = mass(&arm, &q) * &qdd + coriolis(&arm, &q, &qd) * &qd + gravity(&arm, &q);
            assert!((back - tau).amax() < 1e-12);
        }
    }

    #[test]
    fn energy_is_conserved_with_zero_torque_over_ten_seconds() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut state = ArmState::from_slices(&[0.3, -0.8], &[1.0, -2.0]);
        let mut ws = DynamicsWorkspace::new(2);
        let mut energy = |s: &ArmState| {
            kinetic_energy(&arm, &mut ws, s.q.as_slice(), s.qd.as_slice())
                + arm.potential_energy(s.q.as_slice())
        };
        let e0 = energy(&state);
        let tau = [0.0; 2];
        let one = NonZeroU32::new(1).unwrap();
        let mut rk4 = Rk4::new(2);
        let mut max_drift: f64 = 0.0;
        for _ in 0..10_000 {
            rk4.step(&arm, &mut state, &tau, 1e-3, one);
            max_drift = max_drift.max((energy(&state) - e0).abs());
        }
        // Measured: 8.0e-8 J over 10 s at 1 ms for this swing (E0 = 0.175 J); bound with margin.
        assert!(max_drift < 5e-7, "energy drift {max_drift} J");
        // The arm really moved through the swing.
        assert!(state.q.amax() > 0.1);
    }
}
