//! Two-level SVM (authors-simulation.md §3.1) and the 7-segment pattern.

mod common;

use std::f64::consts::PI;

use approx::assert_abs_diff_eq;
use common::{
    Rng, U_DC_V, all_in_unit_interval, hexagon_radius_v, polar, segments_mean_alpha_beta,
};
use nalgebra::{Matrix2, Vector2, Vector3};
use rsm_inverter::{
    Sector, SvmOutput, SwitchState, abc_from_alpha_beta, alpha_beta_from_switch_state,
    alpha_beta_mean_from_duty, segments_from_duty, svm_from_alpha_beta,
};

/// Random reference inside the hexagon (radius uniform up to the boundary).
fn inside_reference(rng: &mut Rng, u_dc_v: f64) -> Vector2<f64> {
    let angle = rng.angle();
    polar(
        rng.uniform(0.0, 1.0) * hexagon_radius_v(angle, u_dc_v),
        angle,
    )
}

/// The checks every inside-the-hexagon reference must pass.
fn assert_realises(u_ref: &Vector2<f64>, u_dc_v: f64) -> SvmOutput {
    let out = svm_from_alpha_beta(u_ref, u_dc_v);
    assert!(all_in_unit_interval(&out.duty_abc), "{out:?}");
    let mean_v = segments_mean_alpha_beta(&segments_from_duty(&out.duty_abc), u_dc_v);
    assert_abs_diff_eq!(mean_v, *u_ref, epsilon = 1e-9);
    assert_abs_diff_eq!(
        alpha_beta_mean_from_duty(&out.duty_abc, u_dc_v),
        *u_ref,
        epsilon = 1e-9
    );
    assert_abs_diff_eq!(out.u_alpha_beta_v, *u_ref, epsilon = 1e-9);
    out
}

/// Authors' sector rule: 1 + floor(mod(angle, 2 pi) / (pi/3)).
fn authors_sector(u: &Vector2<f64>) -> u8 {
    let angle = u.y.atan2(u.x).rem_euclid(2.0 * PI);
    1 + (angle / (PI / 3.0)).floor() as u8
}

/// Distance of the reference angle from the nearest sector boundary (rad).
fn boundary_distance(u: &Vector2<f64>) -> f64 {
    let within = u.y.atan2(u.x).rem_euclid(PI / 3.0);
    within.min(PI / 3.0 - within)
}

#[test]
fn duties_and_ratios_stay_in_range_inside_and_outside() {
    let mut rng = Rng::new(10);
    for _ in 0..20_000 {
        let u_dc_v = rng.uniform(1.0, 1000.0);
        let angle = rng.angle();
        let radius = rng.uniform(0.0, 3.0) * hexagon_radius_v(angle, u_dc_v);
        let out = svm_from_alpha_beta(&polar(radius, angle), u_dc_v);
        assert!(all_in_unit_interval(&out.duty_abc), "{out:?}");
        let r = out.ratios;
        for ratio in [r.active_p, r.active_q, r.zero] {
            assert!((0.0..=1.0 + 1e-15).contains(&ratio), "{out:?}");
        }
        assert_abs_diff_eq!(r.active_p + r.active_q + r.zero, 1.0, epsilon = 1e-12);
        assert!((1..=6).contains(&out.sector.number()));
    }
}

#[test]
fn pattern_average_equals_reference_inside_hexagon() {
    let mut rng = Rng::new(11);
    for u_dc_v in U_DC_V {
        for _ in 0..20_000 {
            let u_ref = inside_reference(&mut rng, u_dc_v);
            assert_realises(&u_ref, u_dc_v);
        }
        // Points strictly inside are never flagged.
        for _ in 0..1000 {
            let angle = rng.angle();
            let u_ref = polar(0.999 * hexagon_radius_v(angle, u_dc_v), angle);
            assert!(!assert_realises(&u_ref, u_dc_v).limited);
        }
    }
}

#[test]
fn pattern_average_equals_reference_on_sector_boundaries_and_vertices() {
    for u_dc_v in U_DC_V {
        for k in 0..6 {
            let angle = f64::from(k) * PI / 3.0;
            let vertex_v = 2.0 / 3.0 * u_dc_v;
            for fraction in [0.0, 1e-9, 0.1, 0.5, 0.866, 0.99, 0.999_999_999] {
                assert_realises(&polar(fraction * vertex_v, angle), u_dc_v);
            }
            // Reference on the boundary ray at a distance of 1/sqrt(3) u_dc (the disk).
            assert_realises(&polar(u_dc_v / 3.0_f64.sqrt(), angle), u_dc_v);
        }
        // The vertices exactly: the six active switch-state voltages.
        for k in 1..=6 {
            let (v_p, _) = sector_vectors(k);
            let u_ref = alpha_beta_from_switch_state(v_p, u_dc_v);
            let out = assert_realises(&u_ref, u_dc_v);
            let expected = Vector3::new(
                f64::from(u8::from(v_p[0])),
                f64::from(u8::from(v_p[1])),
                f64::from(u8::from(v_p[2])),
            );
            assert_abs_diff_eq!(out.duty_abc, expected, epsilon = 1e-12);
            assert_abs_diff_eq!(out.ratios.zero, 0.0, epsilon = 1e-12);
        }
    }
}

/// Adjacent vectors of sector `k` as listed in authors-simulation.md §3.1.
fn sector_vectors(k: u8) -> (SwitchState, SwitchState) {
    let bits = |s: &str| -> SwitchState {
        let b = s.as_bytes();
        [b[0] == b'1', b[1] == b'1', b[2] == b'1']
    };
    let table = [
        ("100", "110"),
        ("110", "010"),
        ("010", "011"),
        ("011", "001"),
        ("001", "101"),
        ("101", "100"),
    ];
    let (p, q) = table[usize::from(k - 1)];
    (bits(p), bits(q))
}

#[test]
fn active_vector_table_matches_authors() {
    let mut rng = Rng::new(12);
    for k in 1..=6 {
        // A reference in the middle of sector k.
        let u = polar(
            100.0,
            (f64::from(k) - 0.5) * PI / 3.0 + rng.uniform(-0.1, 0.1),
        );
        let sector = Sector::from_alpha_beta(&u);
        assert_eq!(sector.number(), k);
        assert_eq!(sector.active_vectors(), sector_vectors(k));
    }
}

#[test]
fn sector_and_ratios_match_authors_formulas() {
    let mut rng = Rng::new(13);
    let sqrt3 = 3.0_f64.sqrt();
    for u_dc_v in U_DC_V {
        let t_si = Matrix2::new(1.0, -1.0 / sqrt3, 0.0, 2.0 / sqrt3) / (2.0 / 3.0 * u_dc_v);
        for _ in 0..20_000 {
            let u_ref = inside_reference(&mut rng, u_dc_v);
            if boundary_distance(&u_ref) < 1e-9 {
                continue;
            }
            let out = svm_from_alpha_beta(&u_ref, u_dc_v);
            let sector = authors_sector(&u_ref);
            assert_eq!(out.sector.number(), sector, "{u_ref:?}");
            // T_p(-(sec-1) pi/3): rotate back into sector 1.
            let back = -(f64::from(sector) - 1.0) * PI / 3.0;
            let t_p = Matrix2::new(back.cos(), -back.sin(), back.sin(), back.cos());
            let r = t_si * t_p * u_ref;
            assert_abs_diff_eq!(out.ratios.active_p, r.x, epsilon = 1e-12);
            assert_abs_diff_eq!(out.ratios.active_q, r.y, epsilon = 1e-12);
            assert_abs_diff_eq!(out.ratios.zero, 1.0 - r.x - r.y, epsilon = 1e-12);
        }
    }
}

#[test]
fn duties_match_min_max_common_mode_injection() {
    // Centred SVM with equally split zero vectors equals sinusoidal PWM plus the
    // -(max + min)/2 common mode: an independent formula for the duties.
    let mut rng = Rng::new(14);
    for u_dc_v in U_DC_V {
        for _ in 0..20_000 {
            let u_ref = inside_reference(&mut rng, u_dc_v);
            let v = abc_from_alpha_beta(&u_ref);
            let common_mode = 0.5 * (v.max() + v.min());
            let expected = (v - Vector3::repeat(common_mode)) / u_dc_v + Vector3::repeat(0.5);
            let out = svm_from_alpha_beta(&u_ref, u_dc_v);
            assert_abs_diff_eq!(out.duty_abc, expected, epsilon = 1e-12);
        }
    }
}

#[test]
fn seven_segment_pattern_follows_authors_sequence() {
    let mut rng = Rng::new(15);
    for u_dc_v in U_DC_V {
        for _ in 0..5000 {
            let u_ref = inside_reference(&mut rng, u_dc_v);
            let out = svm_from_alpha_beta(&u_ref, u_dc_v);
            let segments = segments_from_duty(&out.duty_abc);
            let r = out.ratios;
            let (v_p, v_q) = out.sector.active_vectors();
            let expected_durations = [
                r.zero / 4.0,
                r.active_p / 2.0,
                r.active_q / 2.0,
                r.zero / 2.0,
                r.active_q / 2.0,
                r.active_p / 2.0,
                r.zero / 4.0,
            ];
            let expected_states = [[false; 3], v_p, v_q, [true; 3], v_q, v_p, [false; 3]];
            // One leg switches per transition, so V_p and V_q swap places in even sectors.
            let order: [usize; 7] = if out.sector.number() % 2 == 1 {
                [0, 1, 2, 3, 4, 5, 6]
            } else {
                [0, 2, 1, 3, 5, 4, 6]
            };
            for (segment, &index) in segments.iter().zip(order.iter()) {
                assert_abs_diff_eq!(
                    segment.duration_ratio,
                    expected_durations[index],
                    epsilon = 1e-12
                );
                if expected_durations[index] > 1e-9 {
                    assert_eq!(segment.state, expected_states[index], "{out:?}");
                }
            }
        }
    }
}

#[test]
fn outside_hexagon_is_limited_radially_onto_boundary() {
    let mut rng = Rng::new(16);
    for u_dc_v in U_DC_V {
        for i in 0..20_000 {
            let angle = rng.angle();
            let boundary_v = hexagon_radius_v(angle, u_dc_v);
            let radius = match i % 4 {
                0 => boundary_v * (1.0 + 1e-6),
                1 => boundary_v * rng.uniform(1.0 + 1e-6, 10.0),
                2 => rng.uniform(1e6, 1e9),
                _ => 1e300,
            };
            let u_ref = polar(radius, angle);
            let out = svm_from_alpha_beta(&u_ref, u_dc_v);
            assert!(out.limited);
            assert!(all_in_unit_interval(&out.duty_abc));
            let u_out = out.u_alpha_beta_v;
            // Same angle, on the boundary (independent polar radius of the hexagon).
            let unit_ref = polar(1.0, angle);
            assert_abs_diff_eq!(u_out / u_out.norm(), unit_ref, epsilon = 1e-12);
            assert_abs_diff_eq!(u_out.norm(), boundary_v, epsilon = 1e-9);
            assert_abs_diff_eq!(out.ratios.zero, 0.0, epsilon = 1e-12);
            let mean_v = segments_mean_alpha_beta(&segments_from_duty(&out.duty_abc), u_dc_v);
            assert_abs_diff_eq!(mean_v, u_out, epsilon = 1e-9);
        }
        // Huge components of both signs (overflow-safe).
        let huge = Vector2::new(f64::MAX, -f64::MAX);
        let out = svm_from_alpha_beta(&huge, u_dc_v);
        assert!(out.limited);
        let expected = polar(hexagon_radius_v(-PI / 4.0, u_dc_v), -PI / 4.0);
        assert_abs_diff_eq!(out.u_alpha_beta_v, expected, epsilon = 1e-9);
    }
}

#[test]
fn sector_boundaries_are_consistent() {
    for u_dc_v in U_DC_V {
        for k in 0..6_u8 {
            let angle = f64::from(k) * PI / 3.0;
            let before = k.checked_sub(1).map_or(6, |s| s + 1);
            let after = k + 1;
            for radius in [1e-6, 1.0, 0.5 * u_dc_v, 0.6 * u_dc_v] {
                let delta = 1e-7;
                let u_before = polar(radius, angle - delta);
                let u_at = polar(radius, angle);
                let u_after = polar(radius, angle + delta);
                let out_before = svm_from_alpha_beta(&u_before, u_dc_v);
                let out_at = svm_from_alpha_beta(&u_at, u_dc_v);
                let out_after = svm_from_alpha_beta(&u_after, u_dc_v);
                assert_eq!(out_before.sector.number(), before);
                assert_eq!(out_after.sector.number(), after);
                let at = out_at.sector.number();
                assert!(at == before || at == after, "k {k} sector {at}");
                // On the boundary only the shared active vector is used: it is V_q of the
                // sector before and V_p of the sector after.
                let vanishing = if at == before {
                    out_at.ratios.active_p
                } else {
                    out_at.ratios.active_q
                };
                assert_abs_diff_eq!(vanishing, 0.0, epsilon = 1e-12);
                // Duties are continuous across the boundary.
                let step = 2.0 * delta * radius / u_dc_v;
                assert_abs_diff_eq!(out_before.duty_abc, out_at.duty_abc, epsilon = step);
                assert_abs_diff_eq!(out_after.duty_abc, out_at.duty_abc, epsilon = step);
            }
        }
        // Exact axes: the boundary angle belongs to the sector starting there.
        let on_alpha = svm_from_alpha_beta(&Vector2::new(100.0, 0.0), u_dc_v);
        assert_eq!(on_alpha.sector.number(), 1);
        let on_minus_alpha = svm_from_alpha_beta(&Vector2::new(-100.0, 0.0), u_dc_v);
        assert_eq!(on_minus_alpha.sector.number(), 4);
    }
}

#[test]
fn zero_and_invalid_input_give_zero_voltage() {
    let zero = svm_from_alpha_beta(&Vector2::zeros(), 556.0);
    assert!(!zero.limited);
    assert_eq!(zero.duty_abc, Vector3::repeat(0.5));
    assert_eq!(zero.ratios.zero, 1.0);
    assert_eq!(zero.sector.number(), 1);

    let cases = [
        (Vector2::new(f64::NAN, 0.0), 556.0),
        (Vector2::new(0.0, f64::NAN), 556.0),
        (Vector2::new(f64::INFINITY, 0.0), 556.0),
        (Vector2::new(1.0, f64::NEG_INFINITY), 556.0),
        (Vector2::new(10.0, 10.0), f64::NAN),
        (Vector2::new(10.0, 10.0), 0.0),
        (Vector2::new(10.0, 10.0), -556.0),
        (Vector2::new(10.0, 10.0), f64::INFINITY),
        (Vector2::zeros(), 0.0),
    ];
    for (u_ref, u_dc_v) in cases {
        let out = svm_from_alpha_beta(&u_ref, u_dc_v);
        assert!(out.limited, "{u_ref:?} {u_dc_v}");
        assert_eq!(out.duty_abc, Vector3::repeat(0.5));
        assert_eq!(out.u_alpha_beta_v, Vector2::zeros());
        assert_eq!(out.ratios.zero, 1.0);
    }
}

#[test]
fn segments_realise_each_duty_exactly() {
    let mut rng = Rng::new(17);
    for _ in 0..20_000 {
        let duty = Vector3::new(
            rng.uniform(0.0, 1.0),
            rng.uniform(0.0, 1.0),
            rng.uniform(0.0, 1.0),
        );
        let segments = segments_from_duty(&duty);
        let total: f64 = segments.iter().map(|s| s.duration_ratio).sum();
        assert_abs_diff_eq!(total, 1.0, epsilon = 1e-12);
        for (leg, &d) in duty.iter().enumerate() {
            let high: f64 = segments
                .iter()
                .filter(|s| s.state[leg])
                .map(|s| s.duration_ratio)
                .sum();
            assert_abs_diff_eq!(high, d, epsilon = 1e-12);
            // Centre-aligned: the leg's high interval is centred in the period.
            let mut t = 0.0;
            let (mut rise, mut fall) = (None, None);
            for s in &segments {
                if s.state[leg] && s.duration_ratio > 0.0 && rise.is_none() {
                    rise = Some(t);
                }
                t += s.duration_ratio;
                if s.state[leg] && s.duration_ratio > 0.0 {
                    fall = Some(t);
                }
            }
            if let (Some(rise), Some(fall)) = (rise, fall) {
                assert_abs_diff_eq!(rise, 0.5 * (1.0 - d), epsilon = 1e-12);
                assert_abs_diff_eq!(fall, 0.5 * (1.0 + d), epsilon = 1e-12);
            }
        }
        // Symmetric, starts and ends in 000, centre 111, one leg switches per transition.
        for i in 0..3 {
            assert_eq!(segments[i], segments[6 - i]);
        }
        assert_eq!(segments[0].state, [false; 3]);
        assert_eq!(segments[3].state, [true; 3]);
        for pair in segments.windows(2) {
            let switched = (0..3)
                .filter(|&x| pair[0].state[x] != pair[1].state[x])
                .count();
            assert_eq!(switched, 1);
        }
        assert!(segments.iter().all(|s| s.duration_ratio >= 0.0));
    }
}

#[test]
fn segments_sanitize_out_of_range_and_nan_duties() {
    let segments = segments_from_duty(&Vector3::new(f64::NAN, 1.5, -0.5));
    // Treated as (0, 1, 0): leg b high all period, a and c low.
    let high_b: f64 = segments
        .iter()
        .filter(|s| s.state[1])
        .map(|s| s.duration_ratio)
        .sum();
    assert_eq!(high_b, 1.0);
    let high_a: f64 = segments
        .iter()
        .filter(|s| s.state[0])
        .map(|s| s.duration_ratio)
        .sum();
    assert_eq!(high_a, 0.0);
    let all_nan = segments_from_duty(&Vector3::repeat(f64::NAN));
    assert_eq!(all_nan[0].duration_ratio, 0.5);
    assert_eq!(all_nan[6].duration_ratio, 0.5);
    assert!(all_nan.iter().all(|s| s.duration_ratio.is_finite()));
}

#[test]
fn switch_state_voltages_follow_eq_12() {
    let u_dc_v = 556.0;
    let sqrt3 = 3.0_f64.sqrt();
    for (k, (v_p, _)) in (1..=6).map(|k| (k, sector_vectors(k))) {
        let u = alpha_beta_from_switch_state(v_p, u_dc_v);
        // Vertex k at (k - 1) * 60 deg with length 2/3 u_dc.
        let expected = polar(2.0 / 3.0 * u_dc_v, (f64::from(k) - 1.0) * PI / 3.0);
        assert_abs_diff_eq!(u, expected, epsilon = 1e-12);
    }
    assert_eq!(
        alpha_beta_from_switch_state([false; 3], u_dc_v),
        Vector2::zeros()
    );
    assert_abs_diff_eq!(
        alpha_beta_from_switch_state([true; 3], u_dc_v),
        Vector2::zeros(),
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(
        alpha_beta_from_switch_state([true, true, false], u_dc_v),
        Vector2::new(u_dc_v / 3.0, u_dc_v / sqrt3),
        epsilon = 1e-12
    );
}
