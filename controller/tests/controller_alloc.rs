//! No heap allocation in the real-time path: `feedback` and `prepare` of both controllers,
//! the EKF update and the GL2 step, counted per thread by the counting global allocator of
//! `rsm-alloc-counter` (installed for this test binary).

use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_config::{Config, ControllerKind};
use rsm_controller::{CurrentController, build_controller};
use rsm_ipc::{Measurement, Setpoint};
use rsm_machine::fem::MachineData;
use rsm_test_support::assert_no_allocations;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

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
        let ((), allocations) = counted(true, || {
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
        assert_no_allocations(&allocations, format_args!("{kind:?}, 2000 cycles"));
    }
}

/// The counter does see allocations (so the test above can fail).
#[test]
fn counter_sees_an_allocation() {
    rsm_test_support::assert_counter_sees_an_allocation();
}
