//! Power balance over a transient (issue 3): the energy the DC link delivers to the RSM
//! inverter equals the RSM copper losses plus its mechanical work plus the change of the
//! magnetic energy, to integration accuracy; likewise for the DC-link capacitor, the shaft
//! and the load machine; for both integrators (`plant.integrator`).
//!
//! The magnetic energy of the nonlinear map is path dependent in general (the bilinear
//! interpolation of the FEM table is not exactly a gradient field), so it is computed as
//! the line integral `W_mag = 3/2 ∫ i . dψ` along the simulated flux path, by the trapezoidal
//! rule over the internal steps, independently of the plant's power meters (which
//! integrate `3/2 u . i`, `3/2 R |i|^2` and `m ω` with the state). The trapezoidal rule is
//! second order, so the residual must shrink by about 16 when the step is divided by 4, and
//! it is bounded by the rule's own error estimated on the same path (the trapezoid over every
//! other sample, Richardson: `(W_h - W_2h) / 3`), within a factor of 2, at each of the three
//! step sizes.
//!
//! The other balances compare state functions (`C u^2 / 2`, `J ω^2 / 2`, `3/4 L |i|^2`)
//! with the meters, both from the integrator: the residual is its global error, of the
//! method's order `p`. The tolerance is `(ω_el h)^p` of the energy throughput, `ω_el h` the
//! angle the load machine's rotor frame turns per step (4.7 mrad per 10 us at 157 rad/s:
//! its stator voltage rotates by it within a step, the fastest input variation the
//! integrator resolves): `1.0e-7` of it for Bogacki-Shampine, `4.9e-10` for RK4 (an error
//! of a lower order, e.g. a first-order meter, exceeds it by orders of magnitude). The load
//! machine's balance (linear, no kinks) also shows the order itself: with the average
//! inverter (each period one interval, so the steps halve exactly; the switching model
//! splits its intervals into whole numbers of steps) halving the step divides its
//! residual by `2^p`.

mod common;

use nalgebra::Vector2;
use rsm_config::{Integrator, StartMode, VsiModel};
use rsm_machine::fem::MachineData;
use rsm_plant::{EnergyMeters, Plant};

struct Balance {
    /// RSM: rsm_dc - copper - mechanical - W_mag (path integral), J.
    rsm_residual_j: f64,
    /// Scale of the RSM terms (sum of magnitudes), J.
    rsm_scale_j: f64,
    /// DC link: C/2 (u^2 - u0^2) - (supply - rsm_dc - pmsm_dc), J.
    dc_residual_j: f64,
    /// Shaft: J/2 (w^2 - w0^2) - (rsm + pmsm + friction work), J.
    shaft_residual_j: f64,
    /// Load machine: pmsm_dc - copper - mechanical - 3/4 L (|i|^2 - |i0|^2), J.
    pmsm_residual_j: f64,
    energy: EnergyMeters,
    w_mag_j: f64,
    /// The same trapezoidal path integral over every other internal sample (step 2h).
    w_mag_2h_j: f64,
    u_dc_min_v: f64,
}

/// The plant of the transients, at speed with every power flow active (DC-link sag,
/// friction, load machine).
fn bench_at_speed(
    vsi: VsiModel,
    integrator: Integrator,
    internal_step_s: f64,
    energy_meters: bool,
) -> (Plant, MachineData) {
    let (mut config, machine) = common::default_setup();
    config.plant.vsi = vsi;
    config.plant.integrator = integrator;
    config.plant.internal_step_s = internal_step_s;
    config.plant.start.mode = StartMode::AtSpeed;
    config.plant.dc_link.ideal = false;
    config.plant.shaft.friction = true;
    config.plant.energy_meters = energy_meters;
    let plant = Plant::new(&config, &machine, 157.0).expect("plant builds");
    (plant, machine)
}

fn transient(vsi: VsiModel, integrator: Integrator, internal_step_s: f64) -> Balance {
    let (mut plant, machine) = bench_at_speed(vsi, integrator, internal_step_s, true);
    let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
    let i_58 = common::mtpa_current_a(&machine, 58.0);
    let i_29 = common::mtpa_current_a(&machine, 29.0);
    let start = plant.truth();
    let (psi0, i0) = (Vector2::from(start.psi_dq_wb), Vector2::from(start.i_dq_a));
    let i_pmsm0 = plant.pmsm_current_dq_a();
    let mut path = vec![(psi0, i0)];
    let mut u_dc_min_v = f64::INFINITY;
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&start, &i_58);
    // 58 N*m for 40 ms, zero for 20 ms, 29 N*m for 20 ms: magnetising, torque,
    // demagnetising, and ending magnetised.
    for k in 0..320 {
        let i_ref = match k {
            0..160 => i_58,
            160..240 => Vector2::zeros(),
            _ => i_29,
        };
        let (_m, truth) = plant.step_observed(&applied, 157.0, &mut |sample| {
            path.push((sample.psi_dq_wb, sample.i_dq_a));
            u_dc_min_v = u_dc_min_v.min(sample.u_dc_v);
        });
        applied = pending;
        pending = tracker.actuation(&truth, &i_ref);
    }
    let end = plant.truth();
    let e = plant.energy().expect("energy meters on");
    let trapezoid = |points: &[(Vector2<f64>, Vector2<f64>)]| -> f64 {
        points
            .windows(2)
            .map(|w| 1.5 * 0.5 * (w[0].1 + w[1].1).dot(&(w[1].0 - w[0].0)))
            .sum()
    };
    let w_mag_j = trapezoid(&path);
    let mut every_other: Vec<_> = path.iter().copied().step_by(2).collect();
    if path.len() % 2 == 0 {
        every_other.extend(path.last().copied());
    }
    let w_mag_2h_j = trapezoid(&every_other);
    let p = plant.params();
    let c = p.dc_link.capacitance_f;
    let inertia = p.shaft.inertia_kg_m2;
    let l = p.pmsm.stator_inductance_h;
    let i_pmsm = plant.pmsm_current_dq_a();
    Balance {
        rsm_residual_j: e.rsm_dc_j - e.rsm_copper_j - e.rsm_mechanical_j - w_mag_j,
        rsm_scale_j: e.rsm_dc_j.abs() + e.rsm_copper_j + e.rsm_mechanical_j.abs() + w_mag_j.abs(),
        dc_residual_j: 0.5 * c * (end.u_dc_v.powi(2) - start.u_dc_v.powi(2))
            - (e.supply_j - e.rsm_dc_j - e.pmsm_dc_j),
        shaft_residual_j: 0.5 * inertia * (end.omega_m_rad_s.powi(2) - start.omega_m_rad_s.powi(2))
            - (e.rsm_mechanical_j + e.pmsm_mechanical_j + e.friction_j),
        pmsm_residual_j: e.pmsm_dc_j
            - e.pmsm_copper_j
            - e.pmsm_mechanical_j
            - 0.75 * l * (i_pmsm.norm_squared() - i_pmsm0.norm_squared()),
        energy: e,
        w_mag_j,
        w_mag_2h_j,
        u_dc_min_v,
    }
}

#[test]
fn energy_is_conserved_over_a_torque_transient() {
    // The load machine's rotor frame turns at n_p ω_m.
    let pmsm_pole_pairs = f64::from(common::default_setup().1.pmsm_load_machine.pole_pairs);
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        for (integrator, order) in [(Integrator::BogackiShampine, 3), (Integrator::Rk4, 4)] {
            let coarse = transient(vsi, integrator, 1e-5);
            let half = transient(vsi, integrator, 5e-6);
            let fine = transient(vsi, integrator, 2.5e-6);
            let e = coarse.energy;
            println!(
                "{vsi:?}, {integrator:?}: RSM dc {:.4} J = copper {:.4} + mech {:.4} + W_mag {:.6} J; \
                 residual {:.3e} J (h = 10 us), {:.3e} J (h = 2.5 us); DC-link {:.3e} J, shaft {:.3e} J, \
                 PMSM {:.3e} J (h = 10 us), PMSM {:.3e} J (h = 5 us); u_dc min {:.2} V",
                e.rsm_dc_j,
                e.rsm_copper_j,
                e.rsm_mechanical_j,
                coarse.w_mag_j,
                coarse.rsm_residual_j,
                fine.rsm_residual_j,
                coarse.dc_residual_j,
                coarse.shaft_residual_j,
                coarse.pmsm_residual_j,
                half.pmsm_residual_j,
                coarse.u_dc_min_v,
            );
            assert!(e.rsm_mechanical_j > 100.0 && coarse.w_mag_j > 1.0);
            // The trapezoidal rule's own error, estimated on the same path by doubling its
            // step (Richardson: error(h) = (W_h - W_2h) / 3 for a second-order rule), bounds
            // the residual at every step size, within a factor of 2 (kinks of the bilinear
            // map and the switching model's uneven intervals; measured up to 1.2).
            for (h_us, b) in [(10.0, &coarse), (5.0, &half), (2.5, &fine)] {
                let predicted = (b.w_mag_j - b.w_mag_2h_j) / 3.0;
                println!(
                    "{vsi:?}, {integrator:?}, h = {h_us} us: RSM residual {:.3e} J, trapezoid \
                     error estimate {predicted:.3e} J",
                    b.rsm_residual_j
                );
                assert!(
                    b.rsm_residual_j.abs() < 2.0 * predicted.abs(),
                    "{vsi:?}, {integrator:?}, h = {h_us} us: RSM residual {} J, the path \
                     integral's error estimate {predicted} J",
                    b.rsm_residual_j
                );
            }
            // The trapezoidal path integral: second order in the step.
            assert!(coarse.rsm_residual_j.abs() < 1e-4 * coarse.rsm_scale_j);
            assert!(fine.rsm_residual_j.abs() < coarse.rsm_residual_j.abs() / 8.0);
            // State functions against the meters: the integrator's global error, order p.
            let scale = e.supply_j.abs() + e.rsm_dc_j.abs() + e.pmsm_dc_j.abs();
            let tolerance = (pmsm_pole_pairs * 157.0 * 1e-5).powi(order) * scale;
            for (name, residual) in [
                ("DC link", coarse.dc_residual_j),
                ("shaft", coarse.shaft_residual_j),
                ("load machine", coarse.pmsm_residual_j),
            ] {
                assert!(
                    residual.abs() < tolerance,
                    "{vsi:?}, {integrator:?}: {name} residual {residual} J of {scale} J (tolerance {tolerance} J)"
                );
            }
            let observed = (coarse.pmsm_residual_j / half.pmsm_residual_j).abs().log2();
            println!("{vsi:?}, {integrator:?}: load-machine balance, observed order {observed:.2}");
            if vsi == VsiModel::Average {
                assert!(
                    (observed - f64::from(order)).abs() < 0.2,
                    "{integrator:?}: load-machine residual {} -> {} J, observed order {observed}",
                    coarse.pmsm_residual_j,
                    half.pmsm_residual_j
                );
            }
        }
    }
}

/// The energy meters are an instrument: with `plant.energy_meters` off (the default) there
/// are none, and switching them on changes no bit of the simulation (they do not feed
/// back), through a transient that exercises every power flow (switching inverter, DC-link
/// sag, friction, load machine).
#[test]
fn energy_meters_change_no_bit_of_the_simulation() {
    let run = |energy_meters: bool| {
        let (mut plant, machine) = bench_at_speed(
            VsiModel::Switching,
            Integrator::BogackiShampine,
            1e-5,
            energy_meters,
        );
        let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
        let i_58 = common::mtpa_current_a(&machine, 58.0);
        let mut applied = common::zero_actuation();
        let mut pending = tracker.actuation(&plant.truth(), &i_58);
        let mut bits = Vec::new();
        let mut samples_with_meters = 0;
        for _ in 0..80 {
            let (m, truth) = plant.step_observed(&applied, 157.0, &mut |sample| {
                samples_with_meters += usize::from(sample.energy.is_some());
            });
            bits.push((m.value_bits(), truth.value_bits()));
            applied = pending;
            pending = tracker.actuation(&truth, &i_58);
        }
        (bits, plant.energy(), samples_with_meters)
    };
    let (bits_off, energy_off, samples_off) = run(false);
    let (bits_on, energy_on, samples_on) = run(true);
    assert!(energy_off.is_none() && samples_off == 0);
    let energy_on = energy_on.expect("energy meters on");
    assert!(energy_on.rsm_dc_j > 10.0 && energy_on.friction_j < 0.0 && samples_on > 80 * 25);
    assert_eq!(bits_off, bits_on);
}
