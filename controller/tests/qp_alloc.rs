//! The active-set solver does not allocate in `set_hessian` or `solve` (cold, warm,
//! degenerate and infeasible instances), checked with a counting global allocator.

mod qp_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use qp_support::{Kind, Rng, random_qp};
use rsm_controller::qp::{ActiveSetQp, QpSettings};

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
fn set_hessian_and_solve_do_not_allocate() {
    let mut rng = Rng::new(0xa110c);
    let kinds = [
        Kind::Generic,
        Kind::FacetCoincident,
        Kind::Duplicated,
        Kind::WeaklyActive,
        Kind::Infeasible,
    ];
    for case in 0..100 {
        let stages = [2, 10, 20][case % 3];
        let qp = random_qp(&mut rng, stages, kinds[case % 5]);
        let mut solver =
            ActiveSetQp::new(qp.n, qp.a.nrows(), QpSettings::default()).expect("workspace");
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        solver.set_hessian(&qp.h).expect("SPD");
        let cold = solver.solve(&qp.g, &qp.a, &qp.b, false);
        let warm = solver.solve(&qp.g, &qp.a, &qp.b, true);
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after, before, "case {case}: allocated");
        assert_eq!(cold, warm);
    }
}
