//! Voltage limits: disk, inverter hexagon, dq safety hexagon (authors-simulation.md §4.4).

mod common;

use std::f64::consts::PI;

use approx::assert_abs_diff_eq;
use common::{Rng, U_DC_V, hexagon_radius_v, polar};
use nalgebra::Vector2;
use rsm_inverter::{
    disk_radius_v, is_in_hexagon, is_in_safety_hexagon_dq, limit_to_hexagon, project_onto_disk,
    safety_hexagon_dq, safety_hexagon_vertices_dq,
};

#[test]
fn disk_radius_is_u_dc_over_sqrt3() {
    for u_dc_v in U_DC_V {
        assert_abs_diff_eq!(
            disk_radius_v(u_dc_v),
            u_dc_v / 3.0_f64.sqrt(),
            epsilon = 1e-12
        );
    }
    for invalid in [f64::NAN, f64::INFINITY, -1.0, 0.0] {
        assert_eq!(disk_radius_v(invalid), 0.0);
    }
}

#[test]
fn disk_projection_keeps_inside_points_and_the_angle_of_outside_points() {
    let mut rng = Rng::new(20);
    for u_dc_v in U_DC_V {
        let radius_v = u_dc_v / 3.0_f64.sqrt();
        for i in 0..20_000 {
            let angle = rng.angle();
            let u = polar(rng.uniform(0.0, 0.999_999) * radius_v, angle);
            assert_eq!(project_onto_disk(&u, u_dc_v), (u, false));

            let length = if i % 2 == 0 {
                radius_v * rng.uniform(1.000_001, 100.0)
            } else {
                1e300
            };
            let (projected, outside) = project_onto_disk(&polar(length, angle), u_dc_v);
            assert!(outside);
            assert_abs_diff_eq!(projected.norm(), radius_v, epsilon = 1e-9);
            assert_abs_diff_eq!(
                projected / projected.norm(),
                polar(1.0, angle),
                epsilon = 1e-12
            );
        }
        let (huge, outside) = project_onto_disk(&Vector2::new(f64::MAX, f64::MAX), u_dc_v);
        assert!(outside);
        assert_abs_diff_eq!(huge, polar(radius_v, PI / 4.0), epsilon = 1e-9);
    }
    for bad in [
        Vector2::new(f64::NAN, 0.0),
        Vector2::new(0.0, f64::INFINITY),
    ] {
        assert_eq!(project_onto_disk(&bad, 556.0), (Vector2::zeros(), true));
    }
    // Invalid u_dc: the disk is the origin.
    assert_eq!(
        project_onto_disk(&Vector2::new(1.0, 1.0), f64::NAN),
        (Vector2::zeros(), true)
    );
}

#[test]
fn hexagon_membership_matches_polar_radius() {
    let mut rng = Rng::new(21);
    for u_dc_v in U_DC_V {
        for _ in 0..20_000 {
            let angle = rng.angle();
            let boundary_v = hexagon_radius_v(angle, u_dc_v);
            let inside = polar(boundary_v * (1.0 - 1e-9), angle);
            let outside = polar(boundary_v * (1.0 + 1e-9), angle);
            assert!(is_in_hexagon(&inside, u_dc_v));
            assert!(!is_in_hexagon(&outside, u_dc_v));
            assert_eq!(limit_to_hexagon(&inside, u_dc_v), (inside, false));
            let (limited, flagged) = limit_to_hexagon(&outside, u_dc_v);
            assert!(flagged);
            assert_abs_diff_eq!(limited, polar(boundary_v, angle), epsilon = 1e-9);
            // The SVM disk lies inside the hexagon.
            let on_disk = polar(disk_radius_v(u_dc_v) * (1.0 - 1e-12), angle);
            assert!(is_in_hexagon(&on_disk, u_dc_v));
        }
    }
    assert!(!is_in_hexagon(&Vector2::new(f64::NAN, 0.0), 556.0));
    assert!(!is_in_hexagon(&Vector2::new(1.0, 0.0), f64::NAN));
    assert!(is_in_hexagon(&Vector2::zeros(), 556.0));
}

#[test]
fn safety_hexagon_facets_are_tangent_to_the_disk() {
    let mut rng = Rng::new(22);
    for u_dc_v in U_DC_V {
        let rho = u_dc_v / 3.0_f64.sqrt();
        let (c_matrix, offsets) = safety_hexagon_dq(u_dc_v);
        for row in 0..6 {
            let normal = Vector2::new(c_matrix[(row, 0)], c_matrix[(row, 1)]);
            // Distance of the facet from the origin.
            assert_abs_diff_eq!(offsets[row] / normal.norm(), rho, epsilon = 1e-12);
            // Facet normals at 30 + 60 k degrees.
            let expected_angle = PI / 6.0 + row as f64 * PI / 3.0;
            assert_abs_diff_eq!(
                normal / normal.norm(),
                polar(1.0, expected_angle),
                epsilon = 1e-15
            );
            // The tangent point is on this facet and strictly inside all others.
            let tangent = normal / normal.norm() * rho;
            let slack = offsets - c_matrix * tangent;
            for other in 0..6 {
                if other == row {
                    assert_abs_diff_eq!(slack[other], 0.0, epsilon = 1e-9);
                } else {
                    assert!(slack[other] > 1.0);
                }
            }
        }
        // Contains the disk.
        for _ in 0..20_000 {
            let u = polar(rho * rng.uniform(0.0, 1.0 - 1e-12), rng.angle());
            assert!(is_in_safety_hexagon_dq(&u, u_dc_v));
        }
    }
}

#[test]
fn safety_hexagon_vertices_and_paper_figures() {
    let (c_matrix, offsets) = safety_hexagon_dq(556.0);
    let vertices = safety_hexagon_vertices_dq(556.0);
    for (k, vertex) in vertices.iter().enumerate() {
        let slack = offsets - c_matrix * vertex;
        for row in 0..6 {
            if row == k || row == (k + 5) % 6 {
                assert_abs_diff_eq!(slack[row], 0.0, epsilon = 1e-9);
            } else {
                assert!(slack[row] > 1.0);
            }
        }
        assert!(!is_in_safety_hexagon_dq(&(vertex * (1.0 + 1e-9)), 556.0));
        assert!(is_in_safety_hexagon_dq(&(vertex * (1.0 - 1e-9)), 556.0));
    }
    // authors-simulation.md §4.4: rho = 321.0 V, vertices (+-370.7, 0), (+-185.3, +-321.0).
    assert_abs_diff_eq!(offsets[1], 321.0, epsilon = 0.05);
    assert_abs_diff_eq!(vertices[0], Vector2::new(370.7, 0.0), epsilon = 0.05);
    assert_abs_diff_eq!(vertices[1], Vector2::new(185.3, 321.0), epsilon = 0.05);
    assert_abs_diff_eq!(vertices[3], Vector2::new(-370.7, 0.0), epsilon = 0.05);
    assert_abs_diff_eq!(vertices[4], Vector2::new(-185.3, -321.0), epsilon = 0.05);
}

#[test]
fn safety_hexagon_membership_matches_polar_radius() {
    // The dq safety hexagon has vertices 2 rho / sqrt3 = 2/3 u_dc at k * 60 deg, the same
    // shape as the inverter hexagon in alpha-beta: check against the polar radius formula.
    let mut rng = Rng::new(23);
    for u_dc_v in U_DC_V {
        for _ in 0..20_000 {
            let angle = rng.angle();
            let boundary_v = hexagon_radius_v(angle, u_dc_v);
            let radius = boundary_v * rng.uniform(0.0, 2.0);
            let u = polar(radius, angle);
            if (radius / boundary_v - 1.0).abs() > 1e-9 {
                assert_eq!(is_in_safety_hexagon_dq(&u, u_dc_v), radius < boundary_v);
            }
        }
    }
}

#[test]
fn safety_hexagon_degenerate_input() {
    assert!(!is_in_safety_hexagon_dq(
        &Vector2::new(f64::NAN, 0.0),
        556.0
    ));
    // Invalid u_dc collapses the hexagon to the origin.
    for invalid in [f64::NAN, f64::NEG_INFINITY, -556.0] {
        let (_, offsets) = safety_hexagon_dq(invalid);
        assert_eq!(offsets, nalgebra::SVector::<f64, 6>::zeros());
        assert!(is_in_safety_hexagon_dq(&Vector2::zeros(), invalid));
        assert!(!is_in_safety_hexagon_dq(&Vector2::new(1e-9, 0.0), invalid));
    }
}
