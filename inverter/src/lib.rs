//! Inverter mathematics: amplitude-invariant Clarke and Park transforms, two-level
//! space-vector modulation, and the voltage limits (disk, inverter hexagon, dq safety hexagon).
