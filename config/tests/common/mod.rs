//! Test helpers: a scratch directory holding a configuration and the files it points to.

// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use std::ops::Deref;
use std::path::{Path, PathBuf};

/// The repository's `config/` directory.
pub fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// A fresh directory under the system temp dir, removed on drop (the shared
/// [`rsm_test_support::TestDir`], named `rsm-config-<name>-<process id>`).
pub struct TestDir(rsm_test_support::TestDir);

impl Deref for TestDir {
    type Target = rsm_test_support::TestDir;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl TestDir {
    /// A new empty directory named after `name` and the process id.
    pub fn new(name: &str) -> Self {
        Self(rsm_test_support::TestDir::new(&format!(
            "rsm-config-{name}"
        )))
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
