//! CAN layer: frames, J1939 identifiers and address claim, DBC-driven codec, candump logs,
//! the async bus trait with SocketCAN / in-memory / candump implementations, and the TX safety gate.
//!
//! Pure core: `frame`, `j1939`, `dbc`, `codec`, `candump` (parsing/formatting), `gate` — no tokio, no
//! sockets, time is an argument. `bus` is the I/O shell.
pub mod bus;
pub mod candump;
pub mod codec;
pub mod dbc;
pub mod frame;
pub mod gate;
pub mod j1939;

pub use codec::Codec;
pub use frame::Frame;

/// Errors that combine the layers (loading a codec from files).
#[derive(Debug, thiserror::Error)]
pub enum CanError {
    #[error(transparent)]
    Dbc(#[from] dbc::DbcError),
    #[error(transparent)]
    Codec(#[from] codec::CodecError),
}
