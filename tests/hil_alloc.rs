//! The per-cycle pieces of the HIL plant loop that live in `rsm_hil::hil` allocate
//! nothing: the deadline monitor's decision and the controller liveness check. (The
//! iceoryx2 ports are covered by `rsm-ipc`'s `no_alloc` test, the emulator and the
//! controllers by their crates'.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use rsm_config::MissPolicy;
use rsm_hil::hil::liveness::ProcessWatch;
use rsm_hil::hil::monitor::{DeadlineMonitor, Received};
use rsm_ipc::Actuation;

struct Counting;

thread_local! {
    /// Allocations of this thread (the test harness allocates on its own threads).
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_monitor_and_the_liveness_check_do_not_allocate() {
    let mut monitor = DeadlineMonitor::new(250_000, MissPolicy::Hold, 1_000_000);
    let watch = ProcessWatch::new(i32::try_from(std::process::id()).expect("pid")).expect("watch");
    let before = allocations();
    let mut flags = 0;
    for k in 0..10_000_u64 {
        let received = (k % 7 != 0).then_some(Received {
            actuation: Actuation {
                seq: k,
                ..Actuation::default()
            },
            t_act_rx_ns: k * 250_000 + 40_000,
        });
        let (timing, _) = monitor.close_cycle(k, k * 250_000, received, watch.has_exited());
        flags |= timing.flags;
    }
    assert_eq!(allocations(), before);
    assert_ne!(flags, 0);
    assert!(monitor.deadline_misses() > 0);
}
