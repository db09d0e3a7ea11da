//! The switching inverter's edge scheduler over one period: the nominal edges of the
//! centre-aligned 7-segment pattern ([`rsm_inverter::segments_from_duty`]) and the edges
//! delayed by the dead time (see [`crate::plant`], "Inverter").
//!
//! The plant integrates the state between [`EdgeScheduler::next_time_s`] instants with the
//! leg levels [`EdgeScheduler::legs`] and then lets the scheduler [`EdgeScheduler::cross`]
//! the instant, where it asks for the phase currents (which diode conducts) only for the
//! edges a dead time can delay.

use nalgebra::Vector3;
use rsm_inverter::{SwitchState, segments_from_duty};

/// A nominal edge of the switching pattern: at `time_s` leg `leg` goes to `level`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Edge {
    time_s: f64,
    leg: usize,
    level: bool,
}

/// An edge of one leg delayed by the dead time.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Delayed {
    time_s: f64,
    level: bool,
}

/// The leg levels and the edges still to come in one switching period (no allocation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct EdgeScheduler {
    period_s: f64,
    dead_time_s: f64,
    /// The nominal edges in time order (a 7-segment pattern has at most 6), the first
    /// `edge_count` valid.
    edges: [Edge; 6],
    edge_count: usize,
    /// Index of the first nominal edge not yet crossed.
    next_edge: usize,
    /// Leg levels now.
    legs: SwitchState,
    /// Edges delayed by the dead time, at most one per leg.
    delayed: [Option<Delayed>; 3],
}

impl EdgeScheduler {
    /// The schedule of the period `[0, period_s)` for `duty` with the dead time
    /// `dead_time_s`, at `offset_s` into the period (edges before it are taken as nominal).
    #[inline]
    pub fn new(duty: &Vector3<f64>, period_s: f64, dead_time_s: f64, offset_s: f64) -> Self {
        let segments = segments_from_duty(duty);
        // The nominal edges: at each segment boundary, the legs whose level changes.
        let mut edges = [Edge {
            time_s: period_s,
            leg: 0,
            level: false,
        }; 6];
        let mut edge_count = 0;
        let mut t_boundary = 0.0;
        for pair in segments.windows(2) {
            t_boundary += pair[0].duration_ratio * period_s;
            for leg in 0..3 {
                if pair[0].state[leg] != pair[1].state[leg]
                    && let Some(slot) = edges.get_mut(edge_count)
                {
                    *slot = Edge {
                        time_s: t_boundary.min(period_s),
                        leg,
                        level: pair[1].state[leg],
                    };
                    edge_count += 1;
                }
            }
        }
        // Leg levels at the offset.
        let mut legs = segments[0].state;
        let mut next_edge = 0;
        while next_edge < edge_count && edges[next_edge].time_s <= offset_s {
            let edge = edges[next_edge];
            legs[edge.leg] = edge.level;
            next_edge += 1;
        }
        Self {
            period_s,
            dead_time_s,
            edges,
            edge_count,
            next_edge,
            legs,
            delayed: [None; 3],
        }
    }

    /// The leg levels now (until [`EdgeScheduler::next_time_s`]).
    #[inline]
    pub fn legs(&self) -> SwitchState {
        self.legs
    }

    /// The next instant a leg may change: the next nominal or delayed edge, at most the
    /// period end.
    #[inline]
    pub fn next_time_s(&self) -> f64 {
        let t_nominal = if self.next_edge < self.edge_count {
            self.edges[self.next_edge].time_s
        } else {
            self.period_s
        };
        let t_delayed = self
            .delayed
            .iter()
            .flatten()
            .fold(self.period_s, |t, d| t.min(d.time_s));
        t_nominal.min(t_delayed).min(self.period_s)
    }

    /// Crosses the instant `t_s` (a [`EdgeScheduler::next_time_s`]): applies the delayed
    /// edges due, then the nominal ones, each delayed by the dead time when its phase
    /// current flows through the diode that keeps the old level (rising edge for `i > 0`,
    /// falling edge for `i < 0`); an edge delayed past the period end is cut at the end.
    /// `phase_currents_a` gives the phase currents now; it is called at most once, and
    /// only when a dead time can delay an edge.
    #[inline]
    pub fn cross(&mut self, t_s: f64, phase_currents_a: impl Fn() -> Vector3<f64>) {
        let mut currents: Option<Vector3<f64>> = None;
        for (leg, pending) in self.delayed.iter_mut().enumerate() {
            if let Some(d) = *pending
                && d.time_s <= t_s
            {
                self.legs[leg] = d.level;
                *pending = None;
            }
        }
        while self.next_edge < self.edge_count && self.edges[self.next_edge].time_s <= t_s {
            let Edge { time_s, leg, level } = self.edges[self.next_edge];
            self.next_edge += 1;
            // A pulse shorter than the dead time is swallowed: a still pending edge of
            // this leg is superseded by the new one.
            self.delayed[leg] = None;
            let delay = self.dead_time_s > 0.0 && {
                let i_phase = currents.get_or_insert_with(&phase_currents_a)[leg];
                if level { i_phase > 0.0 } else { i_phase < 0.0 }
            };
            if delay {
                self.delayed[leg] = Some(Delayed {
                    time_s: (time_s + self.dead_time_s).min(self.period_s),
                    level,
                });
            } else {
                self.legs[leg] = level;
            }
        }
    }
}
