//! A blocking client: one request, one reply.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::protocol::{Reply, Request};

/// Where `octopusd` listens by default.
pub const DEFAULT_SOCKET: &str = "/run/octopus/octopusd.sock";

/// Why talking to the daemon failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// Nothing listens at the socket.
    #[error(
        "cannot connect to octopusd at {path}: {source} (is octopusd running? start it with `octopusd`, or pass --socket)"
    )]
    Connect {
        /// The socket path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The connection broke.
    #[error("connection to octopusd lost: {0}")]
    Io(#[from] std::io::Error),
    /// The daemon sent something that is not a reply.
    #[error("octopusd sent an invalid reply: {0}")]
    BadReply(String),
}

/// A connection to `octopusd` over its Unix socket.
pub struct Client {
    writer: UnixStream,
    reader: BufReader<UnixStream>,
}

impl Client {
    /// Connects to the socket at `path`.
    pub fn connect(path: &Path) -> Result<Self, ClientError> {
        let s = UnixStream::connect(path).map_err(|source| ClientError::Connect {
            path: path.to_path_buf(),
            source,
        })?;
        s.set_read_timeout(Some(Duration::from_secs(30)))?;
        Ok(Client {
            reader: BufReader::new(s.try_clone()?),
            writer: s,
        })
    }

    /// Sends a request and waits for its reply.
    pub fn call(&mut self, req: &Request) -> Result<Reply, ClientError> {
        let mut line = serde_json::to_string(req).expect("requests always serialize");
        line.push('\n');
        self.send_raw(&line)
    }

    /// Sends a raw line (for tests and tools) and waits for one reply.
    pub fn send_raw(&mut self, line: &str) -> Result<Reply, ClientError> {
        self.writer.write_all(line.as_bytes())?;
        self.next_reply()
    }

    /// Reads the next reply line (also used for subscription messages).
    pub fn next_reply(&mut self) -> Result<Reply, ClientError> {
        let mut buf = String::new();
        if self.reader.read_line(&mut buf)? == 0 {
            return Err(ClientError::Io(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                "octopusd closed the connection",
            )));
        }
        serde_json::from_str(buf.trim_end())
            .map_err(|e| ClientError::BadReply(format!("{e}: {buf}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_daemon_gives_a_helpful_error() {
        let e = Client::connect(Path::new("/nonexistent/octopusd.sock"))
            .err()
            .unwrap();
        let msg = e.to_string();
        assert!(
            msg.contains("/nonexistent/octopusd.sock") && msg.contains("is octopusd running"),
            "{msg}"
        );
    }
}
