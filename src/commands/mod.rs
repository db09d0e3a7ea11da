//! One module per subcommand of `rsm-hil`.

pub mod bench;
pub mod config;
pub mod error;
pub mod fit_flux;
pub mod io_endpoint;
pub mod mtpa;
pub mod plant;
pub mod replay;
pub mod report;
pub mod run;
pub mod selection;
pub mod simulate;
pub mod speed_limit;
pub mod sweep;

/// Exit code for an error: 2 when the cause is bad input (a configuration, data or input
/// file the user supplied), 1 otherwise.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    let bad_input = err.chain().any(|cause| {
        cause.is::<rsm_config::ConfigError>()
            || cause.is::<rsm_machine::fem::MachineDataError>()
            || cause.is::<rsm_machine::greybox::GreyBoxFileError>()
            || cause.is::<rsm_hil::loader::LoadError>()
            || cause.is::<rsm_hil::open_loop::InputError>()
            || cause.is::<error::ArgumentError>()
            || cause.is::<rsm_plant::PlantError>()
            || cause.is::<rsm_hil::simulation::SimulationError>()
            || cause.is::<rsm_recordings::ReadError>()
            || cause.is::<rsm_hil::replay::RecordingInputError>()
            || cause.is::<rsm_hil::sweep::plan::SweepFileError>()
            || cause.is::<rsm_hil::sweep::run::TrialFileError>()
            || cause.is::<rsm_ipc::names::RunIdError>()
            || cause
                .downcast_ref::<rsm_hil::hil::launcher::LaunchError>()
                .is_some_and(rsm_hil::hil::launcher::LaunchError::is_bad_input)
            || cause
                .downcast_ref::<rsm_hil::sweep::report::ReportError>()
                .is_some_and(rsm_hil::sweep::report::ReportError::is_bad_input)
    });
    if bad_input { 2 } else { 1 }
}

/// Runs `rsm-hil impair` ([`rsm_impair::run_cli`]); exit code 2 for bad settings
/// (naming the flag or field), 1 for a socket failure.
pub fn impair(args: rsm_impair::ImpairArgs) -> std::process::ExitCode {
    match rsm_impair::run_cli(args) {
        Ok(_) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("impair: error: {e}");
            std::process::ExitCode::from(if e.field().is_some() { 2 } else { 1 })
        }
    }
}
