//! Arm models behind two seams, with sizes chosen at run time.
//!
//! - [`RegressorModel`]: what a controller may know of an arm: its joint count, the layout of the
//!   parameter vector it estimates and the regressor `Y(q, qd, v, a)`. Nothing else: a controller
//!   never sees true dynamics or true parameters.
//! - [`ArmDynamics`]: what only a plant knows: the true `M(q)`, `C(q, qd)`, `G(q)` and the true
//!   parameters in the controller's layout (for reporting how far an estimate is from them).
//!
//! [`ControllerModel`] and [`PlantModel`] are the arms halc ships, chosen once at start-up from
//! `[robot] model`; everything above is written against the two traits. Sizes are dynamic
//! (joints 1..=8, any parameter count) and allocated once when a model, a [`DynamicsWorkspace`]
//! or an [`Rk4`] is built; the per-cycle functions write into those buffers and never allocate.
//! Sums run in index order with the first product assigned (the order nalgebra's fixed-size
//! products use), so results do not depend on how a model stores its matrices.

// Numeric kernels over several same-length vectors read best indexed by joint.
#![allow(clippy::needless_range_loop)]

pub mod chain;
mod dynamics;
mod two_link;
pub mod urdf;

pub use dynamics::{
    forward_dynamics, kinetic_energy, ArmState, BiasScratch, DynamicsWorkspace, Rk4,
};
pub use two_link::{TwoLinkArm, TwoLinkParams};

use nalgebra::{DMatrix, DVector};

/// What the controller knows of an arm: joints, the parameter layout and the regressor.
pub trait RegressorModel {
    /// Number of joints.
    fn dof(&self) -> usize;

    /// Number of parameters the regressor multiplies (the length of `theta`).
    fn parameter_count(&self) -> usize;

    /// One name per parameter, in `theta`'s order (with units), for logs and reports.
    fn parameter_names(&self) -> Vec<String>;

    /// Writes `Y(q, qd, v, a)` (dof x parameter_count) into `y`, with
    /// `Y theta = M(q) a + C(q, qd) v + G(q)` for the arm's true `theta`. `y` must have that
    /// shape. Uses only what a controller knows (kinematics, gravity), never `theta`.
    fn regressor_into(&self, q: &[f64], qd: &[f64], v: &[f64], a: &[f64], y: &mut DMatrix<f64>);

    /// [`Self::regressor_into`] a new matrix (allocates; for set-up, tools and tests).
    fn regressor(&self, q: &[f64], qd: &[f64], v: &[f64], a: &[f64]) -> DMatrix<f64> {
        let mut y = DMatrix::zeros(self.dof(), self.parameter_count());
        self.regressor_into(q, qd, v, a, &mut y);
        y
    }
}

/// What only a plant knows: the true rigid-arm dynamics `M(q) qdd + C(q, qd) qd + G(q) = tau`.
pub trait ArmDynamics {
    /// Number of joints.
    fn dof(&self) -> usize;

    /// Writes the joint-space inertia matrix `M(q)` [kg m^2] (dof x dof, symmetric positive
    /// definite) into `m`.
    fn mass_matrix_into(&self, q: &[f64], m: &mut DMatrix<f64>);

    /// Writes the Coriolis and centrifugal matrix `C(q, qd)` [kg m^2 / s] in Christoffel form
    /// (so that `Mdot - 2 C` is skew-symmetric) into `c`.
    fn coriolis_into(&self, q: &[f64], qd: &[f64], c: &mut DMatrix<f64>);

    /// Writes the gravity torque `G(q)` [Nm] into `g`.
    fn gravity_into(&self, q: &[f64], g: &mut [f64]);

    /// The true parameter vector in the layout of the matching [`RegressorModel`].
    fn true_parameters(&self) -> Vec<f64>;

    /// Writes `tau - C(q, qd) qd - G(q)` [Nm], the torque left to accelerate the arm, into
    /// `out`. The default builds `C` and `G` in `scratch`; a model with a cheaper route (one
    /// Newton-Euler pass) overrides it.
    fn accelerating_torque_into(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        scratch: &mut BiasScratch,
        out: &mut [f64],
    ) {
        self.coriolis_into(q, qd, &mut scratch.c);
        self.gravity_into(q, &mut scratch.g);
        mat_vec_into(&scratch.c, qd, &mut scratch.c_qd);
        for i in 0..out.len() {
            out[i] = tau[i] - scratch.c_qd[i] - scratch.g[i];
        }
    }

    /// [`Self::mass_matrix_into`] a new matrix (allocates; for set-up, tools and tests).
    fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        let n = ArmDynamics::dof(self);
        let mut m = DMatrix::zeros(n, n);
        self.mass_matrix_into(q, &mut m);
        m
    }

    /// [`Self::coriolis_into`] a new matrix (allocates; for set-up, tools and tests).
    fn coriolis(&self, q: &[f64], qd: &[f64]) -> DMatrix<f64> {
        let n = ArmDynamics::dof(self);
        let mut c = DMatrix::zeros(n, n);
        self.coriolis_into(q, qd, &mut c);
        c
    }

    /// [`Self::gravity_into`] a new vector (allocates; for set-up, tools and tests).
    fn gravity(&self, q: &[f64]) -> DVector<f64> {
        let mut g = DVector::zeros(ArmDynamics::dof(self));
        self.gravity_into(q, g.as_mut_slice());
        g
    }
}

/// The controller-side models halc ships, chosen from `[robot] model`.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerModel {
    /// The paper's planar two-link arm with its 5 parameters.
    TwoLink(TwoLinkArm),
    /// An arm from a URDF, through its base parameters.
    Urdf(chain::UrdfRegressor),
}

impl RegressorModel for ControllerModel {
    fn dof(&self) -> usize {
        match self {
            ControllerModel::TwoLink(arm) => RegressorModel::dof(arm),
            ControllerModel::Urdf(arm) => RegressorModel::dof(arm),
        }
    }
    fn parameter_count(&self) -> usize {
        match self {
            ControllerModel::TwoLink(arm) => arm.parameter_count(),
            ControllerModel::Urdf(arm) => arm.parameter_count(),
        }
    }
    fn parameter_names(&self) -> Vec<String> {
        match self {
            ControllerModel::TwoLink(arm) => arm.parameter_names(),
            ControllerModel::Urdf(arm) => arm.parameter_names(),
        }
    }
    fn regressor_into(&self, q: &[f64], qd: &[f64], v: &[f64], a: &[f64], y: &mut DMatrix<f64>) {
        match self {
            ControllerModel::TwoLink(arm) => arm.regressor_into(q, qd, v, a, y),
            ControllerModel::Urdf(arm) => arm.regressor_into(q, qd, v, a, y),
        }
    }
}

/// The plant-side models halc ships (the simulated arm's truth).
#[derive(Debug, Clone, PartialEq)]
pub enum PlantModel {
    /// The paper's planar two-link arm.
    TwoLink(TwoLinkArm),
    /// An arm from a URDF (with the payload only the plant knows).
    Urdf(chain::UrdfPlant),
}

impl ArmDynamics for PlantModel {
    fn dof(&self) -> usize {
        match self {
            PlantModel::TwoLink(arm) => ArmDynamics::dof(arm),
            PlantModel::Urdf(arm) => ArmDynamics::dof(arm),
        }
    }
    fn mass_matrix_into(&self, q: &[f64], m: &mut DMatrix<f64>) {
        match self {
            PlantModel::TwoLink(arm) => arm.mass_matrix_into(q, m),
            PlantModel::Urdf(arm) => arm.mass_matrix_into(q, m),
        }
    }
    fn coriolis_into(&self, q: &[f64], qd: &[f64], c: &mut DMatrix<f64>) {
        match self {
            PlantModel::TwoLink(arm) => arm.coriolis_into(q, qd, c),
            PlantModel::Urdf(arm) => arm.coriolis_into(q, qd, c),
        }
    }
    fn gravity_into(&self, q: &[f64], g: &mut [f64]) {
        match self {
            PlantModel::TwoLink(arm) => arm.gravity_into(q, g),
            PlantModel::Urdf(arm) => arm.gravity_into(q, g),
        }
    }
    fn true_parameters(&self) -> Vec<f64> {
        match self {
            PlantModel::TwoLink(arm) => arm.true_parameters(),
            PlantModel::Urdf(arm) => arm.true_parameters(),
        }
    }
    fn accelerating_torque_into(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        scratch: &mut BiasScratch,
        out: &mut [f64],
    ) {
        match self {
            PlantModel::TwoLink(arm) => arm.accelerating_torque_into(q, qd, tau, scratch, out),
            PlantModel::Urdf(arm) => arm.accelerating_torque_into(q, qd, tau, scratch, out),
        }
    }
}

/// `out = a b` for a matrix `a` (rows x cols) and a vector `b` (cols), summed in column order
/// with the first product assigned. Allocation-free.
pub fn mat_vec_into(a: &DMatrix<f64>, b: &[f64], out: &mut [f64]) {
    debug_assert_eq!(a.ncols(), b.len());
    debug_assert_eq!(a.nrows(), out.len());
    if b.is_empty() {
        out.fill(0.0);
        return;
    }
    for (i, o) in out.iter_mut().enumerate() {
        let mut acc = a[(i, 0)] * b[0];
        for (j, bj) in b.iter().enumerate().skip(1) {
            acc += a[(i, j)] * bj;
        }
        *o = acc;
    }
}

/// `out = a^T b` for a matrix `a` (rows x cols) and a vector `b` (rows), summed in row order
/// with the first product assigned. Allocation-free.
pub fn mat_tr_vec_into(a: &DMatrix<f64>, b: &[f64], out: &mut [f64]) {
    debug_assert_eq!(a.nrows(), b.len());
    debug_assert_eq!(a.ncols(), out.len());
    if b.is_empty() {
        out.fill(0.0);
        return;
    }
    for (j, o) in out.iter_mut().enumerate() {
        let mut acc = a[(0, j)] * b[0];
        for (i, bi) in b.iter().enumerate().skip(1) {
            acc += a[(i, j)] * bi;
        }
        *o = acc;
    }
}
