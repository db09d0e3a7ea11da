//! Writes `recordings/reference-lockstep.mcap`, the committed reference recording that
//! `tests/replay_reference.rs` checks (recipe: `tests/reference_support/mod.rs`).
//!
//! A command, not a test: it always overwrites the file and checks nothing; run the test
//! afterwards. Use `scripts/regenerate-reference-recording.sh`, which runs this and then the
//! test.

#[path = "../tests/reference_support/mod.rs"]
mod reference_support;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = reference_support::reference_path();
    reference_support::write_reference(&path)?;
    println!("wrote {}", path.display());
    Ok(())
}
