//! Proves that the real-time functions never allocate: the counting global allocator of
//! `rsm-alloc-counter` wraps the system allocator for this test binary and counts the
//! allocations of the measuring thread only.

mod common;

use std::hint::black_box;

use common::{Rng, polar};
use nalgebra::{Vector2, Vector3};
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_inverter::{
    abc_from_alpha_beta, alpha_beta_from_abc, alpha_beta_from_dq, alpha_beta_from_switch_state,
    alpha_beta_mean_from_duty, dq_from_alpha_beta, is_in_hexagon, is_in_safety_hexagon_dq,
    limit_to_hexagon, project_onto_disk, rotate, safety_hexagon_dq, safety_hexagon_vertices_dq,
    segments_from_duty, svm_from_alpha_beta,
};
use rsm_test_support::assert_no_allocations;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn real_time_functions_do_not_allocate() {
    let mut rng = Rng::new(30);
    // Inputs prepared before counting.
    let mut inputs = [(Vector2::zeros(), 0.0, 0.0); 256];
    for (i, input) in inputs.iter_mut().enumerate() {
        let u_dc_v = rng.uniform(100.0, 800.0);
        let radius = rng.uniform(0.0, 2.0) * u_dc_v;
        *input = (polar(radius, rng.angle()), u_dc_v, rng.angle());
        if i % 64 == 0 {
            input.0 = Vector2::new(f64::NAN, 1.0);
        }
    }

    let (checksum, allocations) = counted(true, || {
        let mut checksum = 0.0;
        for &(u_ab, u_dc_v, angle) in &inputs {
            let out = svm_from_alpha_beta(&u_ab, u_dc_v);
            let segments = segments_from_duty(&out.duty_abc);
            checksum += segments[3].duration_ratio;
            checksum += alpha_beta_from_switch_state(segments[1].state, u_dc_v).x;
            checksum += alpha_beta_mean_from_duty(&out.duty_abc, u_dc_v).y;
            let u_dq = dq_from_alpha_beta(&u_ab, angle);
            checksum += alpha_beta_from_dq(&u_dq, angle).x + rotate(&u_dq, angle).y;
            checksum += alpha_beta_from_abc(&abc_from_alpha_beta(&u_ab)).x;
            checksum += alpha_beta_from_abc(&Vector3::new(1.0, 2.0, 3.0)).y;
            checksum += project_onto_disk(&u_dq, u_dc_v).0.x + limit_to_hexagon(&u_ab, u_dc_v).0.y;
            let (c_matrix, offsets) = safety_hexagon_dq(u_dc_v);
            checksum += (c_matrix * u_dq - offsets).sum() + safety_hexagon_vertices_dq(u_dc_v)[1].y;
            checksum += f64::from(u8::from(is_in_hexagon(&u_ab, u_dc_v)))
                + f64::from(u8::from(is_in_safety_hexagon_dq(&u_dq, u_dc_v)));
        }
        checksum
    });
    black_box(checksum);
    assert_no_allocations(&allocations, format_args!("the real-time path"));
}
