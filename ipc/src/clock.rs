//! CLOCK_MONOTONIC time and an absolute-deadline periodic clock.
//!
//! The plant is the timing master: it wakes at absolute deadlines `start + k * period`
//! (`clock_nanosleep` with `TIMER_ABSTIME`, so a late wake-up does not shift later ones) and
//! counts every deadline it overran. These VMs stall for milliseconds now and then; the clock
//! never assumes they do not.

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;

/// The current CLOCK_MONOTONIC time in ns (the time base of every `*_ns` instant of a run;
/// it is shared by all processes on the machine).
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always supported on
    // Linux, so the call cannot fail (and `ts` stays zero if it did).
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    timespec_to_ns(&ts)
}

fn timespec_to_ns(ts: &libc::timespec) -> u64 {
    // CLOCK_MONOTONIC is never negative.
    (ts.tv_sec as u64)
        .saturating_mul(NS_PER_S)
        .saturating_add(ts.tv_nsec as u64)
}

fn ns_to_timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / NS_PER_S) as libc::time_t,
        tv_nsec: (ns % NS_PER_S) as libc::c_long,
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (returns at once if it has passed).
/// Resumes after signal interruptions; never allocates.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = ns_to_timespec(deadline_ns);
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        // 0: deadline reached; EINTR: a signal handler ran, sleep on to the same deadline;
        // anything else (EINVAL cannot happen for a normalised timespec): give up waiting.
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Failure to build a [`PeriodicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PeriodicClockError {
    /// The period is zero.
    #[error("the period of a periodic clock must be positive, got 0 ns")]
    ZeroPeriod,
}

/// One wake-up of a [`PeriodicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Index k of the deadline this wake-up serves (`deadline = start + k * period`).
    pub index: u64,
    /// The deadline in ns (CLOCK_MONOTONIC).
    pub deadline_ns: u64,
    /// When the thread actually woke, in ns (CLOCK_MONOTONIC); `woke_ns - deadline_ns` is
    /// the wake-up latency.
    pub woke_ns: u64,
    /// Deadlines that passed, unserved, since the previous tick (0 when on time).
    pub overrun_periods: u64,
}

impl Tick {
    /// Wake-up latency in ns (`woke_ns - deadline_ns`).
    pub fn latency_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.deadline_ns)
    }
}

/// Wakes at absolute deadlines `start + k * period` on CLOCK_MONOTONIC.
///
/// When a wake-up is so late that later deadlines have passed too, those deadlines are
/// skipped (the grid keeps its phase), reported in [`Tick::overrun_periods`] and counted in
/// [`PeriodicClock::overruns`]; the caller decides what a skipped period means (for the plant:
/// periods to simulate without a fresh actuation).
#[derive(Debug, Clone)]
pub struct PeriodicClock {
    start_ns: u64,
    period_ns: u64,
    next_index: u64,
    overruns: u64,
}

impl PeriodicClock {
    /// A clock whose first deadline (k = 0) is one period from now.
    pub fn new(period_ns: u64) -> Result<Self, PeriodicClockError> {
        Self::starting_at(monotonic_now_ns().saturating_add(period_ns), period_ns)
    }

    /// A clock whose first deadline (k = 0) is `start_ns`.
    pub fn starting_at(start_ns: u64, period_ns: u64) -> Result<Self, PeriodicClockError> {
        if period_ns == 0 {
            return Err(PeriodicClockError::ZeroPeriod);
        }
        Ok(Self {
            start_ns,
            period_ns,
            next_index: 0,
            overruns: 0,
        })
    }

    /// The period in ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline of index `k` in ns.
    pub fn deadline_ns(&self, k: u64) -> u64 {
        self.start_ns
            .saturating_add(k.saturating_mul(self.period_ns))
    }

    /// The next deadline [`PeriodicClock::wait`] will sleep until, in ns.
    pub fn next_deadline_ns(&self) -> u64 {
        self.deadline_ns(self.next_index)
    }

    /// Deadlines skipped so far because a wake-up came too late.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Sleeps until the next deadline and returns its tick. If the deadline has already
    /// passed, returns at once, serving the latest passed deadline and counting the skipped
    /// ones. Never allocates.
    pub fn wait(&mut self) -> Tick {
        sleep_until_ns(self.next_deadline_ns());
        let woke_ns = monotonic_now_ns();
        self.tick_at(woke_ns)
    }

    /// The tick for a wake-up at `woke_ns` (CLOCK_MONOTONIC), advancing the clock.
    fn tick_at(&mut self, woke_ns: u64) -> Tick {
        // The latest deadline that has passed, never earlier than the one slept for.
        let passed = woke_ns.saturating_sub(self.start_ns) / self.period_ns;
        let index = passed.max(self.next_index);
        let overrun_periods = index - self.next_index;
        self.overruns += overrun_periods;
        self.next_index = index + 1;
        Tick {
            index,
            deadline_ns: self.deadline_ns(index),
            woke_ns,
            overrun_periods,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_time_advances() {
        let a = monotonic_now_ns();
        let b = monotonic_now_ns();
        assert!(b >= a);
        assert!(a > 0);
    }

    #[test]
    fn sleep_until_reaches_the_deadline() {
        let deadline = monotonic_now_ns() + 2_000_000;
        sleep_until_ns(deadline);
        assert!(monotonic_now_ns() >= deadline);
    }

    #[test]
    fn zero_period_is_rejected() {
        assert_eq!(
            PeriodicClock::starting_at(0, 0).err(),
            Some(PeriodicClockError::ZeroPeriod)
        );
    }

    /// Ticks on time serve consecutive deadlines; a late wake-up skips and counts the
    /// deadlines that passed, and the grid keeps its phase.
    #[test]
    fn late_wake_ups_skip_and_count_deadlines() -> Result<(), PeriodicClockError> {
        let mut clock = PeriodicClock::starting_at(1_000, 250)?;
        let t0 = clock.tick_at(1_010);
        assert_eq!(
            (t0.index, t0.deadline_ns, t0.overrun_periods),
            (0, 1_000, 0)
        );
        assert_eq!(t0.latency_ns(), 10);
        let t1 = clock.tick_at(1_250);
        assert_eq!((t1.index, t1.overrun_periods), (1, 0));
        // woke at 2050, after deadlines 2 (1500), 3 (1750) and 4 (2000): 4 is served, 2 and 3
        // are skipped.
        let t4 = clock.tick_at(1_000 + 4 * 250 + 50);
        assert_eq!(
            (t4.index, t4.deadline_ns, t4.overrun_periods),
            (4, 2_000, 2)
        );
        assert_eq!(clock.overruns(), 2);
        assert_eq!(clock.next_deadline_ns(), 2_250);
        // an early return (before the deadline) still serves the deadline slept for.
        let t5 = clock.tick_at(2_100);
        assert_eq!((t5.index, t5.overrun_periods), (5, 0));
        Ok(())
    }

    /// The real clock: ticks come in order, no earlier than their deadlines, on the grid.
    #[test]
    fn real_ticks_follow_the_grid() -> Result<(), PeriodicClockError> {
        let period = 1_000_000;
        let mut clock = PeriodicClock::new(period)?;
        let first = clock.wait();
        let mut last = first;
        for _ in 0..5 {
            let tick = clock.wait();
            assert!(tick.index > last.index);
            assert!(tick.woke_ns >= tick.deadline_ns);
            assert_eq!(
                tick.deadline_ns - first.deadline_ns,
                (tick.index - first.index) * period
            );
            assert_eq!(tick.index - last.index - 1, tick.overrun_periods);
            last = tick;
        }
        Ok(())
    }
}
