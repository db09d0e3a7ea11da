//! Real-time setup of the calling thread or process: SCHED_FIFO priority, locked memory,
//! CPU affinity and timer slack. Where the system does not permit a setting (no CAP_SYS_NICE, a memlock
//! limit, a CPU outside the allowed set), the call returns a warning that says so and the
//! process runs on without it.

/// Highest and lowest SCHED_FIFO priorities on Linux.
pub const FIFO_PRIORITY_RANGE: core::ops::RangeInclusive<i32> = 1..=99;

/// Outcome of a real-time setting that the system may refuse.
#[derive(Debug, Clone, PartialEq, Eq)]
#[must_use = "a refused setting carries a warning to report"]
pub enum Setup {
    /// The setting is in force.
    Applied,
    /// The system refused the setting; the process runs without it.
    Degraded(RealtimeWarning),
}

/// Why a real-time setting is not in force.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{setting} not applied: {reason} (errno {errno}); {consequence}")]
pub struct RealtimeWarning {
    /// The setting, e.g. `SCHED_FIFO priority 80`.
    pub setting: String,
    /// The system's reason.
    pub reason: String,
    /// The errno value.
    pub errno: i32,
    /// What the process does instead.
    pub consequence: &'static str,
}

/// A real-time setting that can never be applied because the request is invalid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RealtimeError {
    /// The SCHED_FIFO priority is outside 1..=99.
    #[error("SCHED_FIFO priority {priority} is outside 1..=99")]
    InvalidPriority {
        /// The rejected priority.
        priority: i32,
    },
    /// The CPU index is outside the kernel's CPU set.
    #[error("CPU {cpu} is outside the CPU set (0..{max})")]
    InvalidCpu {
        /// The rejected CPU index.
        cpu: usize,
        /// The size of the CPU set.
        max: usize,
    },
}

fn last_errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

fn degraded(setting: String, errno: i32, consequence: &'static str) -> Setup {
    Setup::Degraded(RealtimeWarning {
        setting,
        reason: std::io::Error::from_raw_os_error(errno).to_string(),
        errno,
        consequence,
    })
}

/// Runs the calling thread under SCHED_FIFO with `priority` (1..=99). Needs CAP_SYS_NICE or
/// an `rtprio` limit; without them it degrades to a warning.
pub fn set_fifo_priority(priority: i32) -> Result<Setup, RealtimeError> {
    if !FIFO_PRIORITY_RANGE.contains(&priority) {
        return Err(RealtimeError::InvalidPriority { priority });
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    Ok(if rc == 0 {
        Setup::Applied
    } else {
        degraded(
            format!("SCHED_FIFO priority {priority}"),
            last_errno(),
            "running under the default time-sharing scheduler (needs CAP_SYS_NICE or an rtprio limit)",
        )
    })
}

/// Locks all current and future pages of the process in memory (`mlockall(MCL_CURRENT |
/// MCL_FUTURE)`), so the real-time path never takes a page fault to disk. Call it after the
/// ports are created: with a memlock limit, later shared-memory mappings would fail.
pub fn lock_memory() -> Setup {
    // SAFETY: plain system call without pointers.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Setup::Applied
    } else {
        degraded(
            "mlockall(MCL_CURRENT | MCL_FUTURE)".to_owned(),
            last_errno(),
            "memory stays pageable (needs CAP_IPC_LOCK or a larger memlock limit)",
        )
    }
}

/// Restricts the calling thread to the CPUs `cpus` (its affinity mask is exactly that set;
/// the kernel schedules it on any of them). An empty list changes nothing.
pub fn pin_to_cpus(cpus: &[usize]) -> Result<Setup, RealtimeError> {
    let set = cpu_set(cpus)?;
    if cpus.is_empty() {
        return Ok(Setup::Applied);
    }
    Ok(match set_affinity(0, &set) {
        Ok(()) => Setup::Applied,
        Err(errno) => degraded(
            format!("affinity to CPUs [{}]", list(cpus)),
            errno,
            "the thread may run on any CPU",
        ),
    })
}

/// Restricts every thread of the calling process to the CPUs `cpus` (threads started later
/// inherit the mask of the thread that starts them): for a process that is not real-time
/// and must keep off the CPU of the real-time ones, whatever thread of it wakes up. An
/// empty list changes nothing.
pub fn pin_process_to_cpus(cpus: &[usize]) -> Result<Setup, RealtimeError> {
    let set = cpu_set(cpus)?;
    if cpus.is_empty() {
        return Ok(Setup::Applied);
    }
    let refused = |errno| {
        degraded(
            format!("affinity of every thread to CPUs [{}]", list(cpus)),
            errno,
            "the process's threads may run on any CPU",
        )
    };
    let tasks = match std::fs::read_dir("/proc/self/task") {
        Ok(tasks) => tasks,
        Err(e) => return Ok(refused(e.raw_os_error().unwrap_or(0))),
    };
    for task in tasks.flatten() {
        let Some(tid) = task
            .file_name()
            .to_str()
            .and_then(|t| t.parse::<libc::pid_t>().ok())
        else {
            continue;
        };
        match set_affinity(tid, &set) {
            Ok(()) => {}
            // A thread that ended since the listing.
            Err(libc::ESRCH) => {}
            Err(errno) => return Ok(refused(errno)),
        }
    }
    Ok(Setup::Applied)
}

/// The kernel's CPU set of `cpus`.
fn cpu_set(cpus: &[usize]) -> Result<libc::cpu_set_t, RealtimeError> {
    let max = libc::CPU_SETSIZE as usize;
    if let Some(&cpu) = cpus.iter().find(|&&cpu| cpu >= max) {
        return Err(RealtimeError::InvalidCpu { cpu, max });
    }
    // SAFETY: an all-zero cpu_set_t is the empty set; CPU_SET stays inside it (cpu < max).
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    for &cpu in cpus {
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    Ok(set)
}

/// `sched_setaffinity` of thread `tid` (0: the calling thread); the errno on failure.
fn set_affinity(tid: libc::pid_t, set: &libc::cpu_set_t) -> Result<(), i32> {
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    let rc = unsafe { libc::sched_setaffinity(tid, size_of::<libc::cpu_set_t>(), set) };
    if rc == 0 { Ok(()) } else { Err(last_errno()) }
}

/// `0, 2, 3` for the CPUs 0, 2 and 3.
fn list(cpus: &[usize]) -> String {
    cpus.iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The CPUs the calling thread may run on (its affinity mask), or `None` if it cannot be
/// read.
pub fn allowed_cpus() -> Option<Vec<usize>> {
    // SAFETY: an all-zero cpu_set_t is a valid (empty) set for the kernel to fill.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    // SAFETY: `set` is a valid cpu_set_t of the size passed; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut set) };
    (rc == 0).then(|| {
        (0..libc::CPU_SETSIZE as usize)
            // SAFETY: every index is below CPU_SETSIZE.
            .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
            .collect()
    })
}

/// Sets the timer slack of the calling thread (`prctl(PR_SET_TIMERSLACK)`): how late the
/// kernel may wake a sleeping thread to merge wake-ups. Linux defaults to 50 us for threads
/// of the normal scheduler (SCHED_FIFO threads have none), which delays every absolute
/// `clock_nanosleep` of [`crate::clock`] by up to that much; 1 ns asks for none. 0 resets the
/// default.
pub fn set_timer_slack_ns(slack_ns: u64) -> Setup {
    // SAFETY: plain system call without pointers.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack_ns as libc::c_ulong, 0, 0, 0) };
    if rc == 0 {
        Setup::Applied
    } else {
        degraded(
            format!("timer slack {slack_ns} ns"),
            last_errno(),
            "sleeps may end up to the default 50 us late",
        )
    }
}

/// The real-time options of a process.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RealtimeOptions {
    /// SCHED_FIFO priority of the real-time thread, if any.
    pub fifo_priority: Option<i32>,
    /// Whether to lock the process's memory.
    pub lock_memory: bool,
    /// CPUs the thread may run on; empty = no pinning.
    pub cpus: Vec<usize>,
    /// Timer slack of the real-time thread in ns, if any (see [`set_timer_slack_ns`]).
    pub timer_slack_ns: Option<u64>,
}

/// Applies `options` to the calling thread (and, for memory locking, the process). Returns
/// the warnings of the settings the system refused; an invalid request is an error and
/// applies nothing.
pub fn apply(options: &RealtimeOptions) -> Result<Vec<RealtimeWarning>, RealtimeError> {
    if let Some(priority) = options.fifo_priority
        && !FIFO_PRIORITY_RANGE.contains(&priority)
    {
        return Err(RealtimeError::InvalidPriority { priority });
    }
    let mut warnings = Vec::new();
    let mut note = |setup: Setup| {
        if let Setup::Degraded(w) = setup {
            warnings.push(w);
        }
    };
    if !options.cpus.is_empty() {
        note(pin_to_cpus(&options.cpus)?);
    }
    if let Some(slack_ns) = options.timer_slack_ns {
        note(set_timer_slack_ns(slack_ns));
    }
    if options.lock_memory {
        note(lock_memory());
    }
    if let Some(priority) = options.fifo_priority {
        note(set_fifo_priority(priority)?);
    }
    Ok(warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_requests_are_errors() {
        assert_eq!(
            set_fifo_priority(0),
            Err(RealtimeError::InvalidPriority { priority: 0 })
        );
        assert_eq!(
            set_fifo_priority(100),
            Err(RealtimeError::InvalidPriority { priority: 100 })
        );
        assert!(matches!(
            pin_to_cpus(&[0, libc::CPU_SETSIZE as usize]),
            Err(RealtimeError::InvalidCpu { .. })
        ));
        assert!(matches!(
            pin_process_to_cpus(&[libc::CPU_SETSIZE as usize]),
            Err(RealtimeError::InvalidCpu { .. })
        ));
    }

    /// Pinning to a set gives exactly that set (or degrades with a warning that names it,
    /// never an error); on a thread of its own, so no other test's thread is pinned.
    #[test]
    fn pinning_to_a_cpu_set_gives_that_set() -> Result<(), RealtimeError> {
        std::thread::spawn(|| -> Result<(), RealtimeError> {
            let allowed = allowed_cpus().unwrap_or_default();
            assert!(!allowed.is_empty());
            assert_eq!(pin_to_cpus(&[])?, Setup::Applied);
            assert_eq!(allowed_cpus().unwrap_or_default(), allowed);
            for wanted in [allowed.clone(), allowed[..1].to_vec()] {
                match pin_to_cpus(&wanted)? {
                    Setup::Applied => assert_eq!(allowed_cpus().unwrap_or_default(), wanted),
                    Setup::Degraded(w) => {
                        assert!(w.to_string().contains("affinity to CPUs ["), "{w}")
                    }
                }
            }
            Ok(())
        })
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    }

    /// The slack is a per-thread setting every thread may change.
    #[test]
    fn timer_slack_applies() {
        assert_eq!(set_timer_slack_ns(1), Setup::Applied);
        // SAFETY: plain system call without pointers.
        let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
        assert_eq!(slack, 1);
    }

    /// A refused setting reads as a warning that names it, the reason and the consequence.
    #[test]
    fn warnings_say_what_was_refused() {
        let Setup::Degraded(w) = degraded("SCHED_FIFO priority 80".to_owned(), libc::EPERM, "x")
        else {
            panic!("degraded() must build a warning");
        };
        let text = w.to_string();
        assert!(text.starts_with("SCHED_FIFO priority 80 not applied: "));
        assert!(text.contains("errno 1"));
    }
}
