//! Serial (or tree) rigid-body chains: the model built from a URDF, its dynamics and its
//! Slotine-Li regressor.
//!
//! Bodies are numbered in the order of their joints (parents before children). Each body's
//! frame is its joint's frame (the URDF child link's frame); its parameters are the 10
//! standard inertial parameters of [`BodyInertia`], in that frame and about its origin.
//!
//! One algorithm does the dynamics: a recursive Newton-Euler pass with a reference velocity
//! `v` and acceleration `a` beside the actual `qd` that returns `M(q) a + C(q, qd) v + g(q)`
//! with `C` the Christoffel-consistent Coriolis matrix (`Mdot - 2C` skew). Per body, with the
//! actual spatial velocity `w`, the reference velocity `nu` and acceleration `alpha`
//! (propagated with the term `nu x S qd`), the body force is
//! `I alpha + 1/2 (w x* I nu + I (w x nu) + nu x* I w)`, the body-frame form of the
//! Coriolis factorisation of Echeandia and Wensing (2021). With `v = qd`, `a = qdd` it is
//! plain inverse dynamics. `M`, `C` and `g` are columns of it, and the regressor is the same
//! pass with the body force written as a 6 x 10 matrix of the parameters.
//!
//! Everything runs on the stack (at most [`MAX_CHAIN_JOINTS`] bodies): nothing allocates.

// Kernels over joints read best indexed.
#![allow(clippy::needless_range_loop)]

mod base;
mod models;
mod spatial;

pub use base::BaseParameters;
pub use models::{UrdfPlant, UrdfRegressor};
pub use spatial::{momentum_regressor, BodyInertia, Force, Motion, Placement, BODY_PARAMETERS};

use nalgebra::{DMatrix, Rotation3, Unit, Vector3};

/// In a column map of [`Chain::regressor_columns_into`]: the column is left out.
pub const DROPPED_COLUMN: usize = usize::MAX;

/// The most joints a chain may have (the contract's maximum).
pub const MAX_CHAIN_JOINTS: usize = 8;

/// How a joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis [rad].
    Revolute,
    /// Translation along the axis [m].
    Prismatic,
}

/// One joint and the body it moves.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainJoint {
    /// The joint's name.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Unit axis in the joint (body) frame.
    pub axis: Unit<Vector3<f64>>,
    /// The parent body (`None`: the fixed base).
    pub parent: Option<usize>,
    /// The joint frame at `q = 0` in the parent body's frame.
    pub origin: Placement,
    /// The body's inertial parameters (fixed links lumped in).
    pub inertia: BodyInertia,
}

impl ChainJoint {
    /// The body's frame in its parent's at joint position `q`.
    fn placement(&self, q: f64) -> Placement {
        let motion = match self.kind {
            JointKind::Revolute => Placement {
                rot: *Rotation3::from_axis_angle(&self.axis, q).matrix(),
                trans: Vector3::zeros(),
            },
            JointKind::Prismatic => Placement {
                rot: nalgebra::Matrix3::identity(),
                trans: self.axis.into_inner() * q,
            },
        };
        self.origin.then(&motion)
    }

    /// The joint's motion subspace `S` (one column).
    fn subspace(&self) -> Motion {
        match self.kind {
            JointKind::Revolute => Motion {
                ang: self.axis.into_inner(),
                lin: Vector3::zeros(),
            },
            JointKind::Prismatic => Motion {
                ang: Vector3::zeros(),
                lin: self.axis.into_inner(),
            },
        }
    }
}

/// Why joints cannot form a chain.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChainError {
    /// No joints, or more than [`MAX_CHAIN_JOINTS`].
    #[error("a chain has 1 to {MAX_CHAIN_JOINTS} joints, not {0}")]
    JointCount(usize),
    /// A joint's parent is not an earlier joint.
    #[error("joint {joint} `{name}`: its parent must be an earlier joint")]
    ParentOrder {
        /// Index of the joint.
        joint: usize,
        /// Its name.
        name: String,
    },
}

/// A rigid-body chain under gravity.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    joints: Vec<ChainJoint>,
    gravity: Vector3<f64>,
}

/// Quantities of one body in one pass (stack-allocated per call).
#[derive(Clone, Copy, Default)]
struct BodyPass {
    x: Option<Placement>,
    s: Motion,
    vel: Motion,
    nu: Motion,
    alpha: Motion,
}

impl Chain {
    /// A chain of `joints` (parents before children) under `gravity` [m/s^2], given in the
    /// base frame.
    pub fn new(joints: Vec<ChainJoint>, gravity: Vector3<f64>) -> Result<Self, ChainError> {
        if joints.is_empty() || joints.len() > MAX_CHAIN_JOINTS {
            return Err(ChainError::JointCount(joints.len()));
        }
        for (i, j) in joints.iter().enumerate() {
            if j.parent.is_some_and(|p| p >= i) {
                return Err(ChainError::ParentOrder {
                    joint: i,
                    name: j.name.clone(),
                });
            }
        }
        Ok(Self { joints, gravity })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The joints, in order.
    pub fn joints(&self) -> &[ChainJoint] {
        &self.joints
    }

    /// Gravity in the base frame [m/s^2].
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Replaces the bodies' inertial parameters (10 per joint, [`BodyInertia`]'s order).
    pub fn set_parameters(&mut self, pi: &[f64]) {
        assert_eq!(pi.len(), BODY_PARAMETERS * self.dof());
        for (j, chunk) in self.joints.iter_mut().zip(pi.chunks_exact(BODY_PARAMETERS)) {
            j.inertia.0.copy_from_slice(chunk);
        }
    }

    /// The standard parameters `pi` (10 per joint).
    pub fn parameters(&self) -> Vec<f64> {
        self.joints.iter().flat_map(|j| j.inertia.0).collect()
    }

    /// The forward pass: placements, subspaces, actual and reference velocities and the
    /// reference acceleration (gravity as a base acceleration when `with_gravity`).
    fn forward(
        &self,
        q: &[f64],
        qd: &[f64],
        v: &[f64],
        a: &[f64],
        with_gravity: bool,
    ) -> [BodyPass; MAX_CHAIN_JOINTS] {
        let mut pass = [BodyPass::default(); MAX_CHAIN_JOINTS];
        let base_alpha = Motion {
            ang: Vector3::zeros(),
            lin: if with_gravity {
                -self.gravity
            } else {
                Vector3::zeros()
            },
        };
        for (i, joint) in self.joints.iter().enumerate() {
            let x = joint.placement(q[i]);
            let s = joint.subspace();
            let (vel_p, nu_p, alpha_p) = match joint.parent {
                Some(p) => (pass[p].vel, pass[p].nu, pass[p].alpha),
                None => (Motion::zero(), Motion::zero(), base_alpha),
            };
            let vel = x.motion_to_child(&vel_p).add(&s.scaled(qd[i]));
            let nu = x.motion_to_child(&nu_p).add(&s.scaled(v[i]));
            let alpha = x
                .motion_to_child(&alpha_p)
                .add(&s.scaled(a[i]))
                .add(&nu.cross(&s.scaled(qd[i])));
            pass[i] = BodyPass {
                x: Some(x),
                s,
                vel,
                nu,
                alpha,
            };
        }
        pass
    }

    /// Writes `M(q) a + C(q, qd) v + g(q)` into `tau` (without `g` unless `with_gravity`).
    pub fn reference_torque_into(
        &self,
        q: &[f64],
        qd: &[f64],
        v: &[f64],
        a: &[f64],
        with_gravity: bool,
        tau: &mut [f64],
    ) {
        let n = self.dof();
        let pass = self.forward(q, qd, v, a, with_gravity);
        let mut f = [Force::default(); MAX_CHAIN_JOINTS];
        for i in 0..n {
            let b = &pass[i];
            let inertia = &self.joints[i].inertia;
            let i_nu = inertia.apply(&b.nu);
            let i_vel = inertia.apply(&b.vel);
            let coriolis = b
                .vel
                .cross_force(&i_nu)
                .add(&inertia.apply(&b.vel.cross(&b.nu)))
                .add(&b.nu.cross_force(&i_vel))
                .scaled(0.5);
            f[i] = inertia.apply(&b.alpha).add(&coriolis);
        }
        for i in (0..n).rev() {
            tau[i] = pass[i].s.dot(&f[i]);
            if let (Some(p), Some(x)) = (self.joints[i].parent, pass[i].x) {
                let to_parent = x.force_to_parent(&f[i]);
                f[p] = f[p].add(&to_parent);
            }
        }
    }

    /// Inverse dynamics `M(q) qdd + C(q, qd) qd + g(q)`.
    pub fn inverse_dynamics_into(&self, q: &[f64], qd: &[f64], qdd: &[f64], tau: &mut [f64]) {
        self.reference_torque_into(q, qd, qd, qdd, true, tau);
    }

    /// `M(q)` by the composite-rigid-body algorithm: body `i`'s subtree inertia `Ic_i` gives
    /// `M[i][i] = S_i . Ic_i S_i`, and `Ic_i S_i` carried to each ancestor `j` gives `M[i][j]`.
    /// Exactly symmetric (each off-diagonal pair is one number).
    pub fn mass_matrix_into(&self, q: &[f64], m: &mut DMatrix<f64>) {
        let n = self.dof();
        let mut x = [Placement::identity(); MAX_CHAIN_JOINTS];
        let mut composite = [BodyInertia([0.0; BODY_PARAMETERS]); MAX_CHAIN_JOINTS];
        for (i, joint) in self.joints.iter().enumerate() {
            x[i] = joint.placement(q[i]);
            composite[i] = joint.inertia;
        }
        for i in (0..n).rev() {
            if let Some(p) = self.joints[i].parent {
                composite[p] = composite[p].plus(&composite[i].in_parent(&x[i]));
            }
        }
        m.fill(0.0);
        for i in 0..n {
            let mut f = composite[i].apply(&self.joints[i].subspace());
            m[(i, i)] = self.joints[i].subspace().dot(&f);
            let mut j = i;
            while let Some(p) = self.joints[j].parent {
                f = x[j].force_to_parent(&f);
                j = p;
                let mij = self.joints[j].subspace().dot(&f);
                m[(i, j)] = mij;
                m[(j, i)] = mij;
            }
        }
    }

    /// `C(q, qd) qd + g(q)` in one Newton-Euler pass: the torque the arm needs at zero
    /// acceleration.
    pub fn bias_torque_into(&self, q: &[f64], qd: &[f64], h: &mut [f64]) {
        let zero = [0.0; MAX_CHAIN_JOINTS];
        self.reference_torque_into(q, qd, qd, &zero[..self.dof()], true, h);
    }

    /// The Christoffel-consistent Coriolis matrix `C(q, qd)`: column `k` is `C e_k` (`M a + C v`
    /// with `a = 0`, `v = e_k`, no gravity).
    pub fn coriolis_into(&self, q: &[f64], qd: &[f64], c: &mut DMatrix<f64>) {
        let n = self.dof();
        let zero = [0.0; MAX_CHAIN_JOINTS];
        let mut e = [0.0; MAX_CHAIN_JOINTS];
        let mut col = [0.0; MAX_CHAIN_JOINTS];
        for k in 0..n {
            e[k] = 1.0;
            self.reference_torque_into(q, qd, &e[..n], &zero[..n], false, &mut col[..n]);
            e[k] = 0.0;
            for j in 0..n {
                c[(j, k)] = col[j];
            }
        }
    }

    /// The gravity torque `g(q)`.
    pub fn gravity_into(&self, q: &[f64], g: &mut [f64]) {
        let n = self.dof();
        let zero = [0.0; MAX_CHAIN_JOINTS];
        self.reference_torque_into(q, &zero[..n], &zero[..n], &zero[..n], true, g);
    }

    /// The potential energy `-sum m_i g . c_i` [J] (zero at the base frame's origin), with the
    /// centres of mass `c_i` in the base frame.
    pub fn potential_energy(&self, q: &[f64]) -> f64 {
        let mut world = [Placement::identity(); MAX_CHAIN_JOINTS];
        let mut energy = 0.0;
        for (i, joint) in self.joints.iter().enumerate() {
            let parent = joint.parent.map_or(Placement::identity(), |p| world[p]);
            world[i] = parent.then(&joint.placement(q[i]));
            let com = world[i].point_to_parent(&joint.inertia.com());
            energy -= joint.inertia.mass() * self.gravity.dot(&com);
        }
        energy
    }

    /// Names of the standard parameters (10 per joint), e.g. `m[2]`, `m c_x[2]`, `I_xy[2]`
    /// (joint numbers from 1).
    pub fn parameter_names(&self) -> Vec<String> {
        const NAMES: [&str; BODY_PARAMETERS] = [
            "m", "m c_x", "m c_y", "m c_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz",
        ];
        (1..=self.dof())
            .flat_map(|j| NAMES.iter().map(move |n| format!("{n}[{j}]")))
            .collect()
    }

    /// Writes the Slotine-Li regressor `Y(q, qd, v, a)` (dof x 10 dof) with
    /// `Y pi = M(q) a + C(q, qd) v + g(q)` for the standard parameters `pi`.
    pub fn regressor_into(
        &self,
        q: &[f64],
        qd: &[f64],
        v: &[f64],
        a: &[f64],
        y: &mut DMatrix<f64>,
    ) {
        debug_assert_eq!(y.shape(), (self.dof(), BODY_PARAMETERS * self.dof()));
        self.regressor_columns_into(q, qd, v, a, None, y);
    }

    /// The columns of `Y(q, qd, v, a)` that `columns` keeps: `columns[c]` is the column of `y`
    /// that standard column `c` goes to, [`DROPPED_COLUMN`] to leave it out; `None` keeps all.
    pub fn regressor_columns_into(
        &self,
        q: &[f64],
        qd: &[f64],
        v: &[f64],
        a: &[f64],
        columns: Option<&[usize]>,
        y: &mut DMatrix<f64>,
    ) {
        let n = self.dof();
        y.fill(0.0);
        let pass = self.forward(q, qd, v, a, true);
        for i in 0..n {
            let b = &pass[i];
            let half_cross = b.vel.cross(&b.nu).scaled(0.5);
            let phi_alpha = momentum_regressor(&b.alpha.add(&half_cross));
            let phi_nu = momentum_regressor(&b.nu);
            let phi_vel = momentum_regressor(&b.vel);
            let mut cols = [Force::default(); BODY_PARAMETERS];
            for c in 0..BODY_PARAMETERS {
                cols[c] = phi_alpha[c].add(
                    &b.vel
                        .cross_force(&phi_nu[c])
                        .add(&b.nu.cross_force(&phi_vel[c]))
                        .scaled(0.5),
                );
            }
            let target = |c: usize| match columns {
                None => BODY_PARAMETERS * i + c,
                Some(map) => map[BODY_PARAMETERS * i + c],
            };
            // Body i's force reaches joint i and every ancestor.
            let mut j = i;
            loop {
                for c in 0..BODY_PARAMETERS {
                    let t = target(c);
                    if t != DROPPED_COLUMN {
                        y[(j, t)] = pass[j].s.dot(&cols[c]);
                    }
                }
                let (Some(p), Some(x)) = (self.joints[j].parent, pass[j].x) else {
                    break;
                };
                for col in cols.iter_mut() {
                    *col = x.force_to_parent(col);
                }
                j = p;
            }
        }
    }
}
