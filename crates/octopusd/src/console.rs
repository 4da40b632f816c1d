//! `octopusd --console ADDR`: the web operator console. A small HTTP server
//! on its own threads serves the single-page console (HTML, CSS and script
//! embedded in the binary: nothing is fetched from anywhere else) and one
//! WebSocket per open page, over which the page sends operator protocol
//! requests (`octopus_client::Request` as JSON text frames) and receives
//! `octopus_client::Reply` messages: the answers, in order, and a `state`
//! reply pushed 10 times a second (what `subscribe` streams, plus the
//! live view of [`crate::live`]).
//!
//! One control path: every request goes through [`crate::server::answer`],
//! the same dispatch as `octoctl`'s socket, so the same validation, lease,
//! deadman and loop rules apply. Each page is one operator client: closing
//! the tab (or losing the link) while it holds the lease is a link loss, and
//! the robot finishes its step into stance and stops.
//!
//! Access: without a pre-shared key the console binds loopback only and
//! accepts only loopback/`localhost` `Host` names (no DNS rebinding). With a
//! key (`--auth-token-file`) every page must send it first (`auth`) on any
//! address. WebSocket upgrades must come from the console's own origin (no
//! other site can drive the robot through the operator's browser).
//!
//! Bounds: at most [`MAX_CONNECTIONS`] at once, request heads of at most
//! [`MAX_HEAD_BYTES`], WebSocket messages of at most `MAX_REQUEST_BYTES`,
//! the same request rate limit as the socket, and connections silent for
//! [`IDLE_TIMEOUT`] are closed (the page's browser answers our pings).

use std::io::{Read, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_client::{ErrorCode, MAX_REQUEST_BYTES, ProtocolError, Reply, Request, parse_request};
use octopus_gait::{Workspace, support_margin_m};
use octopus_kinematics::Vec3;
use octopus_safety::AuthToken;
use serde_json::{Value, json};
use tungstenite::protocol::{Role, WebSocketConfig};
use tungstenite::{Message, WebSocket};

use crate::live::{ForceSample, LiveEvent};
use crate::server::{self, Conn, Shared};

/// Connections (page loads and WebSockets) served at once; more are
/// answered `503` and closed.
pub const MAX_CONNECTIONS: usize = 16;
/// Longest HTTP request head accepted (bytes).
pub const MAX_HEAD_BYTES: usize = 8192;
/// Time a client has to send its request head.
pub const HEAD_TIMEOUT: Duration = Duration::from_secs(5);
/// A WebSocket from which nothing (not even a pong) arrived for this long is closed.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(10);
/// Time an unauthenticated WebSocket has to send the key.
pub const AUTH_TIMEOUT: Duration = Duration::from_secs(60);
/// Period of the pushed `state` (a mode or fault change is pushed at once).
pub const STATE_PERIOD: Duration = Duration::from_millis(100);
/// Period of our WebSocket pings.
const PING_PERIOD: Duration = Duration::from_secs(2);
/// How long one read waits before the connection's thread looks at the
/// state again (a mode change, e.g. an e-stop, reaches the page this much
/// after the bridge has it, at most).
const POLL: Duration = Duration::from_millis(2);
/// A write that cannot make progress for this long closes the connection.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// The embedded page.
const INDEX_HTML: &str = include_str!("../assets/console.html");
/// The page's script.
const CONSOLE_JS: &str = include_str!("../assets/console.js");
/// The page's style sheet.
const CONSOLE_CSS: &str = include_str!("../assets/console.css");

/// What every console connection shares.
pub struct Console {
    addr: SocketAddr,
    token: Option<Arc<AuthToken>>,
    workspace: Workspace,
    active: AtomicUsize,
}

impl Console {
    /// The console for a listener bound to `addr`; `token` is required from
    /// every page when given. `workspace` computes the centre of mass shown.
    pub fn new(addr: SocketAddr, token: Option<Arc<AuthToken>>, workspace: Workspace) -> Self {
        Console {
            addr,
            token,
            workspace,
            active: AtomicUsize::new(0),
        }
    }
}

/// Binds the console's listener. A non-loopback address (including the
/// unspecified `0.0.0.0`/`::`) is refused unless a key is configured.
pub fn bind(addr: SocketAddr, token: Option<&AuthToken>) -> Result<TcpListener> {
    if !addr.ip().is_loopback() && token.is_none() {
        bail!(
            "--console {addr} is not a loopback address: a console reachable from the network \
             needs a pre-shared key (--auth-token-file PATH: at least {} bytes, in a file only \
             its owner may access), which every page must enter before it sees or commands \
             anything",
            AuthToken::MIN_BYTES
        );
    }
    TcpListener::bind(addr).with_context(|| format!("cannot bind the console on {addr}"))
}

/// Accepts console clients until the daemon stops, one thread per connection.
pub fn serve(listener: TcpListener, shared: Arc<Shared>, console: Arc<Console>) {
    listener.set_nonblocking(true).ok();
    while !shared.stopping.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((mut stream, peer)) => {
                stream.set_nonblocking(false).ok();
                stream.set_nodelay(true).ok();
                if console.active.fetch_add(1, Ordering::AcqRel) >= MAX_CONNECTIONS {
                    console.active.fetch_sub(1, Ordering::AcqRel);
                    stream.set_write_timeout(Some(WRITE_TIMEOUT)).ok();
                    let body = format!(
                        "the console serves at most {MAX_CONNECTIONS} connections at once; \
                         close another page and reload\n"
                    );
                    respond(
                        &mut stream,
                        "503 Service Unavailable",
                        "text/plain",
                        body.as_bytes(),
                    );
                    continue;
                }
                let (shared, console) = (shared.clone(), console.clone());
                let spawned = std::thread::Builder::new()
                    .name("octopus-console".into())
                    .spawn(move || {
                        connection(stream, peer, &shared, &console);
                        console.active.fetch_sub(1, Ordering::AcqRel);
                    });
                if spawned.is_err() {
                    eprintln!("octopusd: console: cannot start a thread for {peer}");
                }
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// Writes a complete response with the console's security headers and
/// closes the exchange (no keep-alive: one request per connection).
fn respond(stream: &mut TcpStream, status: &str, content_type: &str, body: &[u8]) {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\n\
         Referrer-Policy: no-referrer\r\nX-Frame-Options: DENY\r\n\
         Content-Security-Policy: default-src 'none'; script-src 'self'; style-src 'self'; \
         img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; \
         form-action 'none'\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let _ = stream.write_all(head.as_bytes());
    let _ = stream.write_all(body);
    let _ = stream.flush();
}

/// Reads the request head (up to the blank line), bounded in size and time.
fn read_head(stream: &mut TcpStream) -> Option<Vec<u8>> {
    stream.set_read_timeout(Some(HEAD_TIMEOUT)).ok()?;
    let deadline = Instant::now() + HEAD_TIMEOUT;
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        if buf.windows(4).any(|w| w == b"\r\n\r\n") {
            return Some(buf);
        }
        if buf.len() >= MAX_HEAD_BYTES || Instant::now() > deadline {
            return None;
        }
        match stream.read(&mut chunk) {
            Ok(0) | Err(_) => return None,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
        }
    }
}

/// The parts of a request the console looks at.
struct Head {
    method: String,
    path: String,
    host: Option<String>,
    origin: Option<String>,
    upgrade: bool,
    ws_key: Option<String>,
    ws_version: Option<String>,
}

fn parse_head(raw: &[u8]) -> Option<Head> {
    let mut headers = [httparse::EMPTY_HEADER; 48];
    let mut req = httparse::Request::new(&mut headers);
    match req.parse(raw) {
        Ok(httparse::Status::Complete(_)) => {}
        _ => return None,
    }
    let get = |name: &str| {
        req.headers
            .iter()
            .find(|h| h.name.eq_ignore_ascii_case(name))
            .and_then(|h| std::str::from_utf8(h.value).ok())
            .map(|v| v.trim().to_string())
    };
    let upgrade = get("upgrade").is_some_and(|u| u.eq_ignore_ascii_case("websocket"))
        && get("connection").is_some_and(|c| {
            c.split(',')
                .any(|t| t.trim().eq_ignore_ascii_case("upgrade"))
        });
    Some(Head {
        method: req.method?.to_string(),
        path: req.path?.to_string(),
        host: get("host"),
        origin: get("origin"),
        upgrade,
        ws_key: get("sec-websocket-key"),
        ws_version: get("sec-websocket-version"),
    })
}

/// Whether `host` (a `Host` header) names this console. Without a key only
/// loopback addresses and `localhost` with our port are accepted, so that a
/// web page elsewhere cannot reach the robot by pointing its own domain
/// name at 127.0.0.1 (DNS rebinding); with a key, the key protects.
fn host_allowed(console: &Console, host: &str) -> bool {
    if console.token.is_some() {
        return true;
    }
    let port = console.addr.port();
    let (name, p) = match host.rsplit_once(':') {
        Some((n, p)) if !n.ends_with(']') || n.starts_with('[') => (n, p),
        _ => return false,
    };
    if p.parse::<u16>().ok() != Some(port) {
        return false;
    }
    let name = name.trim_start_matches('[').trim_end_matches(']');
    name.eq_ignore_ascii_case("localhost")
        || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

fn connection(mut stream: TcpStream, peer: SocketAddr, shared: &Shared, console: &Console) {
    stream.set_write_timeout(Some(WRITE_TIMEOUT)).ok();
    let Some(raw) = read_head(&mut stream) else {
        respond(
            &mut stream,
            "400 Bad Request",
            "text/plain",
            format!("incomplete request head or longer than {MAX_HEAD_BYTES} bytes\n").as_bytes(),
        );
        return;
    };
    let Some(head) = parse_head(&raw) else {
        respond(
            &mut stream,
            "400 Bad Request",
            "text/plain",
            b"malformed request\n",
        );
        return;
    };
    if head.method != "GET" {
        respond(
            &mut stream,
            "405 Method Not Allowed",
            "text/plain",
            b"the console only serves GET\n",
        );
        return;
    }
    let host = head.host.clone().unwrap_or_default();
    if !host_allowed(console, &host) {
        let body = format!(
            "Host {host:?} is not this console's address ({}); open the console by its loopback \
             address, or configure a key to serve it under other names\n",
            console.addr
        );
        respond(
            &mut stream,
            "421 Misdirected Request",
            "text/plain",
            body.as_bytes(),
        );
        return;
    }
    let path = head.path.split('?').next().unwrap_or("");
    match path {
        "/" | "/index.html" => respond(
            &mut stream,
            "200 OK",
            "text/html; charset=utf-8",
            INDEX_HTML.as_bytes(),
        ),
        "/console.js" => respond(
            &mut stream,
            "200 OK",
            "text/javascript; charset=utf-8",
            CONSOLE_JS.as_bytes(),
        ),
        "/console.css" => respond(
            &mut stream,
            "200 OK",
            "text/css; charset=utf-8",
            CONSOLE_CSS.as_bytes(),
        ),
        "/ws" => upgrade(stream, peer, &head, &host, shared, console),
        _ => respond(&mut stream, "404 Not Found", "text/plain", b"not found\n"),
    }
}

fn upgrade(
    mut stream: TcpStream,
    peer: SocketAddr,
    head: &Head,
    host: &str,
    shared: &Shared,
    console: &Console,
) {
    let origin_ok = head
        .origin
        .as_deref()
        .is_some_and(|o| o == format!("http://{host}") || o == format!("https://{host}"));
    if !origin_ok {
        let body = format!(
            "WebSocket origin {:?} is not this console (http://{host}): only the console's own \
             page may command the robot\n",
            head.origin.as_deref().unwrap_or("(none)")
        );
        respond(&mut stream, "403 Forbidden", "text/plain", body.as_bytes());
        return;
    }
    let (Some(key), true, Some("13")) = (&head.ws_key, head.upgrade, head.ws_version.as_deref())
    else {
        respond(
            &mut stream,
            "400 Bad Request",
            "text/plain",
            b"/ws expects a WebSocket (version 13) upgrade\n",
        );
        return;
    };
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let reply = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {accept}\r\n\r\n"
    );
    if stream.write_all(reply.as_bytes()).is_err() || stream.set_read_timeout(Some(POLL)).is_err() {
        return;
    }
    let config = WebSocketConfig::default()
        .read_buffer_size(8 * 1024)
        .write_buffer_size(0)
        .max_write_buffer_size(1 << 20)
        .max_message_size(Some(MAX_REQUEST_BYTES))
        .max_frame_size(Some(MAX_REQUEST_BYTES));
    let ws = WebSocket::from_raw_socket(stream, Role::Server, Some(config));
    let conn = Conn {
        id: shared.authority.new_client(),
        peer: format!("web console {peer}"),
        token: console.token.clone(),
    };
    Session::new(ws, shared, console, conn).run();
}

/// One open console page.
struct Session<'a> {
    ws: WebSocket<TcpStream>,
    shared: &'a Shared,
    console: &'a Console,
    conn: Conn,
    authenticated: bool,
    unauthenticated: u32,
    opened: Instant,
    last_heard: Instant,
    last_ping: Instant,
    last_push: Option<Instant>,
    last_pushed: (&'static str, Option<&'static str>),
    force_seq: u64,
    event_seq: u64,
    limiter: octopus_safety::RateLimiter,
    forces: Vec<ForceSample>,
    events: Vec<LiveEvent>,
}

/// Why a session ends (what the close frame says).
enum End {
    /// The page closed or the link failed.
    Gone,
    /// We close, with a reason the page shows.
    Close(String),
}

impl<'a> Session<'a> {
    fn new(ws: WebSocket<TcpStream>, shared: &'a Shared, console: &'a Console, conn: Conn) -> Self {
        let now = Instant::now();
        Session {
            ws,
            shared,
            console,
            authenticated: conn.token.is_none(),
            conn,
            unauthenticated: 0,
            opened: now,
            last_heard: now,
            last_ping: now,
            last_push: None,
            last_pushed: ("", None),
            // A new page gets the history kept so far.
            force_seq: 0,
            event_seq: 0,
            limiter: octopus_safety::RateLimiter::new(server::RATE_BURST, server::RATE_PER_S),
            forces: Vec::with_capacity(crate::live::FORCE_HISTORY),
            events: Vec::with_capacity(crate::live::EVENT_HISTORY),
        }
    }

    fn run(mut self) {
        let end = self.serve();
        if let End::Close(why) = end {
            // The reason goes first as a refusal the page shows, then the close.
            let e = ProtocolError::new(ErrorCode::Failed, why);
            let _ = self.send(&Reply::err("close", e));
            let _ = self.ws.close(None);
            let _ = self.ws.flush();
        }
        // However the page went, a lease it held is a lost link (deadman).
        self.shared
            .authority
            .disconnected(self.conn.id, &self.shared.commands);
    }

    fn send(&mut self, reply: &Reply) -> Result<(), End> {
        let text = serde_json::to_string(reply).expect("replies always serialize");
        self.ws.send(Message::text(text)).map_err(|_| End::Gone)
    }

    fn serve(&mut self) -> End {
        let hello = json!({
            "client": self.conn.id,
            "auth_required": self.conn.token.is_some(),
            "lease_timeout_s": self.shared.authority.timeout_s(),
            "max_request_bytes": MAX_REQUEST_BYTES,
        });
        if self.send(&Reply::ok("hello", Some(hello))).is_err() {
            return End::Gone;
        }
        loop {
            if self.shared.stopping.load(Ordering::Relaxed) {
                return End::Close("the daemon is shutting down".into());
            }
            match self.ws.read() {
                Ok(Message::Text(t)) => {
                    self.last_heard = Instant::now();
                    if let Err(end) = self.request(t.as_str()) {
                        return end;
                    }
                }
                Ok(Message::Binary(_)) => {
                    self.last_heard = Instant::now();
                    let e = ProtocolError::new(
                        ErrorCode::Malformed,
                        "binary messages are not accepted: send requests as JSON text",
                    );
                    if self.send(&Reply::err("", e)).is_err() {
                        return End::Gone;
                    }
                }
                Ok(Message::Close(_)) => return End::Gone,
                Ok(_) => self.last_heard = Instant::now(),
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(tungstenite::Error::Capacity(c)) => {
                    return End::Close(format!(
                        "message refused ({c}): requests are at most {MAX_REQUEST_BYTES} bytes; \
                         closing the connection"
                    ));
                }
                Err(_) => return End::Gone,
            }
            let now = Instant::now();
            if now.duration_since(self.last_heard) > IDLE_TIMEOUT {
                return End::Close(format!(
                    "nothing heard from this page for {} s; closing the connection",
                    IDLE_TIMEOUT.as_secs()
                ));
            }
            if !self.authenticated && now.duration_since(self.opened) > AUTH_TIMEOUT {
                return End::Close(format!(
                    "no key within {} s; closing the connection",
                    AUTH_TIMEOUT.as_secs()
                ));
            }
            if now.duration_since(self.last_ping) > PING_PERIOD {
                self.last_ping = now;
                if self.ws.send(Message::Ping(Vec::new().into())).is_err() {
                    return End::Gone;
                }
            }
            if self.authenticated && self.push_due(now) {
                let state = self.state();
                if self.send(&Reply::ok("state", Some(state))).is_err() {
                    return End::Gone;
                }
                self.last_push = Some(now);
            }
        }
    }

    /// Every [`STATE_PERIOD`], and at once when the mode or fault changed.
    fn push_due(&self, now: Instant) -> bool {
        let snap = *self.shared.latest.lock().unwrap_or_else(|p| p.into_inner());
        match self.last_push {
            None => true,
            Some(t) => {
                now.duration_since(t) >= STATE_PERIOD || (snap.mode, snap.fault) != self.last_pushed
            }
        }
    }

    fn request(&mut self, text: &str) -> Result<(), End> {
        if !self.limiter.try_take(self.opened.elapsed().as_secs_f64()) {
            return Err(End::Close(format!(
                "more than {} requests per second (burst {}); closing the connection",
                server::RATE_PER_S,
                server::RATE_BURST
            )));
        }
        let parsed = parse_request(text);
        if !self.authenticated {
            return self.authenticate(parsed);
        }
        let reply = match parsed {
            Err(e) => Reply::err("", e),
            Ok(Request::Subscribe { .. }) => Reply::err(
                "subscribe",
                ProtocolError::new(
                    ErrorCode::WrongState,
                    "subscribe refused: the console pushes the live state on its own",
                ),
            ),
            Ok(req) => server::answer(&req, self.shared, &self.conn),
        };
        self.send(&reply)
    }

    fn authenticate(&mut self, parsed: Result<Request, ProtocolError>) -> Result<(), End> {
        match &parsed {
            Ok(Request::Auth { token }) => {
                let key = self.conn.token.as_ref().expect("a key on this console");
                if key.verify(token.expose()) {
                    self.authenticated = true;
                    return self.send(&Reply::ok("auth", Some(json!({"client": self.conn.id}))));
                }
                eprintln!(
                    "octopusd: {}: wrong authentication key; connection closed",
                    self.conn.peer
                );
                // Guessing is slow: this connection's own thread waits.
                std::thread::sleep(Duration::from_millis(200));
                let e = ProtocolError::new(
                    ErrorCode::Unauthorized,
                    "wrong key; closing the connection (reload the page to try again)",
                );
                let _ = self.send(&Reply::err("auth", e));
                Err(End::Gone)
            }
            other => {
                self.unauthenticated += 1;
                let name = other.as_ref().map(|r| r.name()).unwrap_or("");
                let last = self.unauthenticated >= server::MAX_UNAUTHENTICATED;
                let e = ProtocolError::new(
                    ErrorCode::Unauthorized,
                    format!(
                        "{name} refused: this console requires the key first (request {} of {} \
                         allowed before it){}",
                        self.unauthenticated,
                        server::MAX_UNAUTHENTICATED,
                        if last { "; closing the connection" } else { "" }
                    ),
                );
                self.send(&Reply::err(name, e))?;
                if last { Err(End::Gone) } else { Ok(()) }
            }
        }
    }

    /// The pushed state: `status`'s data plus the console's live view.
    fn state(&mut self) -> Value {
        let snap = *self.shared.latest.lock().unwrap_or_else(|p| p.into_inner());
        self.last_pushed = (snap.mode, snap.fault);
        let mut v = server::snapshot_json(&snap, self.shared);
        let live = &self.shared.live;
        self.forces.clear();
        self.force_seq = live.forces_since(self.force_seq, &mut self.forces);
        self.events.clear();
        let (seq, lost) = live.events_since(self.event_seq, &mut self.events);
        self.event_seq = seq;
        v["console"] = json!({
            "client": self.conn.id,
            "holds_lease": self.shared.authority.holds(self.conn.id),
        });
        v["forces"] = json!(
            self.forces
                .iter()
                .map(|s| json!({"t": s.time_s, "fy": s.force_y_n, "truth": s.truth_y_n}))
                .collect::<Vec<_>>()
        );
        v["events"] = json!(
            self.events
                .iter()
                .map(|e| json!({"cycle": e.cycle, "t": e.time_s, "leg": e.leg,
                                "kind": e.kind, "value": e.value}))
                .collect::<Vec<_>>()
        );
        v["events_lost"] = json!(lost);
        v["stats"] = stats_json(self.shared);
        if let Some(r) = live.latest() {
            v["live"] = live_json(&r, &self.console.workspace);
        }
        v["walk"] = walk_json(self.shared, &snap);
        v
    }
}

/// Loop statistics as the page shows them.
fn stats_json(shared: &Shared) -> Value {
    let s = shared.stats.snapshot();
    json!({
        "cycles": s.cycles,
        "overruns": s.overruns,
        "wake_latency_us": {"mean": s.latency_mean_ns as f64 / 1e3,
                            "max": s.latency_max_ns as f64 / 1e3,
                            // Beyond the histogram's last bound: null.
                            "p99_below": Some(s.latency_quantile_us(0.99)).filter(|&b| b != u64::MAX)},
        "compute_us": {"mean": s.compute_mean_ns as f64 / 1e3, "max": s.compute_max_ns as f64 / 1e3},
        "telemetry_dropped": shared.dropped.load(Ordering::Relaxed),
    })
}

/// Feet, support polygon, centre of mass, attitude and bus state of the
/// latest record. Top-view coordinates are body-frame (x right, z back; m).
fn live_json(r: &octopus_telemetry::CycleRecord, workspace: &Workspace) -> Value {
    let feet: [Vec3; 6] = r.foot_position_m.map(|p| Vec3::new(p[0], p[1], p[2]));
    let com = workspace.com_m(&feet);
    // The supporting feet: those the gait has in stance (phase code 0).
    let mut pts = [[0.0; 2]; 6];
    let mut n = 0;
    let mut support = Vec::with_capacity(6);
    for (i, f) in feet.iter().enumerate() {
        if r.leg_phase[i] == 0 {
            pts[n] = [f.x, f.z];
            n += 1;
            support.push(i + 1);
        }
    }
    let margin = support_margin_m(&pts, n, [com.x, com.z]);
    let drives: Vec<&'static str> = r
        .status_word
        .iter()
        .map(|&w| StatusWord(w).state().name())
        .collect();
    let enabled = r
        .status_word
        .iter()
        .filter(|&&w| StatusWord(w).state() == Cia402State::OperationEnabled)
        .count();
    json!({
        "cycle": r.cycle,
        "feet_m": r.foot_position_m,
        "targets_m": r.foot_target_m,
        "contact": r.contact,
        "phase": r.leg_phase,
        "force_y_n": r.foot_force_n.map(|f| f[1]),
        "com_m": [com.x, com.y, com.z],
        "support_legs": support,
        "support_margin_m": margin.is_finite().then_some(margin),
        "drives": drives,
        "drives_enabled": enabled,
        "truth": r.truth.map(|t| json!({
            "body_position_m": t.body_position_m,
            "body_rpy_deg": t.body_rpy_rad.map(f64::to_degrees),
            "contact": t.contact,
        })),
    })
}

/// Walk progress: steps done of asked, and the distance covered (simulator
/// truth where there is one, else steps times the stride asked).
fn walk_json(shared: &Shared, snap: &crate::link::Snapshot) -> Value {
    let Some(ask) = shared.live.ask() else {
        return Value::Null;
    };
    let distance = match (ask.start_m, snap.body_position_m) {
        (Some(a), Some(b)) => Some(((b[0] - a[0]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()),
        _ => ask.stride_m.map(|s| s * snap.steps_done as f64),
    };
    json!({
        "what": ask.what,
        "steps_asked": ask.steps,
        "steps_done": snap.steps_done,
        "stride_m": ask.stride_m,
        "angle_deg": ask.angle_deg,
        "distance_m": distance,
        "distance_source": if ask.start_m.is_some() { "simulator truth" } else { "steps × stride" },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn console(token: Option<&str>) -> Console {
        let robot = octopus_robot::RobotDescription::octopus3();
        let gait = crate::daemon::gait_config(None).unwrap();
        Console::new(
            "127.0.0.1:8080".parse().unwrap(),
            token.map(|t| Arc::new(AuthToken::new(t).unwrap())),
            Workspace::new(&robot, &gait),
        )
    }

    #[test]
    fn remote_consoles_need_a_key() {
        for a in ["10.1.2.3:8080", "0.0.0.0:8080", "[::]:8080"] {
            let e = bind(a.parse().unwrap(), None).unwrap_err().to_string();
            assert!(
                e.contains("not a loopback address") && e.contains("--auth-token-file"),
                "{e}"
            );
        }
    }

    #[test]
    fn only_loopback_host_names_without_a_key() {
        let c = console(None);
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST:8080",
            "[::1]:8080",
        ] {
            assert!(host_allowed(&c, ok), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "127.0.0.1:9090",
            "127.0.0.1",
            "10.0.0.1:8080",
            "",
            "localhost.evil.example:8080",
        ] {
            assert!(!host_allowed(&c, bad), "{bad}");
        }
        let keyed = console(Some("a-long-enough-pre-shared-key"));
        assert!(host_allowed(&keyed, "robot.local:8080"));
    }

    #[test]
    fn heads_are_parsed_and_upgrades_recognised() {
        let raw = b"GET /ws?x=1 HTTP/1.1\r\nHost: 127.0.0.1:8080\r\nUpgrade: websocket\r\n\
                    Connection: keep-alive, Upgrade\r\nOrigin: http://127.0.0.1:8080\r\n\
                    Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n";
        let h = parse_head(raw).unwrap();
        assert_eq!((h.method.as_str(), h.path.as_str()), ("GET", "/ws?x=1"));
        assert!(h.upgrade);
        assert_eq!(h.origin.as_deref(), Some("http://127.0.0.1:8080"));
        // RFC 6455's own example key and accept value.
        assert_eq!(
            tungstenite::handshake::derive_accept_key(h.ws_key.unwrap().as_bytes()),
            "s3pPLMBiTxaQ9kYGzzhZRbK+xOo="
        );
        assert!(parse_head(b"GET / HTTP/1.1\r\nHost: x\r\n").is_none());
        assert!(
            !parse_head(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
                .unwrap()
                .upgrade
        );
    }
}
