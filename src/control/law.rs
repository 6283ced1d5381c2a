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

use nalgebra::{SMatrix, SVector};
use thiserror::Error;

use super::memory::LearningMemory;
use super::{ControllerKind, LearningFilter};
use crate::model::ArmModel;
use crate::trajectory::Desired;

/// Gains, limits and set-up of the law for `N` joints and `P` parameters (diagonal gains as vectors).
#[derive(Debug, Clone, PartialEq)]
pub struct LawConfig<const N: usize, const P: usize> {
    /// Which parts of the law are active.
    pub kind: ControllerKind,
    /// Loop period [s].
    pub dt_s: f64,
    /// `alpha`, the sliding-surface slope per joint [1/s].
    pub alpha: SVector<f64, N>,
    /// `K`, the PD gain per joint [Nm s/rad].
    pub k: SVector<f64, N>,
    /// `K_l`, the learning gain per joint [Nm s/rad].
    pub k_l: SVector<f64, N>,
    /// `K_a`, the adaptation gain per parameter.
    pub k_a: SVector<f64, P>,
    /// `beta`, the learning forgetting factor, in (0, 1).
    pub beta: f64,
    /// The `Q` filter applied to the learning memory.
    pub filter: LearningFilter,
    /// Saturation of the sent torque per joint [Nm] (positive; `inf` for none).
    pub torque_limit_nm: SVector<f64, N>,
    /// The largest tolerated `|q - q_d|` per joint before the law faults [rad] (positive; `inf` for none).
    pub error_limit_rad: SVector<f64, N>,
    /// The initial parameter estimate `theta_hat(0)`.
    pub theta_hat0: SVector<f64, P>,
    /// Learning memory preallocated per joint [samples]; must cover the longest period
    /// (see [`crate::trajectory::Trajectory::memory_capacity`]).
    pub memory_capacity: [usize; N],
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
    /// A short machine-readable name: `tracking_error`, `non_finite`, `invalid_period`, `memory_capacity`.
    pub fn kind_str(&self) -> &'static str {
        match self {
            ControlFault::TrackingError { .. } => "tracking_error",
            ControlFault::NonFinite { .. } => "non_finite",
            ControlFault::InvalidPeriod { .. } => "invalid_period",
            ControlFault::MemoryCapacity { .. } => "memory_capacity",
        }
    }
}

/// The result of one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput<const N: usize, const P: usize> {
    /// The torque to send, after saturation [Nm].
    pub u: SVector<f64, N>,
    /// The adaptive (model-based) part `U_a` [Nm].
    pub u_a: SVector<f64, N>,
    /// The learning part `U_l` [Nm].
    pub u_l: SVector<f64, N>,
    /// The PD part `U_pd` [Nm].
    pub u_pd: SVector<f64, N>,
    /// The tracking error `dq = q - q_d` [rad].
    pub error: SVector<f64, N>,
    /// The sliding variable `s = dq_dot + alpha dq` [rad/s].
    pub s: SVector<f64, N>,
    /// The parameter estimate used in this cycle, `theta_hat(k)`.
    pub theta_hat: SVector<f64, P>,
    /// Bit `i` set when joint `i`'s torque was saturated.
    pub saturated_mask: u32,
}

/// The hybrid adaptive + learning + PD law over an arm model `M`.
#[derive(Debug, Clone)]
pub struct HybridLaw<M, const N: usize, const P: usize> {
    model: M,
    cfg: LawConfig<N, P>,
    theta_hat: SVector<f64, P>,
    memory: [LearningMemory; N],
}

fn finite<const R: usize>(v: &SVector<f64, R>) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl<M: ArmModel<N, P>, const N: usize, const P: usize> HybridLaw<M, N, P> {
    /// Build the law; allocates the learning memories (`memory_capacity` samples per joint) once.
    pub fn new(model: M, cfg: LawConfig<N, P>) -> Result<Self, LawConfigError> {
        if N > 32 {
            return Err(LawConfigError::TooManyJoints { dof: N });
        }
        if !(cfg.dt_s.is_finite() && cfg.dt_s > 0.0) {
            return Err(LawConfigError::InvalidDt { dt_s: cfg.dt_s });
        }
        let vectors: [(&'static str, bool); 5] = [
            ("alpha", finite(&cfg.alpha)),
            ("k", finite(&cfg.k)),
            ("k_l", finite(&cfg.k_l)),
            ("k_a", finite(&cfg.k_a)),
            ("theta_hat0", finite(&cfg.theta_hat0)),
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
        let memory = std::array::from_fn(|j| LearningMemory::with_capacity(cfg.memory_capacity[j]));
        Ok(Self {
            model,
            theta_hat: cfg.theta_hat0,
            cfg,
            memory,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LawConfig<N, P> {
        &self.cfg
    }

    /// The arm model the law uses for its regressor.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The current parameter estimate (the one the next step will use).
    pub fn theta_hat(&self) -> SVector<f64, P> {
        self.theta_hat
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

    /// One control cycle for measured `q` [rad], `qd` [rad/s] and desired motion `d`. Allocation-free.
    pub fn step(
        &mut self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        d: &Desired<N>,
    ) -> Result<ControlOutput<N, P>, ControlFault> {
        for (what, v) in [
            ("q", q),
            ("qd", qd),
            ("desired q", &d.q),
            ("desired qd", &d.qd),
            ("desired qdd", &d.qdd),
        ] {
            if !finite(v) {
                return Err(ControlFault::NonFinite { what });
            }
        }
        let cfg = &self.cfg;
        let dq = q - d.q;
        let dq_dot = qd - d.qd;
        for joint in 0..N {
            if dq[joint].abs() > cfg.error_limit_rad[joint] {
                return Err(ControlFault::TrackingError {
                    joint,
                    error_rad: dq[joint],
                    limit_rad: cfg.error_limit_rad[joint],
                });
            }
        }
        let s = dq_dot + cfg.alpha.component_mul(&dq);
        let u_pd = -cfg.k.component_mul(&s);

        let theta_used = self.theta_hat;
        let (u_a, theta_next) = if cfg.kind.uses_adaptation() {
            let qd_r = d.qd - cfg.alpha.component_mul(&dq);
            let qdd_r = d.qdd - cfg.alpha.component_mul(&dq_dot);
            let y: SMatrix<f64, N, P> = self.model.regressor(q, qd, &qd_r, &qdd_r);
            let step = cfg.k_a.component_mul(&(y.transpose() * s)) * cfg.dt_s;
            (y * theta_used, theta_used - step)
        } else {
            (SVector::zeros(), theta_used)
        };

        let mut u_l = SVector::<f64, N>::zeros();
        if cfg.kind.uses_learning() {
            for joint in 0..N {
                let period_s = d.period_s[joint];
                if !(period_s.is_finite() && period_s > 0.0) {
                    return Err(ControlFault::InvalidPeriod { joint, period_s });
                }
                let needed = ((period_s / cfg.dt_s).round() as usize).max(1);
                let mem = &mut self.memory[joint];
                mem.ensure_period(needed)
                    .map_err(|e| ControlFault::MemoryCapacity {
                        joint,
                        needed,
                        capacity: e.capacity,
                    })?;
                u_l[joint] = mem.output(cfg.filter);
            }
        }

        let u_raw = u_a + u_l + u_pd;
        if !finite(&u_raw) {
            return Err(ControlFault::NonFinite { what: "u" });
        }
        if !finite(&theta_next) {
            return Err(ControlFault::NonFinite { what: "theta_hat" });
        }

        if cfg.kind.uses_learning() {
            for joint in 0..N {
                let value = cfg.beta * u_l[joint] - cfg.k_l[joint] * s[joint];
                self.memory[joint].commit(value);
            }
        }
        self.theta_hat = theta_next;

        let mut u = u_raw;
        let mut saturated_mask = 0u32;
        for joint in 0..N {
            let lim = cfg.torque_limit_nm[joint];
            if u[joint].abs() > lim {
                u[joint] = u[joint].clamp(-lim, lim);
                saturated_mask |= 1 << joint;
            }
        }
        Ok(ControlOutput {
            u,
            u_a,
            u_l,
            u_pd,
            error: dq,
            s,
            theta_hat: theta_used,
            saturated_mask,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{TwoLinkArm, TwoLinkParams};
    use nalgebra::Vector2;

    fn cfg(kind: ControllerKind, period_samples: usize) -> LawConfig<2, 5> {
        LawConfig {
            kind,
            dt_s: 1e-3,
            alpha: Vector2::new(3.0, 3.0),
            k: Vector2::new(3.0, 3.0),
            k_l: Vector2::new(2.9, 2.9),
            k_a: SVector::from_element(0.01),
            beta: 0.5,
            filter: LearningFilter::ZeroPhase3,
            torque_limit_nm: Vector2::new(50.0, 50.0),
            error_limit_rad: Vector2::new(1.5, 1.5),
            theta_hat0: SVector::zeros(),
            memory_capacity: [period_samples; 2],
        }
    }

    fn law(kind: ControllerKind) -> HybridLaw<TwoLinkArm, 2, 5> {
        HybridLaw::new(TwoLinkArm::new(TwoLinkParams::paper()), cfg(kind, 10)).unwrap()
    }

    fn desired(k: usize, period_s: [f64; 2]) -> Desired<2> {
        let t = k as f64 * 1e-3;
        Desired {
            q: Vector2::new(0.1 * t.sin(), 0.2 * t.cos()),
            qd: Vector2::new(0.1 * t.cos(), -0.2 * t.sin()),
            qdd: Vector2::new(-0.1 * t.sin(), -0.2 * t.cos()),
            period_s,
        }
    }

    const PERIOD: [f64; 2] = [0.01, 0.01];

    fn state(k: usize) -> (Vector2<f64>, Vector2<f64>) {
        let x = k as f64;
        (
            Vector2::new(0.05 * (0.3 * x).sin(), -0.04),
            Vector2::new(0.3, 0.2 * (0.1 * x).cos()),
        )
    }

    #[test]
    fn the_pd_kind_outputs_minus_k_s_and_nothing_else() {
        let mut l = law(ControllerKind::Pd);
        for k in 0..30 {
            let (q, qd) = state(k);
            let d = desired(k, PERIOD);
            let out = l.step(&q, &qd, &d).unwrap();
            let s = (qd - d.qd) + Vector2::new(3.0, 3.0).component_mul(&(q - d.q));
            assert_eq!(out.u, -Vector2::new(3.0, 3.0).component_mul(&s));
            assert_eq!(out.u_pd, out.u);
            assert_eq!(out.u_a, Vector2::zeros());
            assert_eq!(out.u_l, Vector2::zeros());
            assert_eq!(out.s, s);
            assert_eq!(out.error, q - d.q);
        }
        assert_eq!(l.theta_hat(), SVector::<f64, 5>::zeros());
    }

    #[test]
    fn learning_output_is_exactly_zero_during_the_first_period() {
        let mut l = law(ControllerKind::Hybrid);
        for k in 0..10 {
            let (q, qd) = state(k);
            let out = l.step(&q, &qd, &desired(k, PERIOD)).unwrap();
            assert_eq!(out.u_l, Vector2::zeros(), "cycle {k}");
        }
        let (q, qd) = state(10);
        let out = l.step(&q, &qd, &desired(10, PERIOD)).unwrap();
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
            let out = l.step(&q, &qd, &desired(k, PERIOD)).unwrap();
            if k >= 10 {
                assert_eq!(out.u_l, expected[k - 10], "cycle {k}");
            }
            expected.push(out.u_l * 0.5 - Vector2::new(2.9, 2.9).component_mul(&out.s));
            assert_eq!(out.u_a, Vector2::zeros());
        }
    }

    #[test]
    fn adaptation_uses_theta_hat_k_then_steps_by_minus_dt_k_a_y_transpose_s() {
        let mut l = law(ControllerKind::Adaptive);
        let arm = TwoLinkArm::new(TwoLinkParams::paper());
        let alpha = Vector2::new(3.0, 3.0);
        for k in 0..20 {
            let (q, qd) = state(k);
            let d = desired(k, PERIOD);
            let before = l.theta_hat();
            let out = l.step(&q, &qd, &d).unwrap();
            let dq = q - d.q;
            let y = arm.regressor(
                &q,
                &qd,
                &(d.qd - alpha.component_mul(&dq)),
                &(d.qdd - alpha.component_mul(&(qd - d.qd))),
            );
            assert_eq!(out.theta_hat, before);
            assert!((out.u_a - y * before).amax() < 1e-15);
            let after = before - (y.transpose() * out.s) * (0.01 * 1e-3);
            assert!((l.theta_hat() - after).amax() < 1e-15);
            assert_eq!(out.u_l, Vector2::zeros());
        }
        assert!(l.theta_hat().amax() > 0.0);
    }

    #[test]
    fn saturated_joints_are_clamped_and_flagged() {
        let mut c = cfg(ControllerKind::Pd, 10);
        c.torque_limit_nm = Vector2::new(0.1, 100.0);
        let mut l = HybridLaw::new(TwoLinkArm::new(TwoLinkParams::paper()), c).unwrap();
        let d = desired(0, PERIOD);
        let out = l.step(&(d.q + Vector2::new(0.5, 0.0)), &d.qd, &d).unwrap();
        assert_eq!(out.saturated_mask, 0b01);
        assert_eq!(out.u[0], -0.1);
        assert!(out.u_pd[0] < -0.1);
    }

    #[test]
    fn a_large_tracking_error_faults_instead_of_producing_torque() {
        let mut l = law(ControllerKind::Hybrid);
        let d = desired(0, PERIOD);
        let err = l
            .step(&(d.q + Vector2::new(0.0, -1.6)), &d.qd, &d)
            .unwrap_err();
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
        assert_eq!(err.kind_str(), "tracking_error");
        assert_eq!(l.theta_hat(), SVector::<f64, 5>::zeros());
    }

    #[test]
    fn non_finite_inputs_fault_naming_the_input() {
        let mut l = law(ControllerKind::Hybrid);
        let d = desired(0, PERIOD);
        let nan = Vector2::new(f64::NAN, 0.0);
        assert_eq!(
            l.step(&nan, &d.qd, &d),
            Err(ControlFault::NonFinite { what: "q" })
        );
        let mut bad = d;
        bad.qdd[1] = f64::INFINITY;
        assert_eq!(
            l.step(&d.q, &d.qd, &bad),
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
            l.step(&d.q, &d.qd, &d),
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
            let out = l.step(&q, &qd, &desired(k, short)).unwrap();
            written.push(out.u_l * 0.5 - Vector2::new(2.9, 2.9).component_mul(&out.s));
        }
        // Cursor is at slot 2 of 6: the value due now was written at cycle 2.
        assert_eq!(l.memory[0].in_time_order().len(), 6);
        let (q, qd) = state(8);
        let out = l.step(&q, &qd, &desired(8, [0.008, 0.004])).unwrap();
        assert_eq!(out.u_l, Vector2::new(written[2][0], written[2][1]));
        let w8 = out.u_l * 0.5 - Vector2::new(2.9, 2.9).component_mul(&out.s);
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
            let out = l.step(&q, &qd, &desired(k, PERIOD)).unwrap();
            written.push(out.u_l * 0.5 - Vector2::new(2.9, 2.9).component_mul(&out.s));
        }
        let theta = l.theta_hat();
        let contents = l.memory[0].in_time_order();
        l.skip_slots(3);
        assert_eq!(l.theta_hat(), theta);
        let mut rotated = contents.clone();
        rotated.rotate_left(3);
        assert_eq!(l.memory[0].in_time_order(), rotated);
        let (q, qd) = state(13);
        let out = l.step(&q, &qd, &desired(13, PERIOD)).unwrap();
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
