//! References (MTPA current, FEM flux, steady-state voltage) and the encoder signals.

use nalgebra::Vector2;
use rsm_controller::actuation::current_dq_from_abc;
use rsm_controller::references::{ReferenceGenerator, SpeedFilter, electrical_angle_rad};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::mtpa::MtpaTable;

const T_S: f64 = 250e-6;

fn machine() -> MachineData {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/rsm_fem.json");
    MachineData::load(path).expect("machine data loads")
}

fn generator(data: &MachineData, r_s: f64) -> (ReferenceGenerator, MtpaTable, FemFluxMap) {
    let smooth = FemFluxMap::from_machine_data(data, Interpolation::Hermite);
    let mtpa = MtpaTable::compute(&smooth, 2.0, 41, 72.21).expect("MTPA table");
    let bilinear = FemFluxMap::from_machine_data(data, Interpolation::Bilinear);
    (
        ReferenceGenerator::new(mtpa.clone(), bilinear.clone(), r_s),
        mtpa,
        bilinear,
    )
}

/// i_ref is the interpolated MTPA table, psi_ref the bilinear FEM flux of i_ref, and u_ref
/// makes eq. 3 stationary at the reference with the disturbance estimate.
#[test]
fn references_are_mtpa_fem_flux_and_steady_state_voltage() {
    let data = machine();
    let (refs, mtpa, fem) = generator(&data, 0.4);
    for (torque, omega, v) in [
        (58.0, 314.0, (0.0, 0.0)),
        (-14.5, 330.0, (3.0, -7.0)),
        (0.0, 0.0, (1.0, 1.0)),
    ] {
        let v = Vector2::new(v.0, v.1);
        let r = refs.compute(torque, omega, &v);
        assert_eq!(r.i_ref_dq_a, mtpa.reference(torque).i_dq_a());
        assert_eq!(r.psi_ref_dq_wb, fem.psi_dq_wb(&r.i_ref_dq_a));
        // d psi/dt of eq. 3 at (psi_ref, i_ref, u_ref, v): u - R i - omega J psi + v.
        let j_psi = Vector2::new(-r.psi_ref_dq_wb.y, r.psi_ref_dq_wb.x);
        let dpsi = r.u_ref_dq_v - r.i_ref_dq_a * 0.4 - j_psi * omega + v;
        assert!(
            dpsi.amax() < 1e-12,
            "torque {torque}: d psi/dt = {dpsi:?} at the reference"
        );
        // Torque of the reference on the FEM map (eq. 2), within the table's interpolation.
        let m = rsm_machine::torque_nm(2.0, &r.i_ref_dq_a, &r.psi_ref_dq_wb);
        assert!(
            (m - torque).abs() < 0.01 * 58.0,
            "torque {torque}: m(i_ref) = {m}"
        );
    }
    // Zero torque: zero current (the FEM flux at i = 0 is the table's, not exactly 0).
    let r = refs.compute(0.0, 0.0, &Vector2::zeros());
    assert_eq!(r.i_ref_dq_a, Vector2::zeros());
    assert_eq!(r.psi_ref_dq_wb, fem.psi_dq_wb(&Vector2::zeros()));
}

#[test]
fn speed_filter_zero_time_constant_is_exact() {
    let mut f = SpeedFilter::new(2.0, T_S, 0.0).expect("valid filter");
    for w in [0.0, 157.0, -3.25, 165.0] {
        assert_eq!(f.update(w), 2.0 * w);
    }
}

/// tau > 0: the step response at the samples is exactly 1 - exp(-k T_s / tau) (exact
/// discretisation for a piecewise-constant input), starting from the first sample.
#[test]
fn speed_filter_is_an_exactly_discretised_first_order_lag() {
    let tau = 2e-3;
    let mut f = SpeedFilter::new(2.0, T_S, tau).expect("valid filter");
    assert_eq!(f.update(10.0), 20.0, "initialised with the first sample");
    for k in 1..=40 {
        let y = f.update(110.0);
        let expected = 20.0 + 200.0 * (1.0 - (-(k as f64) * T_S / tau).exp());
        assert!(
            (y - expected).abs() < 1e-10,
            "sample {k}: {y} vs {expected}"
        );
    }
    // A non-finite measurement holds the last value.
    let held = f.update(110.0);
    assert_eq!(f.update(f64::NAN), held);
    assert!(SpeedFilter::new(2.0, T_S, -1.0).is_err());
}

/// phi_el = n_p theta_m, and a balanced current set of amplitude A at electrical angle
/// phi + delta reads i_dq = A (cos delta, sin delta).
#[test]
fn measured_current_in_the_rotor_frame() {
    let n_p = 2.0;
    for theta_m in [0.0, 0.7, 2.5, 6.0] {
        let phi = electrical_angle_rad(n_p, theta_m);
        assert_eq!(phi, n_p * theta_m);
        let (amplitude, delta) = (30.0, 1.1);
        let third = 2.0 * std::f64::consts::PI / 3.0;
        let i_abc = [0.0, 1.0, 2.0].map(|k| amplitude * (phi + delta - k * third).cos());
        let i_dq = current_dq_from_abc(&i_abc, phi);
        let expected = Vector2::new(amplitude * delta.cos(), amplitude * delta.sin());
        assert!(
            (i_dq - expected).amax() < 1e-12,
            "theta_m {theta_m}: {i_dq:?}"
        );
    }
}
