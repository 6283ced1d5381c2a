//! Per-period run metrics: the one computation behind the `halc sim` JSON, the controller daemon's
//! summary and `halc report` (from logs).
//!
//! A [`SummaryBuilder`] is created from each joint's period windows (see
//! [`crate::trajectory::Trajectory::period_windows`]) and fed one [`CycleSample`] per control cycle.
//! Accumulators are preallocated, so feeding a sample never allocates. [`RunSummary`] is the JSON shape:
//!
//! ```json
//! {"controller": "hybrid", "period_s": 0.001, "duration_s": 120.0, "cycles": 120000,
//!  "fault": null,
//!  "joints": [{"name": "joint1", "periods": [{"start_s": 0.0, "end_s": 4.0, "max_abs_error": 0.12,
//!              "rms_error": 0.05, "rms_u_adaptive": 0.1, "rms_u_learning": 0.02, "rms_u_pd": 0.3}]}],
//!  "theta_hat": [0.01], "theta_true": [0.0107]}
//! ```

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::control::ControllerKind;
use crate::fault::FaultKind;
use crate::trajectory::{PeriodWindow, Trajectory};

/// The run summary (`halc sim --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSummary {
    /// The controller variant.
    pub controller: ControllerKind,
    /// Control period [s].
    pub period_s: f64,
    /// Requested run duration [s].
    pub duration_s: f64,
    /// Control cycles that produced a torque.
    pub cycles: u64,
    /// Why the run stopped early, if it did.
    pub fault: Option<FaultSummary>,
    /// Per-joint, per-period metrics.
    pub joints: Vec<JointSummary>,
    /// The parameter estimate at the end of the run.
    pub theta_hat: Vec<f64>,
    /// The plant's true parameters where the run knows them: `halc sim`, which integrates the
    /// plant itself. Empty for a controller (`halc run` / `launch`, the report of its log): a
    /// controller never knows them, whatever its drive.
    pub theta_true: Vec<f64>,
}

/// A fault that stopped a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSummary {
    /// Machine-readable kind: a [`FaultKind`] name (`tracking_error`, `state_timeout`, ...) for
    /// runs; for a plant log's report, the lower-case name of its first fault event's code.
    pub kind: String,
    /// Trajectory time of the faulted cycle [s].
    pub t_s: f64,
    /// Human-readable description.
    pub message: String,
}

/// One joint's metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSummary {
    /// Joint name.
    pub name: String,
    /// The joint's own trajectory periods that received samples, in time order.
    pub periods: Vec<PeriodSummary>,
}

/// Metrics over one period window `[start_s, end_s)` of one joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeriodSummary {
    /// Window start [s].
    pub start_s: f64,
    /// Window end (exclusive) [s].
    pub end_s: f64,
    /// `max |q - q_d|` [rad].
    pub max_abs_error: f64,
    /// RMS of `q - q_d` [rad].
    pub rms_error: f64,
    /// RMS of `U_a` [Nm].
    pub rms_u_adaptive: f64,
    /// RMS of `U_l` [Nm].
    pub rms_u_learning: f64,
    /// RMS of `U_pd` [Nm].
    pub rms_u_pd: f64,
}

/// One control cycle's values, per joint (all slices have one entry per joint).
#[derive(Debug, Clone, Copy)]
pub struct CycleSample<'a> {
    /// Cycle index; trajectory time is `k dt`.
    pub k: u64,
    /// Trajectory time `k dt` [s].
    pub t_s: f64,
    /// Tracking error `q - q_d` [rad].
    pub error: &'a [f64],
    /// Adaptive torque `U_a` [Nm].
    pub u_a: &'a [f64],
    /// Learning torque `U_l` [Nm].
    pub u_l: &'a [f64],
    /// PD torque `U_pd` [Nm].
    pub u_pd: &'a [f64],
}

/// Why a sample could not be added.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SummaryError {
    /// A slice's length differs from the number of joints.
    #[error("sample has {got} entries for `{what}`, the summary has {expected} joints")]
    JointCount {
        /// Which slice.
        what: &'static str,
        /// Joints in the summary.
        expected: usize,
        /// Entries in the sample.
        got: usize,
    },
    /// The cycle lies before the window currently being filled (samples must come in cycle order).
    #[error("cycle {k} of joint {joint} arrived out of order or outside the period windows")]
    OutOfOrder {
        /// Joint index.
        joint: usize,
        /// Cycle index.
        k: u64,
    },
    /// The cycle lies after the last window.
    #[error("cycle {k} of joint {joint} is past the end of the run")]
    PastEnd {
        /// Joint index.
        joint: usize,
        /// Cycle index.
        k: u64,
    },
}

#[derive(Debug, Clone, Copy)]
struct WindowAcc {
    window: PeriodWindow,
    start_k: u64,
    end_k: u64,
    n: u64,
    max_abs: f64,
    sum_e2: f64,
    sum_ua2: f64,
    sum_ul2: f64,
    sum_upd2: f64,
}

impl WindowAcc {
    fn empty(window: PeriodWindow, period_s: f64) -> Self {
        let to_k = |t: f64| (t / period_s).round().max(0.0) as u64;
        Self {
            window,
            start_k: to_k(window.start_s),
            end_k: to_k(window.end_s),
            n: 0,
            max_abs: 0.0,
            sum_e2: 0.0,
            sum_ua2: 0.0,
            sum_ul2: 0.0,
            sum_upd2: 0.0,
        }
    }
}

/// Buffers for [`SummaryBuilder::switch_windows`], allocated off the loop thread; after the
/// switch they hold the old windows, to be dropped off the loop thread.
#[derive(Debug, Clone, Default)]
pub struct WindowSpare {
    windows: Vec<PeriodWindow>,
    accs: Vec<WindowAcc>,
}

impl WindowSpare {
    /// Room for `capacity` windows of one joint.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            windows: Vec::with_capacity(capacity),
            accs: Vec::with_capacity(capacity),
        }
    }
}

#[derive(Debug, Clone)]
struct JointAcc {
    name: String,
    windows: Vec<WindowAcc>,
    cursor: usize,
}

/// Accumulates per-period metrics from per-cycle samples; see the module docs.
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    controller: ControllerKind,
    period_s: f64,
    duration_s: f64,
    joints: Vec<JointAcc>,
    cycles: u64,
    fault: Option<FaultSummary>,
}

impl SummaryBuilder {
    /// A builder for `joints` (name, period windows [s]) at control period `period_s` [s].
    ///
    /// Window bounds are converted to cycle indices `round(t / period_s)`, so cycle `k` belongs to the
    /// window with `start_k <= k < end_k`.
    pub fn new(
        controller: ControllerKind,
        period_s: f64,
        duration_s: f64,
        joints: Vec<(String, Vec<PeriodWindow>)>,
    ) -> Self {
        let joints = joints
            .into_iter()
            .map(|(name, windows)| JointAcc {
                name,
                windows: windows
                    .into_iter()
                    .map(|window| WindowAcc::empty(window, period_s))
                    .collect(),
                cursor: 0,
            })
            .collect();
        Self {
            controller,
            period_s,
            duration_s,
            joints,
            cycles: 0,
            fault: None,
        }
    }

    /// A builder over `trajectory`'s own per-joint period windows for a run of `duration_s` [s].
    pub fn for_trajectory(
        trajectory: &Trajectory,
        joint_names: &[String],
        controller: ControllerKind,
        duration_s: f64,
    ) -> Self {
        debug_assert_eq!(trajectory.dof(), joint_names.len());
        let joints = (0..trajectory.dof())
            .map(|j| {
                (
                    joint_names[j].clone(),
                    trajectory.period_windows(j, duration_s),
                )
            })
            .collect();
        Self::new(controller, trajectory.dt_s(), duration_s, joints)
    }

    /// Replaces `joint`'s period windows by those of `trajectory` (a switched one) from the
    /// windows in `spare.windows`, keeping what the windows that start as before have
    /// accumulated (samples so far all lie before the switch, whose windows start as before). The
    /// old windows go to `spare`. Allocation-free while `spare` has the capacity
    /// ([`WindowSpare::with_capacity`]). It regenerates the joint's windows over the whole run:
    /// measured 7 us for the paper's 120 s run, 1.3 ms for a 24 h run of 3-4 s periods (release,
    /// this VM), so in a run of many thousand periods the cycle that applies a switch can miss
    /// its deadline.
    pub fn switch_windows(
        &mut self,
        joint: usize,
        trajectory: &Trajectory,
        spare: &mut WindowSpare,
    ) {
        let period_s = self.period_s;
        trajectory.period_windows_into(joint, self.duration_s, &mut spare.windows);
        let acc = &mut self.joints[joint];
        spare.accs.clear();
        for (i, &window) in spare.windows.iter().enumerate() {
            let mut w = WindowAcc::empty(window, period_s);
            if let Some(old) = acc.windows.get(i).filter(|old| old.start_k == w.start_k) {
                w = WindowAcc {
                    window,
                    end_k: w.end_k,
                    ..*old
                };
            }
            spare.accs.push(w);
        }
        std::mem::swap(&mut acc.windows, &mut spare.accs);
        acc.cursor = acc.cursor.min(acc.windows.len().saturating_sub(1));
    }

    /// Samples added so far.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Add one cycle. Samples must arrive in increasing `k` (gaps are fine). Never allocates.
    pub fn push(&mut self, sample: &CycleSample<'_>) -> Result<(), SummaryError> {
        let expected = self.joints.len();
        for (what, got) in [
            ("error", sample.error.len()),
            ("u_a", sample.u_a.len()),
            ("u_l", sample.u_l.len()),
            ("u_pd", sample.u_pd.len()),
        ] {
            if got != expected {
                return Err(SummaryError::JointCount {
                    what,
                    expected,
                    got,
                });
            }
        }
        let k = sample.k;
        // Locate every joint's window first, so a refused sample changes nothing.
        for (joint, acc) in self.joints.iter().enumerate() {
            let mut c = acc.cursor;
            while c < acc.windows.len() && k >= acc.windows[c].end_k {
                c += 1;
            }
            if c == acc.windows.len() {
                return Err(SummaryError::PastEnd { joint, k });
            }
            if k < acc.windows[c].start_k {
                return Err(SummaryError::OutOfOrder { joint, k });
            }
        }
        for (j, acc) in self.joints.iter_mut().enumerate() {
            while k >= acc.windows[acc.cursor].end_k {
                acc.cursor += 1;
            }
            let w = &mut acc.windows[acc.cursor];
            let e = sample.error[j];
            w.n += 1;
            w.max_abs = w.max_abs.max(e.abs());
            w.sum_e2 += e * e;
            w.sum_ua2 += sample.u_a[j] * sample.u_a[j];
            w.sum_ul2 += sample.u_l[j] * sample.u_l[j];
            w.sum_upd2 += sample.u_pd[j] * sample.u_pd[j];
        }
        self.cycles += 1;
        Ok(())
    }

    /// Record the fault that stopped the run.
    pub fn set_fault(&mut self, kind: FaultKind, t_s: f64, message: String) {
        self.fault = Some(FaultSummary {
            kind: kind.as_str().to_owned(),
            t_s,
            message,
        });
    }

    /// Record a fault as read back (from a log's summary or events).
    pub fn set_fault_summary(&mut self, fault: FaultSummary) {
        self.fault = Some(fault);
    }

    /// The summary. Windows that received no sample (after an early stop) are left out.
    pub fn finish(self, theta_hat: &[f64], theta_true: &[f64]) -> RunSummary {
        let joints = self
            .joints
            .into_iter()
            .map(|acc| JointSummary {
                name: acc.name,
                periods: acc
                    .windows
                    .iter()
                    .filter(|w| w.n > 0)
                    .map(|w| {
                        let n = w.n as f64;
                        PeriodSummary {
                            start_s: w.window.start_s,
                            end_s: w.window.end_s,
                            max_abs_error: w.max_abs,
                            rms_error: (w.sum_e2 / n).sqrt(),
                            rms_u_adaptive: (w.sum_ua2 / n).sqrt(),
                            rms_u_learning: (w.sum_ul2 / n).sqrt(),
                            rms_u_pd: (w.sum_upd2 / n).sqrt(),
                        }
                    })
                    .collect(),
            })
            .collect();
        RunSummary {
            controller: self.controller,
            period_s: self.period_s,
            duration_s: self.duration_s,
            cycles: self.cycles,
            fault: self.fault,
            joints,
            theta_hat: theta_hat.to_vec(),
            theta_true: theta_true.to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn windows(bounds: &[(f64, f64)]) -> Vec<PeriodWindow> {
        bounds
            .iter()
            .map(|&(start_s, end_s)| PeriodWindow { start_s, end_s })
            .collect()
    }

    fn builder() -> SummaryBuilder {
        SummaryBuilder::new(
            ControllerKind::Hybrid,
            0.5,
            3.0,
            vec![
                ("joint1".into(), windows(&[(0.0, 1.5), (1.5, 3.0)])),
                (
                    "joint2".into(),
                    windows(&[(0.0, 1.0), (1.0, 2.0), (2.0, 3.0)]),
                ),
            ],
        )
    }

    fn push(b: &mut SummaryBuilder, k: u64, e: [f64; 2]) -> Result<(), SummaryError> {
        b.push(&CycleSample {
            k,
            t_s: k as f64 * 0.5,
            error: &e,
            u_a: &[1.0, 2.0],
            u_l: &[-3.0, 0.0],
            u_pd: &[e[0], e[1]],
        })
    }

    #[test]
    fn metrics_are_computed_per_joint_over_each_joints_own_windows() {
        let mut b = builder();
        for k in 0..6 {
            push(&mut b, k, [k as f64, -(k as f64) * 0.1]).unwrap();
        }
        let s = b.finish(&[0.5], &[0.6]);
        assert_eq!(s.cycles, 6);
        let j1 = &s.joints[0].periods;
        assert_eq!(j1.len(), 2);
        assert_eq!(j1[0].max_abs_error, 2.0);
        assert!((j1[0].rms_error - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(j1[0].rms_u_adaptive, 1.0);
        assert_eq!(j1[0].rms_u_learning, 3.0);
        assert!((j1[1].rms_u_pd - ((9.0 + 16.0 + 25.0) / 3.0f64).sqrt()).abs() < 1e-15);
        let j2 = &s.joints[1].periods;
        assert_eq!(j2.len(), 3);
        assert_eq!((j2[2].start_s, j2[2].end_s), (2.0, 3.0));
        assert!((j2[2].max_abs_error - 0.5).abs() < 1e-15);
        assert_eq!(j2[1].rms_u_adaptive, 2.0);
    }

    #[test]
    fn the_json_has_exactly_the_documented_shape_and_round_trips() {
        let mut b = builder();
        for k in 0..6 {
            push(&mut b, k, [0.25, 0.5]).unwrap();
        }
        let s = b.finish(&[1.0, 2.0], &[1.5, 2.5]);
        let v: serde_json::Value = serde_json::to_value(&s).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        let mut expected = [
            "controller",
            "period_s",
            "duration_s",
            "cycles",
            "fault",
            "joints",
            "theta_hat",
            "theta_true",
        ];
        expected.sort_unstable();
        let mut keys_sorted = keys.clone();
        keys_sorted.sort_unstable();
        assert_eq!(keys_sorted, expected);
        assert_eq!(v["controller"], "hybrid");
        assert_eq!(v["fault"], serde_json::Value::Null);
        assert_eq!(v["cycles"], 6);
        let period = v["joints"][1]["periods"][0].as_object().unwrap();
        let mut pkeys: Vec<&str> = period.keys().map(String::as_str).collect();
        pkeys.sort_unstable();
        assert_eq!(
            pkeys,
            [
                "end_s",
                "max_abs_error",
                "rms_error",
                "rms_u_adaptive",
                "rms_u_learning",
                "rms_u_pd",
                "start_s"
            ]
        );
        assert_eq!(v["joints"][1]["name"], "joint2");
        let text = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<RunSummary>(&text).unwrap(), s);
    }

    #[test]
    fn a_fault_is_reported_and_unfilled_windows_are_left_out() {
        let mut b = builder();
        push(&mut b, 0, [0.1, 0.1]).unwrap();
        push(&mut b, 1, [0.1, 0.1]).unwrap();
        b.set_fault(FaultKind::TrackingError, 1.0, "joint 0: too far".into());
        let s = b.finish(&[], &[]);
        assert_eq!(s.joints[0].periods.len(), 1);
        assert_eq!(s.joints[1].periods.len(), 1);
        let v = serde_json::to_value(&s).unwrap();
        assert_eq!(v["fault"]["kind"], "tracking_error");
        assert_eq!(v["fault"]["t_s"], 1.0);
        assert_eq!(v["fault"]["message"], "joint 0: too far");
    }

    #[test]
    fn bad_samples_are_refused_without_changing_the_summary() {
        let mut b = builder();
        push(&mut b, 3, [0.1, 0.1]).unwrap();
        assert_eq!(
            push(&mut b, 1, [0.1, 0.1]),
            Err(SummaryError::OutOfOrder { joint: 0, k: 1 })
        );
        assert_eq!(
            push(&mut b, 6, [0.1, 0.1]),
            Err(SummaryError::PastEnd { joint: 0, k: 6 })
        );
        let err = b.push(&CycleSample {
            k: 4,
            t_s: 2.0,
            error: &[0.0],
            u_a: &[0.0, 0.0],
            u_l: &[0.0, 0.0],
            u_pd: &[0.0, 0.0],
        });
        assert_eq!(
            err,
            Err(SummaryError::JointCount {
                what: "error",
                expected: 2,
                got: 1
            })
        );
        assert_eq!(b.cycles(), 1);
    }
}
