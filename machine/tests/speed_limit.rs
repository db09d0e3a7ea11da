//! The paper's speed limit (eqs. 19-20, authors-simulation §1.3): i_ref = (16.45, 31.99) A
//! with psi_ref = Psi_FEM(i_ref) from the bilinear FEM table (the authors' `interp2`,
//! (0.81898, 0.41729) Wb, printed as (0.819, 0.417)), u_dc = 556 V.

use std::path::Path;

use nalgebra::Vector2;
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::speed_limit::speed_limit;

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// The paper prints omega_m* truncated to two decimals: 169.32 rad/s with R_s = 0.45
/// (the plant's value, the one the paper used) and 169.92 rad/s with R_s = 0.4.
#[test]
fn paper_speed_limit_from_the_fem_flux() -> TestResult {
    let data =
        MachineData::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"))?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let i_ref = Vector2::new(16.45, 31.99);
    let psi_ref = map.psi_dq_wb(&i_ref);
    assert!(
        (psi_ref - Vector2::new(0.819, 0.417)).amax() < 5e-4,
        "{psi_ref:?}"
    );
    let u_dc = data.test_bench.dc_link_voltage_v;
    let pole_pairs = f64::from(data.rsm.pole_pairs);
    let plant = speed_limit(
        &i_ref,
        &psi_ref,
        u_dc,
        data.rsm.stator_resistance_ohm,
        pole_pairs,
    )?;
    assert!((169.32..169.33).contains(&plant.omega_m_rad_s), "{plant:?}");
    let table = speed_limit(
        &i_ref,
        &psi_ref,
        u_dc,
        data.rsm.stator_resistance_ohm_paper_table,
        pole_pairs,
    )?;
    assert!((169.92..169.93).contains(&table.omega_m_rad_s), "{table:?}");
    Ok(())
}
