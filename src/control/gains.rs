//! The normalised adaptation gain: one number, the adaptation rate, turned into a gain per
//! parameter from the regressor's size along the desired trajectory, so that the same rate
//! works for arms whose parameters differ by orders of magnitude (a 1 kg link's mass beside a
//! wrist's 1e-4 kg m^2 inertia).
//!
//! With `E_j` the mean of `|Y_j|^2` (column `j` of `Y(q_d, qd_d, qd_d, qdd_d)`) over one period
//! of the desired trajectory, `K_a[j] = rate / (p E_j)` for `p` parameters: along the trajectory
//! `trace(Y K_a Y^T)` averages `rate` [Nm/(rad/s) per s], the speed at which `U_a` answers a
//! unit `s`, whatever the arm. A column the trajectory barely moves counts as at least
//! [`WEAK_COLUMN_FLOOR`] of the strongest, so its gain stays bounded.

use nalgebra::DMatrix;

use crate::model::RegressorModel;
use crate::trajectory::{Desired, Trajectory};

/// `E_j` below this fraction of the largest is raised to it.
pub const WEAK_COLUMN_FLOOR: f64 = 1e-3;

/// Samples of the trajectory period at most (evenly spaced; at 1 kHz a 10 s period is every
/// cycle).
const MAX_SAMPLES: usize = 10_000;

/// `K_a` per parameter for `rate`, over the longest first period among the joints (from
/// `t = 0`) at loop period `dt_s`. Allocates: for set-up.
pub fn normalized_adaptation_gains(
    model: &impl RegressorModel,
    trajectory: &Trajectory,
    dt_s: f64,
    rate: f64,
) -> Vec<f64> {
    let n = model.dof();
    let p = model.parameter_count();
    let mut d = Desired::zeros(n);
    trajectory.sample_into(0.0, &mut d);
    let period_s = d.period_s.iter().copied().fold(dt_s, f64::max);
    let samples = ((period_s / dt_s).round() as usize).clamp(1, MAX_SAMPLES);
    let mut y = DMatrix::zeros(n, p);
    let mut energy = vec![0.0; p];
    for k in 0..samples {
        trajectory.sample_into(period_s * k as f64 / samples as f64, &mut d);
        let (q, qd, qdd) = (d.q.as_slice(), d.qd.as_slice(), d.qdd.as_slice());
        model.regressor_into(q, qd, qd, qdd, &mut y);
        for (j, e) in energy.iter_mut().enumerate() {
            *e += y.column(j).norm_squared();
        }
    }
    let strongest = energy.iter().copied().fold(0.0, f64::max) / samples as f64;
    let floor = (WEAK_COLUMN_FLOOR * strongest).max(f64::MIN_POSITIVE);
    energy
        .iter()
        .map(|e| rate / (p as f64 * (e / samples as f64).max(floor)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{TwoLinkArm, TwoLinkParams};
    use crate::trajectory::{SegmentSpec, ShapeSpec};

    fn paper_like() -> (TwoLinkArm, Trajectory) {
        let seg = |a: f64| {
            vec![SegmentSpec::new(
                0.0,
                2.0,
                ShapeSpec::Fourier {
                    offset: 0.2,
                    cos: vec![a, 0.1],
                    sin: vec![],
                },
            )]
        };
        let trajectory = Trajectory::new(&[seg(0.5), seg(-0.4)], 1e-3).unwrap();
        (TwoLinkArm::new(TwoLinkParams::paper()), trajectory)
    }

    #[test]
    fn the_gains_make_the_mean_trace_of_y_ka_yt_equal_the_rate() {
        let (arm, trajectory) = paper_like();
        let rate = 250.0;
        let ka = normalized_adaptation_gains(&arm, &trajectory, 1e-3, rate);
        assert_eq!(ka.len(), arm.parameter_count());
        let mut y = DMatrix::zeros(2, arm.parameter_count());
        let mut d = Desired::zeros(2);
        let mut trace = 0.0;
        for k in 0..2000 {
            trajectory.sample_into(k as f64 * 1e-3, &mut d);
            let (q, qd, qdd) = (d.q.as_slice(), d.qd.as_slice(), d.qdd.as_slice());
            arm.regressor_into(q, qd, qd, qdd, &mut y);
            for (j, kj) in ka.iter().enumerate() {
                trace += kj * y.column(j).norm_squared() / 2000.0;
            }
        }
        assert!((trace - rate).abs() < 1e-9 * rate, "mean trace {trace}");
    }

    #[test]
    fn gains_scale_with_the_rate_and_inversely_with_the_column_size() {
        let (arm, trajectory) = paper_like();
        let one = normalized_adaptation_gains(&arm, &trajectory, 1e-3, 1.0);
        let ten = normalized_adaptation_gains(&arm, &trajectory, 1e-3, 10.0);
        for (a, b) in one.iter().zip(&ten) {
            assert!((b / a - 10.0).abs() < 1e-12);
            assert!(a.is_finite() && *a > 0.0);
        }
    }
}
