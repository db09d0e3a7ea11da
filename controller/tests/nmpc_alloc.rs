//! RTI feedback and preparation do not allocate (the counting global allocator of
//! `rsm-alloc-counter`, counting the measuring thread only), for N = 2, 10, 20 over a
//! closed-loop transient with active constraints.

mod nmpc_support;

use nalgebra::Vector2;
use nmpc_support::{ModelPlant, R_S_OHM, greybox, params, psi_low, refs_58, settings};
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_controller::nmpc::{RtiSolver, RtiStatus};
use rsm_test_support::assert_no_allocations;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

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
            let (out, allocations) = counted(true, || {
                let out = rti.feedback(&plant.psi, &p, &refs);
                rti.prepare();
                out
            });
            assert_no_allocations(&allocations, format_args!("N = {n}, cycle {cycle}"));
            assert_eq!(out.status, RtiStatus::Solved);
            iterations += out.qp_iterations;
            plant.step(&applied, &p);
            applied = out.u_dq_v;
        }
        assert!(iterations > 0, "N = {n}: no active constraints exercised");
    }
    Ok(())
}
