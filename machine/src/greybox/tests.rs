//! Unit tests of the grey-box model, its derivatives, fit and parameter file.

use nalgebra::{SVector, Vector2};
use num_dual::DualSVec64;

use super::fit::{AxisSample, FitOptions, cost_wb2, fit_axis};
use super::*;

/// Deterministic pseudo-random numbers in [0, 1) (xorshift64*), so the tests need no crate.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    /// Parameters in the range of the RSM's fit, with random signs on c2 so that
    /// non-monotone shapes are covered too.
    fn theta(&mut self) -> [f64; 4] {
        [
            self.uniform(20.0, 200.0),
            self.uniform(0.02, 0.5),
            self.uniform(-0.01, 0.02),
            self.uniform(20.0, 120.0),
        ]
    }
}

fn random_model(rng: &mut Rng) -> GreyBoxFlux {
    GreyBoxFlux {
        theta_d: rng.theta(),
        theta_q: rng.theta(),
    }
}

/// `|a - b| <= tol * max(1, |a|, |b|)`.
fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * 1f64.max(a.abs()).max(b.abs())
}

#[test]
fn current_jacobian_hand_matches_dual_numbers_and_finite_differences() {
    let mut rng = Rng(0x5eed_0001);
    for _ in 0..500 {
        let model = random_model(&mut rng);
        let i = Vector2::new(rng.uniform(-60.0, 60.0), rng.uniform(-60.0, 60.0));
        let (psi, jac) = model.psi_and_jacobian(&i);
        assert_eq!(
            psi,
            model.psi_dq_wb(&i),
            "psi_and_jacobian and psi_dq_wb disagree at {i:?}"
        );

        let (psi_dual, jac_dual) = num_dual::jacobian(
            |x: SVector<DualSVec64<2>, 2>| SVector::from(model.psi_dq_generic(x[0], x[1])),
            &SVector::from([i.x, i.y]),
        );
        let h = 1e-4;
        for r in 0..2 {
            assert!(
                close(psi[r], psi_dual[r], 1e-13),
                "psi[{r}] {} vs dual {} at {i:?}",
                psi[r],
                psi_dual[r]
            );
            for c in 0..2 {
                let mut plus = i;
                let mut minus = i;
                plus[c] += h;
                minus[c] -= h;
                let fd = (model.psi_dq_wb(&plus)[r] - model.psi_dq_wb(&minus)[r]) / (2.0 * h);
                assert!(
                    close(jac[(r, c)], jac_dual[(r, c)], 1e-12),
                    "J[{r},{c}] hand {} vs dual {} at {i:?}, {model:?}",
                    jac[(r, c)],
                    jac_dual[(r, c)]
                );
                // Central differences: truncation ~ h^2 f''' and rounding ~ eps |psi| / h.
                assert!(
                    (jac[(r, c)] - fd).abs() <= 1e-8,
                    "J[{r},{c}] hand {} vs FD {fd} at {i:?}, {model:?}",
                    jac[(r, c)]
                );
            }
        }
    }
}

#[test]
fn parameter_gradient_hand_matches_dual_numbers_and_finite_differences() {
    let mut rng = Rng(0x5eed_0002);
    for _ in 0..500 {
        let theta = rng.theta();
        let (x, y) = (rng.uniform(-60.0, 60.0), rng.uniform(-60.0, 60.0));
        let (psi, grad) = axis_eval_param_gradient(&theta, x, y);
        assert_eq!(
            psi,
            axis_eval(&theta, x, y).psi_wb,
            "value differs from axis_eval"
        );
        let (psi_dual, grad_dual) = num_dual::gradient(
            |t: SVector<DualSVec64<4>, 4>| {
                let theta_t = [t[0], t[1], t[2], t[3]];
                axis_flux(&theta_t, DualSVec64::from_re(x), DualSVec64::from_re(y))
            },
            &SVector::from(theta),
        );
        assert!(close(psi, psi_dual, 1e-13), "psi {psi} vs dual {psi_dual}");
        for p in 0..4 {
            let h = 1e-6 * theta[p].abs().max(1e-3);
            let mut plus = theta;
            let mut minus = theta;
            plus[p] += h;
            minus[p] -= h;
            let fd = (axis_eval(&plus, x, y).psi_wb - axis_eval(&minus, x, y).psi_wb) / (2.0 * h);
            assert!(
                close(grad[p], grad_dual[p], 1e-12),
                "d/d{p}: hand {} vs dual {}",
                grad[p],
                grad_dual[p]
            );
            let tol = 1e-6
                * grad[p]
                    .abs()
                    .max(1e-3 * psi.abs().max(1.0) / theta[p].abs().max(1e-3));
            assert!(
                (grad[p] - fd).abs() <= tol,
                "d/d{p}: hand {} vs FD {fd} (theta {theta:?}, x {x}, y {y})",
                grad[p]
            );
        }
    }
}

#[test]
fn generic_f64_path_equals_hand_path() {
    let mut rng = Rng(0x5eed_0003);
    for _ in 0..200 {
        let model = random_model(&mut rng);
        let i = Vector2::new(rng.uniform(-60.0, 60.0), rng.uniform(-60.0, 60.0));
        let generic = model.psi_dq_generic(i.x, i.y);
        let hand = model.psi_dq_wb(&i);
        assert!(close(generic[0], hand.x, 1e-14) && close(generic[1], hand.y, 1e-14));
    }
}

#[test]
fn model_is_odd_in_its_own_current_and_even_in_the_other() {
    let mut rng = Rng(0x5eed_0004);
    for _ in 0..100 {
        let model = random_model(&mut rng);
        let i = Vector2::new(rng.uniform(-40.0, 40.0), rng.uniform(-40.0, 40.0));
        let psi = model.psi_dq_wb(&i);
        let flip_d = model.psi_dq_wb(&Vector2::new(-i.x, i.y));
        let flip_q = model.psi_dq_wb(&Vector2::new(i.x, -i.y));
        assert!(close(flip_d.x, -psi.x, 1e-15) && close(flip_d.y, psi.y, 1e-15));
        assert!(close(flip_q.x, psi.x, 1e-15) && close(flip_q.y, -psi.y, 1e-15));
    }
}

#[test]
fn sign_conditions_detect_non_monotone_parameters() {
    let good = GreyBoxFlux {
        theta_d: [100.0, 0.1, 0.005, 60.0],
        theta_q: [30.0, 0.05, 0.002, 80.0],
    };
    assert_eq!(good.check_monotone_signs(), Ok(()));
    let cases = [
        ([100.0, 0.1, -0.001, 60.0], "theta_d: c2 >= 0"),
        ([100.0, -0.1, 0.005, 60.0], "theta_d: c0*c1 >= 0"),
        ([100.0, 0.1, 0.005, -60.0], "theta_d: sigma > 0"),
        ([0.0, 0.1, 0.0, 60.0], "theta_d: c0*c1 + c2 > 0"),
    ];
    for (theta_d, expected) in cases {
        assert_eq!(
            GreyBoxFlux { theta_d, ..good }.check_monotone_signs(),
            Err(expected)
        );
    }
    assert_eq!(
        GreyBoxFlux {
            theta_q: [30.0, 0.05, -0.002, 80.0],
            ..good
        }
        .check_monotone_signs(),
        Err("theta_q: c2 >= 0")
    );
    // A negative c2 makes L_dd negative at large |i_d| and large |i_q|: the grid check sees it.
    let bad = GreyBoxFlux {
        theta_d: [100.0, 0.1, -0.005, 30.0],
        ..good
    };
    let report = bad.check_p_matrix(40.0, 81);
    assert!(
        !report.is_p_matrix() && report.min_l_dd_h.0 < 0.0,
        "{report:?}"
    );
}

/// Synthetic data from known parameters on the 21 x 21 grid of the FEM table.
fn synthetic_samples(theta: &[f64; 4]) -> Vec<AxisSample> {
    let axis: Vec<f64> = (0..21).map(|n| -40.0 + 4.0 * n as f64).collect();
    let mut samples = Vec::new();
    for &y in &axis {
        for &x in &axis {
            samples.push(AxisSample {
                i_own_a: x,
                i_other_a: y,
                psi_wb: axis_eval(theta, x, y).psi_wb,
            });
        }
    }
    samples
}

#[test]
fn fit_recovers_known_parameters_from_exact_data() -> Result<(), FitError> {
    for truth in [
        [140.0, 0.12, 0.004, 70.0],
        [25.0, 0.04, 0.001, 45.0],
        [60.0, 0.3, 0.0005, 100.0],
    ] {
        let samples = synthetic_samples(&truth);
        let fit = fit_axis(&samples, &FitOptions::default(), "d")?;
        for p in 0..4 {
            assert!(
                close(fit.theta[p], truth[p], 1e-7),
                "param {p}: fitted {:?} vs truth {truth:?}",
                fit.theta
            );
        }
        assert!(
            fit.rms_error_wb < 1e-10 && fit.max_error_wb < 1e-9,
            "{fit:?}"
        );
        assert_eq!(fit.active_bounds, [false; 4]);
    }
    Ok(())
}

#[test]
fn fit_respects_the_monotonicity_bound_and_reports_it_active() -> Result<(), FitError> {
    // Data from a model with c2 < 0: the unconstrained fit recovers it, the monotone fit
    // must stop at c2 = 0 with that bound reported active and satisfy the KKT conditions.
    let truth = [150.0, 0.1, -0.002, 60.0];
    let samples = synthetic_samples(&truth);
    let free = fit_axis(
        &samples,
        &FitOptions {
            monotone: false,
            ..FitOptions::default()
        },
        "d",
    )?;
    for p in 0..4 {
        assert!(
            close(free.theta[p], truth[p], 1e-7),
            "unconstrained {:?} vs truth {truth:?}",
            free.theta
        );
    }
    let bounded = fit_axis(&samples, &FitOptions::default(), "d")?;
    assert_eq!(bounded.theta[C2], 0.0, "{bounded:?}");
    assert_eq!(bounded.active_bounds, [false, false, true, false]);
    assert!(bounded.converged, "{bounded:?}");
    // KKT: dS/dc2 >= 0 at the bound (increasing c2 cannot lower the cost) ...
    let mut up = bounded.theta;
    up[C2] += 1e-6;
    assert!(cost_wb2(&up, &samples) > bounded.cost_wb2);
    // ... and the free parameters are stationary: perturbations raise the cost.
    for p in [C0, C1, SIGMA] {
        for sign in [-1.0, 1.0] {
            let mut theta = bounded.theta;
            theta[p] *= 1.0 + sign * 1e-5;
            assert!(
                cost_wb2(&theta, &samples) > bounded.cost_wb2,
                "param {p} sign {sign}"
            );
        }
    }
    Ok(())
}

#[test]
fn fit_rejects_bad_samples() {
    let mut samples = synthetic_samples(&[140.0, 0.12, 0.004, 70.0]);
    assert_eq!(
        fit_axis(&samples[..3], &FitOptions::default(), "q"),
        Err(FitError::TooFewSamples {
            axis: "q",
            count: 3
        })
    );
    samples[7].psi_wb = f64::NAN;
    assert_eq!(
        fit_axis(&samples, &FitOptions::default(), "d"),
        Err(FitError::NonFiniteSample {
            axis: "d",
            index: 7
        })
    );
    let zeros = vec![
        AxisSample {
            i_own_a: 1.0,
            i_other_a: 1.0,
            psi_wb: 0.0
        };
        5
    ];
    assert_eq!(
        fit_axis(&zeros, &FitOptions::default(), "d"),
        Err(FitError::DegenerateData { axis: "d" })
    );
}

#[test]
fn grid_samples_follow_the_iq_major_layout() -> Result<(), FitError> {
    let mut tables = crate::fem::FemTables {
        i_d_a: vec![-1.0, 0.0, 2.0],
        i_q_a: vec![-3.0, 5.0],
        psi_d_wb: vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]],
        psi_q_wb: vec![vec![7.0, 8.0, 9.0], vec![10.0, 11.0, 12.0]],
        torque_nm: Vec::new(),
    };
    let (d, q) = fit::grid_samples(&tables)?;
    assert_eq!(
        d[5],
        AxisSample {
            i_own_a: 2.0,
            i_other_a: 5.0,
            psi_wb: 6.0
        }
    );
    assert_eq!(
        q[1],
        AxisSample {
            i_own_a: -3.0,
            i_other_a: 0.0,
            psi_wb: 8.0
        }
    );
    tables.psi_d_wb[1].pop();
    assert_eq!(
        fit::grid_samples(&tables),
        Err(FitError::GridShape {
            rows: 2,
            cols: 2,
            expected_rows: 2,
            expected_cols: 3
        })
    );
    Ok(())
}

mod file_tests {
    use std::path::Path;

    use super::super::file::{GreyBoxFile, GreyBoxFileError};
    use super::GreyBoxFlux;

    const GOOD: &str =
        "theta_d = [140.0, 0.12, 0.004, 70.0]\ntheta_q = [25.0, 0.04, 0.001, 45.0]\n";

    fn parse(text: &str) -> Result<GreyBoxFile, GreyBoxFileError> {
        GreyBoxFile::parse(text, Path::new("dir/fit.toml"))
    }

    fn message(text: &str) -> String {
        match parse(text) {
            Ok(file) => panic!("accepted bad file: {file:?}"),
            Err(err) => err.to_string(),
        }
    }

    #[test]
    fn minimal_file_parses() -> Result<(), GreyBoxFileError> {
        let file = parse(GOOD)?;
        assert_eq!(
            file.flux(),
            GreyBoxFlux {
                theta_d: [140.0, 0.12, 0.004, 70.0],
                theta_q: [25.0, 0.04, 0.001, 45.0]
            }
        );
        assert_eq!(file.fitted_from, None);
        Ok(())
    }

    #[test]
    fn errors_name_the_file_and_the_key() {
        let unknown = message(&format!("{GOOD}theta_x = 1.0\n"));
        assert!(
            unknown.contains("dir/fit.toml") && unknown.contains("theta_x"),
            "{unknown}"
        );
        let missing = message("theta_d = [140.0, 0.12, 0.004, 70.0]\n");
        assert!(
            missing.contains("dir/fit.toml") && missing.contains("theta_q"),
            "{missing}"
        );
        let short = message("theta_d = [140.0, 0.12, 70.0]\ntheta_q = [25.0, 0.04, 0.001, 45.0]\n");
        assert!(
            short.contains("theta_d") && short.contains("length"),
            "{short}"
        );
        let wrong_type = message(&format!("{GOOD}fitted_from = 3\n"));
        assert!(wrong_type.contains("fitted_from"), "{wrong_type}");
        let sigma =
            message("theta_d = [140.0, 0.12, 0.004, 70.0]\ntheta_q = [25.0, 0.04, 0.001, -45.0]\n");
        assert!(
            sigma.contains("`theta_q`") && sigma.contains("sigma > 0"),
            "{sigma}"
        );
        let c2 =
            message("theta_d = [140.0, 0.12, -0.004, 70.0]\ntheta_q = [25.0, 0.04, 0.001, 45.0]\n");
        assert!(c2.contains("`theta_d`") && c2.contains("c2 >= 0"), "{c2}");
        let nan =
            message("theta_d = [140.0, nan, 0.004, 70.0]\ntheta_q = [25.0, 0.04, 0.001, 45.0]\n");
        assert!(
            nan.contains("`theta_d`") && nan.contains("element 1"),
            "{nan}"
        );
        let rms = message(&format!("{GOOD}rms_error_wb_q = -1.0\n"));
        assert!(rms.contains("`rms_error_wb_q`"), "{rms}");
    }

    #[test]
    fn save_then_load_is_bit_exact() -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("rsm-greybox-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("fit.toml");
        let file = GreyBoxFile {
            theta_d: [
                141.234_567_890_123_45,
                0.123_456_789_012_345_67,
                4.5e-3 / 7.0,
                70.0 / 3.0,
            ],
            theta_q: [25.0 / 3.0, 0.04 / 7.0, 1e-17, 45.0 / 11.0],
            rms_error_wb_d: Some(1.0 / 3.0),
            rms_error_wb_q: Some(2.0 / 3.0),
            max_error_wb_d: Some(0.1),
            max_error_wb_q: Some(0.2),
            fitted_from: Some("rsm_fem.json".into()),
        };
        file.save(&path)?;
        assert_eq!(GreyBoxFile::load(&path)?, file);
        file.flux().save(&path)?;
        assert_eq!(
            GreyBoxFile::load(&path)?,
            GreyBoxFile::from_flux(&file.flux())
        );
        assert_eq!(GreyBoxFlux::load(&path)?, file.flux());
        std::fs::remove_dir_all(&dir)?;
        let missing = GreyBoxFlux::load(&dir.join("fit.toml"))
            .map(|_| ())
            .map_err(|e| e.to_string());
        assert!(
            matches!(&missing, Err(m) if m.contains("cannot read") && m.contains("fit.toml")),
            "{missing:?}"
        );
        Ok(())
    }
}
