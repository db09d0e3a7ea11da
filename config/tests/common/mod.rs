//! Test helpers: a scratch directory holding a configuration and the files it points to.

// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The repository's `config/` directory.
pub fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// A fresh directory under the system temp dir, removed on drop.
pub struct TestDir {
    pub path: PathBuf,
}

impl TestDir {
    /// A new empty directory named after `name` and the process id.
    pub fn new(name: &str) -> Self {
        let path = std::env::temp_dir().join(format!("rsm-config-{name}-{}", std::process::id()));
        // A leftover of an earlier run of the same process id is stale.
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("create test directory");
        Self { path }
    }

    /// A new directory with the files `config/default.toml` points to: the machine data,
    /// a (placeholder) flux fit file and the scenario directory.
    pub fn with_data_files(name: &str) -> Self {
        let dir = Self::new(name);
        std::fs::copy(
            config_dir().join("rsm_fem.json"),
            dir.path.join("rsm_fem.json"),
        )
        .expect("copy machine data");
        std::fs::write(dir.path.join("greybox_fit.toml"), "").expect("write flux fit placeholder");
        let scenarios = dir.path.join("scenarios");
        std::fs::create_dir_all(&scenarios).expect("create scenarios directory");
        for scenario in ["paper-157.toml", "paper-165.toml"] {
            std::fs::copy(
                config_dir().join("scenarios").join(scenario),
                scenarios.join(scenario),
            )
            .expect("copy scenario");
        }
        dir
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

/// Loads `text` as the file `name` in `dir` and returns the error message.
pub fn load_error(dir: &TestDir, name: &str, text: &str) -> String {
    let path = dir.write(name, text);
    match rsm_config::Config::load(&path) {
        Ok(_) => panic!("{name} was accepted:\n{text}"),
        Err(err) => err.to_string(),
    }
}

/// Asserts that `message` contains each of `parts`.
pub fn assert_contains_all(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(
            message.contains(part),
            "error message lacks {part:?}:\n{message}"
        );
    }
}
