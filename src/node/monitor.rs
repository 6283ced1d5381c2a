//! Safety monitors on what the controller commands, checked every cycle before the command is
//! sent: a torque-rate limit per joint, a bound on how long a joint's command may stay clamped
//! at its torque limit, and an optional bound on the norm of the parameter estimate. They catch
//! a loop going unstable (growing chatter, a runaway estimate) long before the state limits do;
//! a trip stops the run like any cycle fault (torque off, fault exit). They only read the
//! cycle's values, so a run they do not stop is bit for bit the run without them.

use thiserror::Error;

use crate::config::SafetyConfig;
use crate::contract::MAX_DOF;
use crate::fault::FaultKind;

/// Which monitor tripped, with the values.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum MonitorTrip {
    /// The commanded torque changed faster than the joint's rate limit.
    #[error(
        "joint {joint}'s commanded torque changed at {rate_nm_s:.0} Nm/s, beyond its rate limit \
         {limit_nm_s} Nm/s (safety.torque_rate_limit_nm_s)"
    )]
    TorqueRate {
        /// Joint index.
        joint: usize,
        /// `|tau(k) - tau(k')| / (time between the two commands)` [Nm/s].
        rate_nm_s: f64,
        /// The limit [Nm/s].
        limit_nm_s: f64,
    },
    /// A joint's command stayed clamped at its torque limit too long.
    #[error(
        "joint {joint}'s command has been clamped at its torque limit for {saturated_s:.3} s, \
         longer than {limit_s} s (safety.saturation_limit_s)"
    )]
    SustainedSaturation {
        /// Joint index.
        joint: usize,
        /// How long [s].
        saturated_s: f64,
        /// The limit [s].
        limit_s: f64,
    },
    /// `|theta_hat|` passed its bound.
    #[error(
        "the parameter estimate's norm {norm:.4} is beyond its limit {limit} \
         (safety.theta_norm_limit)"
    )]
    ParameterNorm {
        /// `|theta_hat|`.
        norm: f64,
        /// The limit.
        limit: f64,
    },
}

impl MonitorTrip {
    /// The fault's kind.
    pub fn kind(&self) -> FaultKind {
        match self {
            MonitorTrip::TorqueRate { .. } => FaultKind::TorqueRate,
            MonitorTrip::SustainedSaturation { .. } => FaultKind::SustainedSaturation,
            MonitorTrip::ParameterNorm { .. } => FaultKind::ParameterNorm,
        }
    }
}

/// The monitors' limits and state (fixed-size: checking allocates nothing).
#[derive(Debug, Clone)]
pub struct SafetyMonitors {
    dof: usize,
    dt_s: f64,
    rate_limit_nm_s: [f64; MAX_DOF],
    saturation_limit_cycles: u64,
    saturation_limit_s: f64,
    theta_norm_limit: Option<f64>,
    /// The previous command's cycle and torques (none before the first).
    last: Option<(u64, [f64; MAX_DOF])>,
    /// Consecutive clamped commands per joint.
    saturated_cycles: [u64; MAX_DOF],
}

impl SafetyMonitors {
    /// Monitors for `dof` joints at loop period `dt_s` with `safety`'s limits.
    pub fn new(safety: &SafetyConfig, dof: usize, dt_s: f64) -> Self {
        let mut rate_limit_nm_s = [f64::INFINITY; MAX_DOF];
        rate_limit_nm_s[..dof].copy_from_slice(&safety.torque_rate_limit_nm_s[..dof]);
        Self {
            dof,
            dt_s,
            rate_limit_nm_s,
            // More than this many consecutive clamped commands trips.
            saturation_limit_cycles: (safety.saturation_limit_s / dt_s).round().max(1.0) as u64,
            saturation_limit_s: safety.saturation_limit_s,
            theta_norm_limit: safety.theta_norm_limit,
            last: None,
            saturated_cycles: [0; MAX_DOF],
        }
    }

    /// Swaps the limits (not the state: the previous command, the saturation counts) with
    /// `other`'s, a run-time change of the safety limits. Allocation-free.
    pub fn swap_limits(&mut self, other: &mut SafetyMonitors) {
        debug_assert_eq!((self.dof, self.dt_s), (other.dof, other.dt_s));
        std::mem::swap(&mut self.rate_limit_nm_s, &mut other.rate_limit_nm_s);
        std::mem::swap(
            &mut self.saturation_limit_cycles,
            &mut other.saturation_limit_cycles,
        );
        std::mem::swap(&mut self.saturation_limit_s, &mut other.saturation_limit_s);
        std::mem::swap(&mut self.theta_norm_limit, &mut other.theta_norm_limit);
    }

    /// Checks the command of cycle `k` (`tau`, clamped joints in `saturated_mask`) and the
    /// estimate `theta_hat`; on success it becomes the previous command. The rate is taken over
    /// the time since the previous command (slots a stall skipped included), so a stall does
    /// not turn an ordinary change into a fast one.
    pub fn check(
        &mut self,
        k: u64,
        tau: &[f64],
        saturated_mask: u32,
        theta_hat: &[f64],
    ) -> Result<(), MonitorTrip> {
        if let Some((k_prev, prev)) = &self.last {
            let elapsed_s = (k.saturating_sub(*k_prev)).max(1) as f64 * self.dt_s;
            for joint in 0..self.dof {
                let rate_nm_s = (tau[joint] - prev[joint]).abs() / elapsed_s;
                if rate_nm_s > self.rate_limit_nm_s[joint] {
                    return Err(MonitorTrip::TorqueRate {
                        joint,
                        rate_nm_s,
                        limit_nm_s: self.rate_limit_nm_s[joint],
                    });
                }
            }
        }
        for joint in 0..self.dof {
            if saturated_mask & (1 << joint) != 0 {
                self.saturated_cycles[joint] += 1;
                if self.saturated_cycles[joint] > self.saturation_limit_cycles {
                    return Err(MonitorTrip::SustainedSaturation {
                        joint,
                        saturated_s: self.saturated_cycles[joint] as f64 * self.dt_s,
                        limit_s: self.saturation_limit_s,
                    });
                }
            } else {
                self.saturated_cycles[joint] = 0;
            }
        }
        if let Some(limit) = self.theta_norm_limit {
            let norm = theta_hat.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm > limit {
                return Err(MonitorTrip::ParameterNorm { norm, limit });
            }
        }
        let mut last = [0.0; MAX_DOF];
        last[..self.dof].copy_from_slice(&tau[..self.dof]);
        self.last = Some((k, last));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn monitors(f: impl FnOnce(&mut SafetyConfig)) -> SafetyMonitors {
        let mut safety = Config::paper_default().safety;
        f(&mut safety);
        SafetyMonitors::new(&safety, 2, 1e-3)
    }

    #[test]
    fn a_torque_step_beyond_the_rate_limit_trips_and_the_first_command_is_free() {
        let mut m = monitors(|s| s.torque_rate_limit_nm_s = vec![1000.0, 500.0]);
        // The first command after enabling may jump from nothing.
        m.check(0, &[40.0, 0.0], 0, &[]).unwrap();
        m.check(1, &[40.9, 0.4], 0, &[]).unwrap();
        let trip = m.check(2, &[40.9, 1.0], 0, &[]).unwrap_err();
        match trip {
            MonitorTrip::TorqueRate {
                joint,
                rate_nm_s,
                limit_nm_s,
            } => {
                assert_eq!((joint, limit_nm_s), (1, 500.0));
                assert!((rate_nm_s - 600.0).abs() < 1e-6, "{rate_nm_s}");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(trip.kind(), FaultKind::TorqueRate);
    }

    #[test]
    fn the_rate_is_taken_over_the_slots_since_the_previous_command() {
        let mut m = monitors(|s| s.torque_rate_limit_nm_s = vec![1000.0, 1000.0]);
        m.check(10, &[0.0, 0.0], 0, &[]).unwrap();
        // 5 Nm over 10 skipped slots is 500 Nm/s.
        m.check(20, &[5.0, 0.0], 0, &[]).unwrap();
        assert!(m.check(21, &[6.5, 0.0], 0, &[]).is_err());
    }

    #[test]
    fn saturation_trips_only_when_sustained_beyond_the_limit() {
        let mut m = monitors(|s| s.saturation_limit_s = 0.005);
        for k in 0..5 {
            m.check(k, &[0.0, 0.0], 0b10, &[]).unwrap();
        }
        // A break resets the count.
        m.check(5, &[0.0, 0.0], 0, &[]).unwrap();
        for k in 6..11 {
            m.check(k, &[0.0, 0.0], 0b10, &[]).unwrap();
        }
        let trip = m.check(11, &[0.0, 0.0], 0b10, &[]).unwrap_err();
        assert!(
            matches!(trip, MonitorTrip::SustainedSaturation { joint: 1, .. }),
            "{trip:?}"
        );
    }

    #[test]
    fn the_parameter_norm_bound_is_off_unless_configured() {
        let mut off = monitors(|_| {});
        off.check(0, &[0.0, 0.0], 0, &[1e6, 1e6]).unwrap();
        let mut on = monitors(|s| s.theta_norm_limit = Some(1.0));
        on.check(0, &[0.0, 0.0], 0, &[0.6, 0.7]).unwrap();
        assert!(matches!(
            on.check(1, &[0.0, 0.0], 0, &[0.8, 0.7]),
            Err(MonitorTrip::ParameterNorm { .. })
        ));
    }
}
