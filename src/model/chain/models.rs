//! A chain behind the two model seams: [`UrdfRegressor`] (what a controller knows: kinematics,
//! the base-parameter layout and the base regressor) and [`UrdfPlant`] (the true dynamics).

use nalgebra::DMatrix;

use super::{BaseParameters, Chain, DROPPED_COLUMN};
use crate::model::{ArmDynamics, BiasScratch, RegressorModel};

/// The controller's model of a chain: the regressor over its base parameters (the independent
/// columns of the Slotine-Li regressor), computed from the kinematics alone.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfRegressor {
    chain: Chain,
    base: BaseParameters,
    /// Standard column -> base column, or [`DROPPED_COLUMN`].
    columns: Vec<usize>,
    names: Vec<String>,
}

impl UrdfRegressor {
    /// The base regressor of `chain` (its inertias are the controller's nominal values, used
    /// only by [`Self::nominal_parameters`]).
    pub fn new(chain: Chain) -> Self {
        let base = BaseParameters::of(&chain);
        let mut columns = vec![DROPPED_COLUMN; chain.parameters().len()];
        for (k, &c) in base.independent.iter().enumerate() {
            columns[c] = k;
        }
        let names = base.describe(&chain.parameter_names());
        Self {
            chain,
            base,
            columns,
            names,
        }
    }

    /// The base parameters of the controller's own (nominal) inertias.
    pub fn nominal_parameters(&self) -> Vec<f64> {
        self.base.from_standard(&self.chain.parameters())
    }

    /// The base parameters of another chain with this one's kinematics (e.g. the plant's truth).
    pub fn base_parameters_of(&self, standard: &[f64]) -> Vec<f64> {
        self.base.from_standard(standard)
    }

    /// The base-parameter structure.
    pub fn base(&self) -> &BaseParameters {
        &self.base
    }

    /// The chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }
}

impl RegressorModel for UrdfRegressor {
    fn dof(&self) -> usize {
        self.chain.dof()
    }

    fn parameter_count(&self) -> usize {
        self.base.count()
    }

    fn parameter_names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn regressor_into(&self, q: &[f64], qd: &[f64], v: &[f64], a: &[f64], y: &mut DMatrix<f64>) {
        self.chain
            .regressor_columns_into(q, qd, v, a, Some(&self.columns), y);
    }
}

/// A simulated chain: the true dynamics, and the true parameters in a controller's base layout.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfPlant {
    chain: Chain,
    true_base: Vec<f64>,
}

impl UrdfPlant {
    /// The true `chain`; its base parameters are reported in the layout of `controller` (which
    /// must have the same kinematics).
    pub fn new(chain: Chain, controller: &UrdfRegressor) -> Self {
        let true_base = controller.base_parameters_of(&chain.parameters());
        Self { chain, true_base }
    }

    /// The chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }
}

impl ArmDynamics for UrdfPlant {
    fn dof(&self) -> usize {
        self.chain.dof()
    }

    fn mass_matrix_into(&self, q: &[f64], m: &mut DMatrix<f64>) {
        self.chain.mass_matrix_into(q, m);
    }

    fn coriolis_into(&self, q: &[f64], qd: &[f64], c: &mut DMatrix<f64>) {
        self.chain.coriolis_into(q, qd, c);
    }

    fn gravity_into(&self, q: &[f64], g: &mut [f64]) {
        self.chain.gravity_into(q, g);
    }

    fn true_parameters(&self) -> Vec<f64> {
        self.true_base.clone()
    }

    fn accelerating_torque_into(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        _scratch: &mut BiasScratch,
        out: &mut [f64],
    ) {
        self.chain.bias_torque_into(q, qd, out);
        for (o, t) in out.iter_mut().zip(tau) {
            *o = t - *o;
        }
    }
}
