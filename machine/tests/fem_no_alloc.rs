//! The real-time paths of the FEM map, the guarded inverse, the MTPA lookup, the reduced
//! inductances and the speed limit do not allocate: checked with the counting global
//! allocator of `rsm-alloc-counter` (installed for this test binary), which counts the
//! allocations of the measuring thread only.

use std::hint::black_box;
use std::path::Path;

use nalgebra::Vector2;
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::flux_model::{InverseSettings, current_from_flux, reduced_inductances};
use rsm_machine::mtpa::MtpaTable;
use rsm_machine::speed_limit::speed_limit;
use rsm_machine::{FluxModel, torque_nm};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn real_time_paths_do_not_allocate() -> Result<(), Box<dyn std::error::Error>> {
    let data =
        MachineData::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"))?;
    let bilinear = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let hermite = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let table = MtpaTable::compute(&hermite, 2.0, 41, 72.0)?;
    let settings = InverseSettings::default();
    let bounds = hermite.current_box();
    // Inputs inside, on the edge, outside the table and NaN; reachable and unreachable
    // inverse targets.
    let currents = [
        Vector2::new(16.45, 31.99),
        Vector2::new(40.0, -40.0),
        Vector2::new(55.0, 3.0),
        Vector2::new(f64::NAN, 0.0),
    ];
    let (sink, allocations) = counted(true, || {
        let mut sink = 0.0;
        for map in [&bilinear, &hermite] {
            for i in &currents {
                let (psi, jac) = map.psi_and_jacobian(i);
                sink += map.psi_dq_wb(i).x + psi.y + jac[(0, 0)];
                sink += torque_nm(2.0, i, &psi);
                if let Some(reduced) = reduced_inductances(&jac) {
                    sink += reduced.l_dy_h;
                }
                for target in [psi, Vector2::new(2.0, 0.0)] {
                    let result =
                        current_from_flux(map, &target, &Vector2::zeros(), &bounds, &settings);
                    sink += result.converged().map_or(0.0, |i| i.x);
                }
            }
        }
        for m in [-80.0, -58.0, 0.0, 14.5, 58.0, 72.0, f64::NAN] {
            let point = table.reference(m);
            sink += point.i_q_a;
            if let Ok(limit) = speed_limit(&point.i_dq_a(), &point.psi_dq_wb(), 556.0, 0.45, 2.0) {
                sink += limit.omega_m_rad_s;
            }
        }
        sink
    });
    black_box(sink);
    assert_eq!(
        allocations.count,
        0,
        "the real-time paths allocated; first allocation at:\n{}",
        allocations.where_first()
    );
    Ok(())
}
