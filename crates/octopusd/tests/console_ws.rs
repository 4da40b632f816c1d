//! The web console's server side without a browser: HTTP answers and
//! headers, the origin and host rules, the WebSocket's bounds, and a
//! campaign of random messages that must never move the robot. The
//! WebSocket client is tungstenite's (the protocol's other side), the
//! referee the daemon's own socket.

mod common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use octopus_client::{Client, MAX_REQUEST_BYTES};
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

struct Daemon {
    child: Child,
    socket: PathBuf,
    port: u16,
    dir: PathBuf,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn start(name: &str) -> Daemon {
    let dir =
        std::env::temp_dir().join(format!("octopusd-console-ws-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let socket = dir.join("d.sock");
    let child = Command::new(env!("CARGO_BIN_EXE_octopusd"))
        .args(["run", "--fast", "--rt-priority", "0", "--no-mlock"])
        .arg("--socket")
        .arg(&socket)
        .arg("--log-dir")
        .arg(&dir)
        .args(["--console", &format!("127.0.0.1:{port}")])
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    common::wait_for_socket(&socket);
    Daemon {
        child,
        socket,
        port,
        dir,
    }
}

/// One raw HTTP exchange: the status line, headers and body.
fn get(port: u16, head: &str) -> (String, String) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(head.as_bytes()).unwrap();
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    let text = String::from_utf8_lossy(&raw).to_string();
    let (h, b) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    (h.to_string(), b.to_string())
}

fn ws(port: u16, origin: &str) -> Result<WebSocket<TcpStream>, tungstenite::Error> {
    let stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut req = format!("ws://127.0.0.1:{port}/ws")
        .into_client_request()
        .unwrap();
    req.headers_mut().insert("Origin", origin.parse().unwrap());
    tungstenite::client::client(req, stream)
        .map(|(w, _)| w)
        .map_err(|e| match e {
            tungstenite::HandshakeError::Failure(e) => e,
            tungstenite::HandshakeError::Interrupted(_) => panic!("blocking handshake interrupted"),
        })
}

/// The next reply that is not a pushed `state`.
fn answer(w: &mut WebSocket<TcpStream>) -> Value {
    loop {
        match w.read().expect("a reply") {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["cmd"] != "state" {
                    return v;
                }
            }
            Message::Close(_) => return json!({"closed": true}),
            _ => {}
        }
    }
}

fn call(w: &mut WebSocket<TcpStream>, text: &str) -> Value {
    w.send(Message::text(text.to_string())).unwrap();
    answer(w)
}

#[test]
fn pages_headers_and_the_origin_rules() {
    let d = start("http");
    let p = d.port;
    let host = format!("127.0.0.1:{p}");
    let (h, b) = get(p, &format!("GET / HTTP/1.1\r\nHost: {host}\r\n\r\n"));
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    assert!(b.contains("E-STOP") && b.contains("/console.js"), "{b}");
    assert!(
        h.contains("Content-Security-Policy: default-src 'none'")
            && h.contains("connect-src 'self'"),
        "{h}"
    );
    assert!(h.contains("X-Frame-Options: DENY"), "{h}");
    // Nothing in the page or its script points anywhere but the daemon.
    let (_, js) = get(
        p,
        &format!("GET /console.js HTTP/1.1\r\nHost: {host}\r\n\r\n"),
    );
    let (_, css) = get(
        p,
        &format!("GET /console.css HTTP/1.1\r\nHost: {host}\r\n\r\n"),
    );
    for text in [&b, &js, &css] {
        assert!(
            !text.contains("http://") && !text.contains("https://"),
            "an outside URL"
        );
        assert!(!text.contains("//cdn"), "a CDN");
    }
    assert!(
        js.contains("location.host"),
        "the WebSocket goes back to the page's own host"
    );
    let (h, _) = get(p, &format!("GET /nope HTTP/1.1\r\nHost: {host}\r\n\r\n"));
    assert!(h.starts_with("HTTP/1.1 404"), "{h}");
    let (h, _) = get(
        p,
        &format!("POST / HTTP/1.1\r\nHost: {host}\r\nContent-Length: 0\r\n\r\n"),
    );
    assert!(h.starts_with("HTTP/1.1 405"), "{h}");
    // DNS rebinding: a foreign name for our address is refused.
    let (h, b) = get(
        p,
        &format!("GET / HTTP/1.1\r\nHost: evil.example:{p}\r\n\r\n"),
    );
    assert!(
        h.starts_with("HTTP/1.1 421") && b.contains("evil.example"),
        "{h} {b}"
    );
    // An over-long head is refused, not buffered.
    let big = format!(
        "GET / HTTP/1.1\r\nHost: {host}\r\nX-Pad: {}\r\n\r\n",
        "a".repeat(20_000)
    );
    let (h, _) = get(p, &big);
    assert!(h.starts_with("HTTP/1.1 400"), "{h}");
    // Another site's page cannot open the console's WebSocket.
    match ws(p, "http://evil.example") {
        Err(tungstenite::Error::Http(r)) => assert_eq!(r.status().as_u16(), 403),
        other => panic!("cross-origin WebSocket: {:?}", other.map(|_| ())),
    }
    assert!(ws(p, &format!("http://{host}")).is_ok());
}

#[test]
fn the_same_rules_as_the_socket_and_bounded_messages() {
    let d = start("rules");
    let origin = format!("http://127.0.0.1:{}", d.port);
    let mut w = ws(d.port, &origin).unwrap();
    let hello = answer(&mut w);
    assert_eq!(hello["cmd"], "hello", "{hello}");
    assert_eq!(hello["data"]["auth_required"], false);
    // The pushed state is `status`'s data (same fields as octoctl sees).
    let state = loop {
        if let Message::Text(t) = w.read().unwrap() {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["cmd"] == "state" {
                break v;
            }
        }
    };
    let mut c = Client::connect(&d.socket).unwrap();
    let st = common::status(&mut c);
    for k in ["mode", "legs", "steps_done", "lease", "force_y_n"] {
        assert!(
            !state["data"][k].is_null() && !st[k].is_null(),
            "{k}: {state}"
        );
    }
    // Validation, lease and loop refusals, word for word the socket's.
    let r = call(&mut w, r#"{"cmd":"walk","steps":0}"#);
    assert_eq!(r["error"]["code"], "bad_parameter", "{r}");
    assert!(
        r["error"]["message"]
            .as_str()
            .unwrap()
            .contains("walk.steps"),
        "{r}"
    );
    let r = call(&mut w, r#"{"cmd":"enable"}"#);
    assert_eq!(r["error"]["code"], "no_lease", "{r}");
    let r = call(&mut w, r#"{"cmd":"lease"}"#);
    assert_eq!(r["ok"], true, "{r}");
    let r = call(&mut w, r#"{"cmd":"walk","steps":2}"#);
    assert_eq!(r["error"]["code"], "wrong_state", "{r}");
    assert!(
        r["error"]["message"]
            .as_str()
            .unwrap()
            .contains("not enabled"),
        "{r}"
    );
    // While this page holds the lease, the socket's motion is refused...
    let s = c.call(&octopus_client::Request::Enable).unwrap();
    assert_eq!(s.error.unwrap().code, octopus_client::ErrorCode::NotOwner);
    // ...and closing the page is a lost link (the deadman).
    let lost = common::status(&mut c)["lease"]["links_lost"]
        .as_u64()
        .unwrap();
    let big = "x".repeat(MAX_REQUEST_BYTES + 1);
    let _ = w.send(Message::text(big));
    let r = answer(&mut w);
    assert!(
        r["closed"] == true
            || r["error"]["message"]
                .as_str()
                .unwrap_or("")
                .contains("at most"),
        "{r}"
    );
    let t0 = Instant::now();
    while common::status(&mut c)["lease"]["links_lost"].as_u64() == Some(lost) {
        assert!(t0.elapsed() < Duration::from_secs(10), "no link loss");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn connections_are_bounded() {
    let d = start("limit");
    let host = format!("127.0.0.1:{}", d.port);
    // Idle connections that never send their head hold a slot each (for
    // at most the head timeout); one more is turned away at once.
    let idle: Vec<TcpStream> = (0..octopusd::console::MAX_CONNECTIONS)
        .map(|_| TcpStream::connect(("127.0.0.1", d.port)).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let (h, b) = get(d.port, &format!("GET / HTTP/1.1\r\nHost: {host}\r\n\r\n"));
    assert!(
        h.starts_with("HTTP/1.1 503") && b.contains("at most"),
        "{h} {b}"
    );
    drop(idle);
    let t0 = Instant::now();
    loop {
        let (h, _) = get(d.port, &format!("GET / HTTP/1.1\r\nHost: {host}\r\n\r\n"));
        if h.starts_with("HTTP/1.1 200") {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "slots not freed: {h}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Random requests (mutated valid ones, random JSON, random bytes): each is
/// answered or refused, and none moves the robot (it stays disabled: no
/// lease was ever taken, and motion needs it).
#[test]
fn random_messages_never_move_the_robot() {
    let d = start("campaign");
    let origin = format!("http://127.0.0.1:{}", d.port);
    let mut rng = rand::rngs::SmallRng::seed_from_u64(20);
    let seeds = [
        r#"{"cmd":"walk","steps":2,"stride_m":0.1,"heading_deg":0}"#,
        r#"{"cmd":"turn","angle_deg":30}"#,
        r#"{"cmd":"enable"}"#,
        r#"{"cmd":"stand"}"#,
        r#"{"cmd":"status"}"#,
        r#"{"cmd":"auth","token":"0123456789abcdef"}"#,
        r#"{"cmd":"subscribe","every_cycles":10}"#,
    ];
    let alphabet = b"{}[]\":,0123456789.-eE \\ucmdwalksteps\x00\xff";
    let mut table = std::collections::BTreeMap::<String, u32>::new();
    let mut w = ws(d.port, &origin).unwrap();
    answer(&mut w);
    let n = 600;
    for i in 0..n {
        let msg: Vec<u8> = match i % 3 {
            0 => {
                let mut m = seeds[rng.random_range(0..seeds.len())].as_bytes().to_vec();
                for _ in 0..rng.random_range(1..4) {
                    let at = rng.random_range(0..m.len());
                    m[at] = alphabet[rng.random_range(0..alphabet.len())];
                }
                m
            }
            1 => (0..rng.random_range(0..60))
                .map(|_| alphabet[rng.random_range(0..alphabet.len())])
                .collect(),
            _ => (0..rng.random_range(0..40)).map(|_| rng.random()).collect(),
        };
        let m = match String::from_utf8(msg) {
            Ok(s) => Message::text(s),
            Err(e) => Message::binary(e.into_bytes()),
        };
        w.send(m).unwrap();
        let r = answer(&mut w);
        let k = if r["ok"] == true {
            format!("accepted {}", r["cmd"].as_str().unwrap_or(""))
        } else {
            format!("refused {}", r["error"]["code"].as_str().unwrap_or("?"))
        };
        *table.entry(k).or_default() += 1;
        // Stay inside the rate limit (200/s).
        std::thread::sleep(Duration::from_millis(6));
    }
    println!("campaign of {n} random messages:");
    for (k, v) in &table {
        println!("  {v:4}  {k}");
    }
    let mut c = Client::connect(&d.socket).unwrap();
    let st = common::status(&mut c);
    assert_eq!(st["mode"], "disabled", "{st}");
    assert!(st["lease"]["holder"].is_null() || st["lease"]["holder"] == json!(null));
    assert!(
        table.keys().all(|k| !k.starts_with("accepted walk")
            && !k.starts_with("accepted enable")
            && !k.starts_with("accepted stand")
            && !k.starts_with("accepted turn")),
        "{table:?}"
    );
}
