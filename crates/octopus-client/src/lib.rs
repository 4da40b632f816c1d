//! The operator protocol of `octopusd` and a blocking client for it.
//!
//! One request per line, one reply per request, both JSON objects. See
//! `docs/protocol.md`. The parser lives here (not in the daemon) so that the
//! client, the daemon and the fuzz targets share exactly one definition.
#![deny(missing_docs)]

mod client;
mod protocol;

pub use client::{
    Call, Client, ClientError, DEFAULT_SOCKET, LeasedClient, SecretFileError, read_secret_file,
};
pub use protocol::{
    ErrorCode, MAX_REQUEST_BYTES, ProtocolError, Reply, Request, Secret, Status, parse_request,
};
