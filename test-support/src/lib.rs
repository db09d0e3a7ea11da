//! Helpers shared by the test trees of the workspace: the seeded SplitMix64 generator of
//! the randomised and fuzz tests, scratch directories, and the checks around the counting
//! allocator of `rsm-alloc-counter`. A dev-dependency only: nothing here reaches a
//! shipped binary.

use std::path::{Path, PathBuf};

use rsm_alloc_counter::{Allocations, counted};

/// SplitMix64 (Steele, Lea, Flood 2014): deterministic, seedable, good enough for test
/// data. The output for a seed is fixed: the tests with fixed seeds generate the same cases
/// on every run and every machine.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// The generator whose first output is SplitMix64's output for `seed`.
    pub const fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` (the top 53 bits).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1_u64 << 53) as f64
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// An index in `0..n` (`n > 0`).
    pub fn index(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// Any `f64` bit pattern (NaNs, infinities and subnormals included).
    pub fn any_f64(&mut self) -> f64 {
        f64::from_bits(self.next_u64())
    }
}

/// A fresh, empty directory `<label>-<process id>` under the system temp dir (a leftover of
/// an earlier run with the same process id is removed first). Labels must be unique among
/// the tests of one binary: the tests run in parallel.
pub fn scratch_dir(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch directory");
    dir
}

/// A [`scratch_dir`] removed on drop.
#[derive(Debug)]
pub struct TestDir {
    pub path: PathBuf,
}

impl TestDir {
    /// A new empty directory `<label>-<process id>`.
    pub fn new(label: &str) -> Self {
        Self {
            path: scratch_dir(label),
        }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `text` to `name` in this directory and returns its path.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.path.join(name);
        std::fs::write(&path, text).expect("write test file");
        path
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// The check that makes an allocation test able to fail: with the counting allocator
/// installed in the calling test binary, one allocation is seen. Call it from a `#[test]`
/// of each binary that installs `rsm_alloc_counter::CountingAllocator`.
pub fn assert_counter_sees_an_allocation() {
    let ((), allocations) = counted(false, || {
        std::hint::black_box(Vec::<u8>::with_capacity(16));
    });
    assert!(allocations.count >= 1);
}

/// Asserts that `allocations` counted none; the message names `what` and where the first
/// allocation came from (capture it with `counted(true, ..)`).
pub fn assert_no_allocations(allocations: &Allocations, what: std::fmt::Arguments<'_>) {
    assert_eq!(
        allocations.count,
        0,
        "{what}: {} allocations; first allocation at:\n{}",
        allocations.count,
        allocations.where_first()
    );
}

#[cfg(test)]
mod tests {
    use rsm_alloc_counter::Allocations;

    use super::{SplitMix64, assert_counter_sees_an_allocation, assert_no_allocations};

    #[test]
    fn no_allocations_passes_on_zero() {
        assert_no_allocations(&Allocations::default(), format_args!("none"));
    }

    #[test]
    #[should_panic(expected = "one: 1 allocations; first allocation at:\nhere")]
    fn no_allocations_fails_on_one() {
        let one = Allocations {
            count: 1,
            first_backtrace: Some("here".into()),
        };
        assert_no_allocations(&one, format_args!("one"));
    }

    /// Without the counting allocator (this binary has none) the counter sees nothing, so
    /// the check fails: it cannot pass vacuously.
    #[test]
    #[should_panic]
    fn counter_check_fails_without_the_counting_allocator() {
        assert_counter_sees_an_allocation();
    }

    /// The reference outputs of SplitMix64 for seed 1234567 (Vigna's `splitmix64.c`).
    #[test]
    fn splitmix64_matches_the_reference_sequence() {
        let mut g = SplitMix64::new(1_234_567);
        let expected = [
            6_457_827_717_110_365_317,
            3_203_168_211_198_807_973,
            9_817_491_932_198_370_423,
            4_593_380_528_125_082_431,
            16_408_922_859_458_223_821,
        ];
        for want in expected {
            assert_eq!(g.next_u64(), want);
        }
    }
}
