//! The I/O board's sensors (issue 3 item 6, `[plant.sensors]`), ideal by default as in the
//! authors' simulation (authors-simulation.md §3.8).
//!
//! * Phase currents, per channel: `(1 + gain_error) i + offset + noise`, then quantised to
//!   the ADC step (round to nearest).
//! * Encoder: mechanical angle plus mounting offset, truncated to the resolution (an
//!   incremental count), wrapped to `[0, 2 pi)`.
//! * Speed: true mechanical speed plus noise.
//! * DC-link voltage: true voltage plus noise, quantised.
//!
//! Noise is Gaussian from a ChaCha8 generator seeded with `seed` (ChaCha is portable and
//! value-stable, so the same seed gives the same noise bit for bit). Draws happen only for
//! channels with a non-zero standard deviation, in the fixed order a, b, c, speed, DC link.

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rsm_config::SensorsConfig;

/// Quantisation to the nearest multiple of `lsb` (`lsb = 0`: none).
fn quantise(value: f64, lsb: f64) -> f64 {
    if lsb > 0.0 {
        lsb * (value / lsb).round()
    } else {
        value
    }
}

/// What the sensors deliver at one sampling instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorReading {
    /// Phase currents (a, b, c) in A.
    pub i_abc_a: [f64; 3],
    /// Encoder mechanical angle in rad, in `[0, 2 pi)`.
    pub theta_m_rad: f64,
    /// Mechanical speed in rad/s.
    pub omega_m_rad_s: f64,
    /// DC-link voltage in V.
    pub u_dc_v: f64,
}

/// The sensor models with their noise generator.
#[derive(Clone, Debug)]
pub struct Sensors {
    config: SensorsConfig,
    rng: ChaCha8Rng,
}

impl Sensors {
    /// Sensors as configured, the generator seeded with `config.seed`.
    pub fn new(config: &SensorsConfig) -> Self {
        Self {
            config: config.clone(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
        }
    }

    fn noise(&mut self, std: f64) -> f64 {
        if std > 0.0 {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            std * z
        } else {
            0.0
        }
    }

    /// One sample of the true phase currents, angle, speed and DC-link voltage.
    pub fn read(
        &mut self,
        i_abc_a: &Vector3<f64>,
        theta_m_rad: f64,
        omega_m_rad_s: f64,
        u_dc_v: f64,
    ) -> SensorReading {
        let mut currents = [0.0; 3];
        for (phase, measured) in currents.iter_mut().enumerate() {
            let raw = (1.0 + self.config.current_gain_error[phase]) * i_abc_a[phase]
                + self.config.current_offset_a[phase]
                + self.noise(self.config.current_noise_std_a);
            *measured = quantise(raw, self.config.current_lsb_a);
        }
        let omega = omega_m_rad_s + self.noise(self.config.speed_noise_std_rad_s);
        let u_dc = quantise(
            u_dc_v + self.noise(self.config.dc_link_noise_std_v),
            self.config.dc_link_lsb_v,
        );
        let mut angle = theta_m_rad + self.config.encoder_offset_rad;
        let resolution = self.config.encoder_resolution_rad;
        if resolution > 0.0 {
            angle = resolution * (angle / resolution).floor();
        }
        SensorReading {
            i_abc_a: currents,
            theta_m_rad: wrap_angle_rad(angle),
            omega_m_rad_s: omega,
            u_dc_v: u_dc,
        }
    }
}

/// `angle` wrapped to `[0, 2 pi)`.
pub fn wrap_angle_rad(angle: f64) -> f64 {
    let wrapped = angle.rem_euclid(std::f64::consts::TAU);
    // rem_euclid can round up to exactly 2 pi for tiny negative inputs.
    if wrapped >= std::f64::consts::TAU {
        0.0
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_sensors_pass_values_through() {
        let mut sensors = Sensors::new(&SensorsConfig::default());
        let i = Vector3::new(1.5, -0.25, -1.25);
        let reading = sensors.read(&i, 7.0, 157.0, 556.0);
        assert_eq!(reading.i_abc_a, [1.5, -0.25, -1.25]);
        assert_eq!(reading.theta_m_rad, 7.0 - std::f64::consts::TAU);
        assert_eq!(reading.omega_m_rad_s, 157.0);
        assert_eq!(reading.u_dc_v, 556.0);
    }

    #[test]
    fn gain_offset_quantisation_and_encoder() {
        let config = SensorsConfig {
            current_gain_error: [0.1, 0.0, -0.1],
            current_offset_a: [0.0, 0.5, 0.0],
            current_lsb_a: 0.25,
            encoder_resolution_rad: std::f64::consts::TAU / 2048.0,
            encoder_offset_rad: 0.0,
            dc_link_lsb_v: 2.0,
            ..SensorsConfig::default()
        };
        let mut sensors = Sensors::new(&config);
        let reading = sensors.read(&Vector3::new(10.0, 1.0, -11.0), 0.01, 0.0, 556.9);
        assert_eq!(reading.i_abc_a, [11.0, 1.5, -10.0]);
        // 0.01 rad = 3.26 counts of 2 pi/2048 -> 3 counts.
        assert!((reading.theta_m_rad - 3.0 * std::f64::consts::TAU / 2048.0).abs() < 1e-15);
        assert_eq!(reading.u_dc_v, 556.0);
    }

    #[test]
    fn wrap_is_in_range() {
        for angle in [-1e-18, -7.0, 0.0, std::f64::consts::TAU, 1e6] {
            let w = wrap_angle_rad(angle);
            assert!((0.0..std::f64::consts::TAU).contains(&w), "{angle} -> {w}");
        }
    }
}
