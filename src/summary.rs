//! Per-period run metrics: the one computation behind the `halc sim` JSON, the controller daemon's
//! summary and `halc report` (from logs).
//!
//! A [`SummaryBuilder`] is created from a trajectory (or fixed period window lists) and fed one
//! [`CycleSample`] per control cycle. It follows each joint's period windows (see
//! [`crate::trajectory::Trajectory::period_window`]) one at a time as the run reaches them, so a
//! cycle and a trajectory switch cost the same at the start of a run as after ten hours; room for
//! the finished windows is reserved before the run, so feeding a sample never allocates. [`RunSummary`] is the JSON shape:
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
use crate::trajectory::{PeriodWindow, Trajectory, TrajectorySwitch, WindowIndex};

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

/// The number of `joint`'s period windows over `[0, duration_s)` (set-up work, before a run).
fn window_count(trajectory: &Trajectory, joint: usize, duration_s: f64) -> usize {
    let mut n = 0;
    let mut next = trajectory.first_window_from(joint, 0, duration_s);
    while let Some((at, _)) = next {
        n += 1;
        next = trajectory.next_window(joint, at, duration_s);
    }
    n
}

/// Where a joint's windows come from: fixed lists (for tools that cut windows themselves) or a
/// trajectory, followed one window at a time.
#[derive(Debug, Clone)]
enum WindowSource {
    Lists(Vec<Vec<PeriodWindow>>),
    Trajectory(Trajectory),
}

/// The position of a joint's current window in its source: an index in its list, or a
/// segment and period of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cursor {
    List(usize),
    Trajectory(WindowIndex),
}

/// The windows a joint has finished (those that received samples), in time order; a switch adds
/// a part (allocated off the loop thread) in front of the older ones, so that no finished window
/// is copied in the cycle.
#[derive(Debug, Clone, Default)]
pub struct DonePart {
    windows: Vec<WindowAcc>,
    older: Option<Box<DonePart>>,
}

/// What [`SummaryBuilder::switch_windows`] needs, allocated off the loop thread: the switched
/// trajectory (as the cycle's own, anchored at the same cycle) and, per switched joint, room for
/// the windows it finishes after the switch. After the switch it holds the builder's old
/// trajectory, to be dropped off the loop thread.
#[derive(Debug, Clone)]
pub struct WindowSpare {
    switch: TrajectorySwitch,
    parts: Vec<(usize, Option<Box<DonePart>>)>,
}

impl WindowSpare {
    /// For `switch` (a copy of the cycle's), with room for `capacity` finished windows per
    /// switched joint `(joint, capacity)`.
    pub fn new(switch: TrajectorySwitch, joints: &[(usize, usize)]) -> Self {
        let parts = joints
            .iter()
            .map(|&(joint, capacity)| {
                (
                    joint,
                    Some(Box::new(DonePart {
                        windows: Vec::with_capacity(capacity),
                        older: None,
                    })),
                )
            })
            .collect();
        Self { switch, parts }
    }
}

#[derive(Debug, Clone)]
struct JointAcc {
    name: String,
    /// The window being filled (`None` past the last window).
    current: Option<(Cursor, WindowAcc)>,
    done: Box<DonePart>,
}

/// Accumulates per-period metrics from per-cycle samples; see the module docs.
///
/// It holds one window per joint (the one being filled) and the finished ones: the next window
/// is computed from the trajectory when a sample passes the current one's end, so neither a
/// cycle nor a switch does work that grows with the run's length.
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    controller: ControllerKind,
    period_s: f64,
    duration_s: f64,
    source: WindowSource,
    joints: Vec<JointAcc>,
    cycles: u64,
    fault: Option<FaultSummary>,
    windows_computed: u64,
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
        let (names, lists): (Vec<String>, Vec<Vec<PeriodWindow>>) = joints.into_iter().unzip();
        let capacities: Vec<usize> = lists.iter().map(Vec::len).collect();
        Self::with_source(
            controller,
            period_s,
            duration_s,
            names,
            &capacities,
            WindowSource::Lists(lists),
        )
    }

    /// A builder over `trajectory`'s own per-joint period windows for a run of `duration_s` [s].
    pub fn for_trajectory(
        trajectory: &Trajectory,
        joint_names: &[String],
        controller: ControllerKind,
        duration_s: f64,
    ) -> Self {
        debug_assert_eq!(trajectory.dof(), joint_names.len());
        // Room for every window of the run, counted here, before the run.
        let capacities: Vec<usize> = (0..trajectory.dof())
            .map(|j| window_count(trajectory, j, duration_s))
            .collect();
        Self::with_source(
            controller,
            trajectory.dt_s(),
            duration_s,
            joint_names.to_vec(),
            &capacities,
            WindowSource::Trajectory(trajectory.clone()),
        )
    }

    fn with_source(
        controller: ControllerKind,
        period_s: f64,
        duration_s: f64,
        names: Vec<String>,
        capacities: &[usize],
        source: WindowSource,
    ) -> Self {
        let mut builder = Self {
            controller,
            period_s,
            duration_s,
            source,
            joints: Vec::with_capacity(names.len()),
            cycles: 0,
            fault: None,
            windows_computed: 0,
        };
        for (joint, name) in names.into_iter().enumerate() {
            let current = builder.first_window(joint, 0);
            builder.joints.push(JointAcc {
                name,
                current,
                done: Box::new(DonePart {
                    windows: Vec::with_capacity(capacities[joint]),
                    older: None,
                }),
            });
        }
        builder
    }

    /// The first window of `joint` from segment `segment` on (list: from index `segment`).
    fn first_window(&mut self, joint: usize, segment: usize) -> Option<(Cursor, WindowAcc)> {
        self.windows_computed += 1;
        let period_s = self.period_s;
        match &self.source {
            WindowSource::Lists(lists) => lists[joint]
                .get(segment)
                .map(|&w| (Cursor::List(segment), WindowAcc::empty(w, period_s))),
            WindowSource::Trajectory(t) => t
                .first_window_from(joint, segment, self.duration_s)
                .map(|(at, w)| (Cursor::Trajectory(at), WindowAcc::empty(w, period_s))),
        }
    }

    /// The window of `joint` after the one at `at`.
    fn next_window(&mut self, joint: usize, at: Cursor) -> Option<(Cursor, WindowAcc)> {
        self.windows_computed += 1;
        let period_s = self.period_s;
        match (&self.source, at) {
            (WindowSource::Lists(lists), Cursor::List(i)) => lists[joint]
                .get(i + 1)
                .map(|&w| (Cursor::List(i + 1), WindowAcc::empty(w, period_s))),
            (WindowSource::Trajectory(t), Cursor::Trajectory(at)) => t
                .next_window(joint, at, self.duration_s)
                .map(|(at, w)| (Cursor::Trajectory(at), WindowAcc::empty(w, period_s))),
            _ => None,
        }
    }

    /// How many windows the builder has computed so far (one per window the run reaches, plus
    /// one per switched joint and switch): a work counter for tests; it does not grow with the
    /// run's length at a switch.
    pub fn windows_computed(&self) -> u64 {
        self.windows_computed
    }

    /// Follows the switched trajectory of `spare` (a copy of the cycle's switch, anchored here
    /// with the same `k_now` and `tracking` as the cycle's, see [`TrajectorySwitch::anchor`]):
    /// each switched joint's current window is recomputed (kept with what it has accumulated if
    /// it starts as before, cut at the switch if the switch falls inside it) and its later
    /// windows come from the new trajectory as the run reaches them. Work per switched joint is
    /// bounded by its segment count, independent of the run's length; allocation-free (the
    /// builder's old trajectory goes to `spare`, to be dropped off the loop thread). A builder of
    /// fixed window lists ignores switches. Measured (release, this VM, `apply_cost`): 0.23 us
    /// for the paper's 120 s run, 0.38 us for a 24 h run (was 7.2 us and 1.3 ms).
    pub fn switch_windows(&mut self, spare: &mut WindowSpare, k_now: u64, tracking: bool) {
        let WindowSource::Trajectory(current) = &mut self.source else {
            return;
        };
        spare.switch.anchor(k_now, tracking);
        spare.switch.swap_with(current);
        let period_s = self.period_s;
        for (joint, part) in &mut spare.parts {
            let joint = *joint;
            let WindowSource::Trajectory(t) = &self.source else {
                return;
            };
            let acc = &mut self.joints[joint];
            if let Some(mut part) = part.take() {
                std::mem::swap(&mut acc.done, &mut part);
                acc.done.older = Some(part);
            }
            let Some((Cursor::Trajectory(at), old)) = acc.current else {
                continue;
            };
            self.windows_computed += 1;
            acc.current = match t.period_window(joint, at, self.duration_s) {
                Some(window) if WindowAcc::empty(window, period_s).start_k == old.start_k => {
                    let fresh = WindowAcc::empty(window, period_s);
                    Some((
                        Cursor::Trajectory(at),
                        WindowAcc {
                            window,
                            end_k: fresh.end_k,
                            ..old
                        },
                    ))
                }
                // Not reached (the window being filled starts before the switch, whose
                // segments stay); a fresh window from the same segment on.
                _ => t
                    .first_window_from(joint, at.segment, self.duration_s)
                    .map(|(at, w)| (Cursor::Trajectory(at), WindowAcc::empty(w, period_s))),
            };
        }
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
        // Locate every joint's window first (on copies), so a refused sample changes nothing.
        for joint in 0..self.joints.len() {
            let mut current = self.joints[joint].current;
            while let Some((at, _)) = current.filter(|(_, w)| k >= w.end_k) {
                current = self.next_window(joint, at);
            }
            match current {
                None => return Err(SummaryError::PastEnd { joint, k }),
                Some((_, w)) if k < w.start_k => {
                    return Err(SummaryError::OutOfOrder { joint, k });
                }
                Some(_) => {}
            }
        }
        for j in 0..self.joints.len() {
            while let Some((at, w)) = self.joints[j].current.filter(|(_, w)| k >= w.end_k) {
                if w.n > 0 {
                    // Within the capacity reserved for the run (or by the switch's part).
                    self.joints[j].done.windows.push(w);
                }
                self.joints[j].current = self.next_window(j, at);
            }
            let Some((_, w)) = self.joints[j].current.as_mut() else {
                unreachable!("checked above");
            };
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
            .map(|acc| {
                let mut parts = Vec::new();
                let mut part = Some(acc.done);
                while let Some(p) = part {
                    let DonePart { windows, older } = *p;
                    parts.push(windows);
                    part = older;
                }
                let periods = parts
                    .into_iter()
                    .rev()
                    .flatten()
                    .chain(acc.current.map(|(_, w)| w))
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
                    .collect();
                JointSummary {
                    name: acc.name,
                    periods,
                }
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

    fn paper_builder(duration_s: f64) -> (Trajectory, SummaryBuilder) {
        let t = Trajectory::new(&Trajectory::paper_segments(), 1e-3).unwrap();
        let names = vec!["joint1".to_owned(), "joint2".to_owned()];
        let b = SummaryBuilder::for_trajectory(&t, &names, ControllerKind::Hybrid, duration_s);
        (t, b)
    }

    fn feed(b: &mut SummaryBuilder, ks: std::ops::Range<u64>) {
        for k in ks {
            let e = [(k as f64 * 1e-3).sin(), (k as f64 * 2e-3).cos()];
            b.push(&CycleSample {
                k,
                t_s: k as f64 * 1e-3,
                error: &e,
                u_a: &[e[1], 1.0],
                u_l: &[0.5, e[0]],
                u_pd: &[e[0] * e[1], 2.0],
            })
            .unwrap();
        }
    }

    /// A switch at 10.5 s (joint 2 to a 4 s q3 at its next period boundary).
    fn switch(t: &Trajectory, duration_s: f64) -> (TrajectorySwitch, WindowSpare) {
        let q3 = vec![crate::trajectory::SegmentSpec::new(
            0.0,
            4.0,
            crate::trajectory::ShapeSpec::PaperQ3,
        )];
        let sw = t
            .prepare_switch(&[(1, q3, crate::trajectory::SwitchTime::NextPeriodBoundary)])
            .unwrap();
        let n = t.period_windows(1, duration_s).len() + (duration_s / 4.0) as usize + 2;
        let spare = WindowSpare::new(sw.clone(), &[(1, n)]);
        (sw, spare)
    }

    #[test]
    fn a_switch_computes_one_window_per_switched_joint_however_long_the_run() {
        const WEEK_S: f64 = 7.0 * 24.0 * 3600.0;
        let mut touched = Vec::new();
        for duration_s in [120.0, WEEK_S] {
            let (t, mut b) = paper_builder(duration_s);
            feed(&mut b, 0..10_500);
            let (_, mut spare) = switch(&t, duration_s);
            let before = b.windows_computed();
            b.switch_windows(&mut spare, 10_500, true);
            touched.push(b.windows_computed() - before);
        }
        // The old builder regenerated every window of the run (about 200 000 for a week).
        assert_eq!(touched, [1, 1]);
    }

    #[test]
    fn a_switched_summary_equals_one_built_for_the_switched_trajectory() {
        let (t, mut b) = paper_builder(120.0);
        feed(&mut b, 0..10_500);
        let (mut sw, mut spare) = switch(&t, 120.0);
        b.switch_windows(&mut spare, 10_500, true);
        feed(&mut b, 10_500..120_000);
        sw.anchor(10_500, true);
        let names = vec!["joint1".to_owned(), "joint2".to_owned()];
        let mut whole =
            SummaryBuilder::for_trajectory(sw.trajectory(), &names, ControllerKind::Hybrid, 120.0);
        feed(&mut whole, 0..120_000);
        let (got, expected) = (b.finish(&[], &[]), whole.finish(&[], &[]));
        assert_eq!(got, expected);
        // 10.5 s is inside joint 2's fourth 3 s window; it switches at 12 s, then 4 s periods.
        assert_eq!(got.joints[1].periods[4].start_s, 12.0);
        assert_eq!(got.joints[1].periods[4].end_s, 16.0);
    }

    #[test]
    fn following_the_trajectory_gives_its_period_windows() {
        let (t, b) = paper_builder(121.5);
        let mut b = b;
        feed(&mut b, 0..121_500);
        let s = b.finish(&[], &[]);
        for j in 0..2 {
            let w: Vec<(f64, f64)> = s.joints[j]
                .periods
                .iter()
                .map(|p| (p.start_s, p.end_s))
                .collect();
            let expected: Vec<(f64, f64)> = t
                .period_windows(j, 121.5)
                .iter()
                .map(|w| (w.start_s, w.end_s))
                .collect();
            assert_eq!(w, expected);
        }
    }

    /// The apply cost of a switch in a 120 s and a 24 h run (`cargo test --release --lib --
    /// --ignored apply_cost --nocapture`); timing only, so not part of the normal run.
    #[test]
    #[ignore = "a measurement; run in release"]
    fn apply_cost() {
        for duration_s in [120.0, 24.0 * 3600.0] {
            let (t, mut b) = paper_builder(duration_s);
            feed(&mut b, 0..10_500);
            let mut spares: Vec<WindowSpare> = (0..200).map(|_| switch(&t, duration_s).1).collect();
            let mut best = std::time::Duration::MAX;
            for spare in &mut spares {
                let mut b = b.clone();
                let started = std::time::Instant::now();
                b.switch_windows(spare, 10_500, true);
                best = best.min(started.elapsed());
            }
            println!("apply cost, {duration_s} s run: {best:?} (best of 200)");
        }
    }
}
