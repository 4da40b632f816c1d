//! The operator protocol of `octopusd` and a blocking client for it.
//!
//! One request per line, one reply per request, both JSON objects. See
//! `docs/protocol.md`. The parser lives here (not in the daemon) so that the
//! client, the daemon and the fuzz targets share exactly one definition.
#![deny(missing_docs)]

mod client;
mod protocol;

pub use client::{Client, ClientError, DEFAULT_SOCKET};
pub use protocol::{
    ErrorCode, MAX_REQUEST_BYTES, ProtocolError, Reply, Request, Status, parse_request,
};
