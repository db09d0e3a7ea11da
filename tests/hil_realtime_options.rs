//! Issue 5 point 4: the `[run.realtime]` options reach the plant and controller processes:
//! SCHED_FIFO with the configured priority, locked memory, and each process's CPU list as
//! its affinity set (the whole list, not one CPU of it), read back from `/proc` while the
//! run is going; the recorder keeps normal scheduling and the whole CPU set.
//!
//! Every setting must be verified: the test fails if one was not applied, even when the
//! process warned about it on stderr, and if `/proc` cannot be read for a process.
//! Opt-out for unprivileged hosts (no CAP_SYS_NICE, a memlock limit, a restricted `/proc`):
//! `RSM_HIL_ALLOW_UNPRIVILEGED=1` accepts, per setting, the process's warning that the
//! system refused it instead, and a missing `/proc` reading of the recorder; the test then
//! prints what it did not verify. A root host (as this project's CI) needs no opt-out.

mod hil_support;

use std::time::{Duration, Instant};

use rsm_config::Config;
use rsm_ipc::realtime::allowed_cpus;

/// The explicit opt-out of the full checks (module documentation).
const ALLOW_UNPRIVILEGED: &str = "RSM_HIL_ALLOW_UNPRIVILEGED";

/// Whether the opt-out is set (to `1`).
fn unprivileged_allowed() -> bool {
    std::env::var(ALLOW_UNPRIVILEGED).is_ok_and(|v| v == "1")
}

/// What `/proc` says about a process's main thread.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Scheduling {
    cpus: Vec<usize>,
    /// 1 = SCHED_FIFO, 0 = SCHED_OTHER.
    policy: u32,
    rt_priority: u32,
    locked_kb: u64,
}

/// Parses a kernel CPU list such as `0-2,5`.
fn cpu_list(text: &str) -> Vec<usize> {
    text.trim()
        .split(',')
        .filter(|part| !part.is_empty())
        .flat_map(|part| {
            let (first, last) = part.split_once('-').unwrap_or((part, part));
            let first: usize = first.parse().expect("cpu number");
            let last: usize = last.parse().expect("cpu number");
            first..=last
        })
        .collect()
}

fn scheduling(pid: i32) -> Option<Scheduling> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|line| line.strip_prefix(name))
            .map(str::trim)
    };
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after "(comm) ": state is field 3 of proc(5); rt_priority 40, policy 41.
    let after_comm: Vec<&str> = stat.rsplit_once(") ")?.1.split_whitespace().collect();
    Some(Scheduling {
        cpus: cpu_list(field("Cpus_allowed_list:")?),
        rt_priority: after_comm.get(40 - 3)?.parse().ok()?,
        policy: after_comm.get(41 - 3)?.parse().ok()?,
        locked_kb: field("VmLck:")?
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()?,
    })
}

/// Polls `pid` until `done` holds for its scheduling (the process applies its options
/// after its set-up), or returns the last reading it got (the process may have exited).
fn settled(pid: i32, done: impl Fn(&Scheduling) -> bool) -> Option<Scheduling> {
    let start = Instant::now();
    let mut last = None;
    while start.elapsed() < Duration::from_secs(20) {
        match scheduling(pid) {
            Some(reading) => {
                let finished = done(&reading);
                last = Some(reading);
                if finished {
                    break;
                }
            }
            // Gone (or unreadable) after a reading: keep that one.
            None if last.is_some() => break,
            None => {}
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    last
}

#[test]
fn fifo_locked_memory_and_cpu_sets_reach_the_processes() {
    const PRIORITY: u32 = 10;
    let allowed = allowed_cpus().expect("this thread's affinity");
    let plant_cpus = allowed.clone();
    let controller_cpus = vec![allowed[allowed.len() - 1]];
    let dir = hil_support::scratch_dir("realtime-options");
    let mut config = Config::load(hil_support::default_config()).expect("default config");
    config.run.realtime.sched_fifo_priority = u64::from(PRIORITY);
    config.run.realtime.mlockall = true;
    config.run.realtime.plant_cpus = plant_cpus.clone();
    config.run.realtime.controller_cpus = controller_cpus.clone();
    // A polling wait (yield, spin) under SCHED_FIFO runs into the kernel's real-time
    // throttling (95 % per second): the blocking futex wait is the one to use with it.
    config.run.wait.realtime = rsm_config::WaitStrategy::Futex;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config.to_toml_string().expect("toml")).expect("config file");
    let record = dir.join("run.mcap");
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_rsm-hil"));
    command
        .args(["run", "--config"])
        .arg(&config_path)
        .args(["--duration", "4", "--json", "--record"])
        .arg(&record)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let launcher = command.spawn().expect("rsm-hil run");
    let wait = Duration::from_secs(60);
    let plant = hil_support::wait_for_child(launcher.id(), "plant", wait).expect("plant");
    let controller =
        hil_support::wait_for_child(launcher.id(), "controller", wait).expect("controller");
    let recorder = hil_support::wait_for_child(launcher.id(), "recorder", wait).expect("recorder");
    let applied = |s: &Scheduling, cpus: &[usize]| {
        s.cpus == cpus && s.policy == 1 && s.rt_priority == PRIORITY && s.locked_kb > 0
    };
    let plant_seen = settled(plant, |s| applied(s, &plant_cpus));
    let controller_seen = settled(controller, |s| applied(s, &controller_cpus));
    let recorder_seen = scheduling(recorder);
    let output = launcher.wait_with_output().expect("launcher");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "the run: {stderr}");
    eprintln!("plant {plant_seen:?}\ncontroller {controller_seen:?}\nrecorder {recorder_seen:?}");

    let allow = unprivileged_allowed();
    let mut not_verified = Vec::new();
    for (name, seen, cpus) in [
        ("plant", plant_seen, &plant_cpus),
        ("controller", controller_seen, &controller_cpus),
    ] {
        let seen = seen.unwrap_or_else(|| panic!("no /proc reading of the {name}"));
        let warned = |setting: &str| {
            stderr
                .lines()
                .any(|l| l.starts_with(&format!("{name}: warning: {setting}")))
        };
        let checks = [
            (
                "affinity to CPUs",
                seen.cpus == *cpus,
                format!("affinity {:?}, configured {cpus:?}", seen.cpus),
            ),
            (
                "SCHED_FIFO",
                seen.policy == 1 && seen.rt_priority == PRIORITY,
                format!(
                    "policy {} priority {}, configured FIFO {PRIORITY}",
                    seen.policy, seen.rt_priority
                ),
            ),
            (
                "mlockall",
                seen.locked_kb > 0,
                format!("{} kB locked", seen.locked_kb),
            ),
        ];
        for (setting, applied, what) in checks {
            if applied {
                continue;
            }
            assert!(
                allow && warned(setting),
                "{name}: {setting} not applied ({what}); {}; stderr: {stderr}",
                if warned(setting) {
                    format!("the process warned, accepted only with {ALLOW_UNPRIVILEGED}=1")
                } else {
                    "and no warning".to_owned()
                }
            );
            not_verified.push(format!("{name}: {setting} (refused by the system: {what})"));
        }
    }
    // The recorder never gets SCHED_FIFO (it compresses; it must not starve the others).
    match recorder_seen {
        Some(recorder) => {
            assert_eq!(recorder.policy, 0, "recorder {recorder:?}");
            // Its list is empty: the shared-CPU placement gives it every allowed CPU but
            // the highest (plant and controller's), on a machine with at least 2.
            let expected = match allowed.split_last() {
                Some((_, others)) if !others.is_empty() => others.to_vec(),
                _ => allowed.clone(),
            };
            assert_eq!(recorder.cpus, expected, "recorder {recorder:?}");
        }
        None => {
            assert!(
                allow,
                "no /proc reading of the recorder (accepted only with {ALLOW_UNPRIVILEGED}=1)"
            );
            not_verified
                .push("recorder: normal scheduling and CPU set (no /proc reading)".to_owned());
        }
    }
    if not_verified.is_empty() {
        eprintln!("every realtime setting verified");
    } else {
        eprintln!(
            "NOT VERIFIED ({ALLOW_UNPRIVILEGED}=1):\n  {}",
            not_verified.join("\n  ")
        );
    }
}

#[test]
fn cpu_lists_parse_as_the_kernel_writes_them() {
    assert_eq!(cpu_list("0-1\n"), vec![0, 1]);
    assert_eq!(cpu_list("1"), vec![1]);
    assert_eq!(cpu_list("0,2-4,7"), vec![0, 2, 3, 4, 7]);
}

/// The CPU lists of every thread of process `pid` (`/proc/PID/task/*/status`).
fn thread_cpus(pid: u32) -> Vec<Vec<usize>> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .flatten()
        .filter_map(|task| std::fs::read_to_string(task.path().join("status")).ok())
        .filter_map(|status| {
            status
                .lines()
                .find_map(|line| line.strip_prefix("Cpus_allowed_list:"))
                .map(cpu_list)
        })
        .collect()
}

/// Once the set is started, the launcher (`rsm-hil run`, every thread of it) keeps off the
/// CPU of plant and controller: under the default shared-CPU placement it runs on the
/// recorder's CPUs, all but the highest. A waking unpinned task would otherwise be put on
/// the real-time CPU whenever the others are busy (a viewer on the same machine).
#[test]
fn the_launcher_keeps_off_the_real_time_cpu() {
    let allowed = allowed_cpus().expect("this thread's affinity");
    let expected = match allowed.split_last() {
        Some((_, others)) if !others.is_empty() => others.to_vec(),
        _ => allowed.clone(),
    };
    let dir = hil_support::scratch_dir("launcher-cpus");
    let record = dir.join("run.mcap");
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_rsm-hil"));
    command
        .args(["run", "--config"])
        .arg(hil_support::default_config())
        .args(["--duration", "3", "--json", "--record"])
        .arg(&record)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let launcher = command.spawn().expect("rsm-hil run");
    let pid = launcher.id();
    let plant = hil_support::wait_for_child(pid, "plant", Duration::from_secs(60));
    // The launcher pins itself right after starting the plant, its last process.
    let start = Instant::now();
    let mut seen = thread_cpus(pid);
    while start.elapsed() < Duration::from_secs(20)
        && (seen.is_empty() || seen.iter().any(|cpus| *cpus != expected))
    {
        std::thread::sleep(Duration::from_millis(5));
        seen = thread_cpus(pid);
    }
    let output = launcher.wait_with_output().expect("launcher");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "the run: {stderr}");
    assert!(plant.is_some(), "the plant started");
    assert!(
        !seen.is_empty(),
        "no /proc reading of the launcher's threads"
    );
    assert!(
        seen.iter().all(|cpus| *cpus == expected),
        "launcher threads' CPUs {seen:?}, expected {expected:?} (allowed {allowed:?}); stderr: {stderr}"
    );
}
