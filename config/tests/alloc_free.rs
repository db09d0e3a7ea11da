//! `Scenario::torque_ref_at` runs every period on the real-time path: it must not allocate.

use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_config::Scenario;
use rsm_test_support::assert_no_allocations;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn torque_reference_does_not_allocate() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let scenario = Scenario::load_by_name_or_path("paper-157", &dir).expect("paper-157");
    let (sum, allocations) = counted(true, || {
        let mut sum = 0.0;
        for k in 0..10_000_u32 {
            sum += scenario.torque_ref_at(f64::from(k) * 2.5e-4);
        }
        sum + scenario.torque_ref_at(f64::NAN)
            + scenario.torque_ref_at(-1.0)
            + scenario.duration_s()
    });
    assert_no_allocations(&allocations, format_args!("torque_ref_at"));
    assert!(sum.is_finite());
}
