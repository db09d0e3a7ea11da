//! Cost of the grey-box model on the NMPC's real-time path: psi and the Jacobian
//! (eqs. 4-8) and the guarded inverse of eq. 3 on it, at the shipped fit's parameters.
//!
//! `CARGO_TARGET_DIR=... cargo bench -p rsm-machine --bench greybox`

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector2;
use rsm_machine::FluxModel;
use rsm_machine::flux_model::{CurrentBox, InverseSettings, current_from_flux};
use rsm_machine::greybox::GreyBoxFlux;

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/greybox_fit.toml");
    let model = match GreyBoxFlux::load(&path) {
        Ok(model) => model,
        Err(err) => {
            eprintln!("skipping the grey-box benchmarks: {err}");
            return;
        }
    };
    let i = Vector2::new(16.45, 31.99);
    c.bench_function("greybox psi_dq_wb", |b| {
        b.iter(|| model.psi_dq_wb(black_box(&i)))
    });
    c.bench_function("greybox psi_and_jacobian", |b| {
        b.iter(|| model.psi_and_jacobian(black_box(&i)))
    });
    let psi = model.psi_dq_wb(&i);
    let bounds = CurrentBox {
        min_dq_a: Vector2::new(-40.0, -40.0),
        max_dq_a: Vector2::new(40.0, 40.0),
    };
    let settings = InverseSettings::default();
    let warm = i + Vector2::new(0.5, -0.5);
    c.bench_function("greybox current_from_flux (warm start 0.7 A away)", |b| {
        b.iter(|| {
            current_from_flux(
                &model,
                black_box(&psi),
                black_box(&warm),
                &bounds,
                &settings,
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
