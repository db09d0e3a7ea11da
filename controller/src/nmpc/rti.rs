//! The real-time iteration for eq. 14: [`RtiSolver`].

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use rsm_inverter::{disk_radius_v, project_onto_disk, safety_hexagon_dq};
use rsm_machine::greybox::GreyBoxFlux;

use super::condensing::{Condenser, LinearStage, StageCosts};
use super::ocp::{OcpWeights, disk_curvature, disk_gradient, disk_offset};
use super::riccati::dare;
use super::{
    NmpcError, NmpcParams, NmpcReferences, NmpcSettings, PrepareError, PrepareStatus, RtiOutput,
    RtiStatus, TerminalWeight,
};
use crate::collocation::{CollocationError, Gl2Integrator, StepInputs};
use crate::qp::{ActiveSetQp, QpStatus};

/// Rows of the hexagon per stage.
const HEXAGON_ROWS: usize = 6;

/// The RTI solver of eq. 14 with preallocated workspaces: neither [`RtiSolver::feedback`]
/// nor [`RtiSolver::prepare`] allocates.
///
/// Call order per sample: `feedback` (send its voltage at once), then `prepare`.
/// [`RtiSolver::new`] prepares the first sample from the zero trajectory.
#[derive(Debug, Clone)]
pub struct RtiSolver {
    settings: NmpcSettings,
    flux: GreyBoxFlux,
    integrator: Gl2Integrator,
    weights: OcpWeights,
    /// Shift of the iterate per sample, in shooting intervals (`T_s / dt`).
    shift_intervals: f64,
    rows_per_stage: usize,
    // The iterate.
    psi: Vec<Vector2<f64>>,
    u: Vec<Vector2<f64>>,
    mu: Vec<f64>,
    i_warm: Vec<Vector2<f64>>,
    // The linearisation at the (shifted) iterate and the parameters it used.
    stages: Vec<LinearStage>,
    d_omega: Vec<Vector2<f64>>,
    lin_params: NmpcParams,
    prepared: bool,
    // The condensed QP.
    condenser: Condenser,
    h: DMatrix<f64>,
    g: DVector<f64>,
    a: DMatrix<f64>,
    b: DVector<f64>,
    qp: ActiveSetQp,
    // Feedback scratch.
    defects: Vec<Vector2<f64>>,
    state_gradient: Vec<Vector2<f64>>,
    control_gradient: Vec<Vector2<f64>>,
    control_weight: Vec<f64>,
    dpsi: Vec<Vector2<f64>>,
    last_output: Vector2<f64>,
}

impl RtiSolver {
    /// Builds the solver for the grey-box model `flux_model` with stator resistance
    /// `r_s_ohm`: the GL2 integrator of step `T_h/N`, the terminal weight (the LQR at the
    /// origin if so configured), all workspaces, and the first preparation (zero
    /// trajectory, zero speed and disturbance). The settings are in range by construction
    /// ([`NmpcSettings`]).
    pub fn new(
        settings: &NmpcSettings,
        flux_model: GreyBoxFlux,
        r_s_ohm: f64,
    ) -> Result<Self, NmpcError> {
        let n = settings.shooting_intervals;
        let dt = settings.interval_s();
        let integrator = Gl2Integrator::new(dt, r_s_ohm, settings.newton)?;
        let terminal = match settings.terminal {
            TerminalWeight::Explicit(w) => Matrix2::identity() * w,
            TerminalWeight::Lqr => lqr_terminal_weight(&integrator, &flux_model, settings, dt)?,
        };
        let weights = OcpWeights::new(
            dt,
            settings.stage_weight_flux,
            settings.stage_weight_voltage,
            terminal,
        );
        let rows_per_stage = usize::from(settings.disk_constraint)
            + if settings.safety_hexagon {
                HEXAGON_ROWS
            } else {
                0
            };
        let m = rows_per_stage * n;
        let mut a = DMatrix::zeros(m, 2 * n);
        if settings.safety_hexagon {
            // The hexagon's rows do not depend on the iterate (only its offsets do).
            let (c_hex, _) = safety_hexagon_dq(1.0);
            let first = usize::from(settings.disk_constraint);
            for k in 0..n {
                for f in 0..HEXAGON_ROWS {
                    let row = k * rows_per_stage + first + f;
                    a[(row, 2 * k)] = c_hex[(f, 0)];
                    a[(row, 2 * k + 1)] = c_hex[(f, 1)];
                }
            }
        }
        let zero_params = NmpcParams {
            omega_el_rad_s: 0.0,
            v_dq_v: Vector2::zeros(),
            u_dc_v: 0.0,
        };
        let mut solver = Self {
            settings: *settings,
            flux: flux_model,
            integrator,
            weights,
            shift_intervals: settings.sample_period_s / dt,
            rows_per_stage,
            psi: vec![Vector2::zeros(); n + 1],
            u: vec![Vector2::zeros(); n],
            mu: vec![0.0; n],
            i_warm: vec![Vector2::zeros(); n],
            stages: vec![LinearStage::zero(); n],
            d_omega: vec![Vector2::zeros(); n],
            lin_params: zero_params,
            prepared: false,
            condenser: Condenser::new(n),
            h: DMatrix::zeros(2 * n, 2 * n),
            g: DVector::zeros(2 * n),
            a,
            b: DVector::zeros(m),
            qp: ActiveSetQp::new(2 * n, m, settings.qp)?,
            defects: vec![Vector2::zeros(); n],
            state_gradient: vec![Vector2::zeros(); n + 1],
            control_gradient: vec![Vector2::zeros(); n],
            control_weight: vec![0.0; n],
            dpsi: vec![Vector2::zeros(); n + 1],
            last_output: Vector2::zeros(),
        };
        if let PrepareStatus::Failed(e) = solver.prepare_linearisation() {
            return Err(NmpcError::Prepare(e));
        }
        Ok(solver)
    }

    /// The settings.
    pub fn settings(&self) -> &NmpcSettings {
        &self.settings
    }

    /// The QP weights (stage weights with the `T_h/N` factor, `W_N`).
    pub fn weights(&self) -> &OcpWeights {
        &self.weights
    }

    /// The terminal weight `W_N` in 1/Wb^2.
    pub fn terminal_weight(&self) -> Matrix2<f64> {
        self.weights.terminal
    }

    /// The flux iterate `psi_bar_0..psi_bar_N` (Wb).
    pub fn psi_trajectory(&self) -> &[Vector2<f64>] {
        &self.psi
    }

    /// The control iterate `u_bar_0..u_bar_{N-1}` (V).
    pub fn u_trajectory(&self) -> &[Vector2<f64>] {
        &self.u
    }

    /// The disk multipliers `mu_0..mu_{N-1}` of the iterate (1/V^2, cost units).
    pub fn disk_multipliers(&self) -> &[f64] {
        &self.mu
    }

    /// The linearised dynamics of the last preparation.
    pub fn linearisation(&self) -> &[LinearStage] {
        &self.stages
    }

    /// The condensed QP of the last feedback, `min 1/2 w'Hw + g'w s.t. A w <= b` in the
    /// control increments `w` (`H` and `A` from the preparation, `g` and `b` from the
    /// feedback). Rows per stage: the linearised disk (if enabled), then the 6 hexagon
    /// facets (if enabled).
    pub fn condensed_qp(&self) -> (&DMatrix<f64>, &DVector<f64>, &DMatrix<f64>, &DVector<f64>) {
        (&self.h, &self.g, &self.a, &self.b)
    }

    /// The QP solver (last solution, multipliers, iterations).
    pub fn qp(&self) -> &ActiveSetQp {
        &self.qp
    }

    /// The voltage of the last feedback (V).
    pub fn last_output(&self) -> Vector2<f64> {
        self.last_output
    }

    /// Resets the iterate to the constant flux `psi_dq_wb` and control `u_dq_v` (zero
    /// multipliers, cold QP start), linearises it with `params` and prepares. For a start
    /// from a known state; the initial output memory becomes `u_dq_v`.
    pub fn reset(
        &mut self,
        psi_dq_wb: &Vector2<f64>,
        u_dq_v: &Vector2<f64>,
        params: &NmpcParams,
    ) -> PrepareStatus {
        self.lin_params = *params;
        self.last_output = *u_dq_v;
        self.psi.fill(*psi_dq_wb);
        self.u.fill(*u_dq_v);
        self.mu.fill(0.0);
        self.i_warm.fill(Vector2::zeros());
        self.qp.clear_warm_start();
        self.prepare_linearisation()
    }

    /// RTI feedback: insert the state estimate `psi_est_dq_wb`, the sample's parameters and
    /// references (only an affine update of the condensed gradient and of the constraint
    /// offsets), solve the QP, take the full SQP step and return `u_0`.
    ///
    /// Parameters differing from those of the linearisation enter to first order: `v`
    /// through `d psi_next/d v = B`, `omega` through `d psi_next/d omega`; `u_dc` and the
    /// references exactly. On failure the output is the previous voltage projected onto
    /// the disk and the iterate is kept. A successful feedback consumes the preparation: a
    /// second feedback without [`RtiSolver::prepare`] in between returns the safe output
    /// with [`RtiStatus::NotPrepared`].
    pub fn feedback(
        &mut self,
        psi_est_dq_wb: &Vector2<f64>,
        params: &NmpcParams,
        refs: &NmpcReferences,
    ) -> RtiOutput {
        let finite = psi_est_dq_wb.iter().all(|v| v.is_finite())
            && params.omega_el_rad_s.is_finite()
            && params.v_dq_v.iter().all(|v| v.is_finite())
            && params.u_dc_v.is_finite()
            && refs.psi_ref_dq_wb.iter().all(|v| v.is_finite())
            && refs.u_ref_dq_v.iter().all(|v| v.is_finite());
        if !finite {
            return self.safe_output(params.u_dc_v, RtiStatus::InvalidInput, 0);
        }
        // The next preparation linearises with this sample's parameters.
        let lin = self.lin_params;
        self.lin_params = *params;
        if !self.prepared {
            return self.safe_output(params.u_dc_v, RtiStatus::NotPrepared, 0);
        }
        let n = self.settings.shooting_intervals;
        let dv = params.v_dq_v - lin.v_dq_v;
        let domega = params.omega_el_rad_s - lin.omega_el_rad_s;
        for k in 0..n {
            let s = &self.stages[k];
            self.defects[k] = s.c + s.b * dv + self.d_omega[k] * domega;
        }
        let psi_ref = refs.psi_ref_dq_wb;
        for k in 1..n {
            self.state_gradient[k] = (self.psi[k] - psi_ref) * self.weights.flux;
        }
        self.state_gradient[n] = self.weights.terminal * (self.psi[n] - psi_ref);
        for k in 0..n {
            self.control_gradient[k] = (self.u[k] - refs.u_ref_dq_v) * self.weights.voltage;
        }
        let x0 = psi_est_dq_wb - self.psi[0];
        let costs = StageCosts {
            flux_weight: self.weights.flux,
            terminal: &self.weights.terminal,
        };
        self.condenser.gradient(
            &self.stages,
            &self.defects,
            &costs,
            &x0,
            &self.state_gradient,
            &self.control_gradient,
            &mut self.g,
        );
        self.constraint_offsets(params.u_dc_v);
        let status = self.qp.solve_prepared(&self.g, &self.b, true);
        let iterations = self.qp.iterations();
        match status {
            QpStatus::Optimal => {}
            QpStatus::Infeasible => {
                return self.safe_output(params.u_dc_v, RtiStatus::QpInfeasible, iterations);
            }
            QpStatus::IterationLimit => {
                return self.safe_output(params.u_dc_v, RtiStatus::QpIterationLimit, iterations);
            }
            QpStatus::InvalidInput => {
                return self.safe_output(params.u_dc_v, RtiStatus::InvalidInput, iterations);
            }
        }
        // Full SQP step on the primal and dual iterate.
        let w = self.qp.x();
        self.condenser
            .expand(&self.stages, &self.defects, &x0, w, &mut self.dpsi);
        for k in 0..n {
            self.u[k] += Vector2::new(w[2 * k], w[2 * k + 1]);
        }
        for (p, d) in self.psi.iter_mut().zip(&self.dpsi) {
            *p += d;
        }
        self.psi[0] = *psi_est_dq_wb;
        if self.settings.disk_constraint {
            let lambda = self.qp.multipliers();
            for k in 0..n {
                self.mu[k] = lambda[k * self.rows_per_stage];
            }
        }
        if self.settings.safety_hexagon {
            self.u[0] = into_safety_hexagon(&self.u[0], params.u_dc_v);
        }
        self.last_output = self.u[0];
        // The linearisation belongs to the iterate before this step: the next feedback
        // needs a new preparation.
        self.prepared = false;
        RtiOutput {
            u_dq_v: self.u[0],
            status: RtiStatus::Solved,
            qp_iterations: iterations,
        }
    }

    /// RTI preparation (after the actuation is sent): shift the iterate by one sampling
    /// period, linearise it with the last feedback's parameters, build and factorise the
    /// condensed Hessian and the constraint rows.
    pub fn prepare(&mut self) -> PrepareStatus {
        self.shift();
        self.prepare_linearisation()
    }

    /// [`RtiSolver::prepare`] linearising with `params` (a prediction of the next sample's
    /// speed and disturbance) instead of the last feedback's parameters.
    pub fn prepare_with(&mut self, params: &NmpcParams) -> PrepareStatus {
        self.lin_params = *params;
        self.prepare()
    }

    fn prepare_linearisation(&mut self) -> PrepareStatus {
        self.prepared = false;
        let mut status = PrepareStatus::Ready;
        if let Err(first) = self.linearise() {
            // Restart from a constant-flux, constant-control trajectory.
            let psi0 = self.psi[0];
            self.psi.fill(psi0);
            self.u.fill(self.last_output);
            self.mu.fill(0.0);
            self.i_warm.fill(Vector2::zeros());
            self.qp.clear_warm_start();
            match self.linearise() {
                Ok(()) => status = PrepareStatus::ReadyAfterReset(first),
                Err(e) => return PrepareStatus::Failed(PrepareError::Collocation(e)),
            }
        }
        if let Err(e) = self.build_qp() {
            return PrepareStatus::Failed(e);
        }
        self.prepared = true;
        status
    }

    /// Moves the iterate forward by `T_s`: node `k` takes the flux interpolated linearly at
    /// `t_k + T_s` and the control (multiplier, collocation warm start) of the interval
    /// containing `t_k + T_s`, both clamped at the horizon's end.
    fn shift(&mut self) {
        let s = self.shift_intervals;
        if s <= 0.0 {
            return;
        }
        let n = self.settings.shooting_intervals;
        for k in 0..=n {
            let pos = (k as f64 + s).min(n as f64);
            let j = (pos.floor() as usize).min(n);
            self.psi[k] = if j >= n {
                self.psi[n]
            } else {
                let frac = pos - j as f64;
                self.psi[j] + (self.psi[j + 1] - self.psi[j]) * frac
            };
        }
        for k in 0..n {
            let j = ((k as f64 + s).floor() as usize).min(n - 1);
            self.u[k] = self.u[j];
            self.mu[k] = self.mu[j];
            self.i_warm[k] = self.i_warm[j];
        }
    }

    /// One GL2 step per interval at the iterate: `A_k`, `B_k`, defects, `d/d omega`.
    fn linearise(&mut self) -> Result<(), CollocationError> {
        let n = self.settings.shooting_intervals;
        for k in 0..n {
            let inputs = StepInputs {
                psi_dq_wb: self.psi[k],
                u_dq_v: self.u[k],
                v_dq_v: self.lin_params.v_dq_v,
                omega_el_rad_s: self.lin_params.omega_el_rad_s,
            };
            let step = self.integrator.step(&self.flux, &inputs, &self.i_warm[k])?;
            self.stages[k] = LinearStage {
                a: step.d_psi_next_d_psi,
                b: step.d_psi_next_d_u,
                c: step.psi_next_dq_wb - self.psi[k + 1],
            };
            self.d_omega[k] = step.d_psi_next_d_omega;
            self.i_warm[k] = step.i_stage_dq_a;
        }
        Ok(())
    }

    /// Condensed Hessian (Gauss-Newton plus the disk's `2 mu I`), its factorisation, and the
    /// constraint rows (disk rows `2 u_bar_k'`, hexagon rows `C`) handed to the QP solver.
    fn build_qp(&mut self) -> Result<(), PrepareError> {
        let n = self.settings.shooting_intervals;
        for k in 0..n {
            let curvature = if self.settings.disk_constraint {
                disk_curvature(self.mu[k])
            } else {
                0.0
            };
            self.control_weight[k] = self.weights.voltage + curvature;
        }
        let costs = StageCosts {
            flux_weight: self.weights.flux,
            terminal: &self.weights.terminal,
        };
        self.condenser
            .hessian(&self.stages, &costs, &self.control_weight, &mut self.h);
        self.qp.set_hessian(&self.h)?;
        if self.settings.disk_constraint {
            for k in 0..n {
                let row = k * self.rows_per_stage;
                let grad = disk_gradient(&self.u[k]);
                self.a[(row, 2 * k)] = grad.x;
                self.a[(row, 2 * k + 1)] = grad.y;
            }
        }
        self.qp.set_constraints(&self.a)?;
        Ok(())
    }

    /// Offsets of the linearised disk and of the hexagon for the measured `u_dc_v`.
    fn constraint_offsets(&mut self, u_dc_v: f64) {
        let radius_v = disk_radius_v(u_dc_v);
        let (c_hex, c_off) = safety_hexagon_dq(u_dc_v);
        let first = usize::from(self.settings.disk_constraint);
        for k in 0..self.settings.shooting_intervals {
            let row = k * self.rows_per_stage;
            if self.settings.disk_constraint {
                self.b[row] = disk_offset(&self.u[k], radius_v);
            }
            if self.settings.safety_hexagon {
                let cu = c_hex * self.u[k];
                for f in 0..HEXAGON_ROWS {
                    self.b[row + first + f] = c_off[f] - cu[f];
                }
            }
        }
    }

    /// The previous output projected onto the disk, with `status`.
    fn safe_output(&mut self, u_dc_v: f64, status: RtiStatus, qp_iterations: usize) -> RtiOutput {
        let (u, _) = project_onto_disk(&self.last_output, u_dc_v);
        self.last_output = u;
        RtiOutput {
            u_dq_v: u,
            status,
            qp_iterations,
        }
    }
}

/// The LQR terminal weight: the model linearised at the origin by one GL2 step of `dt`,
/// stage weights `dt q I`, `dt r I`.
fn lqr_terminal_weight(
    integrator: &Gl2Integrator,
    flux: &GreyBoxFlux,
    settings: &NmpcSettings,
    dt: f64,
) -> Result<Matrix2<f64>, NmpcError> {
    let origin = StepInputs {
        psi_dq_wb: Vector2::zeros(),
        u_dq_v: Vector2::zeros(),
        v_dq_v: Vector2::zeros(),
        omega_el_rad_s: 0.0,
    };
    let step = integrator.step(flux, &origin, &Vector2::zeros())?;
    let q = Matrix2::identity() * (dt * settings.stage_weight_flux);
    let r = Matrix2::identity() * (dt * settings.stage_weight_voltage);
    Ok(dare(&step.d_psi_next_d_psi, &step.d_psi_next_d_u, &q, &r)?)
}

/// `u` scaled towards the origin just enough to satisfy every facet of the safety hexagon
/// in floating point (the QP satisfies them to its feasibility tolerance, ~1e-8 V).
fn into_safety_hexagon(u_dq_v: &Vector2<f64>, u_dc_v: f64) -> Vector2<f64> {
    let (c_hex, c_off) = safety_hexagon_dq(u_dc_v);
    let cu = c_hex * u_dq_v;
    let mut scale: f64 = 1.0;
    for f in 0..HEXAGON_ROWS {
        if cu[f] > c_off[f] {
            scale = scale.min(c_off[f] / cu[f]);
        }
    }
    if scale < 1.0 {
        u_dq_v * (scale * (1.0 - 4.0 * f64::EPSILON)).max(0.0)
    } else {
        *u_dq_v
    }
}
