//! Time sources for the periodic loop: the real `CLOCK_MONOTONIC` clock, a fake clock that tests and
//! lockstep modes drive by hand, and a no-sleep clock for `halc launch --fast`.
//!
//! Every clock speaks `CLOCK_MONOTONIC`-style nanoseconds as `u64` (the project's time convention).
//! The loop only ever asks two things of a clock: "what time is it" and "wake me at this absolute
//! time"; everything else (lateness, skips, deadlines) is computed by the loop from those answers, so
//! the same loop logic runs on real time, on scripted fake time and in fast mode.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

/// A source of monotonic time that can also sleep to an absolute time.
pub trait Clock {
    /// The current time [ns] on this clock's monotonic time line.
    fn now_ns(&self) -> u64;

    /// Returns once the clock has reached `t_ns` [ns] (or at once if it is already past).
    ///
    /// Real clocks may return later than asked (that is the lateness the loop measures); no clock
    /// returns earlier, except a clock whose [`Clock::is_paced`] is `false`, which does not sleep.
    fn sleep_until_ns(&mut self, t_ns: u64);

    /// `true` if [`Clock::sleep_until_ns`] really waits for the time to come (real and fake clocks);
    /// `false` for a clock that returns at once ([`NoSleepClock`]), in which case something outside
    /// the loop (the plant's lockstep) paces it and the loop neither skips nor measures lateness.
    fn is_paced(&self) -> bool {
        true
    }

    /// Asks the clock to finish each sleep by spinning for the last `spin_tail_ns` [ns] before the
    /// target (0 = plain sleep). Clocks that do not really sleep ignore it (the default).
    fn set_spin_tail_ns(&mut self, spin_tail_ns: u64) {
        let _ = spin_tail_ns;
    }
}

/// Reads `CLOCK_MONOTONIC` [ns].
///
/// `clock_gettime(CLOCK_MONOTONIC)` cannot fail on Linux for a valid `timespec`, so the result is not
/// checked (it is served by the vDSO: no system call, no allocation).
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always available on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `t_ns` [ns] with `clock_nanosleep(TIMER_ABSTIME)`,
/// retrying on `EINTR` (a signal does not shorten an absolute sleep: the retry aims at the same time).
fn monotonic_sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME the remainder pointer may be null.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        // clock_nanosleep returns the error number itself (it does not set errno).
        if rc != libc::EINTR {
            return;
        }
    }
}

/// The real clock: `CLOCK_MONOTONIC`, absolute `clock_nanosleep`, and an optional spin tail.
///
/// With a spin tail of `s` [ns], a sleep to `t` sleeps until `t - s` and then spins on
/// `clock_gettime` until `t`. That trades one busy core for a shorter wake-up latency; it only makes
/// sense on an isolated core, so it is off (0) by default.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MonotonicClock {
    spin_tail_ns: u64,
}

impl MonotonicClock {
    /// The real clock with no spin tail.
    pub fn new() -> Self {
        Self { spin_tail_ns: 0 }
    }

    /// The real clock that spins for the last `spin_tail_ns` [ns] of each sleep.
    pub fn with_spin_tail_ns(spin_tail_ns: u64) -> Self {
        Self { spin_tail_ns }
    }

    /// The spin tail [ns] (0 = none).
    pub fn spin_tail_ns(&self) -> u64 {
        self.spin_tail_ns
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_now_ns()
    }

    fn sleep_until_ns(&mut self, t_ns: u64) {
        if self.spin_tail_ns == 0 {
            monotonic_sleep_until_ns(t_ns);
            return;
        }
        let sleep_to = t_ns.saturating_sub(self.spin_tail_ns);
        if monotonic_now_ns() < sleep_to {
            monotonic_sleep_until_ns(sleep_to);
        }
        while monotonic_now_ns() < t_ns {
            std::hint::spin_loop();
        }
    }

    fn set_spin_tail_ns(&mut self, spin_tail_ns: u64) {
        self.spin_tail_ns = spin_tail_ns;
    }
}

/// The clock of fast mode (`halc launch --fast`): real `CLOCK_MONOTONIC` time, but sleeping returns
/// at once.
///
/// Its [`Clock::is_paced`] is `false`: the loop then runs every slot in order (nothing is skipped,
/// the plant's lockstep is what paces it) and takes each slot as starting when it is asked for, so
/// the lateness reported in fast mode is 0 by construction (the loop never waits, so it is never late
/// against itself), while compute time (wake to publish, which includes waiting for the plant) and
/// the deadline flag (compute time within the budget) are measured on real time as usual.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoSleepClock;

impl Clock for NoSleepClock {
    fn now_ns(&self) -> u64 {
        monotonic_now_ns()
    }

    fn sleep_until_ns(&mut self, _t_ns: u64) {}

    fn is_paced(&self) -> bool {
        false
    }
}

/// A per-wake extra delay function for [`FakeClock`]: given the wake index (0 for the first sleep)
/// and the target time [ns], returns how much later [ns] than the target the sleep ends.
pub type WakeDelayFn = Box<dyn FnMut(u64, u64) -> u64 + Send>;

/// The state shared by all handles of one [`FakeClock`].
struct FakeInner {
    now_ns: AtomicU64,
    wakes: AtomicU64,
    delays: Mutex<VecDeque<u64>>,
    delay_fn: Mutex<Option<WakeDelayFn>>,
}

/// A clock whose time only moves when told: sleeping jumps to the target, and the test (or a
/// lockstep driver) moves time forward with [`FakeClock::advance_ns`] to "spend" compute time.
///
/// Clones share one time line (an `Arc`), so a test keeps a handle while the loop owns another.
/// Lateness can be injected per wake, either from a scripted queue ([`FakeClock::push_wake_delays`],
/// consumed one entry per sleep call) or from a function ([`FakeClock::set_wake_delay_fn`], used when
/// the queue is empty). A sleep call to `t` ends at `max(now, t) + delay`. Only calls to
/// [`Clock::sleep_until_ns`] consume delays; the loop does not call it when it is already late.
#[derive(Clone)]
pub struct FakeClock {
    inner: Arc<FakeInner>,
}

impl std::fmt::Debug for FakeClock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FakeClock")
            .field("now_ns", &self.now_ns())
            .field("wakes", &self.wakes())
            .finish_non_exhaustive()
    }
}

fn unpoison<'a, T>(
    r: Result<MutexGuard<'a, T>, PoisonError<MutexGuard<'a, T>>>,
) -> MutexGuard<'a, T> {
    r.unwrap_or_else(PoisonError::into_inner)
}

impl FakeClock {
    /// A fake clock reading `start_ns` [ns], with no injected lateness.
    pub fn new(start_ns: u64) -> Self {
        Self {
            inner: Arc::new(FakeInner {
                now_ns: AtomicU64::new(start_ns),
                wakes: AtomicU64::new(0),
                delays: Mutex::new(VecDeque::new()),
                delay_fn: Mutex::new(None),
            }),
        }
    }

    /// Moves time forward by `d_ns` [ns] (e.g. the compute time of a simulated cycle).
    pub fn advance_ns(&self, d_ns: u64) {
        self.inner.now_ns.fetch_add(d_ns, Ordering::SeqCst);
    }

    /// Sets the time to `t_ns` [ns]; time never goes backwards, so an earlier `t_ns` is ignored.
    pub fn set_ns(&self, t_ns: u64) {
        self.inner.now_ns.fetch_max(t_ns, Ordering::SeqCst);
    }

    /// Appends scripted extra delays [ns], consumed one per sleep call, in order.
    pub fn push_wake_delays(&self, delays_ns: &[u64]) {
        unpoison(self.inner.delays.lock()).extend(delays_ns.iter().copied());
    }

    /// Sets the delay function used for sleep calls when the scripted queue is empty.
    pub fn set_wake_delay_fn(&self, f: WakeDelayFn) {
        *unpoison(self.inner.delay_fn.lock()) = Some(f);
    }

    /// How many sleep calls have been made so far.
    pub fn wakes(&self) -> u64 {
        self.inner.wakes.load(Ordering::SeqCst)
    }
}

impl Clock for FakeClock {
    fn now_ns(&self) -> u64 {
        self.inner.now_ns.load(Ordering::SeqCst)
    }

    fn sleep_until_ns(&mut self, t_ns: u64) {
        let wake_index = self.inner.wakes.fetch_add(1, Ordering::SeqCst);
        let scripted = unpoison(self.inner.delays.lock()).pop_front();
        let delay_ns = match scripted {
            Some(d) => d,
            None => unpoison(self.inner.delay_fn.lock())
                .as_mut()
                .map_or(0, |f| f(wake_index, t_ns)),
        };
        let woke = self.now_ns().max(t_ns) + delay_ns;
        self.set_ns(woke);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fake_clock_sleeps_to_the_target_plus_the_scripted_delay() {
        let mut c = FakeClock::new(100);
        c.push_wake_delays(&[7]);
        c.sleep_until_ns(1_000);
        assert_eq!(c.now_ns(), 1_007);
        c.sleep_until_ns(2_000);
        assert_eq!(c.now_ns(), 2_000);
        assert_eq!(c.wakes(), 2);
    }

    #[test]
    fn fake_clock_sleep_to_a_past_time_does_not_go_back() {
        let mut c = FakeClock::new(5_000);
        c.sleep_until_ns(1_000);
        assert_eq!(c.now_ns(), 5_000);
        c.set_ns(10);
        assert_eq!(c.now_ns(), 5_000);
    }

    #[test]
    fn fake_clock_clones_share_one_time_line_and_the_delay_function_applies() {
        let handle = FakeClock::new(0);
        let mut owned = handle.clone();
        handle.set_wake_delay_fn(Box::new(|i, _t| if i == 1 { 50 } else { 0 }));
        owned.sleep_until_ns(10);
        owned.sleep_until_ns(20);
        assert_eq!(handle.now_ns(), 70);
        handle.advance_ns(5);
        assert_eq!(owned.now_ns(), 75);
    }

    #[test]
    fn monotonic_clock_never_wakes_before_the_target() {
        let mut c = MonotonicClock::new();
        for spin in [0, 20_000] {
            c.set_spin_tail_ns(spin);
            let target = c.now_ns() + 200_000;
            c.sleep_until_ns(target);
            assert!(c.now_ns() >= target, "spin tail {spin} ns woke early");
        }
    }

    #[test]
    fn no_sleep_clock_returns_at_once_and_is_not_paced() {
        let mut c = NoSleepClock;
        let before = c.now_ns();
        c.sleep_until_ns(before + 10_000_000_000);
        assert!(c.now_ns() < before + 10_000_000_000);
        assert!(!c.is_paced());
        assert!(MonotonicClock::new().is_paced());
    }
}
