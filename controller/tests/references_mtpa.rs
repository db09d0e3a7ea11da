//! References (MTPA current, FEM flux, steady-state voltage) and the encoder signals.

use nalgebra::Vector2;
use rsm_controller::actuation::current_dq_from_abc;
use rsm_controller::references::{ReferenceGenerator, SpeedFilter, electrical_angle_rad};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::mtpa::MtpaTable;

const T_S: f64 = 250e-6;
/// The MTPA table of `config/default.toml` (`controller.references`).
const MTPA_POINTS: usize = 41;
const MTPA_MAX_NM: f64 = 72.21;

fn machine() -> MachineData {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/rsm_fem.json");
    MachineData::load(path).expect("machine data loads")
}

fn generator(data: &MachineData, r_s: f64) -> (ReferenceGenerator, MtpaTable, FemFluxMap) {
    let smooth = FemFluxMap::from_machine_data(data, Interpolation::Hermite);
    let mtpa = MtpaTable::compute(&smooth, 2.0, MTPA_POINTS, MTPA_MAX_NM).expect("MTPA table");
    let bilinear = FemFluxMap::from_machine_data(data, Interpolation::Bilinear);
    (
        ReferenceGenerator::new(mtpa.clone(), bilinear.clone(), r_s),
        mtpa,
        bilinear,
    )
}

/// i_ref is the interpolated MTPA table (checked against an independent search in
/// `mtpa_reference_is_the_interpolated_least_current`), psi_ref the bilinear FEM flux of
/// i_ref, and u_ref makes eq. 3 stationary at the reference with the disturbance estimate.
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
        // Torque of the reference on the bilinear FEM map (eq. 2, with psi_ref): it differs
        // from the table's torque on the Hermite map by the two maps' difference (up to
        // 0.54 N*m at 27 N*m over the table, 0.19 N*m at 14.5 N*m, 0.15 N*m at 58 N*m),
        // not by the table's interpolation, which
        // `mtpa_reference_is_the_interpolated_least_current` bounds to 0.005 N*m there.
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

/// Torque by eq. 2 on `map`, written out: 3/2 n_p (psi_d i_q - psi_q i_d), n_p = 2.
fn torque(map: &FemFluxMap, i: &Vector2<f64>) -> f64 {
    let psi = map.psi_dq_wb(i);
    3.0 * (psi.x * i.y - psi.y * i.x)
}

/// The smallest r in (0, 100 A] with torque(r (cos theta, sin theta)) = `m` (m != 0):
/// marching in 1 A steps to the first sign change, then bisection to f64 resolution.
fn ray_radius(map: &FemFluxMap, m: f64, theta: f64) -> Option<f64> {
    let e = Vector2::new(theta.cos(), theta.sin());
    let excess = |r: f64| m.signum() * (torque(map, &(e * r)) - m);
    let (mut lo, mut hi) = (0.0, 1.0);
    while excess(hi) < 0.0 {
        (lo, hi) = (hi, hi + 1.0);
        if hi > 100.0 {
            return None;
        }
    }
    while hi - lo > 4.0 * f64::EPSILON * hi {
        let mid = 0.5 * (lo + hi);
        if excess(mid) < 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    Some(hi)
}

/// A least current found by [`least_current`].
struct LeastCurrent {
    i: Vector2<f64>,
    /// Bound on |i| - min |i|.
    magnitude_resolution_a: f64,
    /// Bound on the distance to the true minimiser.
    position_resolution_a: f64,
}

/// The least current for torque `m` on `map`, found without the MTPA code (no optimality
/// condition, no derivatives): |i| = r(theta) on the torque contour ([`ray_radius`]) swept
/// over the quarter plane of the branch (i_d >= 0, sign(i_q) = sign(m)) at 0.5 deg, then a
/// golden-section search of r(theta) in the 1 deg bracket of the best sample.
fn least_current(map: &FemFluxMap, m: f64) -> LeastCurrent {
    if m == 0.0 {
        return LeastCurrent {
            i: Vector2::zeros(),
            magnitude_resolution_a: 0.0,
            position_resolution_a: 0.0,
        };
    }
    const SWEEP: usize = 180;
    let step = m.signum() * std::f64::consts::FRAC_PI_2 / SWEEP as f64;
    let r = |theta: f64| ray_radius(map, m, theta).unwrap_or(f64::INFINITY);
    let k_best = (1..SWEEP)
        .map(|k| (k, r(step * k as f64)))
        .fold(
            (0, f64::INFINITY),
            |best, (k, rk)| {
                if rk < best.1 { (k, rk) } else { best }
            },
        )
        .0;
    assert!(
        k_best > 1 && k_best < SWEEP - 1,
        "{m} N*m: the least current is not inside the quarter plane"
    );
    let (mut a, mut b) = (step * (k_best - 1) as f64, step * (k_best + 1) as f64);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut rc, mut rd) = (r(c), r(d));
    for _ in 0..80 {
        if rc < rd {
            (b, d, rd) = (d, c, rc);
            c = b - g * (b - a);
            rc = r(c);
        } else {
            (a, c, rc) = (c, d, rd);
            d = a + g * (b - a);
            rd = r(d);
        }
    }
    let theta = 0.5 * (a + b);
    let r_min = r(theta);
    // r'' at the minimum. Each r carries a rounding error below 16 eps r (the bisection's
    // 4 eps r, and the torque's rounding, about eps m, over dm/dr ~ 2 m / r): within
    // delta = sqrt(2 * 16 eps r / r'') of the minimiser the samples cannot tell the angles
    // apart, so the search ends within delta (plus its final bracket) of it, with |i| at
    // most r'' delta^2 / 2 (plus the rounding) above the minimum.
    let s = 1e-3;
    let r2 = (r(theta + s) - 2.0 * r_min + r(theta - s)) / (s * s);
    assert!(r2 > 0.0, "{m} N*m: r(theta) is not convex at the minimum");
    let noise = 16.0 * f64::EPSILON * r_min;
    let delta = (2.0 * noise / r2).sqrt() + (b - a).abs();
    LeastCurrent {
        i: Vector2::new(theta.cos(), theta.sin()) * r_min,
        magnitude_resolution_a: 0.5 * r2 * delta * delta + noise,
        position_resolution_a: r_min * delta,
    }
}

/// The MTPA current reference against an independent least-current search
/// ([`least_current`]) on the same C1 (Hermite) FEM map, for the table of the default
/// configuration (41 points over ±72.21 N*m, step dm = 3.61 N*m):
///
/// * every table point produces its torque (eq. 2, to 1e-9 of the range) and is the
///   least current for it, to the search's resolution (about 1e-13 A in magnitude and
///   1e-6 A in position: the minimum is flat along the contour);
/// * the reference generator's `i_ref` is the linear interpolation, with the requested
///   torque's weight t, of the least currents searched at the two neighbouring table
///   torques, to the search's position resolution (an interpolation weight off by 1e-4
///   moves it by about 1e-4 A);
/// * the torque of `i_ref` (eq. 2, Hermite map) is the requested torque up to the
///   interpolation remainder along the chord c(s) between those points,
///   `t (1 - t) / 2 max |d^2 m(c(s)) / ds^2|` (the second derivative by finite differences
///   at 63 points along the chord, times 1.25 for its variation between them), plus the
///   position resolution times |grad m|: at most 0.005 N*m at the paper's torques (0.002
///   N*m at 14.5 N*m), 0.02 N*m in the middle of an interval, except within one table step
///   of 0, where i ~ sqrt(m) and the chord from i = 0 leaves up to 0.9 N*m (at 1.8 N*m);
/// * |i_ref| is the least current for the requested torque up to the chord's shortening
///   and the curve's bending: with rho(m) the least-current magnitude (exact to the
///   search's resolution) and phi the angle between the chord's ends, the chord's
///   magnitude is the interpolation of rho less about `t (1 - t) rho phi^2 / 2`, the
///   curve's is less `t (1 - t) dm^2 rho'' / 2` (rho'' by second differences at the table
///   torques, the larger of the interval's two ends, times 1.5 for its variation); not
///   checked within one step of 0 (rho'' unbounded).
///
/// Requested: the paper's torques (±14.5, ±29, ±58 N*m) and the middle of every table
/// interval (t = 1/2, the largest remainder).
#[test]
fn mtpa_reference_is_the_interpolated_least_current() {
    let data = machine();
    let (refs, mtpa, _) = generator(&data, 0.4);
    let smooth = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let intervals = (MTPA_POINTS - 1) as f64;
    let dm = 2.0 * MTPA_MAX_NM / intervals;
    let grid: Vec<f64> = (0..MTPA_POINTS)
        .map(|k| MTPA_MAX_NM * (2.0 * k as f64 - intervals) / intervals)
        .collect();
    let least: Vec<LeastCurrent> = grid.iter().map(|&m| least_current(&smooth, m)).collect();
    // The table points.
    assert_eq!(mtpa.points().len(), MTPA_POINTS);
    let (mut worst_magnitude, mut worst_position) = (0.0f64, 0.0f64);
    for ((p, &m), l) in mtpa.points().iter().zip(&grid).zip(&least) {
        let i = p.i_dq_a();
        assert!(
            (p.torque_nm - m).abs() <= 1e-12 * MTPA_MAX_NM,
            "table torque {} N*m, expected {m} N*m",
            p.torque_nm
        );
        let m_table = torque(&smooth, &i);
        assert!(
            (m_table - m).abs() <= 1e-9 * MTPA_MAX_NM,
            "table point for {m} N*m produces {m_table} N*m"
        );
        let excess = i.norm() - l.i.norm();
        let distance = (i - l.i).norm();
        worst_magnitude = worst_magnitude.max(excess.abs());
        worst_position = worst_position.max(distance);
        assert!(
            excess.abs() <= l.magnitude_resolution_a && distance <= l.position_resolution_a,
            "{m} N*m: table {i:?}, least current {:?}: |i| differs by {excess:e} A \
             (resolution {:e} A), the point by {distance:e} A (resolution {:e} A)",
            l.i,
            l.magnitude_resolution_a,
            l.position_resolution_a
        );
    }
    println!(
        "table points vs the least-current search: |i| within {worst_magnitude:.1e} A, \
         position within {worst_position:.1e} A"
    );
    // Second derivative of rho(m) = |i(m)| at the interior table torques.
    let rho: Vec<f64> = least.iter().map(|l| l.i.norm()).collect();
    let rho2: Vec<f64> = (0..MTPA_POINTS)
        .map(|k| {
            if k == 0 || k == MTPA_POINTS - 1 {
                f64::INFINITY
            } else {
                ((rho[k - 1] - 2.0 * rho[k] + rho[k + 1]) / (dm * dm)).abs()
            }
        })
        .collect();
    let mut requested = vec![14.5, 29.0, 58.0, -14.5, -29.0, -58.0];
    requested.extend(grid.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    for &m in &requested {
        let i_ref = refs.compute(m, 0.0, &Vector2::zeros()).i_ref_dq_a;
        let k = (((m + MTPA_MAX_NM) / dm).floor() as usize).min(MTPA_POINTS - 2);
        let t = (m - grid[k]) / dm;
        let (a, b) = (&least[k], &least[k + 1]);
        // The interpolation of the searched points.
        let chord = a.i * (1.0 - t) + b.i * t;
        let position = a.position_resolution_a.max(b.position_resolution_a);
        assert!(
            (i_ref - chord).norm() <= position,
            "{m} N*m: i_ref {i_ref:?}, interpolated least currents {chord:?} ({:e} A)",
            (i_ref - chord).norm()
        );
        // The torque: the interpolation remainder along the chord.
        let along = |s: f64| torque(&smooth, &(a.i * (1.0 - s) + b.i * s));
        let h = 1.0 / 64.0;
        let curvature = (1..64)
            .map(|n| {
                let s = n as f64 * h;
                ((along(s + h) - 2.0 * along(s) + along(s - h)) / (h * h)).abs()
            })
            .fold(0.0, f64::max);
        let step_a = 1e-4;
        let gradient = Vector2::new(
            torque(&smooth, &(i_ref + Vector2::x() * step_a))
                - torque(&smooth, &(i_ref - Vector2::x() * step_a)),
            torque(&smooth, &(i_ref + Vector2::y() * step_a))
                - torque(&smooth, &(i_ref - Vector2::y() * step_a)),
        ) / (2.0 * step_a);
        let torque_tolerance = 0.5 * t * (1.0 - t) * 1.25 * curvature + gradient.norm() * position;
        let m_ref = torque(&smooth, &i_ref);
        assert!(
            (m_ref - m).abs() <= torque_tolerance,
            "{m} N*m: m(i_ref) = {m_ref} N*m, tolerance {torque_tolerance} N*m"
        );
        // The magnitude: the chord's shortening and the curve's bending.
        let near_zero = grid[k].abs().min(grid[k + 1].abs()) < 0.5 * dm;
        let l = least_current(&smooth, m);
        let excess = i_ref.norm() - l.i.norm();
        let i_tolerance = if near_zero {
            f64::INFINITY
        } else {
            let phi2 = 2.0 * (1.0 - a.i.dot(&b.i) / (rho[k] * rho[k + 1]));
            let bending = 1.5 * dm * dm * rho2[k].max(rho2[k + 1]);
            0.5 * t * (1.0 - t) * (bending + rho[k].max(rho[k + 1]) * phi2)
                + l.magnitude_resolution_a
                + position
        };
        if m.abs() == 14.5 || m.abs() == 29.0 || m.abs() == 58.0 {
            println!(
                "{m:+6.1} N*m: m(i_ref) {:+.1e} N*m (tolerance {torque_tolerance:.1e}), \
                 |i_ref| - least {excess:+.1e} A (tolerance {i_tolerance:.1e})",
                m_ref - m
            );
        }
        assert!(
            excess.abs() <= i_tolerance,
            "{m} N*m: |i_ref| = {} A, least current {} A, tolerance {i_tolerance} A",
            i_ref.norm(),
            l.i.norm()
        );
    }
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
