//! The four timestamps of one period and what they give without synchronised clocks.

/// The instants of period k: t1, t4 on the board's clock, t2, t3 on the host's.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Timestamps {
    /// t1: board send instant of MEAS k (MEAS header `send_ns`; echoed in ACT k).
    pub board_meas_tx_ns: u64,
    /// t2: host receive instant of MEAS k (ACT `host_rx_ns`).
    pub host_meas_rx_ns: u64,
    /// t3: host send instant of ACT k (ACT header `send_ns`).
    pub host_act_tx_ns: u64,
    /// t4: board receive instant of ACT k (`last_act_rx_ns` of the MEAS whose
    /// `last_act_period` is k).
    pub board_act_rx_ns: u64,
}

impl Timestamps {
    /// Host residence t3 - t2 (host clock only: exact). `None` if t3 < t2.
    pub const fn host_residence_ns(&self) -> Option<u64> {
        self.host_act_tx_ns.checked_sub(self.host_meas_rx_ns)
    }

    /// Board span t4 - t1 (board clock only: exact). `None` if t4 < t1.
    pub const fn board_span_ns(&self) -> Option<u64> {
        self.board_act_rx_ns.checked_sub(self.board_meas_tx_ns)
    }

    /// Round trip on the wire (both ways, without the host's residence):
    /// (t4 - t1) - (t3 - t2). Exact whatever the clock offset (up to the clocks' rate
    /// difference over t4 - t1). `None` if an interval or the result is negative.
    pub const fn round_trip_ns(&self) -> Option<u64> {
        match (self.board_span_ns(), self.host_residence_ns()) {
            (Some(span), Some(residence)) => span.checked_sub(residence),
            _ => None,
        }
    }

    /// Wire time of one way estimated as half the round trip (the clocks are not
    /// synchronised, so the split between the two ways is unknown; the error of this
    /// estimate is half the difference of the two ways, at most half the round trip).
    pub const fn one_way_estimate_ns(&self) -> Option<u64> {
        match self.round_trip_ns() {
            Some(rtt) => Some(rtt / 2),
            None => None,
        }
    }

    /// Host clock minus board clock, estimated as ((t2 - t1) + (t3 - t4)) / 2 (the NTP
    /// estimate; exact if both ways take equally long).
    pub const fn clock_offset_estimate_ns(&self) -> i128 {
        let a = self.host_meas_rx_ns as i128 - self.board_meas_tx_ns as i128;
        let b = self.host_act_tx_ns as i128 - self.board_act_rx_ns as i128;
        (a + b) / 2
    }
}
