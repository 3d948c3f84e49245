//! The two buses of both daemons (the vehicle's J1939 bus and the gearbox bus) and the outbox a
//! core's cycle fills with frames to send on them.

use dogsync_can::frame::Frame;

/// Which bus a frame came from or goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The vehicle's J1939 bus (engine, shift console, gateway).
    Vehicle = 0,
    /// The private gearbox bus (gateway and gearbox I/O unit).
    Gearbox = 1,
}

impl Side {
    /// The bus's name in logs and JSON ("vehicle", "gearbox").
    pub fn name(self) -> &'static str {
        match self {
            Side::Vehicle => "vehicle",
            Side::Gearbox => "gearbox",
        }
    }
}

/// Frames to send: (bus, frame). The shell reuses one buffer; pushing within capacity never allocates.
pub type Outbox = Vec<(Side, Frame)>;
