//! The gain-scheduled PI baseline (authors-simulation §2) against steps computed by hand
//! from the FEM table entries, its anti-windup and its disk projection.

use nalgebra::Vector2;
use rsm_controller::pi::{PiGains, PiLaw, PiSchedule};
use rsm_machine::fem::MachineData;

const T_S: f64 = 250e-6;
const U_DC: f64 = 556.0;

fn machine() -> MachineData {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/rsm_fem.json");
    MachineData::load(path).expect("machine data loads")
}

fn law(data: &MachineData) -> PiLaw {
    let gains = PiGains {
        bandwidth_rad_s: 500.0,
        integral_gain_v_per_a_s: 225.0,
        stator_resistance_ohm: 0.45,
        sampling_time_s: T_S,
    };
    PiLaw::new(PiSchedule::from_machine_data(data), gains)
}

/// Grid index of a current on the FEM axes (-40, -36, ..., 40).
fn node(i_a: f64) -> usize {
    ((i_a + 40.0) / 4.0).round() as usize
}

/// The authors' Ls tables at a grid node, by hand: central differences of the flux table
/// inside, one-sided at the edges; returns (psi_d, psi_q, L_dd, L_dq, L_qd, L_qq).
fn tables_at_node(data: &MachineData, k: usize, j: usize) -> [f64; 6] {
    let pd = |k: usize, j: usize| data.fem.psi_d_wb[k][j];
    let pq = |k: usize, j: usize| data.fem.psi_q_wb[k][j];
    let (jl, jh) = (j.saturating_sub(1), (j + 1).min(20));
    let (kl, kh) = (k.saturating_sub(1), (k + 1).min(20));
    let di_d = 4.0 * (jh - jl) as f64;
    let di_q = 4.0 * (kh - kl) as f64;
    [
        pd(k, j),
        pq(k, j),
        (pd(k, jh) - pd(k, jl)) / di_d,
        (pd(kh, j) - pd(kl, j)) / di_q,
        (pq(k, jh) - pq(k, jl)) / di_d,
        (pq(kh, j) - pq(kl, j)) / di_q,
    ]
}

/// One step of the law of §2.2-2.5 written out by hand in scalars. Returns
/// (u_d, u_q, I_d', I_q', integrated, projected) for the state (I_d, I_q, u_old_d,
/// u_old_q): which branch of the anti-windup (`int_sw` = 1) and of the disk limit was
/// taken.
#[allow(clippy::too_many_arguments)]
fn hand_step(
    t: [f64; 6],
    i: (f64, f64),
    i_ref: (f64, f64),
    omega: f64,
    integral: (f64, f64),
    u_old: (f64, f64),
) -> (f64, f64, f64, f64, bool, bool) {
    let [psi_d, psi_q, l_dd, l_dq, l_qd, l_qq] = t;
    let l_dy = l_dd - l_dq * l_qd / l_qq;
    let l_qy = l_qq - l_dq * l_qd / l_dd;
    let (e_d, e_q) = (i_ref.0 - i.0, i_ref.1 - i.1);
    let u_pi_d = 500.0 * l_dy * e_d + integral.0;
    let u_pi_q = 500.0 * l_qy * e_q + integral.1;
    let int_sw = if u_pi_d * u_pi_d + u_pi_q * u_pi_q > U_DC * U_DC / 3.0 {
        0.0
    } else {
        1.0
    };
    let next_integral = (
        integral.0 + T_S * 225.0 * e_d * int_sw,
        integral.1 + T_S * 225.0 * e_q * int_sw,
    );
    // omega J psi = omega (-psi_q, psi_d)
    let (emf_d, emf_q) = (-omega * psi_q, omega * psi_d);
    let inner_d = u_old.0 - 0.45 * i.0 - emf_d;
    let inner_q = u_old.1 - 0.45 * i.1 - emf_q;
    // Ys = [0, -L_dq/L_qq; -L_qd/L_dd, 0]; u_ff = emf - Ys inner
    let u_ff_d = emf_d + l_dq / l_qq * inner_q;
    let u_ff_q = emf_q + l_qd / l_dd * inner_d;
    let (mut u_d, mut u_q) = (u_ff_d + u_pi_d, u_ff_q + u_pi_q);
    let radius = U_DC / 3f64.sqrt();
    let norm = (u_d * u_d + u_q * u_q).sqrt();
    let projected = norm > radius;
    if projected {
        u_d *= radius / norm;
        u_q *= radius / norm;
    }
    (
        u_d,
        u_q,
        next_integral.0,
        next_integral.1,
        int_sw == 1.0,
        projected,
    )
}

fn assert_close(what: &str, got: f64, want: f64) {
    let tol = 1e-9 * want.abs().max(1.0);
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, by hand {want}"
    );
}

/// Five consecutive samples from a given state: two at grid nodes, one in the middle of a
/// cell (bilinear interpolation of the Ls tables = the mean of the four corner values), one
/// with a far reference, and one after it (whose feed-forward reads the projected output);
/// between them they take both branches of the anti-windup and both of the disk limit,
/// each checked against the hand computation.
#[test]
fn matches_hand_computed_steps() {
    let data = machine();
    let mut pi = law(&data);
    let integral = (10.0, -20.0);
    let u_old = (-100.0, 250.0);
    pi.set_state(
        Vector2::new(integral.0, integral.1),
        Vector2::new(u_old.0, u_old.1),
    );
    let omega = 314.0;
    let i_ref = (17.5, 30.0);

    // Sample 1 at the node (16, 32) A.
    let i1 = (16.0, 32.0);
    let t1 = tables_at_node(&data, node(i1.1), node(i1.0));
    let want1 = hand_step(t1, i1, i_ref, omega, integral, u_old);
    let out1 = pi.step(
        &Vector2::new(i1.0, i1.1),
        &Vector2::new(i_ref.0, i_ref.1),
        omega,
        U_DC,
    );
    assert_close("sample 1 u_d", out1.u_dq_v.x, want1.0);
    assert_close("sample 1 u_q", out1.u_dq_v.y, want1.1);
    assert_close("sample 1 I_d", pi.integral_dq_v().x, want1.2);
    assert_close("sample 1 I_q", pi.integral_dq_v().y, want1.3);
    assert!(out1.integrating);

    // Sample 2 at the node (12, 36) A; u_old is sample 1's output.
    let i2 = (12.0, 36.0);
    let t2 = tables_at_node(&data, node(i2.1), node(i2.0));
    let want2 = hand_step(t2, i2, i_ref, omega, (want1.2, want1.3), (want1.0, want1.1));
    let out2 = pi.step(
        &Vector2::new(i2.0, i2.1),
        &Vector2::new(i_ref.0, i_ref.1),
        omega,
        U_DC,
    );
    assert_close("sample 2 u_d", out2.u_dq_v.x, want2.0);
    assert_close("sample 2 u_q", out2.u_dq_v.y, want2.1);
    assert_close("sample 2 I_d", pi.integral_dq_v().x, want2.2);
    assert_close("sample 2 I_q", pi.integral_dq_v().y, want2.3);

    // Sample 3 at the centre of the cell [12, 16] x [32, 36] A.
    let i3 = (14.0, 34.0);
    let corners =
        [(18, 13), (18, 14), (19, 13), (19, 14)].map(|(k, j)| tables_at_node(&data, k, j));
    let mut t3 = [0.0; 6];
    for c in corners {
        for (acc, value) in t3.iter_mut().zip(c) {
            *acc += 0.25 * value;
        }
    }
    let want3 = hand_step(t3, i3, i_ref, omega, (want2.2, want2.3), (want2.0, want2.1));
    let out3 = pi.step(
        &Vector2::new(i3.0, i3.1),
        &Vector2::new(i_ref.0, i_ref.1),
        omega,
        U_DC,
    );
    assert_close("sample 3 u_d", out3.u_dq_v.x, want3.0);
    assert_close("sample 3 u_q", out3.u_dq_v.y, want3.1);
    assert_close("sample 3 I_d", pi.integral_dq_v().x, want3.2);
    assert_close("sample 3 I_q", pi.integral_dq_v().y, want3.3);
    assert_eq!(pi.previous_output_dq_v(), out3.u_dq_v);

    // Sample 4 at the node (16, 32) A again, the reference far away: the PI part leaves the
    // disk (integrator held) and the output is projected.
    let i_far = (-40.0, 40.0);
    let want4 = hand_step(t1, i1, i_far, omega, (want3.2, want3.3), (want3.0, want3.1));
    let out4 = pi.step(
        &Vector2::new(i1.0, i1.1),
        &Vector2::new(i_far.0, i_far.1),
        omega,
        U_DC,
    );
    assert_close("sample 4 u_d", out4.u_dq_v.x, want4.0);
    assert_close("sample 4 u_q", out4.u_dq_v.y, want4.1);
    assert_close("sample 4 I_d", pi.integral_dq_v().x, want4.2);
    assert_close("sample 4 I_q", pi.integral_dq_v().y, want4.3);

    // Sample 5 back at the cell centre: its feed-forward uses the projected output of
    // sample 4 as u_old (the saturated output, not u_ff + u_PI).
    let want5 = hand_step(t3, i3, i_ref, omega, (want4.2, want4.3), (want4.0, want4.1));
    let out5 = pi.step(
        &Vector2::new(i3.0, i3.1),
        &Vector2::new(i_ref.0, i_ref.1),
        omega,
        U_DC,
    );
    assert_close("sample 5 u_d", out5.u_dq_v.x, want5.0);
    assert_close("sample 5 u_q", out5.u_dq_v.y, want5.1);
    assert_close("sample 5 I_d", pi.integral_dq_v().x, want5.2);
    assert_close("sample 5 I_q", pi.integral_dq_v().y, want5.3);

    // The law takes the hand computation's branches, and the samples take each branch
    // of both limits: integrating and held (anti-windup), inside the disk and projected.
    let branches = [
        (out1, want1),
        (out2, want2),
        (out3, want3),
        (out4, want4),
        (out5, want5),
    ]
    .map(|(out, want)| {
        assert_eq!((out.integrating, out.saturated), (want.4, want.5));
        (want.4, want.5)
    });
    println!("hand-computed samples (integrating, projected): {branches:?}");
    for (name, taken) in [
        ("integrating", branches.iter().any(|b| b.0)),
        ("integrator held", branches.iter().any(|b| !b.0)),
        ("inside the disk", branches.iter().any(|b| !b.1)),
        ("projected onto the disk", branches.iter().any(|b| b.1)),
    ] {
        assert!(taken, "no hand-computed sample takes the branch: {name}");
    }
}

/// Beyond the table the scheduling clips the current to ±40 A: flux and inductances are
/// the corner values (one-sided differences there), while the error and the resistive term
/// use the measured current.
#[test]
fn scheduling_clips_at_the_table_edge() {
    let data = machine();
    let schedule = PiSchedule::from_machine_data(&data);
    let (psi, l) = schedule.evaluate(&Vector2::new(47.0, -55.0));
    let t = tables_at_node(&data, 0, 20);
    assert_eq!((psi.x, psi.y), (t[0], t[1]));
    let got = [l[(0, 0)], l[(0, 1)], l[(1, 0)], l[(1, 1)]];
    for (g, w) in got.iter().zip(&t[2..]) {
        assert_close("clipped inductance", *g, *w);
    }

    let mut pi = law(&data);
    let i = (47.0, -55.0);
    let want = hand_step(t, i, (40.0, -40.0), 100.0, (0.0, 0.0), (0.0, 0.0));
    let out = pi.step(
        &Vector2::new(i.0, i.1),
        &Vector2::new(40.0, -40.0),
        100.0,
        U_DC,
    );
    assert_close("u_d", out.u_dq_v.x, want.0);
    assert_close("u_q", out.u_dq_v.y, want.1);
}

/// Conditional integration: while |u_PI|^2 > u_dc^2/3 the integrator holds (both axes),
/// and it integrates again once the PI part is back inside.
#[test]
fn anti_windup_freezes_the_integrator_when_the_pi_part_saturates() {
    let data = machine();
    let mut pi = law(&data);
    let i = Vector2::new(0.0, 0.0);
    let far = Vector2::new(40.0, -40.0);
    pi.set_state(Vector2::new(5.0, -3.0), Vector2::zeros());
    for _ in 0..10 {
        let out = pi.step(&i, &far, 300.0, U_DC);
        assert!(out.u_pi_dq_v.norm_squared() > U_DC * U_DC / 3.0);
        assert!(!out.integrating);
        assert_eq!(pi.integral_dq_v(), Vector2::new(5.0, -3.0));
    }
    let near = Vector2::new(0.5, -0.5);
    let out = pi.step(&i, &near, 300.0, U_DC);
    assert!(out.integrating);
    let expected = Vector2::new(5.0, -3.0) + near * (T_S * 225.0);
    assert!((pi.integral_dq_v() - expected).amax() < 1e-12);
}

/// The disk projection is radial: the saturated output has the angle of u_ff + u_PI and
/// the disk's radius; inside the disk the output is u_ff + u_PI itself (both branches
/// taken: two cases outside the disk, one inside).
#[test]
fn projection_keeps_the_angle() {
    let data = machine();
    let mut pi = law(&data);
    let i = Vector2::new(8.0, 20.0);
    let mut saturated = Vec::new();
    for (i_ref, omega) in [
        ((30.0, -30.0), 300.0),
        ((-40.0, 40.0), -330.0),
        ((8.5, 20.5), 10.0),
    ] {
        let out = pi.step(&i, &Vector2::new(i_ref.0, i_ref.1), omega, U_DC);
        saturated.push(out.saturated);
        let unsaturated = out.u_ff_dq_v + out.u_pi_dq_v;
        let radius = U_DC / 3f64.sqrt();
        if out.saturated {
            assert!(unsaturated.norm() > radius);
            assert!((out.u_dq_v.norm() - radius).abs() < 1e-9);
            let cross = unsaturated.x * out.u_dq_v.y - unsaturated.y * out.u_dq_v.x;
            assert!(
                cross.abs() < 1e-9 * unsaturated.norm() * radius,
                "angle changed"
            );
            assert!(unsaturated.dot(&out.u_dq_v) > 0.0);
        } else {
            assert_eq!(out.u_dq_v, unsaturated);
        }
    }
    // Both branches are checked: the first two cases saturate, the third does not.
    assert_eq!(saturated, [true, true, false]);
    let mut pi = law(&data);
    assert!(
        pi.step(&i, &Vector2::new(30.0, -30.0), 300.0, U_DC)
            .saturated
    );
}
