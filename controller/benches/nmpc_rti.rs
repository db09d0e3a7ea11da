//! RTI feedback and preparation latency for N = 2, 10, 20 at the paper's operating point:
//! 58 N*m MTPA (i_ref = (16.45, 31.99) A, psi_ref = (0.819, 0.417) Wb), 157 rad/s mechanical
//! = 314 rad/s electrical, u_dc = 556 V, in closed loop with the grey-box model as plant
//! (one-period actuation delay; the plant step is not timed).
//!
//! Two measurements per N:
//! 1. A percentile pass: every call timed individually with `Instant` (its own ~20-40 ns
//!    included), printed as p50/p99/p99.9/max, (a) in steady state at 58 N*m and (b) over
//!    torque steps between i = (8, 12) A and the 58 N*m point every 25 ms (transients with
//!    voltage saturation and active-set changes).
//! 2. criterion estimates of feedback and preparation separately (steady state), with
//!    `iter_custom` timing only the measured call.
//!
//! `cargo bench -p rsm-controller --bench nmpc_rti`

#[path = "../tests/nmpc_support/mod.rs"]
mod nmpc_support;

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector2;
use nmpc_support::{ModelPlant, R_S_OHM, greybox, params, psi_low, refs_58, refs_at, settings};
use rsm_controller::nmpc::{NmpcReferences, RtiSolver};

const T_S: f64 = 250e-6;
const SAMPLES: usize = 100_000;

/// A closed loop of the RTI and the model plant.
struct Loop {
    rti: RtiSolver,
    plant: ModelPlant,
    applied: Vector2<f64>,
}

impl Loop {
    fn new(n: usize) -> Self {
        let mut l = Self {
            rti: RtiSolver::new(&settings(n, T_S), greybox(), R_S_OHM).expect("RTI solver"),
            plant: ModelPlant::new(psi_low(), T_S, 2),
            applied: Vector2::zeros(),
        };
        for _ in 0..400 {
            l.cycle(&refs_58());
        }
        l
    }

    /// One untimed cycle.
    fn cycle(&mut self, refs: &NmpcReferences) -> usize {
        let out = self.rti.feedback(&self.plant.psi, &params(), refs);
        self.rti.prepare();
        self.advance(out.u_dq_v);
        out.qp_iterations
    }

    fn advance(&mut self, u: Vector2<f64>) {
        self.plant.step(&self.applied, &params());
        self.applied = u;
    }

    /// One cycle timing feedback and preparation separately (ns).
    fn timed_cycle(&mut self, refs: &NmpcReferences) -> (u64, u64, usize) {
        let psi = self.plant.psi;
        let p = params();
        let t0 = Instant::now();
        let out = self.rti.feedback(black_box(&psi), &p, refs);
        let t1 = Instant::now();
        black_box(self.rti.prepare());
        let t2 = Instant::now();
        self.advance(out.u_dq_v);
        (
            (t1 - t0).as_nanos() as u64,
            (t2 - t1).as_nanos() as u64,
            out.qp_iterations,
        )
    }
}

fn percentiles(mut ns: Vec<u64>) -> String {
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize];
    format!(
        "p50 {:>6} ns  p99 {:>6} ns  p99.9 {:>6} ns  max {:>8} ns",
        at(0.5),
        at(0.99),
        at(0.999),
        ns[ns.len() - 1]
    )
}

fn percentile_pass(n: usize, transient: bool) {
    let mut l = Loop::new(n);
    let (low, high) = (refs_at(&Vector2::new(8.0, 12.0)), refs_58());
    let (mut fb, mut prep, mut total) = (Vec::new(), Vec::new(), Vec::new());
    let (mut iterations, mut max_iterations) = (0, 0);
    for k in 0..SAMPLES {
        let refs = if transient && (k / 100) % 2 == 1 {
            &low
        } else {
            &high
        };
        let (f, p, it) = l.timed_cycle(refs);
        fb.push(f);
        prep.push(p);
        total.push(f + p);
        iterations += it;
        max_iterations = max_iterations.max(it);
    }
    let label = if transient { "steps " } else { "steady" };
    println!("N = {n:>2} {label} feedback     {}", percentiles(fb));
    println!("N = {n:>2} {label} preparation  {}", percentiles(prep));
    println!("N = {n:>2} {label} prep+feedb.  {}", percentiles(total));
    println!(
        "N = {n:>2} {label} QP iterations mean {:.3} max {max_iterations}",
        iterations as f64 / SAMPLES as f64
    );
}

fn bench(c: &mut Criterion) {
    for n in [2, 10, 20] {
        percentile_pass(n, false);
        percentile_pass(n, true);
    }
    let refs = refs_58();
    let mut group = c.benchmark_group("rti");
    group
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    for n in [2, 10, 20] {
        let mut l = Loop::new(n);
        group.bench_function(format!("feedback/N={n}"), |b| {
            b.iter_custom(|iters| {
                let mut timed = Duration::ZERO;
                for _ in 0..iters {
                    let psi = l.plant.psi;
                    let t0 = Instant::now();
                    let out = l.rti.feedback(black_box(&psi), &params(), &refs);
                    timed += t0.elapsed();
                    l.rti.prepare();
                    l.advance(out.u_dq_v);
                }
                timed
            });
        });
        group.bench_function(format!("preparation/N={n}"), |b| {
            b.iter_custom(|iters| {
                let mut timed = Duration::ZERO;
                for _ in 0..iters {
                    let out = l.rti.feedback(&l.plant.psi, &params(), &refs);
                    let t0 = Instant::now();
                    black_box(l.rti.prepare());
                    timed += t0.elapsed();
                    l.advance(out.u_dq_v);
                }
                timed
            });
        });
        // Keep the loop's state used.
        black_box(l.cycle(&refs));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
