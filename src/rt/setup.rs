//! Real-time set-up of the calling thread before its loop starts: scheduling policy and priority,
//! memory locking, CPU affinity, timer slack, and stack pre-faulting.
//!
//! Each setting is attempted on its own. A refusal is a `tracing` warning naming the setting and the
//! errno, unless the setting is marked required, in which case [`apply_rt_settings`] returns an
//! error naming it. What was actually obtained (read back from the kernel where it can be) is
//! returned as [`RtObtained`], which goes into the `"rt"` key of the timing summary.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Scheduling policy of the loop thread.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SchedPolicy {
    /// `SCHED_FIFO`: fixed real-time priority (1..=99), runs until it blocks.
    Fifo,
    /// `SCHED_OTHER`: the normal time-sharing policy.
    #[default]
    Other,
}

/// The RT settings requested for the loop thread (the config maps its TOML to this).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtSettings {
    /// Scheduling policy to set on the calling thread.
    pub scheduler: SchedPolicy,
    /// `SCHED_FIFO` priority (1..=99); ignored for [`SchedPolicy::Other`] (which has priority 0).
    pub priority: i32,
    /// A refused scheduler setting is an error instead of a warning.
    pub require_scheduler: bool,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` (process-wide).
    pub lock_memory: bool,
    /// A refused memory lock is an error instead of a warning.
    pub require_lock_memory: bool,
    /// Pin the calling thread to this CPU (`None` = leave the affinity alone).
    pub cpu: Option<usize>,
    /// A refused CPU affinity is an error instead of a warning.
    pub require_cpu: bool,
    /// Timer slack of the calling thread [ns] (`None` = leave it). The kernel reads 0 as "reset to
    /// the default", so 0 is passed as 1 ns, the smallest slack there is. The kernel ignores timer
    /// slack for `SCHED_FIFO` threads. A refusal is always a warning.
    pub timer_slack_ns: Option<u64>,
}

/// What the calling thread actually got, read back from the kernel (the `"rt"` summary object).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtObtained {
    /// Scheduling policy in effect (`SCHED_RR` and the other non-FIFO policies read as `other`).
    pub policy: SchedPolicy,
    /// Priority in effect (0 under `SCHED_OTHER`).
    pub priority: i32,
    /// Memory is locked (`mlockall` succeeded, or the process has locked memory).
    pub locked: bool,
    /// The single CPU the thread is pinned to, or `None` if it may run on several.
    pub cpu: Option<usize>,
    /// Timer slack in effect [ns].
    pub timer_slack_ns: u64,
}

/// A required RT setting was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum RtSetupError {
    /// The scheduler setting (policy and priority) was refused.
    #[error("required RT setting `scheduler` ({policy:?}, priority {priority}) refused: {}", os_error(*errno))]
    Scheduler {
        /// The requested policy.
        policy: SchedPolicy,
        /// The requested priority.
        priority: i32,
        /// The error number returned.
        errno: i32,
    },
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` was refused.
    #[error("required RT setting `lock_memory` refused: mlockall: {}", os_error(*errno))]
    LockMemory {
        /// The error number returned.
        errno: i32,
    },
    /// The CPU affinity was refused (or the CPU does not exist).
    #[error("required RT setting `cpu` = {cpu} refused: sched_setaffinity: {}", os_error(*errno))]
    Cpu {
        /// The requested CPU.
        cpu: usize,
        /// The error number returned.
        errno: i32,
    },
}

fn os_error(errno: i32) -> std::io::Error {
    std::io::Error::from_raw_os_error(errno)
}

fn last_errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

/// Applies `s` to the calling thread (memory locking is process-wide) and reports what was obtained.
///
/// Order: CPU affinity, memory lock, scheduler, timer slack. Stops at the first refused *required*
/// setting (the ones before it stay applied); a refused optional one is a warning.
pub fn apply_rt_settings(s: &RtSettings) -> Result<RtObtained, RtSetupError> {
    if let Some(cpu) = s.cpu {
        if let Err(errno) = set_affinity(cpu) {
            if s.require_cpu {
                return Err(RtSetupError::Cpu { cpu, errno });
            }
            tracing::warn!(setting = "cpu", cpu, errno, error = %os_error(errno),
                "RT setting refused, running without it");
        }
    }

    let mut locked = false;
    if s.lock_memory {
        // SAFETY: mlockall has no memory-safety preconditions.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            locked = true;
        } else {
            let errno = last_errno();
            if s.require_lock_memory {
                return Err(RtSetupError::LockMemory { errno });
            }
            tracing::warn!(setting = "lock_memory", errno, error = %os_error(errno),
                "RT setting refused, running without it");
        }
    }

    let (policy, priority) = match s.scheduler {
        SchedPolicy::Fifo => (libc::SCHED_FIFO, s.priority),
        SchedPolicy::Other => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) };
    if rc != 0 {
        if s.require_scheduler {
            return Err(RtSetupError::Scheduler {
                policy: s.scheduler,
                priority: s.priority,
                errno: rc,
            });
        }
        tracing::warn!(setting = "scheduler", policy = ?s.scheduler, priority = s.priority,
            errno = rc, error = %os_error(rc), "RT setting refused, running without it");
    }

    if let Some(slack) = s.timer_slack_ns {
        let slack = slack.max(1) as libc::c_ulong;
        // SAFETY: PR_SET_TIMERSLACK takes an unsigned long value and no pointers.
        if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack, 0 as libc::c_ulong, 0, 0) } != 0 {
            let errno = last_errno();
            tracing::warn!(setting = "timer_slack_ns", timer_slack_ns = slack, errno,
                error = %os_error(errno), "RT setting refused, running without it");
        }
    }

    let mut obtained = RtObtained::current();
    obtained.locked |= locked;
    Ok(obtained)
}

fn set_affinity(cpu: usize) -> Result<(), i32> {
    let max_cpus = 8 * std::mem::size_of::<libc::cpu_set_t>();
    if cpu >= max_cpus {
        return Err(libc::EINVAL);
    }
    // SAFETY: cpu_set_t is plain data (all-zero is the empty set); `cpu` is within the set's size;
    // pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(last_errno());
        }
    }
    Ok(())
}

/// The single CPU the calling thread is pinned to, if it is pinned to exactly one.
fn pinned_cpu() -> Option<usize> {
    // SAFETY: as in `set_affinity`; the kernel fills `set`.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        if libc::CPU_COUNT(&set) != 1 {
            return None;
        }
        (0..8 * std::mem::size_of::<libc::cpu_set_t>()).find(|&c| libc::CPU_ISSET(c, &set))
    }
}

/// Whether the process has locked memory (`VmLck` in `/proc/self/status` is above 0).
fn memory_locked() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmLck:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
        })
        .is_some_and(|kb| kb > 0)
}

impl RtObtained {
    /// The RT state of the calling thread as the kernel reports it now (reads `/proc`: call it
    /// outside the loop).
    pub fn current() -> Self {
        let mut policy = 0;
        let mut param = libc::sched_param { sched_priority: 0 };
        // SAFETY: pthread_self() is valid; both out-pointers point to live locals.
        let rc =
            unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
        let (policy, priority) = match (rc, policy) {
            (0, libc::SCHED_FIFO) => (SchedPolicy::Fifo, param.sched_priority),
            (0, _) => (SchedPolicy::Other, param.sched_priority),
            _ => (SchedPolicy::Other, 0),
        };
        // SAFETY: PR_GET_TIMERSLACK takes no pointers and returns the slack.
        let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
        Self {
            policy,
            priority,
            locked: memory_locked(),
            cpu: pinned_cpu(),
            timer_slack_ns: u64::try_from(slack).unwrap_or(0),
        }
    }
}

/// A stack size worth pre-faulting for the loop thread [bytes] (256 KiB).
pub const DEFAULT_PREFAULT_STACK_BYTES: usize = 256 * 1024;

const PREFAULT_CHUNK: usize = 4096;

#[inline(never)]
fn touch_stack(remaining: usize) {
    let mut buf = [0u8; PREFAULT_CHUNK];
    std::hint::black_box(&mut buf);
    if remaining > PREFAULT_CHUNK {
        touch_stack(remaining - PREFAULT_CHUNK);
    }
    // Using the buffer after the call keeps the frame alive (no tail call reusing it).
    std::hint::black_box(&buf);
}

/// Touches about `bytes` of the calling thread's stack so its pages are faulted in (and, after
/// `mlockall(MCL_FUTURE)`, locked) before the loop runs. Must stay well below the thread's stack
/// size (8 MiB for the main thread, 2 MiB by default for spawned threads).
pub fn prefault_stack(bytes: usize) {
    touch_stack(bytes);
}

/// Resets the calling thread to `SCHED_OTHER`: a thread inherits its spawner's policy, and the
/// non-real-time threads (the record writer, the live-view server) must never compete with the
/// control loop.
pub fn set_normal_priority() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling thread with a valid parameter struct. Failure
    // (already SCHED_OTHER, or not permitted) leaves the policy unchanged, which is fine.
    unsafe {
        libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefaulting_the_default_stack_returns() {
        prefault_stack(DEFAULT_PREFAULT_STACK_BYTES);
        prefault_stack(0);
    }

    #[test]
    fn rt_obtained_serialises_with_lowercase_policy_and_null_cpu() {
        let o = RtObtained {
            policy: SchedPolicy::Other,
            priority: 0,
            locked: false,
            cpu: None,
            timer_slack_ns: 50_000,
        };
        assert_eq!(
            serde_json::to_string(&o).unwrap(),
            r#"{"policy":"other","priority":0,"locked":false,"cpu":null,"timer_slack_ns":50000}"#
        );
    }

    #[test]
    fn a_plain_thread_reads_back_as_sched_other_with_a_timer_slack() {
        let o = std::thread::spawn(RtObtained::current).join().unwrap();
        assert_eq!(o.policy, SchedPolicy::Other);
        assert_eq!(o.priority, 0);
        assert!(o.timer_slack_ns > 0);
    }
}
