//! The machine data file (`config/rsm_fem.json`): FEM flux maps of the RSM and the
//! parameters of the test bench, with validation.
//!
//! Every section is required and unknown keys are errors (typos must not pass silently).
//! The top-level `description` and `conventions` (documentation) and
//! `paper_controller_settings` (kept as loose JSON; the controller configuration lives in
//! the TOML files) are optional.

use std::path::Path;

use serde::Deserialize;

use super::error::{InvalidField, MachineDataError, Problem};

/// Largest allowed |table - eq. 2| for the FEM torque map, in N*m.
pub const TORQUE_TOLERANCE_NM: f64 = 1e-6;

/// The whole machine data file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineData {
    /// Free text.
    #[serde(default)]
    pub description: Option<String>,
    /// Documentation of the conventions (frame, grid layout, signs), free form.
    #[serde(default)]
    pub conventions: Option<serde_json::Value>,
    /// The reluctance synchronous machine.
    pub rsm: RsmData,
    /// Its FEM flux-linkage and torque maps.
    pub fem: FemTables,
    /// The PMSM load machine and its controllers.
    pub pmsm_load_machine: LoadMachineData,
    /// The coupled shaft.
    pub shaft: ShaftData,
    /// Inverter, sampling and scenario constants of the bench.
    pub test_bench: TestBenchData,
    /// The paper's controller settings, not interpreted here.
    #[serde(default)]
    pub paper_controller_settings: Option<serde_json::Value>,
}

/// Parameters of the RSM (`rsm` section).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RsmData {
    /// n_p.
    pub pole_pairs: u32,
    /// R_s used by the authors' plant and by eq. 19 (0.45 Ohm).
    pub stator_resistance_ohm: f64,
    /// R_s of the paper's Table I and of the controller model (0.4 Ohm).
    pub stator_resistance_ohm_paper_table: f64,
    /// Rated current amplitude in A.
    pub rated_current_amplitude_a: f64,
    /// Maximum current amplitude in A.
    pub max_current_amplitude_a: f64,
    /// Maximum phase voltage amplitude in V.
    pub max_phase_voltage_amplitude_v: f64,
    /// Rated mechanical speed in rad/s.
    pub rated_speed_rad_s: f64,
    /// Rated torque in N*m.
    pub rated_torque_nm: f64,
    /// Rotor inertia in kg*m^2.
    pub rotor_inertia_kg_m2: f64,
    /// Speeds of the friction table in rad/s (strictly increasing).
    pub friction_speed_rad_s: Vec<f64>,
    /// Friction torque at those speeds in N*m (opposes the motion).
    pub friction_nm: Vec<f64>,
}

/// The FEM maps (`fem` section): `psi_d_wb[k][j]` is psi_d at `i_q = i_q_a[k]`,
/// `i_d = i_d_a[j]` (outer index i_q, inner index i_d; authors-simulation §3.4).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FemTables {
    /// d-current grid in A (strictly increasing).
    pub i_d_a: Vec<f64>,
    /// q-current grid in A (strictly increasing).
    pub i_q_a: Vec<f64>,
    /// psi_d in Wb, `[n_iq][n_id]`.
    pub psi_d_wb: Vec<Vec<f64>>,
    /// psi_q in Wb, `[n_iq][n_id]`.
    pub psi_q_wb: Vec<Vec<f64>>,
    /// Torque in N*m, `[n_iq][n_id]`, equal to eq. 2 of the flux entries.
    pub torque_nm: Vec<Vec<f64>>,
}

/// The PMSM load machine (`pmsm_load_machine` section).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadMachineData {
    /// n_p.
    pub pole_pairs: u32,
    /// R_s in Ohm.
    pub stator_resistance_ohm: f64,
    /// L_s in H.
    pub stator_inductance_h: f64,
    /// Permanent-magnet flux in Wb.
    pub permanent_magnet_flux_wb: f64,
    /// Rated current amplitude in A.
    pub rated_current_amplitude_a: f64,
    /// Maximum current amplitude in A.
    pub max_current_amplitude_a: f64,
    /// Maximum phase voltage amplitude in V.
    pub max_phase_voltage_amplitude_v: f64,
    /// Rotor inertia in kg*m^2.
    pub rotor_inertia_kg_m2: f64,
    /// Rated mechanical speed in rad/s.
    pub rated_speed_rad_s: f64,
    /// Rated torque in N*m.
    pub rated_torque_nm: f64,
    /// Current PI proportional gain in V/A.
    pub current_pi_kp_v_per_a: f64,
    /// Current PI integral gain in V/(A*s).
    pub current_pi_ki_v_per_a_s: f64,
    /// Speed PI proportional gain in N*m*s/rad.
    pub speed_pi_kp_nm_s_per_rad: f64,
    /// Speed PI integral gain in N*m/rad.
    pub speed_pi_ki_nm_per_rad: f64,
}

/// The coupled shaft (`shaft` section).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShaftData {
    /// Total inertia of both rotors in kg*m^2.
    pub total_inertia_kg_m2: f64,
    /// Speeds of the coupled friction table in rad/s (strictly increasing).
    pub coupled_friction_speed_rad_s: Vec<f64>,
    /// Friction torque of the coupled rig in N*m (opposes the motion).
    pub coupled_friction_nm: Vec<f64>,
}

/// Bench constants (`test_bench` section).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TestBenchData {
    /// DC-link voltage u_dc in V (556 V, used by eq. 19).
    pub dc_link_voltage_v: f64,
    /// DC-link voltage set-point in V.
    pub dc_link_voltage_setpoint_v: f64,
    /// Controller sampling time in s.
    pub sampling_time_s: f64,
    /// Encoder resolution in rad.
    pub encoder_resolution_rad: f64,
    /// Mechanical speed reference of the paper's scenario in rad/s.
    pub reference_speed_rad_s: f64,
    /// Mechanical speed reference of the appendix scenario in rad/s.
    pub reference_speed_high_rad_s: f64,
}

impl MachineData {
    /// Reads, parses and validates the machine data file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, MachineDataError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|error| MachineDataError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_json_str(&text, path)
    }

    /// Parses and validates JSON text; `origin` names the source in errors.
    pub fn from_json_str(text: &str, origin: impl AsRef<Path>) -> Result<Self, MachineDataError> {
        let origin = origin.as_ref();
        let parse_error = |field: String, err: serde_json::Error| MachineDataError::Parse {
            path: origin.to_path_buf(),
            field: if field == "." {
                "(top level)".to_owned()
            } else {
                field
            },
            message: err.to_string(),
        };
        let mut deserializer = serde_json::Deserializer::from_str(text);
        let data: Self = serde_path_to_error::deserialize(&mut deserializer)
            .map_err(|err| parse_error(err.path().to_string(), err.into_inner()))?;
        deserializer
            .end()
            .map_err(|err| parse_error(".".to_owned(), err))?;
        data.validate()
            .map_err(|invalid| MachineDataError::Invalid {
                path: origin.to_path_buf(),
                invalid,
            })?;
        Ok(data)
    }

    /// Checks every rule; the first violation found is returned.
    ///
    /// Rules: all numbers finite; resistances, inductance, magnet flux, inertias, pole
    /// pairs, currents, voltages, speeds, torques, sampling time and encoder resolution
    /// positive; grids strictly increasing with at least 2 points; FEM tables shaped
    /// `[n_iq][n_id]`; FEM torque equal to eq. 2 within [`TORQUE_TOLERANCE_NM`]; friction
    /// tables of equal length, speeds strictly increasing, friction opposing the motion.
    pub fn validate(&self) -> Result<(), InvalidField> {
        self.rsm.validate()?;
        self.fem.validate(self.rsm.pole_pairs)?;
        self.pmsm_load_machine.validate()?;
        self.shaft.validate()?;
        self.test_bench.validate()
    }
}

impl RsmData {
    fn validate(&self) -> Result<(), InvalidField> {
        positive("rsm.pole_pairs", f64::from(self.pole_pairs))?;
        for (name, value) in [
            ("rsm.stator_resistance_ohm", self.stator_resistance_ohm),
            (
                "rsm.stator_resistance_ohm_paper_table",
                self.stator_resistance_ohm_paper_table,
            ),
            (
                "rsm.rated_current_amplitude_a",
                self.rated_current_amplitude_a,
            ),
            ("rsm.max_current_amplitude_a", self.max_current_amplitude_a),
            (
                "rsm.max_phase_voltage_amplitude_v",
                self.max_phase_voltage_amplitude_v,
            ),
            ("rsm.rated_speed_rad_s", self.rated_speed_rad_s),
            ("rsm.rated_torque_nm", self.rated_torque_nm),
            ("rsm.rotor_inertia_kg_m2", self.rotor_inertia_kg_m2),
        ] {
            positive(name, value)?;
        }
        friction_table(
            ("rsm.friction_speed_rad_s", &self.friction_speed_rad_s),
            ("rsm.friction_nm", &self.friction_nm),
        )
    }
}

impl FemTables {
    /// Checks the grids, the table shapes, finiteness and the eq. 2 torque consistency.
    pub fn validate(&self, pole_pairs: u32) -> Result<(), InvalidField> {
        self.validate_structure()?;
        self.table("fem.torque_nm", &self.torque_nm)?;
        let c = 1.5 * f64::from(pole_pairs);
        for (k, &i_q) in self.i_q_a.iter().enumerate() {
            for (j, &i_d) in self.i_d_a.iter().enumerate() {
                let eq2_nm = c * (i_q * self.psi_d_wb[k][j] - i_d * self.psi_q_wb[k][j]);
                let table_nm = self.torque_nm[k][j];
                if (table_nm - eq2_nm).abs() > TORQUE_TOLERANCE_NM {
                    return Err(InvalidField::new(
                        format!("fem.torque_nm[{k}][{j}]"),
                        Problem::TorqueMismatch {
                            table_nm,
                            eq2_nm,
                            tolerance_nm: TORQUE_TOLERANCE_NM,
                        },
                    ));
                }
            }
        }
        Ok(())
    }

    /// Checks what interpolating `psi_d_wb` and `psi_q_wb` needs: both grids finite,
    /// strictly increasing with at least 2 points, both tables `[n_iq][n_id]` and finite
    /// (`torque_nm` is not looked at).
    pub fn validate_structure(&self) -> Result<(), InvalidField> {
        grid("fem.i_d_a", &self.i_d_a)?;
        grid("fem.i_q_a", &self.i_q_a)?;
        self.table("fem.psi_d_wb", &self.psi_d_wb)?;
        self.table("fem.psi_q_wb", &self.psi_q_wb)
    }

    fn table(&self, name: &str, table: &[Vec<f64>]) -> Result<(), InvalidField> {
        if table.len() != self.i_q_a.len() {
            return Err(InvalidField::new(
                name,
                Problem::LengthMismatch {
                    len: table.len(),
                    expected: self.i_q_a.len(),
                    of: "fem.i_q_a",
                },
            ));
        }
        for (k, row) in table.iter().enumerate() {
            if row.len() != self.i_d_a.len() {
                return Err(InvalidField::new(
                    format!("{name}[{k}]"),
                    Problem::LengthMismatch {
                        len: row.len(),
                        expected: self.i_d_a.len(),
                        of: "fem.i_d_a",
                    },
                ));
            }
            for (j, &value) in row.iter().enumerate() {
                if !value.is_finite() {
                    return Err(InvalidField::new(
                        format!("{name}[{k}][{j}]"),
                        Problem::NotFinite,
                    ));
                }
            }
        }
        Ok(())
    }
}

impl LoadMachineData {
    fn validate(&self) -> Result<(), InvalidField> {
        positive("pmsm_load_machine.pole_pairs", f64::from(self.pole_pairs))?;
        for (name, value) in [
            (
                "pmsm_load_machine.stator_resistance_ohm",
                self.stator_resistance_ohm,
            ),
            (
                "pmsm_load_machine.stator_inductance_h",
                self.stator_inductance_h,
            ),
            (
                "pmsm_load_machine.permanent_magnet_flux_wb",
                self.permanent_magnet_flux_wb,
            ),
            (
                "pmsm_load_machine.rated_current_amplitude_a",
                self.rated_current_amplitude_a,
            ),
            (
                "pmsm_load_machine.max_current_amplitude_a",
                self.max_current_amplitude_a,
            ),
            (
                "pmsm_load_machine.max_phase_voltage_amplitude_v",
                self.max_phase_voltage_amplitude_v,
            ),
            (
                "pmsm_load_machine.rotor_inertia_kg_m2",
                self.rotor_inertia_kg_m2,
            ),
            (
                "pmsm_load_machine.rated_speed_rad_s",
                self.rated_speed_rad_s,
            ),
            ("pmsm_load_machine.rated_torque_nm", self.rated_torque_nm),
            (
                "pmsm_load_machine.current_pi_kp_v_per_a",
                self.current_pi_kp_v_per_a,
            ),
            (
                "pmsm_load_machine.current_pi_ki_v_per_a_s",
                self.current_pi_ki_v_per_a_s,
            ),
            (
                "pmsm_load_machine.speed_pi_kp_nm_s_per_rad",
                self.speed_pi_kp_nm_s_per_rad,
            ),
            (
                "pmsm_load_machine.speed_pi_ki_nm_per_rad",
                self.speed_pi_ki_nm_per_rad,
            ),
        ] {
            positive(name, value)?;
        }
        Ok(())
    }
}

impl ShaftData {
    fn validate(&self) -> Result<(), InvalidField> {
        positive("shaft.total_inertia_kg_m2", self.total_inertia_kg_m2)?;
        friction_table(
            (
                "shaft.coupled_friction_speed_rad_s",
                &self.coupled_friction_speed_rad_s,
            ),
            ("shaft.coupled_friction_nm", &self.coupled_friction_nm),
        )
    }
}

impl TestBenchData {
    fn validate(&self) -> Result<(), InvalidField> {
        for (name, value) in [
            ("test_bench.dc_link_voltage_v", self.dc_link_voltage_v),
            (
                "test_bench.dc_link_voltage_setpoint_v",
                self.dc_link_voltage_setpoint_v,
            ),
            ("test_bench.sampling_time_s", self.sampling_time_s),
            (
                "test_bench.encoder_resolution_rad",
                self.encoder_resolution_rad,
            ),
            (
                "test_bench.reference_speed_rad_s",
                self.reference_speed_rad_s,
            ),
            (
                "test_bench.reference_speed_high_rad_s",
                self.reference_speed_high_rad_s,
            ),
        ] {
            positive(name, value)?;
        }
        Ok(())
    }
}

fn positive(name: &str, value: f64) -> Result<(), InvalidField> {
    if !value.is_finite() {
        Err(InvalidField::new(name, Problem::NotFinite))
    } else if value <= 0.0 {
        Err(InvalidField::new(name, Problem::NotPositive { value }))
    } else {
        Ok(())
    }
}

/// Finite and strictly increasing, at least 2 entries.
fn grid(name: &str, values: &[f64]) -> Result<(), InvalidField> {
    if values.len() < 2 {
        return Err(InvalidField::new(
            name,
            Problem::TooShort {
                len: values.len(),
                min: 2,
            },
        ));
    }
    for (n, &value) in values.iter().enumerate() {
        if !value.is_finite() {
            return Err(InvalidField::new(
                format!("{name}[{n}]"),
                Problem::NotFinite,
            ));
        }
        if n > 0 && value <= values[n - 1] {
            return Err(InvalidField::new(
                format!("{name}[{n}]"),
                Problem::NotIncreasing {
                    previous: values[n - 1],
                    value,
                },
            ));
        }
    }
    Ok(())
}

/// Speed grid strictly increasing, friction of the same length, finite, opposing motion
/// (`friction * speed >= 0`).
fn friction_table(
    (speed_name, speeds): (&'static str, &[f64]),
    (friction_name, friction): (&str, &[f64]),
) -> Result<(), InvalidField> {
    grid(speed_name, speeds)?;
    if friction.len() != speeds.len() {
        return Err(InvalidField::new(
            friction_name,
            Problem::LengthMismatch {
                len: friction.len(),
                expected: speeds.len(),
                of: speed_name,
            },
        ));
    }
    for (n, (&speed_rad_s, &friction_nm)) in speeds.iter().zip(friction).enumerate() {
        let field = || format!("{friction_name}[{n}]");
        if !friction_nm.is_finite() {
            return Err(InvalidField::new(field(), Problem::NotFinite));
        }
        if friction_nm * speed_rad_s < 0.0 {
            return Err(InvalidField::new(
                field(),
                Problem::FrictionSign {
                    speed_rad_s,
                    friction_nm,
                },
            ));
        }
    }
    Ok(())
}
