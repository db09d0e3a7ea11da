//! The active-set solver does not allocate in `set_hessian` or `solve` (cold, warm,
//! degenerate and infeasible instances), checked with the counting global allocator of
//! `rsm-alloc-counter`, which counts the allocations of the measuring thread only.

mod qp_support;

use qp_support::{Kind, Rng, random_qp};
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_controller::qp::{ActiveSetQp, QpSettings};
use rsm_test_support::assert_no_allocations;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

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
        let ((cold, warm), allocations) = counted(true, || {
            solver.set_hessian(&qp.h).expect("SPD");
            let cold = solver.solve(&qp.g, &qp.a, &qp.b, false);
            let warm = solver.solve(&qp.g, &qp.a, &qp.b, true);
            (cold, warm)
        });
        assert_no_allocations(&allocations, format_args!("case {case}"));
        assert_eq!(cold, warm);
    }
}
