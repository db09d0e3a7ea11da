//! `config/default.toml` is the paper's setup, complete and documented; paths resolve
//! against the configuration file's directory.

mod common;

use std::path::Path;

use common::{TestDir, config_dir};
use rsm_config::{Config, ControllerKind, Integrator, RunMode, StartMode, TerminalCost, VsiModel};

fn default_text() -> String {
    std::fs::read_to_string(config_dir().join("default.toml")).expect("read config/default.toml")
}

#[test]
fn repository_default_toml_loads() {
    let config = Config::load(config_dir().join("default.toml")).expect("config/default.toml");
    assert!(config.machine.data_file.is_absolute());
    assert_eq!(config.machine.data_file, config_dir().join("rsm_fem.json"));
    let scenario = config.load_scenario().expect("its scenario");
    assert_eq!(scenario.name, "paper-157");
}

#[test]
fn default_toml_has_the_papers_values() {
    let dir = TestDir::with_data_files("paper-values");
    let path = dir.write("default.toml", &default_text());
    let config = Config::load(&path).expect("default.toml in a scratch directory");
    assert_eq!(config.plant.vsi, VsiModel::Average);
    // The plant's default is the cheapest method within 1 mA and 0.01 N*m of a 1 us RK4
    // over paper-157 (rsm-plant tests/default_accuracy.rs); the authors' 10 us ode3
    // (Bogacki-Shampine) stays selectable.
    assert_eq!(config.plant.internal_step_s, 250e-6);
    assert_eq!(config.plant.integrator, Integrator::DormandPrince5);
    assert!(config.plant.dc_link.ideal);
    assert_eq!(config.plant.dc_link.supply_voltage_v, 556.0);
    assert_eq!(config.plant.load_machine.speed_kp_a_s_per_rad, 1.54);
    assert_eq!(config.plant.load_machine.q_current_limit_a, 56.0);
    assert!(!config.plant.load_machine.torque_feedforward);
    assert_eq!(config.plant.shaft.total_inertia_kg_m2, None);
    assert_eq!(config.plant.start.mode, StartMode::Standstill);
    assert_eq!(config.controller.kind, ControllerKind::Nmpc);
    assert_eq!(config.controller.model.stator_resistance_ohm, 0.4);
    assert_eq!(config.controller.nmpc.shooting_intervals, 2);
    assert_eq!(config.controller.nmpc.horizon_s, 0.0032);
    assert_eq!(config.controller.nmpc.stage_weight_flux, 312.5);
    assert_eq!(config.controller.nmpc.stage_weight_voltage, 1e-4);
    assert_eq!(config.controller.nmpc.terminal_cost, TerminalCost::Lqr);
    assert_eq!(
        config.controller.ekf.process_noise_diag,
        [1e-2, 1e-2, 1e4, 1e4]
    );
    assert_eq!(config.controller.ekf.measurement_noise_diag, [2.0, 2.0]);
    assert_eq!(config.controller.pi.bandwidth_rad_s, 500.0);
    assert_eq!(config.controller.pi.integral_gain_v_per_a_s, 225.0);
    assert_eq!(config.controller.pi.stator_resistance_ohm, 0.45);
    assert_eq!(config.controller.references.mtpa_points, 41);
    assert_eq!(config.run.rate_hz, 4000.0);
    assert_eq!(config.run.period_s(), 250e-6);
    assert_eq!(config.run.mode, RunMode::Realtime);
    assert_eq!(config.run.scenario, "paper-157");
    assert_eq!(config.file(), path.as_path());
}

#[test]
fn default_toml_equals_the_built_in_defaults() {
    let dir = TestDir::with_data_files("builtin");
    let path = dir.path.join("c.toml");
    let from_file = Config::from_toml(&default_text(), &path).expect("default.toml");
    let from_empty = Config::from_toml("", &path).expect("an empty file");
    assert_eq!(from_file, from_empty);
}

/// Every key of the schema (as the built-in defaults serialise) is in default.toml and
/// vice versa; keys that are absent by default appear as commented-out examples.
#[test]
fn default_toml_lists_every_key() {
    fn keys(table: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (key, value) in table {
            let full = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            match value {
                toml::Value::Table(inner) => keys(inner, &full, out),
                _ => out.push(full),
            }
        }
    }
    let text = default_text();
    let in_file: toml::Table = toml::from_str(&text).expect("default.toml is TOML");
    let builtin: toml::Table = toml::from_str(
        &Config::default()
            .to_toml_string()
            .expect("serialise the defaults"),
    )
    .expect("serialised defaults are TOML");
    let (mut a, mut b) = (Vec::new(), Vec::new());
    keys(&in_file, "", &mut a);
    keys(&builtin, "", &mut b);
    a.sort();
    b.sort();
    assert_eq!(a, b);
    for optional in ["# total_inertia_kg_m2 = ", "# terminal_weight_flux = "] {
        assert!(text.contains(optional), "{optional} is not documented");
    }
}

/// Every key line is preceded by a comment (directly, or through a run of key lines that
/// is).
#[test]
fn default_toml_documents_every_key() {
    let mut documented = false;
    for (number, line) in default_text().lines().enumerate() {
        let line = line.trim();
        if line.starts_with('#') {
            documented = true;
        } else if line.is_empty() || line.starts_with('[') {
            documented = false;
        } else {
            assert!(
                documented,
                "default.toml line {}: `{line}` has no comment",
                number + 1
            );
        }
    }
}

#[test]
fn relative_paths_resolve_against_the_config_directory() {
    let dir = TestDir::with_data_files("paths");
    std::fs::create_dir_all(dir.path.join("sub")).expect("sub directory");
    let path = dir.write(
        "sub/c.toml",
        "[machine]\ndata_file = \"../rsm_fem.json\"\n\
         [controller.model]\nflux_fit_file = \"../greybox_fit.toml\"\n\
         [run]\nscenario = \"../scenarios/paper-165.toml\"\nscenarios_directory = \"../scenarios\"\n\
         [recording]\ndirectory = \"./rec\"\n",
    );
    let config = Config::load(&path).expect("relative paths");
    let base = std::path::absolute(&dir.path).expect("absolute");
    assert_eq!(config.machine.data_file, base.join("rsm_fem.json"));
    assert_eq!(
        config.controller.model.flux_fit_file,
        base.join("greybox_fit.toml")
    );
    assert_eq!(config.run.scenarios_directory, base.join("scenarios"));
    assert_eq!(config.recording.directory, base.join("sub/rec"));
    let scenario_path = base.join("scenarios/paper-165.toml");
    assert_eq!(Path::new(&config.run.scenario), scenario_path.as_path());
    assert_eq!(
        config
            .load_scenario()
            .expect("scenario by path")
            .speed_ref_rad_s,
        165.0
    );
}

#[test]
fn absolute_paths_stay() {
    let dir = TestDir::with_data_files("absolute");
    let data = std::path::absolute(dir.path.join("rsm_fem.json")).expect("absolute");
    let other = TestDir::new("absolute-other");
    std::fs::write(other.path.join("greybox_fit.toml"), "").expect("placeholder");
    let path = other.write(
        "c.toml",
        &format!("[machine]\ndata_file = \"{}\"\n", data.display()),
    );
    let config = Config::load(&path).expect("absolute data path");
    assert_eq!(config.machine.data_file, data);
}

#[test]
fn printed_configuration_loads_back_unchanged() {
    let dir = TestDir::with_data_files("roundtrip");
    let path = dir.write(
        "c.toml",
        "[plant]\nvsi = \"switching\"\n[plant.shaft]\ntotal_inertia_kg_m2 = 0.05\n\
         [controller.nmpc]\nterminal_cost = \"explicit\"\nterminal_weight_flux = 87.0\n\
         [run.realtime]\nplant_cpus = [1]\n",
    );
    let config = Config::load(&path).expect("valid");
    let printed = config.to_toml_string().expect("printable");
    let again = Config::from_toml(&printed, &path).expect("printed configuration loads");
    assert_eq!(again, config);
    assert_eq!(again.plant.shaft.total_inertia_kg_m2, Some(0.05));
}

#[test]
fn problems_of_a_changed_configuration() {
    let dir = TestDir::with_data_files("problems");
    let path = dir.write("c.toml", "");
    let mut config = Config::load(&path).expect("valid");
    assert!(config.problems().is_empty());
    config.controller.nmpc.shooting_intervals = 0;
    let problems = config.problems();
    assert_eq!(problems.len(), 1);
    assert_eq!(problems[0].key, "controller.nmpc.shooting_intervals");
    assert_eq!(
        problems[0].to_string(),
        "controller.nmpc.shooting_intervals = 0: must be in 1..=20"
    );
}

/// A busy-polling wait (`spin`, realtime `sleep_spin`) where plant and controller surely
/// share one CPU (the default shared-CPU placement, or both CPU lists the same single CPU)
/// is a problem of the wait's key: the poller would starve the other side and every cycle
/// would miss (measured 4.3 ms turnaround at 4 kHz). On CPUs of their own it is none, and
/// the default waits are none on the shared CPU.
#[test]
fn a_busy_polling_wait_on_a_shared_cpu_is_a_problem() {
    use rsm_config::{Placement, WaitStrategy};
    let dir = TestDir::with_data_files("polling-shared");
    let path = dir.write("c.toml", "");
    let base = Config::load(&path).expect("valid");
    assert_eq!(base.run.realtime.placement, Placement::SharedCpu);
    assert!(base.problems().is_empty());
    let shared = "run.realtime.placement = \"shared_cpu\"";
    for (realtime, lockstep, key, value) in [
        (
            WaitStrategy::Spin,
            WaitStrategy::Yield,
            "run.wait.realtime",
            "\"spin\"",
        ),
        (
            WaitStrategy::SleepSpin,
            WaitStrategy::Yield,
            "run.wait.realtime",
            "\"sleep_spin\"",
        ),
        (
            WaitStrategy::Yield,
            WaitStrategy::Spin,
            "run.wait.lockstep",
            "\"spin\"",
        ),
    ] {
        let mut config = base.clone();
        config.run.wait.realtime = realtime;
        config.run.wait.lockstep = lockstep;
        let problems = config.problems();
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert_eq!(problems[0].key, key);
        assert_eq!(problems[0].value, value);
        assert!(problems[0].reason.contains(shared), "{}", problems[0]);
        // The same single CPU in both lists.
        config.run.realtime.plant_cpus = vec![1];
        config.run.realtime.controller_cpus = vec![1];
        let problems = config.problems();
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(
            problems[0]
                .reason
                .contains("run.realtime.plant_cpus = controller_cpus = [1]"),
            "{}",
            problems[0]
        );
        // CPUs of their own: no problem.
        config.run.realtime.controller_cpus = vec![0];
        assert_eq!(config.problems(), [], "plant [1], controller [0]");
        config.run.realtime.plant_cpus.clear();
        config.run.realtime.controller_cpus.clear();
        config.run.realtime.placement = Placement::None;
        assert_eq!(config.problems(), [], "placement none");
    }
    for strategy in [
        WaitStrategy::Yield,
        WaitStrategy::Futex,
        WaitStrategy::Event,
    ] {
        let mut config = base.clone();
        config.run.wait.realtime = strategy;
        config.run.wait.lockstep = strategy;
        assert_eq!(config.problems(), [], "{strategy:?} on the shared CPU");
    }
}

/// Each strategy's name is the one the configuration file spells.
#[test]
fn wait_strategy_names_are_the_toml_names() {
    use rsm_config::WaitStrategy;
    for strategy in [
        WaitStrategy::Yield,
        WaitStrategy::Futex,
        WaitStrategy::Event,
        WaitStrategy::Spin,
        WaitStrategy::SleepSpin,
    ] {
        let toml_value = toml::Value::try_from(strategy).expect("serializes");
        assert_eq!(toml_value.as_str(), Some(strategy.name()));
    }
}
