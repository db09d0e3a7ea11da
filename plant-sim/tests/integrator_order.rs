//! The integrators (`plant.integrator`) against a fine-step reference: over a transient of
//! the whole bench (RSM magnetised from zero flux to the paper's 58 N*m MTPA point at
//! 157 rad/s through the average inverter, load machine with its speed and current loops
//! and the torque feed-forward, free shaft), the state of each integrator at step `h`
//! differs from classical RK4 at 0.5 us by an error that halving `h` divides by about
//! 2^3 (Bogacki-Shampine, third order) or 2^4 (RK4, fourth order).
//!
//! The order of a Runge-Kutta method needs a smooth right-hand side: the bilinear FEM map
//! is only continuous across its grid lines (its inverse has kinks there), so this test
//! runs the plant on the grey-box flux model of eqs. 4-8 (`config/greybox_fit.toml`,
//! smooth), through the same `Plant` code (`Plant::from_params` takes any flux model).
//! The actuations are recorded once (flux tracker on the reference run) and replayed to
//! every run, so the runs differ only by the integration; the load machine's controller
//! runs inside the plant on the sampled state (smooth, no limit active).

mod common;

use nalgebra::Vector2;
use rsm_config::{Integrator, StartMode};
use rsm_ipc::Actuation;
use rsm_machine::greybox::{GreyBoxFile, GreyBoxFlux};
use rsm_plant::{Plant, PlantParams, ShaftMode};

/// Periods of the transient (15 ms).
const PERIODS: usize = 60;

/// The state after each period: RSM flux (Wb), load-machine current (A), speed (rad/s).
type Trajectory = Vec<(Vector2<f64>, Vector2<f64>, f64)>;

fn greybox() -> GreyBoxFlux {
    GreyBoxFile::load(&common::config_dir().join("greybox_fit.toml"))
        .expect("grey-box fit loads")
        .flux()
}

/// The plant with `integrator` at `internal_step_s` on the grey-box map, driven by
/// `actuations` (one per period; `None`: record them from the flux tracker instead).
fn run(
    integrator: Integrator,
    internal_step_s: f64,
    actuations: Option<&[Actuation]>,
) -> (Trajectory, Vec<Actuation>) {
    let (mut config, machine) = common::default_setup();
    config.plant.integrator = integrator;
    config.plant.internal_step_s = internal_step_s;
    config.plant.start.mode = StartMode::AtSpeed;
    config.plant.load_machine.torque_feedforward = true;
    let (params, _) = PlantParams::from_config(&config, &machine, 157.0, ShaftMode::LoadMachine)
        .expect("parameters");
    let mut plant = Plant::from_params(params, greybox()).expect("plant builds");
    let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
    let i_ref = common::mtpa_current_a(&machine, 58.0);
    let mut recorded = vec![common::zero_actuation()];
    let mut trajectory = Vec::with_capacity(PERIODS);
    for k in 0..PERIODS {
        let applied = actuations.map_or(recorded[k], |a| a[k]);
        let (_m, truth) = plant.step(&applied, 157.0);
        recorded.push(tracker.actuation(&truth, &i_ref));
        trajectory.push((
            Vector2::from(truth.psi_dq_wb),
            plant.pmsm_current_dq_a(),
            truth.omega_m_rad_s,
        ));
    }
    (trajectory, recorded)
}

/// Largest deviation from the reference over the trajectory: flux (Wb), load-machine
/// current (A), speed (rad/s).
fn deviation(run: &Trajectory, reference: &Trajectory) -> [f64; 3] {
    run.iter()
        .zip(reference)
        .fold([0.0; 3], |worst, ((psi, i, w), (psi_r, i_r, w_r))| {
            [
                worst[0].max((psi - psi_r).amax()),
                worst[1].max((i - i_r).amax()),
                worst[2].max((w - w_r).abs()),
            ]
        })
}

#[test]
fn each_integrator_converges_with_its_order_to_the_fine_reference() {
    let (reference, actuations) = run(Integrator::Rk4, 0.5e-6, None);
    // The transient: from zero flux to the MTPA flux, the load machine taking the torque.
    let (psi_end, i_pmsm_end, _) = reference[PERIODS - 1];
    assert!(
        psi_end.x > 0.5 && i_pmsm_end.y < -20.0,
        "{psi_end} {i_pmsm_end}"
    );
    // Steps dividing the 250 us period: 25, 12.5 and 6.25 us.
    let steps_s = [25e-6, 12.5e-6, 6.25e-6];
    for (integrator, order) in [(Integrator::BogackiShampine, 3.0), (Integrator::Rk4, 4.0)] {
        let errors: Vec<[f64; 3]> = steps_s
            .iter()
            .map(|&h| deviation(&run(integrator, h, Some(&actuations)).0, &reference))
            .collect();
        for (h, e) in steps_s.iter().zip(&errors) {
            println!(
                "{integrator:?} h = {:.2} us: flux {:.3e} Wb, load-machine current {:.3e} A, speed {:.3e} rad/s",
                h * 1e6,
                e[0],
                e[1],
                e[2]
            );
        }
        for pair in errors.windows(2) {
            for (quantity, (coarse, fine)) in ["flux", "current", "speed"]
                .iter()
                .zip(pair[0].iter().zip(&pair[1]))
            {
                let observed = (coarse / fine).log2();
                println!("{integrator:?} {quantity}: observed order {observed:.2}");
                // Halving the step divides the error by 2^order (to 0.35 in the exponent:
                // the next term of the error expansion at these steps).
                assert!(
                    (observed - order).abs() < 0.35,
                    "{integrator:?} {quantity}: error {coarse:e} -> {fine:e}, observed order {observed}"
                );
            }
        }
    }
}
