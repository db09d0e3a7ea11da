//! Deterministic samples for tests: sample `k` of every type has every field set to a
//! distinct value that depends on `k` (so a swapped, dropped or shifted field, or a sample
//! of another `k`, never compares equal).

use crate::{FieldKind, SampleType};

/// A deterministic test sample with sequence number `k`.
pub trait Fixture: Sized {
    /// Sample `k`: `seq = k`, every other field distinct and depending on `k`.
    fn fixture(k: u64) -> Self;
}

/// Field `i` of sample `k` as f64: distinct per field and per sample, not a round number.
fn f(k: u64, i: u32) -> f64 {
    (k as f64) * 1.000_1 + f64::from(i) * 0.37 - 5.0
}

/// Field `i` of sample `k` as u64.
fn u(k: u64, i: u64) -> u64 {
    k * 1_000 + i
}

/// Every sample type, from its field table: word 0 (`seq`) is `k`, word `i` is `u(k, i)` in
/// a `u64` field and `f(k, i)` in a float field.
impl<T: SampleType> Fixture for T {
    fn fixture(k: u64) -> Self {
        // Allocation-free: the no-allocation tests publish fixtures in their counted window.
        let kinds = T::FIELDS
            .iter()
            .flat_map(|field| core::iter::repeat_n(field.kind, field.kind.words()));
        let words = (0u64..).zip(kinds).map(|(i, kind)| match (i, kind) {
            (0, _) => k,
            (_, FieldKind::U64) => u(k, i),
            (_, FieldKind::F64 | FieldKind::F64Array(_)) => f(k, i as u32).to_bits(),
        });
        // The words come from the type's own table, so none is missing.
        T::from_words(words).unwrap_or_default()
    }
}
