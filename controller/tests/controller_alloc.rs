//! No heap allocation in the real-time path: `feedback` and `prepare` of both controllers,
//! the EKF update and the GL2 step, counted by a global allocator (per test binary).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use rsm_config::{Config, ControllerKind};
use rsm_controller::{CurrentController, build_controller};
use rsm_ipc::{Measurement, Setpoint};
use rsm_machine::fem::MachineData;

/// Counts allocations made by threads that have switched counting on.
struct CountingAllocator;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note_allocation() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every method forwards to the system allocator unchanged; the counter is a
// relaxed atomic and the thread-local flag is a const-initialised `Cell` (no allocation).
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's pointer and layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's pointer, layout and size.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Allocations made by `f` on this thread.
fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

fn config_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn measurement(k: u64) -> Measurement {
    let t = k as f64 * 250e-6;
    let theta_m = (157.0 * t).rem_euclid(2.0 * std::f64::consts::PI);
    let third = 2.0 * std::f64::consts::PI / 3.0;
    Measurement {
        seq: k,
        t_sample_ns: k * 250_000,
        i_abc_a: [0.0, 1.0, 2.0].map(|n| 25.0 * (2.0 * theta_m + 1.0 - n * third).cos()),
        theta_m_rad: theta_m,
        omega_m_rad_s: 157.0,
        u_dc_v: 556.0,
    }
}

#[test]
fn feedback_and_prepare_do_not_allocate() {
    let machine = MachineData::load(config_dir().join("rsm_fem.json")).expect("machine data");
    for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
        let mut config = Config::default();
        config.controller.kind = kind;
        config.controller.model.flux_fit_file = config_dir().join("greybox_fit.toml");
        let mut controller = build_controller(&config, &machine).expect("controller builds");
        let count = allocations_in(|| {
            for k in 0..2000 {
                let setpoint = Setpoint {
                    seq: k,
                    torque_ref_nm: if k % 400 < 200 { 14.5 } else { -58.0 },
                    speed_ref_rad_s: 157.0,
                };
                let out = controller.feedback(&measurement(k), &setpoint);
                std::hint::black_box(out);
                controller.prepare();
            }
        });
        assert_eq!(count, 0, "{kind:?}: {count} allocations in 2000 cycles");
    }
}

/// The counter does see allocations (so the test above can fail).
#[test]
fn counter_sees_an_allocation() {
    let count = allocations_in(|| {
        std::hint::black_box(Vec::<u8>::with_capacity(16));
    });
    assert!(count >= 1);
}
