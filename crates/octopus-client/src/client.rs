//! A blocking client: one request, one reply; and a client that holds the
//! motion lease with a heartbeat thread.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::protocol::{ProtocolError, Reply, Request, Secret};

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
        /// The socket path (or TCP address).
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
    /// The daemon refused a request the client needs (authentication, the
    /// lease).
    #[error("{}", refused_text(cmd, &error.message))]
    Refused {
        /// The request refused.
        cmd: &'static str,
        /// The daemon's error (code and message; for `not_owner` the
        /// message names the holder).
        error: ProtocolError,
    },
}

/// "`cmd` refused: why", without repeating a prefix the daemon already gave.
fn refused_text(cmd: &str, message: &str) -> String {
    if message.starts_with(cmd) {
        message.to_string()
    } else {
        format!("{cmd} refused: {message}")
    }
}

/// Anything that sends a request and returns its reply: a [`Client`] or a
/// [`LeasedClient`] (so that tools and tests can share helpers).
pub trait Call {
    /// Sends `req` and waits for its reply.
    fn call(&mut self, req: &Request) -> Result<Reply, ClientError>;
}

type Reader = BufReader<Box<dyn Read + Send>>;

/// A connection to `octopusd` over its Unix socket or TCP.
pub struct Client {
    writer: Box<dyn Write + Send>,
    reader: Reader,
}

/// How long a reply may take before the client gives up.
const REPLY_TIMEOUT: Duration = Duration::from_secs(30);

impl Client {
    /// Connects to the socket at `path`.
    pub fn connect(path: &Path) -> Result<Self, ClientError> {
        let s = UnixStream::connect(path).map_err(|source| ClientError::Connect {
            path: path.to_path_buf(),
            source,
        })?;
        s.set_read_timeout(Some(REPLY_TIMEOUT))?;
        Ok(Client {
            reader: BufReader::new(Box::new(s.try_clone()?)),
            writer: Box::new(s),
        })
    }

    /// Connects over TCP (loopback, or a remote daemon: then
    /// [`Client::authenticate`] before anything else).
    pub fn connect_tcp(addr: SocketAddr) -> Result<Self, ClientError> {
        let s = TcpStream::connect_timeout(&addr, Duration::from_secs(10)).map_err(|source| {
            ClientError::Connect {
                path: PathBuf::from(format!("tcp {addr}")),
                source,
            }
        })?;
        s.set_read_timeout(Some(REPLY_TIMEOUT))?;
        s.set_nodelay(true)?;
        Ok(Client {
            reader: BufReader::new(Box::new(s.try_clone()?)),
            writer: Box::new(s),
        })
    }

    /// Sends the pre-shared key (`auth`). A wrong key is refused and the
    /// daemon closes the connection.
    pub fn authenticate(&mut self, token: &str) -> Result<(), ClientError> {
        let r = self.call(&Request::Auth {
            token: Secret::new(token),
        })?;
        expect_ok("auth", r).map(|_| ())
    }

    /// Sends a request and waits for its reply. A request the daemon's
    /// range checks ([`Request::validate`]) refuse is not sent: the reply
    /// is the refusal the daemon would give.
    pub fn call(&mut self, req: &Request) -> Result<Reply, ClientError> {
        if let Err(e) = req.validate() {
            return Ok(Reply::err(req.name(), e));
        }
        let mut line = serde_json::to_string(req).expect("requests always serialize");
        line.push('\n');
        self.send_raw(&line)
    }

    /// Sends a raw line (for tests and tools) and waits for one reply.
    pub fn send_raw(&mut self, line: &str) -> Result<Reply, ClientError> {
        self.writer.write_all(line.as_bytes())?;
        self.writer.flush()?;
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

    /// Takes the motion lease and keeps it with a heartbeat thread (see
    /// [`LeasedClient`]).
    pub fn acquire_lease(self) -> Result<LeasedClient, ClientError> {
        LeasedClient::acquire(self)
    }
}

impl Call for Client {
    fn call(&mut self, req: &Request) -> Result<Reply, ClientError> {
        Client::call(self, req)
    }
}

fn expect_ok(cmd: &'static str, r: Reply) -> Result<Reply, ClientError> {
    if r.ok {
        return Ok(r);
    }
    Err(ClientError::Refused {
        cmd,
        error: r.error.unwrap_or_else(|| {
            ProtocolError::new(crate::ErrorCode::Failed, "refused without a reason")
        }),
    })
}

/// A connection that holds the motion lease.
///
/// A helper thread sends `heartbeat` every quarter of the lease timeout (the
/// daemon says which in its `lease` reply), so the lease survives however
/// long the caller waits between its own requests. The connection sits
/// behind a mutex that only this client's two threads take: one request and
/// its reply at a time, so replies never interleave. Do not `subscribe` on
/// a leased connection (the daemon refuses it: a streaming connection cannot
/// heartbeat); use a second, plain [`Client`] to watch.
///
/// [`LeasedClient::release`] gives the lease back deliberately. Dropping the
/// client without releasing it (an error path, a panic) stops the heartbeats
/// and closes the connection, which the daemon treats as a lost operator:
/// the robot finishes its step and stops. That is on purpose: a tool that
/// died must not leave the robot walking.
pub struct LeasedClient {
    conn: Arc<Mutex<Client>>,
    lost: Arc<Mutex<Option<String>>>,
    stop: Option<mpsc::Sender<()>>,
    thread: Option<JoinHandle<()>>,
    client_id: u64,
    timeout_s: f64,
}

impl LeasedClient {
    /// Sends `lease` on `client` and starts the heartbeats. Refused
    /// (`not_owner`, naming the holder) while another connection holds it.
    pub fn acquire(mut client: Client) -> Result<Self, ClientError> {
        let r = expect_ok("lease", client.call(&Request::Lease)?)?;
        let data = r.data.unwrap_or_default();
        let timeout_s = data["timeout_s"]
            .as_f64()
            .filter(|t| t.is_finite() && *t > 0.0)
            .ok_or_else(|| ClientError::BadReply(format!("lease without timeout_s: {data}")))?;
        let client_id = data["client"].as_u64().unwrap_or(0);
        let period = Duration::from_secs_f64(timeout_s / 4.0);
        let conn = Arc::new(Mutex::new(client));
        let lost = Arc::new(Mutex::new(None));
        let (stop, stopped) = mpsc::channel::<()>();
        let thread = {
            let conn = conn.clone();
            let lost = lost.clone();
            std::thread::Builder::new()
                .name("octopus-heartbeat".into())
                .spawn(move || {
                    loop {
                        match stopped.recv_timeout(period) {
                            Err(RecvTimeoutError::Timeout) => {}
                            _ => return,
                        }
                        let r = conn
                            .lock()
                            .expect("connection lock")
                            .call(&Request::Heartbeat);
                        let why = match r {
                            Ok(r) if r.ok => continue,
                            Ok(r) => r.error.map(|e| e.message).unwrap_or_default(),
                            Err(e) => e.to_string(),
                        };
                        *lost.lock().expect("lost lock") = Some(why);
                        return;
                    }
                })?
        };
        Ok(LeasedClient {
            conn,
            lost,
            stop: Some(stop),
            thread: Some(thread),
            client_id,
            timeout_s,
        })
    }

    /// The daemon's number for this connection (what `not_owner` refusals
    /// and `status.lease.holder` show to others).
    pub fn client_id(&self) -> u64 {
        self.client_id
    }

    /// The lease timeout the daemon applies (s, wall clock).
    pub fn timeout_s(&self) -> f64 {
        self.timeout_s
    }

    /// Why the heartbeats stopped (the daemon refused one or the connection
    /// broke), if they did: the lease is then gone.
    pub fn lost(&self) -> Option<String> {
        self.lost.lock().expect("lost lock").clone()
    }

    /// Sends a request and waits for its reply.
    pub fn call(&mut self, req: &Request) -> Result<Reply, ClientError> {
        self.conn.lock().expect("connection lock").call(req)
    }

    /// Sends a raw line and waits for one reply.
    pub fn send_raw(&mut self, line: &str) -> Result<Reply, ClientError> {
        self.conn.lock().expect("connection lock").send_raw(line)
    }

    fn stop_heartbeats(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Gives the lease back deliberately (no link-lost event) and returns the
    /// plain connection.
    pub fn release(mut self) -> Result<Client, ClientError> {
        self.stop_heartbeats();
        let conn = std::mem::replace(&mut self.conn, Arc::new(Mutex::new(dead_client())));
        let Ok(conn) = Arc::try_unwrap(conn) else {
            unreachable!("the heartbeat thread has ended and held the only other handle")
        };
        let mut conn = conn.into_inner().expect("connection lock");
        expect_ok("release", conn.call(&Request::Release)?)?;
        Ok(conn)
    }
}

/// A placeholder connection (reads nothing, writes nowhere).
fn dead_client() -> Client {
    Client {
        writer: Box::new(std::io::sink()),
        reader: BufReader::new(Box::new(std::io::empty())),
    }
}

impl Call for LeasedClient {
    fn call(&mut self, req: &Request) -> Result<Reply, ClientError> {
        LeasedClient::call(self, req)
    }
}

impl Drop for LeasedClient {
    fn drop(&mut self) {
        self.stop_heartbeats();
    }
}

/// Why a secret (token) file was refused.
#[derive(Debug, thiserror::Error)]
pub enum SecretFileError {
    /// It cannot be read.
    #[error("cannot read the token file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Group or others may access it.
    #[error(
        "the token file {path} has mode {mode:04o}: a pre-shared key must be accessible by its \
         owner only (no group or other permission bits; chmod 600 {path})"
    )]
    Permissions {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Not a regular file.
    #[error("the token file {path} is not a regular file")]
    NotAFile {
        /// The file.
        path: PathBuf,
    },
    /// Not UTF-8 text.
    #[error("the token file {path} is not UTF-8 text")]
    NotText {
        /// The file.
        path: PathBuf,
    },
}

/// Reads a pre-shared key from `path`, refusing a file that group or others
/// may read or write (rule shared by the daemon and `octoctl`). Surrounding
/// whitespace (a trailing newline) is removed. The key is never put into an
/// error message.
pub fn read_secret_file(path: &Path) -> Result<Secret, SecretFileError> {
    let err = |source| SecretFileError::Read {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(err)?;
    if !meta.is_file() {
        return Err(SecretFileError::NotAFile {
            path: path.to_path_buf(),
        });
    }
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(SecretFileError::Permissions {
            path: path.to_path_buf(),
            mode,
        });
    }
    let bytes = std::fs::read(path).map_err(err)?;
    let text = String::from_utf8(bytes).map_err(|_| SecretFileError::NotText {
        path: path.to_path_buf(),
    })?;
    let key = Secret::new(text.trim());
    drop(Secret::new(text));
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A client on one end of a socket pair, and the daemon's end.
    fn pair() -> (Client, UnixStream) {
        let (ours, theirs) = UnixStream::pair().unwrap();
        // A request wrongly sent waits for a reply that never comes: fail.
        ours.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        theirs.set_nonblocking(true).unwrap();
        let c = Client {
            reader: BufReader::new(Box::new(ours.try_clone().unwrap())),
            writer: Box::new(ours),
        };
        (c, theirs)
    }

    #[test]
    fn out_of_range_requests_are_refused_before_sending() {
        // A NaN stride would be JSON `null` on the wire: "default stride".
        for stride in [f64::NAN, f64::INFINITY, 0.0, 0.6] {
            let (mut c, mut daemon) = pair();
            let r = c
                .call(&Request::Walk {
                    steps: 2,
                    stride_m: Some(stride),
                    heading_deg: 0.0,
                })
                .unwrap();
            assert!(!r.ok, "stride {stride}: {r:?}");
            let e = r.error.unwrap();
            assert_eq!(e.code, crate::ErrorCode::BadParameter);
            assert!(e.message.contains("walk.stride_m"), "{}", e.message);
            let mut buf = [0u8; 64];
            let sent = daemon.read(&mut buf);
            assert!(
                matches!(&sent, Err(e) if e.kind() == std::io::ErrorKind::WouldBlock),
                "stride {stride}: sent {sent:?}"
            );
        }
        // A valid request does go out.
        let (mut c, mut daemon) = pair();
        std::thread::spawn(move || {
            daemon.set_nonblocking(false).unwrap();
            let mut line = String::new();
            BufReader::new(daemon.try_clone().unwrap())
                .read_line(&mut line)
                .unwrap();
            assert!(line.contains("\"stride_m\":0.2"), "{line}");
            daemon
                .write_all(Reply::ok("walk", None).to_line().as_bytes())
                .unwrap();
        });
        let r = c
            .call(&Request::Walk {
                steps: 2,
                stride_m: Some(0.2),
                heading_deg: 0.0,
            })
            .unwrap();
        assert!(r.ok, "{r:?}");
    }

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

    #[test]
    fn secret_files_must_be_owner_only() {
        let dir = std::env::temp_dir().join(format!("octopus-secret-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("token");
        std::fs::write(&f, "0123456789abcdef-key\n").unwrap();
        for mode in [0o644, 0o640, 0o604, 0o620, 0o602] {
            std::fs::set_permissions(&f, std::fs::Permissions::from_mode(mode)).unwrap();
            let e = read_secret_file(&f).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains(f.to_str().unwrap()) && msg.contains("owner only"),
                "{msg}"
            );
            assert!(!msg.contains("0123456789abcdef"), "{msg}");
        }
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(
            read_secret_file(&f).unwrap().expose(),
            "0123456789abcdef-key"
        );
        assert!(matches!(
            read_secret_file(&dir),
            Err(SecretFileError::NotAFile { .. }) | Err(SecretFileError::Permissions { .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
    }
}
