//! The controller's real-time loop: one slot after another, receive, step, publish, record.
//! Nothing here allocates, locks or logs; every way out returns a [`LoopOutcome`] to the
//! daemon, which sends the torque-off and logs the stop.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::change_inbox::ChangeInbox;
use super::cycle::{ControlCycle, CycleOutput};
use super::stop::{IpcFault, StopCause};
use crate::contract::{ContractWaitError, ControllerEndpoint, JointState, StatusWord};
use crate::record::{ControllerCycleRecord, Recorder};
use crate::rt::{Clock, CycleTiming, MissFault, PeriodicLoop, StatusCounters, Tick};
use crate::summary::SummaryBuilder;

/// How the loop ended, as seen from inside it.
pub(super) struct LoopOutcome {
    pub(super) cause: StopCause,
    /// The loop's next cycle index when it ended.
    pub(super) next_k: u64,
    /// Sequence number of the last state seen (the torque-off answers it).
    pub(super) last_seq: u64,
    /// Tracking cycle at which a fault stopped the run (for the summary's fault time).
    pub(super) fault_t_cycle: Option<u64>,
}

impl LoopOutcome {
    fn new(cause: StopCause, last_seq: u64, fault_t_cycle: Option<u64>) -> Self {
        Self {
            next_k: cause.cycle().map_or(0, |k| k + 1),
            cause,
            last_seq,
            fault_t_cycle,
        }
    }
}

/// Fast mode: the longest slice of a wait for the drive before the stop flag is looked at.
const FAST_STOP_POLL: Duration = Duration::from_millis(10);

/// `Err`: the loop ends with this outcome.
type Flow<T = ()> = Result<T, LoopOutcome>;

/// What the loop works on, borrowed from the set-up.
pub(super) struct LoopParts<'a> {
    pub(super) cycle: &'a mut ControlCycle,
    pub(super) endpoint: &'a mut ControllerEndpoint,
    pub(super) recorder: &'a mut Option<Recorder<ControllerCycleRecord>>,
    pub(super) summary: &'a mut SummaryBuilder,
    /// Prepared changes to apply at cycle starts.
    pub(super) changes: Option<&'a mut ChangeInbox>,
}

/// The loop's fixed inputs.
pub(super) struct LoopRun<'a> {
    pub(super) cycles: u64,
    pub(super) state_timeout: u64,
    pub(super) dt_s: f64,
    pub(super) fast: bool,
    pub(super) counters: &'a StatusCounters,
    pub(super) stop: &'a AtomicBool,
    pub(super) hook: Option<fn(&ControllerCycleRecord)>,
}

/// What the loop carries from one cycle to the next.
struct LoopState {
    /// A fresh state not yet stepped on.
    pending: Option<JointState>,
    last_state: JointState,
    /// Consecutive slots (skipped ones included) without a fresh state.
    stale_run: u64,
    /// Tracking cycles done (the run ends after `LoopRun::cycles`).
    tracking_cycles: u64,
    /// Fast mode: the last wait for the drive ended without a state.
    fast_wait_expired: bool,
    /// Fast mode: how long one wait for the drive may take.
    fast_wait: Duration,
    window: ErrorWindow,
}

/// The worst tracking error of the last full second, for the status line.
struct ErrorWindow {
    cycles: u64,
    running_max: f64,
    last_max: f64,
}

impl ErrorWindow {
    fn push(&mut self, k_tracking: u64, errors: &[f64]) {
        // NaN (not 0) until the first full second has been tracked.
        if k_tracking > 0 && k_tracking % self.cycles == 0 {
            self.last_max = self.running_max;
            self.running_max = 0.0;
        }
        for e in errors {
            self.running_max = self.running_max.max(e.abs());
        }
    }
}

impl LoopRun<'_> {
    /// Runs slots until the run completes, is stopped or faults.
    pub(super) fn drive<C: Clock>(
        &self,
        lp: &mut PeriodicLoop<C>,
        parts: &mut LoopParts<'_>,
        first: JointState,
    ) -> LoopOutcome {
        let mut st = LoopState {
            pending: Some(first),
            last_state: first,
            stale_run: 0,
            tracking_cycles: 0,
            fast_wait_expired: false,
            fast_wait: Duration::from_nanos(lp.settings().period_ns * self.state_timeout.max(1))
                .max(Duration::from_millis(500)),
            window: ErrorWindow {
                cycles: ((1.0 / self.dt_s).round() as u64).max(1),
                running_max: 0.0,
                last_max: f64::NAN,
            },
        };
        loop {
            if let Err(outcome) = self.slot(lp, parts, &mut st) {
                return outcome;
            }
        }
    }

    /// One loop slot.
    fn slot<C: Clock>(
        &self,
        lp: &mut PeriodicLoop<C>,
        parts: &mut LoopParts<'_>,
        st: &mut LoopState,
    ) -> Flow {
        self.check_end(lp, st)?;
        self.wait_for_drive(lp, parts.endpoint, st)?;
        let tick = lp.next_tick();
        parts.cycle.skipped(tick.skipped_before);
        if let Some(inbox) = parts.changes.as_deref_mut() {
            // The clock is read only when a change is applied (its record's stamp).
            inbox.apply_next(
                tick.k,
                || lp.now_ns(),
                parts.cycle,
                parts.summary,
                parts.recorder.as_mut(),
                self.fast,
            );
        }
        let record = match self.receive(parts.endpoint, &tick, st) {
            Ok(()) => match st.pending.take() {
                Some(state) => self.control(lp, parts, &tick, state, st),
                None => {
                    st.stale_run += 1 + tick.skipped_before;
                    lp.note_stale();
                    Ok(parts.cycle.stale(tick.k, &st.last_state))
                }
            },
            Err(outcome) => Err(outcome),
        };
        let record = match record {
            Ok(record) => record,
            Err(outcome) => {
                // The stop cycle was run (it received and judged its input): it and the slots
                // skipped before it are accounted for like any cycle, in the statistics and in
                // the log, so every slot up to the stop is run or counted skipped.
                let record = parts.cycle.stop_record(tick.k, &st.last_state);
                let _ = self.complete(lp, parts.recorder, &tick, record, st);
                return Err(outcome);
            }
        };
        let timing = self.complete(lp, parts.recorder, &tick, record, st);
        if parts.recorder.as_ref().is_some_and(Recorder::writer_failed) {
            return Err(LoopOutcome::new(
                StopCause::Recording { k: tick.k },
                st.last_state.seq,
                Some(st.tracking_cycles),
            ));
        }
        if let Err(fault) = timing {
            return Err(LoopOutcome::new(
                StopCause::Misses {
                    k: tick.k,
                    // Formatting only on the way out of the loop.
                    message: fault.to_string(),
                },
                st.last_state.seq,
                Some(st.tracking_cycles),
            ));
        }
        self.check_state_timeout(lp, parts.endpoint, &tick, st)
    }

    /// A stop request, or all cycles done.
    fn check_end<C: Clock>(&self, lp: &PeriodicLoop<C>, st: &LoopState) -> Flow {
        if self.stop.load(Ordering::Relaxed) {
            return Err(LoopOutcome::new(
                StopCause::Interrupted { k: lp.next_k() },
                st.last_state.seq,
                None,
            ));
        }
        if st.tracking_cycles >= self.cycles {
            return Err(LoopOutcome {
                next_k: lp.next_k(),
                ..LoopOutcome::new(StopCause::Completed, st.last_state.seq, None)
            });
        }
        Ok(())
    }

    /// Fast mode waits for the drive before the slot starts, so waiting is not compute. One
    /// wait covers at least the state timeout: if it ends without a state, the run stops at the
    /// end of this slot instead of waiting `state_timeout` times.
    fn wait_for_drive<C: Clock>(
        &self,
        lp: &PeriodicLoop<C>,
        endpoint: &mut ControllerEndpoint,
        st: &mut LoopState,
    ) -> Flow {
        st.fast_wait_expired = false;
        if !self.fast || st.pending.is_some() {
            return Ok(());
        }
        let deadline = Instant::now() + st.fast_wait;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match endpoint.wait_for_state(left.min(FAST_STOP_POLL)) {
                Ok(Some(state)) => {
                    st.pending = Some(state);
                    return Ok(());
                }
                Ok(None) if left <= FAST_STOP_POLL => {
                    st.fast_wait_expired = true;
                    return Ok(());
                }
                // A slice without a state, or a signal interrupted the wait (EINTR). With the
                // stop flag set this is the requested stop; the flag may be set by the signal
                // thread a moment after the EINTR, or the signal was another one (SIGCONT
                // after a SIGSTOP), so the wait goes on in slices that look at the flag.
                Ok(None) | Err(ContractWaitError::Interrupted) => {
                    if self.stop.load(Ordering::Relaxed) {
                        return Err(LoopOutcome::new(
                            StopCause::Interrupted { k: lp.next_k() },
                            st.last_state.seq,
                            None,
                        ));
                    }
                }
                Err(e) => {
                    return Err(LoopOutcome::new(
                        StopCause::Ipc {
                            k: lp.next_k(),
                            error: IpcFault::Wait(e),
                        },
                        st.last_state.seq,
                        None,
                    ))
                }
            }
        }
    }

    /// Real time: takes the newest state, which wins over one announced before the loop.
    fn receive(&self, endpoint: &mut ControllerEndpoint, tick: &Tick, st: &mut LoopState) -> Flow {
        if self.fast {
            return Ok(());
        }
        match endpoint.receive_state() {
            Ok(state) => {
                st.pending = state.or(st.pending);
                Ok(())
            }
            Err(e) => Err(LoopOutcome::new(
                StopCause::Ipc {
                    k: tick.k,
                    error: IpcFault::Receive(e),
                },
                st.last_state.seq,
                None,
            )),
        }
    }

    /// A fresh state: the cycle steps on it and its command is published.
    fn control<C: Clock>(
        &self,
        lp: &PeriodicLoop<C>,
        parts: &mut LoopParts<'_>,
        tick: &Tick,
        state: JointState,
        st: &mut LoopState,
    ) -> Flow<ControllerCycleRecord> {
        st.last_state = state;
        if state.status.intersects(StatusWord::STOPPING)
            && !state.status.intersects(StatusWord::FAULT_MASK)
        {
            return Err(LoopOutcome::new(
                StopCause::DriveStopped {
                    k: tick.k,
                    seq: state.seq,
                },
                state.seq,
                None,
            ));
        }
        st.stale_run = 0;
        let out = match parts.cycle.step(tick.k, &state) {
            Ok(out) => out,
            Err(stop) => {
                return Err(LoopOutcome::new(
                    StopCause::Fault {
                        k: tick.k,
                        fault: stop.kind(),
                        message: stop.to_string(),
                    },
                    state.seq,
                    Some(parts.cycle.tracking_cycle_at(tick.k)),
                ));
            }
        };
        let mut command = out.command;
        command.stamp_ns = lp.now_ns();
        if let Err(e) = parts.endpoint.publish_command(&command) {
            return Err(LoopOutcome::new(
                StopCause::Ipc {
                    k: tick.k,
                    error: IpcFault::Send(e),
                },
                state.seq,
                None,
            ));
        }
        let mut record = out.record;
        record.command_stamp_ns = command.stamp_ns;
        if out.tracking {
            self.track(parts.summary, &out, st);
        }
        Ok(record)
    }

    /// A tracking cycle feeds the summary and the status line's error window.
    fn track(&self, summary: &mut SummaryBuilder, out: &CycleOutput, st: &mut LoopState) {
        let k_track = out.k_tracking;
        // Samples come in order inside the configured duration.
        let _ = summary.push(&out.summary_sample(self.dt_s, k_track));
        st.tracking_cycles = k_track + 1;
        st.window
            .push(k_track, &out.record.error[..usize::from(out.record.dof)]);
    }

    /// Ends the slot: its timing into the record, the record to the log, the counters.
    fn complete<C: Clock>(
        &self,
        lp: &mut PeriodicLoop<C>,
        recorder: &mut Option<Recorder<ControllerCycleRecord>>,
        tick: &Tick,
        mut record: ControllerCycleRecord,
        st: &LoopState,
    ) -> Result<CycleTiming, MissFault> {
        let publish_ns = lp.now_ns();
        let timing = lp.complete(tick, publish_ns);
        let t = match &timing {
            Ok(t) => *t,
            Err(fault) => fault.timing,
        };
        record.set_timing(&t, lp.settings().deadline_ns);
        if let Some(hook) = self.hook {
            hook(&record);
        }
        if let Some(rec) = recorder.as_mut() {
            if self.fast {
                // Not real time: the log must be complete, so wait for the writer.
                rec.push_waiting(record);
            } else {
                rec.push(record);
            }
        }
        self.counters.publish(lp.stats(), &t);
        self.counters.set_user(st.window.last_max);
        timing
    }

    /// No fresh state for too long. Off the fast path: the run is over either way.
    fn check_state_timeout<C: Clock>(
        &self,
        lp: &PeriodicLoop<C>,
        endpoint: &ControllerEndpoint,
        tick: &Tick,
        st: &LoopState,
    ) -> Flow {
        if st.stale_run < self.state_timeout && !st.fast_wait_expired {
            return Ok(());
        }
        let waited_ms = if st.fast_wait_expired {
            st.fast_wait.as_millis() as u64
        } else {
            st.stale_run * lp.settings().period_ns / 1_000_000
        };
        Err(LoopOutcome::new(
            StopCause::StateTimeout {
                k: tick.k,
                cycles: st.stale_run,
                waited_ms,
                drive_alive: endpoint.drive_alive(),
            },
            st.last_state.seq,
            Some(st.tracking_cycles),
        ))
    }
}
