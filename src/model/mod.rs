//! Arm dynamics: the [`ArmModel`] trait (mass matrix, Christoffel-form Coriolis matrix, gravity and the
//! linear-in-parameters regressor `Y`), the first concrete arm ([`TwoLinkArm`]) and the RK4 plant
//! integrator ([`Rk4`]).
//!
//! Everything here uses nalgebra static-size types, so a model evaluation never allocates. The control
//! law is generic over [`ArmModel`]; adding an arm means implementing this trait, nothing else.

mod rk4;
mod two_link;

pub use rk4::{ArmState, Rk4};
pub use two_link::{TwoLinkArm, TwoLinkParams};

use nalgebra::{SMatrix, SVector};

/// Rigid-arm dynamics `M(q) qdd + C(q, qd) qd + G(q) = tau` with `N` joints and `P` dynamic parameters.
///
/// Implementations must satisfy, for every state, `regressor(q, qd, v, a) * theta() =
/// mass_matrix(q) a + coriolis(q, qd) v + gravity(q)` (exactly, up to rounding), and `coriolis` must be
/// the Christoffel-symbol form so that `Mdot - 2 C` is skew-symmetric.
pub trait ArmModel<const N: usize, const P: usize> {
    /// Joint-space inertia matrix `M(q)` [kg m^2], symmetric positive definite.
    fn mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N>;

    /// Coriolis and centrifugal matrix `C(q, qd)` in Christoffel form [kg m^2 / s].
    fn coriolis(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, N, N>;

    /// Gravity torque vector `G(q)` [Nm].
    fn gravity(&self, q: &SVector<f64, N>) -> SVector<f64, N>;

    /// The regressor `Y(q, qd, qd_r, qdd_r)` with `Y theta = M(q) qdd_r + C(q, qd) qd_r + G(q)`.
    ///
    /// It uses only the quantities a controller knows (kinematic lengths, gravity), never `theta`.
    fn regressor(
        &self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        qd_r: &SVector<f64, N>,
        qdd_r: &SVector<f64, N>,
    ) -> SMatrix<f64, N, P>;

    /// The true dynamic parameter vector `theta` of this arm instance (units per entry, see the model).
    fn theta(&self) -> SVector<f64, P>;

    /// Number of joints `N`.
    fn dof(&self) -> usize {
        N
    }

    /// Number of dynamic parameters `P`.
    fn param_count(&self) -> usize {
        P
    }

    /// Joint accelerations `qdd = M^-1 (tau - C qd - G)` [rad/s^2] for torques `tau` [Nm].
    ///
    /// Solved with a stack-allocated Cholesky factorisation of `M` (symmetric positive definite for any
    /// physical arm). Should `M` not be positive definite (a broken model or a non-finite state) the
    /// result is NaN, which callers detect as non-finite.
    fn forward_dynamics(
        &self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        tau: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        let m = self.mass_matrix(q);
        let rhs = tau - self.coriolis(q, qd) * qd - self.gravity(q);
        match m.cholesky() {
            Some(chol) => chol.solve(&rhs),
            None => SVector::from_element(f64::NAN),
        }
    }

    /// Kinetic energy `qd^T M(q) qd / 2` [J].
    fn kinetic_energy(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> f64 {
        0.5 * qd.dot(&(self.mass_matrix(q) * qd))
    }
}
