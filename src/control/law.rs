//! The discretised hybrid law `U = U_a + U_l + U_pd` (paper eqs. 2, 6, 9-13) at loop period `dt`.
//!
//! Per cycle `k`, with `dq = q - q_d`:
//! - `s = dq_dot + alpha dq`, `qd_r = qd_d - alpha dq`, `qdd_r = qdd_d - alpha dq_dot`;
//! - `U_a = Y(q, qd, qd_r, qdd_r) theta_hat(k)`, then `theta_hat(k+1) = theta_hat(k) - dt K_a Y^T s(k)`
//!   (forward Euler of eq. 11);
//! - `U_pd = -K s`;
//! - `U_l(k) = Q(m)(k)`, then the slot is overwritten with `beta U_l(k) - K_l s(k)` (eq. 12), one memory
//!   per joint of `N_i = T_i / dt` slots.
//!
//! Parts not used by the [`ControllerKind`] are exactly 0 and their state (memory, estimate) is untouched.

// Numeric kernels over several same-length vectors read best indexed by joint.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::memory::LearningMemory;
use super::{ControllerKind, LearningFilter};
use crate::fault::FaultKind;
use crate::model::{mat_tr_vec_into, mat_vec_into, RegressorModel};
use crate::trajectory::Desired;

/// Gains, limits and set-up of the law (diagonal gains as vectors): joint-sized vectors have the
/// model's dof, `k_a` and `theta_hat0` its parameter count.
#[derive(Debug, Clone, PartialEq)]
pub struct LawConfig {
    /// Which parts of the law are active.
    pub kind: ControllerKind,
    /// Loop period [s].
    pub dt_s: f64,
    /// `alpha`, the sliding-surface slope per joint [1/s].
    pub alpha: DVector<f64>,
    /// `K`, the PD gain per joint [Nm s/rad].
    pub k: DVector<f64>,
    /// `K_l`, the learning gain per joint [Nm s/rad].
    pub k_l: DVector<f64>,
    /// `K_a`, the adaptation gain per parameter.
    pub k_a: DVector<f64>,
    /// `beta`, the learning forgetting factor, in (0, 1).
    pub beta: f64,
    /// The `Q` filter applied to the learning memory.
    pub filter: LearningFilter,
    /// Saturation of the sent torque per joint [Nm] (positive; `inf` for none).
    pub torque_limit_nm: DVector<f64>,
    /// The largest tolerated `|q - q_d|` per joint before the law faults [rad] (positive; `inf` for none).
    pub error_limit_rad: DVector<f64>,
    /// The initial parameter estimate `theta_hat(0)`.
    pub theta_hat0: DVector<f64>,
    /// Learning memory preallocated per joint [samples]; must cover the longest period
    /// (see [`crate::trajectory::Trajectory::memory_capacity`]).
    pub memory_capacity: Vec<usize>,
}

/// Why a [`LawConfig`] cannot build a law. Gain policy (signs, the paper's condition 26) is checked by
/// the config layer; this only refuses what would make a step meaningless.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LawConfigError {
    /// The loop period is not positive and finite.
    #[error("loop period dt = {dt_s} s must be positive and finite")]
    InvalidDt {
        /// The offending period [s].
        dt_s: f64,
    },
    /// A gain or the initial estimate has a non-finite entry.
    #[error("`{what}` has a non-finite entry")]
    NonFinite {
        /// Which field.
        what: &'static str,
    },
    /// A torque or error limit is not positive (NaN included).
    #[error("`{what}` of joint index {joint} is {value}, it must be positive")]
    InvalidLimit {
        /// Which field.
        what: &'static str,
        /// Joint index (0-based).
        joint: usize,
        /// The offending value.
        value: f64,
    },
    /// A vector's length does not match the model (dof or parameter count).
    #[error("`{what}` has {len} entries, the model needs {expected}")]
    Length {
        /// Which field.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The model's dof or parameter count.
        expected: usize,
    },
    /// More joints than the saturation bitmask can report.
    #[error("{dof} joints exceed the 32 the saturation mask can report")]
    TooManyJoints {
        /// The number of joints.
        dof: usize,
    },
}

/// Why a control step produced no torque. The law's state is unchanged by a faulted step, except that
/// a learning memory may already have been resized to a new period.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ControlFault {
    /// `|q - q_d|` of a joint exceeded its limit.
    #[error(
        "joint index {joint}: tracking error {error_rad:.6} rad exceeds the limit {limit_rad} rad"
    )]
    TrackingError {
        /// Joint index (0-based).
        joint: usize,
        /// The signed error `q - q_d` [rad].
        error_rad: f64,
        /// The limit [rad].
        limit_rad: f64,
    },
    /// An input or a computed quantity is NaN or infinite.
    #[error("non-finite {what}")]
    NonFinite {
        /// Which quantity (`q`, `qd`, `desired q`, `u`, `theta_hat`, ...).
        what: &'static str,
    },
    /// A joint's trajectory period is not positive and finite.
    #[error("joint index {joint}: trajectory period {period_s} s is not positive and finite")]
    InvalidPeriod {
        /// Joint index (0-based).
        joint: usize,
        /// The period [s].
        period_s: f64,
    },
    /// A joint's period needs more learning memory than was preallocated.
    #[error(
        "joint index {joint}: period needs {needed} learning samples, the memory holds {capacity}"
    )]
    MemoryCapacity {
        /// Joint index (0-based).
        joint: usize,
        /// Samples needed.
        needed: usize,
        /// Samples preallocated.
        capacity: usize,
    },
}

impl ControlFault {
    /// The fault's kind (`tracking_error`, `non_finite`, `invalid_period`, `memory_capacity`).
    pub fn kind(&self) -> FaultKind {
        match self {
            ControlFault::TrackingError { .. } => FaultKind::TrackingError,
            ControlFault::NonFinite { .. } => FaultKind::NonFinite,
            ControlFault::InvalidPeriod { .. } => FaultKind::InvalidPeriod,
            ControlFault::MemoryCapacity { .. } => FaultKind::MemoryCapacity,
        }
    }
}

/// The result of one control step, in buffers the law owns (sized once at construction).
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutput {
    /// The torque to send, after saturation [Nm].
    pub u: DVector<f64>,
    /// The adaptive (model-based) part `U_a` [Nm].
    pub u_a: DVector<f64>,
    /// The learning part `U_l` [Nm].
    pub u_l: DVector<f64>,
    /// The PD part `U_pd` [Nm].
    pub u_pd: DVector<f64>,
    /// The tracking error `dq = q - q_d` [rad].
    pub error: DVector<f64>,
    /// The sliding variable `s = dq_dot + alpha dq` [rad/s].
    pub s: DVector<f64>,
    /// The parameter estimate used in this cycle, `theta_hat(k)`.
    pub theta_hat: DVector<f64>,
    /// Bit `i` set when joint `i`'s torque was saturated.
    pub saturated_mask: u32,
}

impl ControlOutput {
    fn zeros(dof: usize, params: usize) -> Self {
        Self {
            u: DVector::zeros(dof),
            u_a: DVector::zeros(dof),
            u_l: DVector::zeros(dof),
            u_pd: DVector::zeros(dof),
            error: DVector::zeros(dof),
            s: DVector::zeros(dof),
            theta_hat: DVector::zeros(params),
            saturated_mask: 0,
        }
    }
}

/// Intermediate quantities of one step.
#[derive(Debug, Clone)]
struct Work {
    dq_dot: DVector<f64>,
    qd_r: DVector<f64>,
    qdd_r: DVector<f64>,
    /// The regressor `Y` (dof x params).
    y: DMatrix<f64>,
    /// `Y^T s`, then the estimate's step.
    y_t_s: DVector<f64>,
    theta_next: DVector<f64>,
}

/// The hybrid adaptive + learning + PD law over a regressor model `M`.
#[derive(Debug, Clone)]
pub struct HybridLaw<M> {
    model: M,
    cfg: LawConfig,
    theta_hat: DVector<f64>,
    memory: Vec<LearningMemory>,
    work: Work,
    out: ControlOutput,
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl<M: RegressorModel> HybridLaw<M> {
    /// Build the law; allocates the learning memories (`memory_capacity` samples per joint) and
    /// the step's buffers once.
    pub fn new(model: M, cfg: LawConfig) -> Result<Self, LawConfigError> {
        let (n, p) = (model.dof(), model.parameter_count());
        if n > 32 {
            return Err(LawConfigError::TooManyJoints { dof: n });
        }
        if !(cfg.dt_s.is_finite() && cfg.dt_s > 0.0) {
            return Err(LawConfigError::InvalidDt { dt_s: cfg.dt_s });
        }
        let lengths: [(&'static str, usize, usize); 8] = [
            ("alpha", cfg.alpha.len(), n),
            ("k", cfg.k.len(), n),
            ("k_l", cfg.k_l.len(), n),
            ("torque_limit_nm", cfg.torque_limit_nm.len(), n),
            ("error_limit_rad", cfg.error_limit_rad.len(), n),
            ("memory_capacity", cfg.memory_capacity.len(), n),
            ("k_a", cfg.k_a.len(), p),
            ("theta_hat0", cfg.theta_hat0.len(), p),
        ];
        if let Some(&(what, len, expected)) = lengths.iter().find(|(_, l, e)| l != e) {
            return Err(LawConfigError::Length {
                what,
                len,
                expected,
            });
        }
        let vectors: [(&'static str, bool); 5] = [
            ("alpha", finite(cfg.alpha.as_slice())),
            ("k", finite(cfg.k.as_slice())),
            ("k_l", finite(cfg.k_l.as_slice())),
            ("k_a", finite(cfg.k_a.as_slice())),
            ("theta_hat0", finite(cfg.theta_hat0.as_slice())),
        ];
        if let Some((what, _)) = vectors.iter().find(|(_, ok)| !ok) {
            return Err(LawConfigError::NonFinite { what });
        }
        if !cfg.beta.is_finite() {
            return Err(LawConfigError::NonFinite { what: "beta" });
        }
        for (what, limits) in [
            ("torque_limit_nm", &cfg.torque_limit_nm),
            ("error_limit_rad", &cfg.error_limit_rad),
        ] {
            if let Some((joint, &value)) = limits
                .iter()
                .enumerate()
                .find(|(_, v)| v.is_nan() || **v <= 0.0)
            {
                return Err(LawConfigError::InvalidLimit { what, joint, value });
            }
        }
        let memory = cfg
            .memory_capacity
            .iter()
            .map(|&capacity| LearningMemory::with_capacity(capacity))
            .collect();
        Ok(Self {
            model,
            theta_hat: cfg.theta_hat0.clone(),
            cfg,
            memory,
            work: Work {
                dq_dot: DVector::zeros(n),
                qd_r: DVector::zeros(n),
                qdd_r: DVector::zeros(n),
                y: DMatrix::zeros(n, p),
                y_t_s: DVector::zeros(p),
                theta_next: DVector::zeros(p),
            },
            out: ControlOutput::zeros(n, p),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LawConfig {
        &self.cfg
    }

    /// Swaps the law's configuration with `cfg` (a run-time change of gains and limits): the
    /// next step uses the new one, the old one is left in `cfg`. Allocation-free. The learning
    /// memory and the estimate are the law's state and stay; `cfg` must have been made from this
    /// law's configuration (same kind, period, filter, memory and vector lengths), which is
    /// checked in debug builds.
    pub fn swap_config(&mut self, cfg: &mut LawConfig) {
        debug_assert_eq!(
            (cfg.kind, cfg.dt_s, cfg.filter, &cfg.memory_capacity),
            (
                self.cfg.kind,
                self.cfg.dt_s,
                self.cfg.filter,
                &self.cfg.memory_capacity
            )
        );
        debug_assert_eq!(
            (cfg.alpha.len(), cfg.k.len(), cfg.k_l.len(), cfg.k_a.len()),
            (
                self.cfg.alpha.len(),
                self.cfg.k.len(),
                self.cfg.k_l.len(),
                self.cfg.k_a.len()
            )
        );
        std::mem::swap(&mut self.cfg, cfg);
    }

    /// The arm model the law uses for its regressor.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.cfg.alpha.len()
    }

    /// The current parameter estimate (the one the next step will use).
    pub fn theta_hat(&self) -> &DVector<f64> {
        &self.theta_hat
    }

    /// Advance every learning memory `n` slots without writing, leaving memory contents and
    /// `theta_hat` unchanged (for real-time slots that were missed).
    pub fn skip_slots(&mut self, n: u64) {
        if self.cfg.kind.uses_learning() {
            for m in &mut self.memory {
                m.advance(n);
            }
        }
    }

    /// The model term `Y(q, qd, v, a) theta_hat` [Nm] with the current estimate, into `out`
    /// (for a move to the start, which uses the law's model without adapting). Allocation-free.
    pub fn model_torque_into(
        &mut self,
        q: &[f64],
        qd: &[f64],
        v: &[f64],
        a: &[f64],
        out: &mut [f64],
    ) {
        self.model.regressor_into(q, qd, v, a, &mut self.work.y);
        mat_vec_into(&self.work.y, self.theta_hat.as_slice(), out);
    }

    /// One control cycle for measured `q` [rad], `qd` [rad/s] and desired motion `d` (all of the
    /// model's dof). Allocation-free; the output lives in the law until the next step.
    pub fn step(
        &mut self,
        q: &[f64],
        qd: &[f64],
        d: &Desired,
    ) -> Result<&ControlOutput, ControlFault> {
        for (what, v) in [
            ("q", q),
            ("qd", qd),
            ("desired q", d.q.as_slice()),
            ("desired qd", d.qd.as_slice()),
            ("desired qdd", d.qdd.as_slice()),
        ] {
            if !finite(v) {
                return Err(ControlFault::NonFinite { what });
            }
        }
        let n = self.dof();
        let Self {
            model,
            cfg,
            theta_hat,
            memory,
            work,
            out,
        } = self;
        for j in 0..n {
            out.error[j] = q[j] - d.q[j];
            work.dq_dot[j] = qd[j] - d.qd[j];
        }
        for joint in 0..n {
            if out.error[joint].abs() > cfg.error_limit_rad[joint] {
                return Err(ControlFault::TrackingError {
                    joint,
                    error_rad: out.error[joint],
                    limit_rad: cfg.error_limit_rad[joint],
                });
            }
        }
        for j in 0..n {
            out.s[j] = work.dq_dot[j] + cfg.alpha[j] * out.error[j];
            out.u_pd[j] = -(cfg.k[j] * out.s[j]);
        }

        out.theta_hat.copy_from(theta_hat);
        if cfg.kind.uses_adaptation() {
            for j in 0..n {
                work.qd_r[j] = d.qd[j] - cfg.alpha[j] * out.error[j];
                work.qdd_r[j] = d.qdd[j] - cfg.alpha[j] * work.dq_dot[j];
            }
            model.regressor_into(
                q,
                qd,
                work.qd_r.as_slice(),
                work.qdd_r.as_slice(),
                &mut work.y,
            );
            mat_tr_vec_into(&work.y, out.s.as_slice(), work.y_t_s.as_mut_slice());
            mat_vec_into(&work.y, theta_hat.as_slice(), out.u_a.as_mut_slice());
            for (i, next) in work.theta_next.iter_mut().enumerate() {
                *next = theta_hat[i] - cfg.k_a[i] * work.y_t_s[i] * cfg.dt_s;
            }
        } else {
            out.u_a.fill(0.0);
            work.theta_next.copy_from(theta_hat);
        }

        out.u_l.fill(0.0);
        if cfg.kind.uses_learning() {
            for joint in 0..n {
                let period_s = d.period_s[joint];
                if !(period_s.is_finite() && period_s > 0.0) {
                    return Err(ControlFault::InvalidPeriod { joint, period_s });
                }
                let needed = ((period_s / cfg.dt_s).round() as usize).max(1);
                let mem = &mut memory[joint];
                mem.ensure_period(needed)
                    .map_err(|e| ControlFault::MemoryCapacity {
                        joint,
                        needed,
                        capacity: e.capacity,
                    })?;
                out.u_l[joint] = mem.output(cfg.filter);
            }
        }

        for j in 0..n {
            out.u[j] = out.u_a[j] + out.u_l[j] + out.u_pd[j];
        }
        if !finite(out.u.as_slice()) {
            return Err(ControlFault::NonFinite { what: "u" });
        }
        if !finite(work.theta_next.as_slice()) {
            return Err(ControlFault::NonFinite { what: "theta_hat" });
        }

        if cfg.kind.uses_learning() {
            for joint in 0..n {
                let value = cfg.beta * out.u_l[joint] - cfg.k_l[joint] * out.s[joint];
                memory[joint].commit(value);
            }
        }
        theta_hat.copy_from(&work.theta_next);

        out.saturated_mask = 0;
        for joint in 0..n {
            let lim = cfg.torque_limit_nm[joint];
            if out.u[joint].abs() > lim {
                out.u[joint] = out.u[joint].clamp(-lim, lim);
                out.saturated_mask |= 1 << joint;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{TwoLinkArm, TwoLinkParams};

    type Vector2 = DVector<f64>;

    fn v2(a: f64, b: f64) -> Vector2 {
        DVector::from_vec(vec![a, b])
    }

    fn z2() -> Vector2 {
        DVector::zeros(2)
    }

    fn cfg(kind: ControllerKind, period_samples: usize) -> LawConfig {
        LawConfig {
            kind,
            dt_s: 1e-3,
            alpha: v2(3.0, 3.0),
            k: v2(3.0, 3.0),
            k_l: v2(2.9, 2.9),
            k_a: DVector::from_element(5, 0.01),
            beta: 0.5,
            filter: LearningFilter::ZeroPhase3,
            torque_limit_nm: v2(50.0, 50.0),
            error_limit_rad: v2(1.5, 1.5),
            theta_hat0: DVector::zeros(5),
            memory_capacity: vec![period_samples; 2],
        }
    }

    fn law(kind: ControllerKind) -> HybridLaw<TwoLinkArm> {
        HybridLaw::new(TwoLinkArm::new(TwoLinkParams::paper()), cfg(kind, 10)).unwrap()
    }

    /// One step on vectors, returning a copy of the output.
    fn step(
        l: &mut HybridLaw<TwoLinkArm>,
        q: &Vector2,
        qd: &Vector2,
        d: &Desired,
    ) -> Result<ControlOutput, ControlFault> {
        l.step(q.as_slice(), qd.as_slice(), d).cloned()
    }

    fn desired(k: usize, period_s: [f64; 2]) -> Desired {
        let t = k as f64 * 1e-3;
        Desired {
            q: v2(0.1 * t.sin(), 0.2 * t.cos()),
            qd: v2(0.1 * t.cos(), -0.2 * t.sin()),
            qdd: v2(-0.1 * t.sin(), -0.2 * t.cos()),
            period_s: period_s.to_vec(),
        }
    }

    const PERIOD: [f64; 2] = [0.01, 0.01];

    fn state(k: usize) -> (Vector2, Vector2) {
        let x = k as f64;
        (
            v2(0.05 * (0.3 * x).sin(), -0.04),
            v2(0.3, 0.2 * (0.1 * x).cos()),
        )
    }

    fn regressor(
        arm: &TwoLinkArm,
        q: &Vector2,
        qd: &Vector2,
        v: &Vector2,
        a: &Vector2,
    ) -> DMatrix<f64> {
        arm.regressor(q.as_slice(), qd.as_slice(), v.as_slice(), a.as_slice())
    }

    #[test]
    fn the_pd_kind_outputs_minus_k_s_and_nothing_else() {
        let mut l = law(ControllerKind::Pd);
        for k in 0..30 {
            let (q, qd) = state(k);
            let d = desired(k, PERIOD);
            let out = step(&mut l, &q, &qd, &d).unwrap();
            let s = (&qd - &d.qd) + v2(3.0, 3.0).component_mul(&(&q - &d.q));
            assert_eq!(out.u, -v2(3.0, 3.0).component_mul(&s));
            assert_eq!(out.u_pd, out.u);
            assert_eq!(out.u_a, z2());
            assert_eq!(out.u_l, z2());
            assert_eq!(out.s, s);
            assert_eq!(out.error, &q - &d.q);
        }
        assert_eq!(l.theta_hat(), &DVector::<f64>::zeros(5));
    }

    #[test]
    fn learning_output_is_exactly_zero_during_the_first_period() {
        let mut l = law(ControllerKind::Hybrid);
        for k in 0..10 {
            let (q, qd) = state(k);
            let out = step(&mut l, &q, &qd, &desired(k, PERIOD)).unwrap();
            assert_eq!(out.u_l, z2(), "cycle {k}");
        }
        let (q, qd) = state(10);
        let out = step(&mut l, &q, &qd, &desired(10, PERIOD)).unwrap();
        assert!(out.u_l.amax() > 0.0);
    }

    #[test]
    fn the_learning_memory_replays_beta_u_l_minus_k_l_s_one_period_later() {
        let mut c = cfg(ControllerKind::Learning, 10);
        c.filter = LearningFilter::None;
        let mut l = HybridLaw::new(TwoLinkArm::new(TwoLinkParams::paper()), c).unwrap();
        let mut expected = Vec::new();
        for k in 0..30 {
            let (q, qd) = state(k);
            let out = step(&mut l, &q, &qd, &desired(k, PERIOD)).unwrap();
            if k >= 10 {
                assert_eq!(out.u_l, expected[k - 10], "cycle {k}");
            }
            expected.push(out.u_l * 0.5 - v2(2.9, 2.9).component_mul(&out.s));
            assert_eq!(out.u_a, z2());
        }
    }

    #[test]
    fn adaptation_uses_theta_hat_k_then_steps_by_minus_dt_k_a_y_transpose_s() {
        let mut l = law(ControllerKind::Adaptive);
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let alpha = v2(3.0, 3.0);
        for k in 0..20 {
            let (q, qd) = state(k);
            let d = desired(k, PERIOD);
            let before = l.theta_hat().clone();
            let out = step(&mut l, &q, &qd, &d).unwrap();
            let dq = &q - &d.q;
            let y = regressor(
                &arm,
                &q,
                &qd,
                &(&d.qd - alpha.component_mul(&dq)),
                &(&d.qdd - alpha.component_mul(&(&qd - &d.qd))),
            );
            assert_eq!(out.theta_hat, before);
            assert!((&out.u_a - &y * &before).amax() < 1e-15);
            let after = &before - (y.transpose() * &out.s) * (0.01 * 1e-3);
            assert!((l.theta_hat() - &after).amax() < 1e-15);
            assert_eq!(out.u_l, z2());
        }
        assert!(l.theta_hat().amax() > 0.0);
    }

    #[test]
    fn saturated_joints_are_clamped_and_flagged() {
        let mut c = cfg(ControllerKind::Pd, 10);
        c.torque_limit_nm = v2(0.1, 100.0);
        let mut l = HybridLaw::new(TwoLinkArm::new(TwoLinkParams::paper()), c).unwrap();
        let d = desired(0, PERIOD);
        let out = step(&mut l, &(&d.q + v2(0.5, 0.0)), &d.qd, &d).unwrap();
        assert_eq!(out.saturated_mask, 0b01);
        assert_eq!(out.u[0], -0.1);
        assert!(out.u_pd[0] < -0.1);
    }

    #[test]
    fn a_large_tracking_error_faults_instead_of_producing_torque() {
        let mut l = law(ControllerKind::Hybrid);
        let d = desired(0, PERIOD);
        let err = step(&mut l, &(&d.q + v2(0.0, -1.6)), &d.qd, &d).unwrap_err();
        match err {
            ControlFault::TrackingError {
                joint,
                error_rad,
                limit_rad,
            } => {
                assert_eq!((joint, limit_rad), (1, 1.5));
                assert!((error_rad + 1.6).abs() < 1e-12);
            }
            other => panic!("expected a tracking error, got {other:?}"),
        }
        assert_eq!(err.kind(), FaultKind::TrackingError);
        assert_eq!(l.theta_hat(), &DVector::<f64>::zeros(5));
    }

    #[test]
    fn non_finite_inputs_fault_naming_the_input() {
        let mut l = law(ControllerKind::Hybrid);
        let d = desired(0, PERIOD);
        let nan = v2(f64::NAN, 0.0);
        assert_eq!(
            step(&mut l, &nan, &d.qd, &d),
            Err(ControlFault::NonFinite { what: "q" })
        );
        let mut bad = d.clone();
        bad.qdd[1] = f64::INFINITY;
        assert_eq!(
            step(&mut l, &d.q, &d.qd, &bad),
            Err(ControlFault::NonFinite {
                what: "desired qdd"
            })
        );
    }

    #[test]
    fn a_period_beyond_the_memory_capacity_faults() {
        let mut l = law(ControllerKind::Learning);
        let d = desired(0, [0.01, 0.011]);
        assert_eq!(
            step(&mut l, &d.q, &d.qd, &d),
            Err(ControlFault::MemoryCapacity {
                joint: 1,
                needed: 11,
                capacity: 10
            })
        );
    }

    #[test]
    fn a_period_change_resizes_the_memory_keeping_the_sample_due_now_first() {
        let mut c = cfg(ControllerKind::Learning, 8);
        c.filter = LearningFilter::None;
        let mut l = HybridLaw::new(TwoLinkArm::new(TwoLinkParams::paper()), c).unwrap();
        let short = [0.006, 0.006];
        let mut written = Vec::new();
        for k in 0..8 {
            let (q, qd) = state(k);
            let out = step(&mut l, &q, &qd, &desired(k, short)).unwrap();
            written.push(out.u_l * 0.5 - v2(2.9, 2.9).component_mul(&out.s));
        }
        // Cursor is at slot 2 of 6: the value due now was written at cycle 2.
        assert_eq!(l.memory[0].in_time_order().len(), 6);
        let (q, qd) = state(8);
        let out = step(&mut l, &q, &qd, &desired(8, [0.008, 0.004])).unwrap();
        assert_eq!(out.u_l, v2(written[2][0], written[2][1]));
        let w8 = out.u_l * 0.5 - v2(2.9, 2.9).component_mul(&out.s);
        // Joint 1 grew to 8: kept samples in order, then the two added zero slots, then the slot just
        // written (due one new period later).
        let w = |k: usize, j: usize| written[k][j];
        assert_eq!(
            l.memory[0].in_time_order(),
            [w(3, 0), w(4, 0), w(5, 0), w(6, 0), w(7, 0), 0.0, 0.0, w8[0]]
        );
        // Joint 2 shrank to 4: the surplus (samples of cycles 6 and 7) is dropped.
        assert_eq!(
            l.memory[1].in_time_order(),
            [w(3, 1), w(4, 1), w(5, 1), w8[1]]
        );
    }

    #[test]
    fn skipping_slots_moves_the_cursors_but_changes_no_memory_or_estimate() {
        let mut c = cfg(ControllerKind::Hybrid, 10);
        c.filter = LearningFilter::None;
        let mut l = HybridLaw::new(TwoLinkArm::new(TwoLinkParams::paper()), c).unwrap();
        let mut written = Vec::new();
        for k in 0..10 {
            let (q, qd) = state(k);
            let out = step(&mut l, &q, &qd, &desired(k, PERIOD)).unwrap();
            written.push(out.u_l * 0.5 - v2(2.9, 2.9).component_mul(&out.s));
        }
        let theta = l.theta_hat().clone();
        let contents = l.memory[0].in_time_order();
        l.skip_slots(3);
        assert_eq!(l.theta_hat(), &theta);
        let mut rotated = contents.clone();
        rotated.rotate_left(3);
        assert_eq!(l.memory[0].in_time_order(), rotated);
        let (q, qd) = state(13);
        let out = step(&mut l, &q, &qd, &desired(13, PERIOD)).unwrap();
        assert_eq!(out.u_l, written[3]);
    }

    #[test]
    fn invalid_configs_are_refused() {
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let mut c = cfg(ControllerKind::Hybrid, 10);
        c.dt_s = 0.0;
        assert!(matches!(
            HybridLaw::new(arm, c).unwrap_err(),
            LawConfigError::InvalidDt { .. }
        ));
        let mut c = cfg(ControllerKind::Hybrid, 10);
        c.k_a[3] = f64::NAN;
        assert_eq!(
            HybridLaw::new(arm, c).unwrap_err(),
            LawConfigError::NonFinite { what: "k_a" }
        );
        let mut c = cfg(ControllerKind::Hybrid, 10);
        c.error_limit_rad[1] = f64::NAN;
        assert!(matches!(
            HybridLaw::new(arm, c).unwrap_err(),
            LawConfigError::InvalidLimit {
                what: "error_limit_rad",
                joint: 1,
                ..
            }
        ));
    }
}
