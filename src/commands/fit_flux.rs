//! `rsm-hil fit-flux`: fit the grey-box flux model (eqs. 4-8) to the FEM flux maps by
//! nonlinear least squares (eq. 9), report it, and optionally write the parameter file the
//! controller configuration points at (`controller.model.flux_fit_file`).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use rsm_machine::fem::MachineData;
use rsm_machine::greybox::fit::PARAMETER_NAMES;
use rsm_machine::greybox::{FitOptions, GreyBoxFile, GreyBoxFit, PMatrixReport, fit_fem};
use serde::Serialize;

/// Grid points per axis of the monotonicity / P-matrix check over the table range.
const CHECK_POINTS_PER_AXIS: usize = 401;

/// Arguments of `rsm-hil fit-flux` (the command's help text is on its variant in `main.rs`).
#[derive(Debug, Args)]
pub struct FitFluxArgs {
    /// Machine data file with the FEM flux maps (a relative path is taken from the working
    /// directory).
    #[arg(long, value_name = "FILE", default_value = "config/rsm_fem.json")]
    pub machine: PathBuf,
    /// Also write the fitted parameters to FILE as TOML (the shipped one is
    /// config/greybox_fit.toml). There is no default: without --write nothing is written.
    #[arg(long, value_name = "FILE")]
    pub write: Option<PathBuf>,
    /// Print only {"theta_d": [..], "theta_q": [..], "rms_error_wb": {"d", "q"},
    /// "max_error_wb": {"d", "q"}} as JSON on stdout (errors in Wb).
    #[arg(long)]
    pub json: bool,
}

/// The `--json` output, exactly these keys.
#[derive(Debug, Serialize)]
struct JsonReport {
    theta_d: [f64; 4],
    theta_q: [f64; 4],
    rms_error_wb: PerAxis,
    max_error_wb: PerAxis,
}

#[derive(Debug, Serialize)]
struct PerAxis {
    d: f64,
    q: f64,
}

/// Runs `rsm-hil fit-flux`.
pub fn run(args: FitFluxArgs) -> anyhow::Result<()> {
    let data = MachineData::load(&args.machine)?;
    let fit = fit_fem(&data.fem, &FitOptions::default())
        .with_context(|| format!("{}: grey-box fit failed", args.machine.display()))?;
    let range_a = table_half_width_a(&data);
    let check = fit.flux.check_p_matrix(range_a, CHECK_POINTS_PER_AXIS);

    if args.json {
        let report = JsonReport {
            theta_d: fit.flux.theta_d,
            theta_q: fit.flux.theta_q,
            rms_error_wb: PerAxis {
                d: fit.d.rms_error_wb,
                q: fit.q.rms_error_wb,
            },
            max_error_wb: PerAxis {
                d: fit.d.max_error_wb,
                q: fit.q.max_error_wb,
            },
        };
        println!(
            "{}",
            serde_json::to_string(&report).context("cannot serialise the fit report")?
        );
    } else {
        print!("{}", text_report(&args.machine, &data, &fit, &check));
    }

    for (axis, f) in [("d", &fit.d), ("q", &fit.q)] {
        if !f.converged {
            bail!(
                "{}: the fit of Psi_{axis} did not converge (relative gradient {:.3e}); nothing written",
                args.machine.display(),
                f.relative_gradient
            );
        }
    }
    if let Err(condition) = fit.flux.check_monotone_signs() {
        bail!(
            "{}: fitted parameters violate {condition}; nothing written",
            args.machine.display()
        );
    }
    if !check.is_p_matrix() {
        bail!(
            "{}: the fitted map's Jacobian is not a P-matrix on the table (min L_dd {:e} H, min L_qq {:e} H, \
             min det {:e} H^2); nothing written",
            args.machine.display(),
            check.min_l_dd_h.0,
            check.min_l_qq_h.0,
            check.min_det_h2.0
        );
    }

    if let Some(path) = &args.write {
        let fitted_from = args.machine.file_name().map_or_else(
            || args.machine.display().to_string(),
            |name| name.to_string_lossy().into_owned(),
        );
        GreyBoxFile::from_fit(&fit, &fitted_from).save(path)?;
        if args.json {
            eprintln!("wrote {}", path.display());
        } else {
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}

/// Largest |current| of the FEM grid, A: the half-width of the checked square.
fn table_half_width_a(data: &MachineData) -> f64 {
    data.fem
        .i_d_a
        .iter()
        .chain(&data.fem.i_q_a)
        .fold(0.0, |m, v| v.abs().max(m))
}

fn text_report(
    machine: &Path,
    data: &MachineData,
    fit: &GreyBoxFit,
    check: &PMatrixReport,
) -> String {
    let mut out = format!(
        "grey-box flux fit (eqs. 4-9) to {}: {} x {} grid (i_q x i_d), each axis independently\n\
         theta = (c0 [Wb*A], c1 [1/A], c2 [H], sigma [A]); bounds c0, c1, c2 >= 0 (monotone in the own current)\n",
        machine.display(),
        data.fem.i_q_a.len(),
        data.fem.i_d_a.len(),
    );
    for (axis, other, f) in [("d", "q", &fit.d), ("q", "d", &fit.q)] {
        let active: Vec<&str> = PARAMETER_NAMES
            .iter()
            .zip(f.active_bounds)
            .filter(|(_, on)| *on)
            .map(|(name, _)| *name)
            .collect();
        out += &format!(
            "theta_{axis} = ({:?}, {:?}, {:?}, {:?})   (sigma: Gaussian width in i_{other})\n\
             \x20 error over the grid: RMS {:.6} Wb, max |error| {:.6} Wb\n\
             \x20 Levenberg-Marquardt: {} iterations (start {} of {}; {} starts reach the best cost), \
             |dS/dtheta| = {:.3e}, max_i |theta_i dS/dtheta_i| / S = {:.3e} ({})\n\
             \x20 active bounds: {}\n",
            f.theta[0],
            f.theta[1],
            f.theta[2],
            f.theta[3],
            f.rms_error_wb,
            f.max_error_wb,
            f.iterations,
            f.start_index + 1,
            f.starts,
            f.starts_at_best,
            f.gradient_norm,
            f.relative_gradient,
            if f.converged {
                "converged"
            } else {
                "NOT converged"
            },
            if active.is_empty() {
                "none (the unconstrained optimum is monotone)".to_owned()
            } else {
                active.join(", ")
            },
        );
    }
    let at = |p: &nalgebra::Vector2<f64>| format!("({}, {}) A", p.x, p.y);
    out += &format!(
        "check on [-{r}, {r}]^2 A, {n} x {n} points: min L_dd = {:.6e} H at {}, min L_qq = {:.6e} H at {}, \
         min det(d psi/d i) = {:.6e} H^2 at {}\n\
         \x20 {}\n",
        check.min_l_dd_h.0,
        at(&check.min_l_dd_h.1),
        check.min_l_qq_h.0,
        at(&check.min_l_qq_h.1),
        check.min_det_h2.0,
        at(&check.min_det_h2.1),
        if check.is_p_matrix() {
            "P-matrix everywhere: psi = Psi(i) has a unique solution on the table (Gale-Nikaido)"
        } else {
            "NOT a P-matrix everywhere"
        },
        r = check.i_max_a,
        n = check.points_per_axis,
    );
    out
}
