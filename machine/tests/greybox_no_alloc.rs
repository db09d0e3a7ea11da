//! The grey-box model's real-time path (psi and its Jacobian, eqs. 4-8, and the guarded
//! inverse on it) does not allocate: checked with the counting global allocator of
//! `rsm-alloc-counter` (installed for this test binary), which counts the allocations of
//! the measuring thread only.

use nalgebra::Vector2;
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_machine::FluxModel;
use rsm_machine::flux_model::{CurrentBox, InverseSettings, current_from_flux};
use rsm_machine::greybox::{GreyBoxFlux, axis_eval};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn psi_jacobian_and_inverse_do_not_allocate() {
    let model = GreyBoxFlux {
        theta_d: [166.0, 0.122, 0.000_62, 83.7],
        theta_q: [3.5, 0.18, 0.0098, 15.3],
    };
    let bounds = CurrentBox {
        min_dq_a: Vector2::new(-40.0, -40.0),
        max_dq_a: Vector2::new(40.0, 40.0),
    };
    let settings = InverseSettings::default();
    let (checksum, allocations) = counted(true, || {
        let mut checksum = 0.0;
        for k in 0..2000 {
            let i = Vector2::new(-40.0 + 0.04 * k as f64, 35.0 - 0.03 * k as f64);
            let (psi, jac) = model.psi_and_jacobian(&i);
            checksum += psi.x + psi.y + jac[(0, 1)] + model.psi_dq_wb(&i).x;
            checksum += axis_eval(&model.theta_q, i.y, i.x).d_own_h;
            if let Some(back) =
                current_from_flux(&model, &psi, &Vector2::zeros(), &bounds, &settings).converged()
            {
                checksum += back.x;
            }
        }
        checksum
    });
    assert!(checksum.is_finite());
    assert_eq!(
        allocations.count,
        0,
        "the grey-box real-time path allocated; first allocation at:\n{}",
        allocations.where_first()
    );
}
