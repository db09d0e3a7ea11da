//! One module per subcommand of `rsm-hil`.

pub mod bench;
pub mod config;
pub mod fit_flux;
pub mod mtpa;
pub mod plant;
pub mod replay;
pub mod report;
pub mod run;
pub mod simulate;
pub mod speed_limit;

/// Exit code for an error: 2 when the cause is bad input (a configuration, data or input
/// file the user supplied), 1 otherwise.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    let bad_input = err.chain().any(|cause| {
        cause.is::<rsm_config::ConfigError>()
            || cause.is::<rsm_machine::fem::MachineDataError>()
            || cause.is::<rsm_machine::greybox::GreyBoxFileError>()
            || cause.is::<plant::InputError>()
            || cause.is::<plant::ArgumentError>()
            || cause.is::<rsm_plant::PlantError>()
            || cause.is::<rsm_hil::simulation::SimulationError>()
            || cause.is::<rsm_recordings::ReadError>()
            || cause.is::<rsm_hil::replay::RecordingInputError>()
    });
    if bad_input { 2 } else { 1 }
}
