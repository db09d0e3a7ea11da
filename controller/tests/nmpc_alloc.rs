//! RTI feedback and preparation do not allocate (counting global allocator), for
//! N = 2, 10, 20 over a closed-loop transient with active constraints.

mod nmpc_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Vector2;
use nmpc_support::{ModelPlant, R_S_OHM, greybox, params, psi_low, refs_58, settings};
use rsm_controller::nmpc::{RtiSolver, RtiStatus};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn feedback_and_prepare_do_not_allocate() -> Result<(), Box<dyn std::error::Error>> {
    for n in [2, 10, 20] {
        let ts = 250e-6;
        let mut rti = RtiSolver::new(&settings(n, ts), greybox(), R_S_OHM)?;
        let (p, refs) = (params(), refs_58());
        let mut plant = ModelPlant::new(psi_low(), ts, 2);
        let mut applied = Vector2::zeros();
        let mut iterations = 0;
        for cycle in 0..200 {
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            let out = rti.feedback(&plant.psi, &p, &refs);
            rti.prepare();
            let after = ALLOCATIONS.load(Ordering::SeqCst);
            assert_eq!(after, before, "N = {n}, cycle {cycle}: allocated");
            assert_eq!(out.status, RtiStatus::Solved);
            iterations += out.qp_iterations;
            plant.step(&applied, &p);
            applied = out.u_dq_v;
        }
        assert!(iterations > 0, "N = {n}: no active constraints exercised");
    }
    Ok(())
}
