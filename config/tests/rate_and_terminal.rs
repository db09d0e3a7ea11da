//! The configuration's own derived values: a run at another rate ([`Config::set_rate_hz`])
//! and the terminal cost of the NMPC ([`NmpcConfig::terminal`]), each decided in one place.

use rsm_config::{Config, NmpcConfig, Terminal, TerminalCost};

/// A faster rate caps the turnaround budget at one period and the wait margins at half a
/// period, and makes the plant's step divide the period; the result is valid. Setting only
/// `run.rate_hz` leaves a budget longer than the period, which the checks reject.
#[test]
fn another_rate_fits_the_values_tied_to_the_period() {
    let mut config = Config::default();
    config.run.wait.futex_spin_s = 100e-6;
    // 8 kHz: period 125 us; the 250 us step becomes one step per period.
    let mut fast = config.clone();
    fast.set_rate_hz(8000.0);
    assert_eq!(fast.run.rate_hz, 8000.0);
    assert_eq!(fast.run.deadline_budget_s, 125e-6);
    assert_eq!(fast.run.wait.spin_margin_s, 62.5e-6);
    assert_eq!(fast.run.wait.futex_spin_s, 62.5e-6);
    assert_eq!(fast.plant.internal_step_s, 125e-6);
    assert_eq!(fast.problems(), []);
    // 3 kHz: period 333.3 us; the largest step not above 250 us that divides it is half
    // the period; the budget and the margins fit already.
    let mut slow = config.clone();
    slow.set_rate_hz(3000.0);
    assert_eq!(slow.run.deadline_budget_s, 250e-6);
    assert_eq!(slow.run.wait.spin_margin_s, 100e-6);
    assert_eq!(slow.plant.internal_step_s, (1.0 / 3000.0) / 2.0);
    assert_eq!(slow.problems(), []);
    // 1 kHz: the 250 us step already divides the 1 ms period and stays to the bit.
    let mut divisor = config.clone();
    divisor.set_rate_hz(1000.0);
    assert_eq!(divisor.plant.internal_step_s, 250e-6);
    // The rate alone, without what depends on it, is invalid.
    let mut rate_only = config.clone();
    rate_only.run.rate_hz = 8000.0;
    assert!(
        rate_only
            .problems()
            .iter()
            .any(|p| p.key == "run.deadline_budget_s"),
        "{:?}",
        rate_only.problems()
    );
    // A rate out of range changes nothing else and is reported by its key.
    let mut bad = config.clone();
    bad.set_rate_hz(f64::NAN);
    assert_eq!(bad.run.deadline_budget_s, config.run.deadline_budget_s);
    assert_eq!(bad.plant.internal_step_s, config.plant.internal_step_s);
    let problems = bad.problems();
    assert_eq!(problems[0].key, "run.rate_hz", "{problems:?}");
}

/// `terminal_cost` and `terminal_weight_flux` read together: an explicit cost carries its
/// weight, a missing or out-of-range weight or one with the LQR cost is a problem of the
/// weight's key, and the configuration's checks report exactly that problem.
#[test]
fn the_terminal_cost_carries_its_weight() {
    let lqr = NmpcConfig::default();
    assert_eq!(lqr.terminal(), Ok(Terminal::Lqr));
    let explicit = NmpcConfig {
        terminal_cost: TerminalCost::Explicit,
        terminal_weight_flux: Some(87.0),
        ..NmpcConfig::default()
    };
    assert_eq!(
        explicit.terminal(),
        Ok(Terminal::Explicit { weight_flux: 87.0 })
    );
    let cases = [
        (TerminalCost::Explicit, None, "(missing)", "required when"),
        (TerminalCost::Explicit, Some(-1.0), "-1", "must be >= 0"),
        (
            TerminalCost::Explicit,
            Some(f64::NAN),
            "nan",
            "must be a finite",
        ),
        (TerminalCost::Lqr, Some(87.0), "87", "only allowed when"),
    ];
    for (cost, weight, value, reason) in cases {
        let nmpc = NmpcConfig {
            terminal_cost: cost,
            terminal_weight_flux: weight,
            ..NmpcConfig::default()
        };
        let problem = match nmpc.terminal() {
            Err(problem) => problem,
            Ok(terminal) => panic!("{cost:?} {weight:?}: {terminal:?}"),
        };
        assert_eq!(problem.key, "controller.nmpc.terminal_weight_flux");
        assert_eq!(problem.value, value);
        assert!(problem.reason.starts_with(reason), "{problem}");
        let mut config = Config::default();
        config.controller.nmpc = nmpc;
        assert_eq!(config.problems(), [problem]);
    }
}
