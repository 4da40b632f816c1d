//! The web console in a real browser: headless Chromium driven through
//! ChromeDriver (W3C WebDriver) against `octopusd --console` on the
//! simulated robot, in real time. Two operators (two browsers) log in with
//! the key; the first enables, stands and walks; the second's motion
//! commands are refused while the first holds the lease, its e-stop is
//! not; closing the first one's tab mid-walk stops the robot in stance;
//! every request the pages make stays on the daemon's address.
//!
//! Needs `chromium` and `chromedriver` (Debian: `apt-get install chromium
//! chromium-driver`; `.ci/run` installs them). Without them the test
//! prints SKIP with the reason. `OCTOPUS_CHROMIUM` and
//! `OCTOPUS_CHROMEDRIVER` name other binaries.
//!
//! The WebDriver client is the few HTTP calls below (std only): the
//! browser and its driver are the referee, not this code.

mod common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use octopus_client::Client;
use serde_json::{Value, json};

const KEY: &str = "console-test-key-0123456789";

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn find(var: &str, default: &str) -> Option<PathBuf> {
    let p = std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(default));
    p.exists().then_some(p)
}

/// A child process killed (and reaped) when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// ChromeDriver on a loopback port.
struct Driver {
    _proc: Proc,
    port: u16,
    chromium: PathBuf,
    dir: PathBuf,
}

/// One browser (one WebDriver session, its own profile).
struct Browser<'d> {
    d: &'d Driver,
    id: String,
}

fn http(port: u16, method: &str, path: &str, body: Option<&Value>) -> Result<Value, String> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).map_err(|e| e.to_string())?;
    s.set_read_timeout(Some(Duration::from_secs(60))).ok();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).map_err(|e| e.to_string())?;
    // ChromeDriver keeps the connection open: read the head, then exactly
    // Content-Length bytes.
    let mut raw = Vec::new();
    let mut buf = [0u8; 65536];
    let (head, body_at, len) = loop {
        let n = s.read(&mut buf).map_err(|e| e.to_string())?;
        if n == 0 {
            return Err(format!("{method} {path}: connection closed"));
        }
        raw.extend_from_slice(&buf[..n]);
        if let Some(i) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
            let head = String::from_utf8_lossy(&raw[..i]).to_string();
            let len = head
                .lines()
                .find_map(|l| {
                    let (k, v) = l.split_once(':')?;
                    k.eq_ignore_ascii_case("content-length")
                        .then(|| v.trim().parse::<usize>().ok())?
                })
                .unwrap_or(0);
            break (head, i + 4, len);
        }
    };
    while raw.len() < body_at + len {
        let n = s.read(&mut buf).map_err(|e| e.to_string())?;
        if n == 0 {
            break;
        }
        raw.extend_from_slice(&buf[..n]);
    }
    let body = String::from_utf8_lossy(&raw[body_at..]);
    let v: Value = serde_json::from_str(&body).map_err(|e| format!("{e}: {body}"))?;
    if !head.starts_with("HTTP/1.1 200") {
        return Err(format!("{method} {path}: {head}: {v}"));
    }
    Ok(v["value"].clone())
}

impl Driver {
    fn start(dir: &Path) -> Result<Driver, String> {
        let chromium = find("OCTOPUS_CHROMIUM", "/usr/bin/chromium")
            .ok_or("no Chromium (/usr/bin/chromium; apt-get install chromium)")?;
        let driver = find("OCTOPUS_CHROMEDRIVER", "/usr/bin/chromedriver")
            .ok_or("no ChromeDriver (/usr/bin/chromedriver; apt-get install chromium-driver)")?;
        let port = free_port();
        let child = Command::new(driver)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start chromedriver: {e}"))?;
        let proc = Proc(child);
        let t0 = Instant::now();
        while http(port, "GET", "/status", None).is_err() {
            if t0.elapsed() > Duration::from_secs(30) {
                return Err("chromedriver did not answer within 30 s".into());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        Ok(Driver {
            _proc: proc,
            port,
            chromium,
            dir: dir.to_path_buf(),
        })
    }

    /// A fresh headless browser with its own profile directory.
    fn browser(&self, name: &str, width: u32, height: u32) -> Browser<'_> {
        let profile = self.dir.join(format!("profile-{name}"));
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:loggingPrefs": {"performance": "ALL"},
            "goog:chromeOptions": {
                "binary": self.chromium,
                "args": [
                    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync",
                    "--disable-default-apps", "--disable-extensions",
                    "--hide-scrollbars",
                    format!("--window-size={width},{height}"),
                    format!("--user-data-dir={}", profile.display()),
                ],
            },
        }}});
        let v = http(self.port, "POST", "/session", Some(&caps)).expect("a browser session");
        Browser {
            d: self,
            id: v["sessionId"].as_str().unwrap().to_string(),
        }
    }
}

impl Browser<'_> {
    fn cmd(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let p = format!("/session/{}{path}", self.id);
        http(self.d.port, method, &p, body.as_ref()).unwrap_or_else(|e| panic!("{e}"))
    }

    fn goto(&self, url: &str) {
        self.cmd("POST", "/url", Some(json!({ "url": url })));
    }

    fn js(&self, script: &str) -> Value {
        self.cmd(
            "POST",
            "/execute/sync",
            Some(json!({"script": script, "args": []})),
        )
    }

    fn element(&self, css: &str) -> String {
        let v = self.cmd(
            "POST",
            "/element",
            Some(json!({"using": "css selector", "value": css})),
        );
        v["element-6066-11e4-a52e-4f735466cecf"]
            .as_str()
            .unwrap_or_else(|| panic!("{css}: not an element: {v}"))
            .to_string()
    }

    fn click(&self, css: &str) {
        let e = self.element(css);
        self.cmd("POST", &format!("/element/{e}/click"), Some(json!({})));
    }

    fn type_into(&self, css: &str, text: &str) {
        let e = self.element(css);
        self.cmd("POST", &format!("/element/{e}/clear"), Some(json!({})));
        self.cmd(
            "POST",
            &format!("/element/{e}/value"),
            Some(json!({ "text": text })),
        );
    }

    /// The page's own measurements (`window.octopusConsole`).
    fn probe(&self) -> Value {
        self.js("return window.octopusConsole || null;")
    }

    fn text(&self, css: &str) -> String {
        self.js(&format!(
            "const e = document.querySelector({css:?}); return e ? e.textContent : null;"
        ))
        .as_str()
        .unwrap_or("")
        .to_string()
    }

    /// Polls the page's probe until `done`, at most `max` of wall time.
    fn wait(&self, what: &str, max: Duration, done: impl Fn(&Value) -> bool) -> Value {
        let t0 = Instant::now();
        loop {
            let p = self.probe();
            if done(&p) {
                return p;
            }
            assert!(
                t0.elapsed() < max,
                "{what}: not seen within {max:?}; page: {p}; answer: {}",
                self.text("#answer")
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn screenshot(&self, path: &Path) {
        let b64 = self.cmd("GET", "/screenshot", None);
        let png = base64_decode(b64.as_str().unwrap());
        std::fs::write(path, png).unwrap();
    }

    /// Every URL the page fetched or opened a WebSocket to, from Chrome's
    /// performance log (DevTools network events), plus its resource timing.
    fn urls(&self) -> Vec<String> {
        let mut out = Vec::new();
        let log = self.cmd("POST", "/se/log", Some(json!({"type": "performance"})));
        for entry in log.as_array().into_iter().flatten() {
            let Ok(m) = serde_json::from_str::<Value>(entry["message"].as_str().unwrap_or(""))
            else {
                continue;
            };
            let m = &m["message"];
            match m["method"].as_str() {
                Some("Network.requestWillBeSent") => {
                    out.push(m["params"]["request"]["url"].as_str().unwrap().to_string())
                }
                Some("Network.webSocketCreated") => {
                    out.push(m["params"]["url"].as_str().unwrap().to_string())
                }
                _ => {}
            }
        }
        let timing = self.js(
            "return performance.getEntriesByType('resource').map(e => e.name)\
             .concat(performance.getEntriesByType('navigation').map(e => e.name));",
        );
        for u in timing.as_array().into_iter().flatten() {
            out.push(u.as_str().unwrap().to_string());
        }
        out
    }

    /// Closes the browser's only tab (the session ends with it).
    fn close_tab(self) {
        self.cmd("DELETE", "/window", None);
    }

    fn quit(self) {}
}

impl Drop for Browser<'_> {
    /// Ends the session, so that no browser outlives the test (also when it fails).
    fn drop(&mut self) {
        let _ = http(
            self.d.port,
            "DELETE",
            &format!("/session/{}", self.id),
            None,
        );
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=' && c != b'\n').collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| val(c) as u32).collect();
        let n = v
            .iter()
            .enumerate()
            .fold(0u32, |a, (i, &x)| a | x << (18 - 6 * i));
        for i in 0..chunk.len().saturating_sub(1) {
            out.push((n >> (16 - 8 * i)) as u8);
        }
    }
    out
}

struct Daemon {
    proc: Option<Proc>,
    socket: PathBuf,
    port: u16,
}

fn start_daemon(dir: &Path, scenario: &str) -> Daemon {
    let key = dir.join("key");
    std::fs::write(&key, format!("{KEY}\n")).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    let port = free_port();
    let socket = dir.join("d.sock");
    let child = Command::new(env!("CARGO_BIN_EXE_octopusd"))
        .args([
            "run",
            "--rt-priority",
            "0",
            "--no-mlock",
            "--scenario",
            scenario,
        ])
        // Real time (the operator's pace); the loop's timing is not under
        // test on a shared machine, and the lease outlives a loaded moment.
        .args(["--overrun-budget", "1000000", "--lease-timeout-s", "3"])
        .arg("--socket")
        .arg(&socket)
        .arg("--log-dir")
        .arg(dir)
        .args(["--log-name", "run.mcap"])
        .arg("--auth-token-file")
        .arg(&key)
        .args(["--console", &format!("127.0.0.1:{port}")])
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("octopusd starts");
    let d = Daemon {
        proc: Some(Proc(child)),
        socket,
        port,
    };
    common::wait_for_socket(&d.socket);
    d
}

impl Daemon {
    fn status(&self) -> Value {
        let mut c = Client::connect(&self.socket).unwrap();
        common::status(&mut c)
    }

    fn stop(mut self) {
        let mut p = self.proc.take().unwrap();
        let err = {
            let (ok, _) = common::sigterm(&mut p.0);
            ok
        };
        assert!(err, "octopusd did not shut down cleanly");
    }
}

/// Logs in with the key (after a wrong one, which must be refused in words).
fn log_in(b: &Browser, url: &str, wrong_first: bool) {
    b.goto(url);
    b.wait("the login form", Duration::from_secs(30), |_| true);
    let shown =
        |b: &Browser| b.js("return !document.getElementById('login').hidden;") == json!(true);
    let t0 = Instant::now();
    while !shown(b) {
        assert!(t0.elapsed() < Duration::from_secs(30), "no login form");
        std::thread::sleep(Duration::from_millis(50));
    }
    if wrong_first {
        b.type_into("#key", "not-the-key-at-all-000");
        b.click("#login-button");
        let t0 = Instant::now();
        loop {
            let e = b.text("#login-error");
            if e.contains("wrong key") {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "no refusal shown: {e:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        // The daemon closed that connection; the page reconnects.
        b.wait("the reconnection", Duration::from_secs(30), |p| {
            p["connected"] == json!(true) && p["authenticated"] == json!(false)
        });
        std::thread::sleep(Duration::from_millis(300));
    }
    b.type_into("#key", KEY);
    b.click("#login-button");
    b.wait("the login", Duration::from_secs(30), |p| {
        p["authenticated"] == json!(true) && p["states"].as_u64().unwrap_or(0) > 0
    });
}

fn mode_is(m: &'static str) -> impl Fn(&Value) -> bool {
    move |p: &Value| p["mode"] == json!(m)
}

fn assert_local(b: &Browser, origin: &str, ws: &str) {
    let urls = b.urls();
    assert!(
        urls.iter().any(|u| u.starts_with(ws)),
        "the page's WebSocket is not in the log: {urls:?}"
    );
    // Network traffic: every http(s) and ws(s) URL. (The browser's own
    // chrome://, about: and data: URLs never leave it.)
    let net: Vec<&String> = urls
        .iter()
        .filter(|u| {
            ["http:", "https:", "ws:", "wss:"]
                .iter()
                .any(|s| u.starts_with(s))
        })
        .collect();
    for u in &net {
        assert!(
            u.starts_with(&format!("{origin}/")) || u.starts_with(ws),
            "the page reached beyond the daemon ({origin}): {u}"
        );
    }
    println!("  {} network requests, all to {origin}", net.len());
}

#[test]
fn two_operators_in_real_browsers() {
    let dir = std::env::temp_dir().join(format!("octopusd-console-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let driver = match Driver::start(&dir) {
        Ok(d) => d,
        Err(why) => {
            println!("SKIP two_operators_in_real_browsers: {why}");
            return;
        }
    };
    let daemon = start_daemon(&dir, "flat");
    let origin = format!("http://127.0.0.1:{}", daemon.port);
    let ws = format!("ws://127.0.0.1:{}/ws", daemon.port);
    let url = format!("{origin}/");

    // Operator A on a laptop-sized window, operator B on a phone-sized one.
    let a = driver.browser("a", 1280, 900);
    log_in(&a, &url, true);
    let b = driver.browser("b", 390, 844);
    log_in(&b, &url, false);
    println!("both operators logged in");
    // The phone-sized page: one column, no sideways scrolling, and the
    // e-stop on screen.
    let fit = b.js(
        "const r = document.getElementById('estop').getBoundingClientRect();\
         return {w: document.documentElement.scrollWidth, vw: window.innerWidth,\
                 top: r.top, bottom: r.bottom, vh: window.innerHeight};",
    );
    assert!(
        fit["w"].as_f64() <= fit["vw"].as_f64(),
        "sideways scrolling: {fit}"
    );
    assert!(
        fit["top"].as_f64().unwrap() >= 0.0 && fit["bottom"].as_f64() <= fit["vh"].as_f64(),
        "e-stop off screen: {fit}"
    );

    a.click("#cmd-enable");
    a.wait("enabled", Duration::from_secs(60), |p| {
        p["mode"] == json!("home") && p["holdsLease"] == json!(false)
    });
    a.click("#cmd-stand");
    a.wait("standing", Duration::from_secs(90), |p| {
        p["mode"] == json!("standing") && p["holdsLease"] == json!(false)
    });
    println!("A: enabled and standing");

    // A walks 2 steps; meanwhile B's walk is refused in words.
    let forces_before = a.probe()["forceSamples"].as_u64().unwrap();
    let plot_before = a.js("return document.getElementById('forces').toDataURL();");
    a.type_into("#walk-steps", "2");
    a.click("#cmd-walk");
    a.wait("walking", Duration::from_secs(30), mode_is("walking"));
    b.click("#cmd-walk");
    let refusal = b.wait("B's refusal", Duration::from_secs(30), |p| {
        p["lastRefusal"].as_str().is_some()
    })["lastRefusal"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        refusal.contains("holds the motion lease") && refusal.contains("web console"),
        "{refusal}"
    );
    assert_eq!(
        b.text("#answer"),
        refusal,
        "the refusal is shown on B's page"
    );
    println!("B refused while A walks: {refusal}");
    let done = a.wait("2 steps", Duration::from_secs(120), |p| {
        p["stepsDone"] == json!(2) && p["mode"] == json!("standing")
    });
    assert_eq!(a.text("#steps-done"), "2");
    assert_eq!(a.text("#steps-asked"), "2");
    let forces_after = done["forceSamples"].as_u64().unwrap();
    let plot_after = a.js("return document.getElementById('forces').toDataURL();");
    assert!(
        forces_after > forces_before + 100,
        "force samples {forces_before} -> {forces_after}"
    );
    assert_ne!(plot_before, plot_after, "the force plot was redrawn");
    let st = daemon.status();
    assert_eq!(st["steps_done"], 2, "{st}");
    println!("A: 2 steps done; {forces_after} force samples plotted");

    // A walks again and closes the tab mid-walk: the deadman stops the
    // robot in stance after the step in progress.
    let lost_before = daemon.status()["lease"]["links_lost"].as_u64().unwrap();
    a.type_into("#walk-steps", "8");
    a.click("#cmd-walk");
    // The new walk counts from 0: seen at 0 first, then a step done.
    a.wait("the second walk", Duration::from_secs(30), |p| {
        p["mode"] == json!("walking") && p["stepsDone"] == json!(0)
    });
    a.wait("a step of the second walk", Duration::from_secs(60), |p| {
        p["mode"] == json!("walking") && p["stepsDone"].as_u64() >= Some(1)
    });
    assert_local(&a, &origin, &ws);
    a.close_tab();
    let t0 = Instant::now();
    let st = loop {
        let s = daemon.status();
        if s["mode"] == "standing" && s["motion"].is_null() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the robot did not stop: {s}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let steps = st["steps_done"].as_u64().unwrap();
    assert!(
        (1..8).contains(&steps),
        "stopped after {steps} of 8 steps: {st}"
    );
    assert_eq!(
        st["lease"]["links_lost"].as_u64(),
        Some(lost_before + 1),
        "{st}"
    );
    assert!(st["lease"]["holder"].is_null(), "{st}");
    for leg in st["legs"].as_array().unwrap() {
        assert_eq!(leg, "stance", "{st}");
    }
    b.wait(
        "B sees the stop",
        Duration::from_secs(10),
        mode_is("standing"),
    );
    println!("A's tab closed mid-walk: stopped in stance after {steps} of 8 steps");

    // A third operator takes the lease for a walk; B's e-stop (no lease)
    // works, and B's page sees the mode change within 100 ms of the click.
    let c = driver.browser("c", 1024, 768);
    log_in(&c, &url, false);
    // The lost link is latched: the next walk needs a reset-fault first
    // (the loop's rule, which the console shows in words).
    c.type_into("#walk-steps", "8");
    c.click("#cmd-walk");
    let r = c.wait("the latched link loss", Duration::from_secs(30), |p| {
        p["lastRefusal"].as_str().is_some()
    });
    assert!(
        r["lastRefusal"].as_str().unwrap().contains("reset-fault"),
        "{r}"
    );
    c.click("#cmd-reset");
    c.wait("the reset", Duration::from_secs(30), |p| {
        p["lastAnswer"] == json!("reset-fault: accepted") && p["holdsLease"] == json!(false)
    });
    c.click("#cmd-walk");
    c.wait("C walking", Duration::from_secs(30), |p| {
        p["mode"] == json!("walking") && p["holdsLease"] == json!(true)
    });
    assert!(!b.probe()["holdsLease"].as_bool().unwrap());
    b.click("#estop");
    let p = b.wait("B's e-stop", Duration::from_secs(10), mode_is("estop"));
    let latency = p["estopLatencyMs"].as_f64().unwrap();
    println!("B's e-stop: mode estop on B's page {latency:.1} ms after the click");
    assert!(latency < 100.0, "e-stop took {latency} ms to show");
    assert_eq!(daemon.status()["mode"], "estop");
    c.wait(
        "C sees the e-stop",
        Duration::from_secs(10),
        mode_is("estop"),
    );
    // The keyboard e-stop: Esc anywhere on the page (here in a field).
    let field = c.element("#walk-steps");
    c.cmd(
        "POST",
        &format!("/element/{field}/value"),
        Some(json!({"text": "\u{E00C}"})),
    );
    c.wait("C's Esc e-stop", Duration::from_secs(10), |p| {
        // The request went out and was answered (accepted again, here).
        p["estopClickAt"].as_f64().is_some()
            && p["lastAnswer"]
                .as_str()
                .is_some_and(|a| a.starts_with("estop"))
    });
    assert_local(&b, &origin, &ws);
    assert_local(&c, &origin, &ws);
    c.quit();
    b.quit();
    daemon.stop();
    let _ = std::fs::remove_dir_all(&dir);
}

/// The README's screenshot: the console during the paper's brick walk.
/// `cargo test --release -p octopusd --test console_browser -- --ignored`
/// writes docs/img/console-brick-walk.png.
#[test]
#[ignore = "writes the documentation's screenshot; run by hand"]
fn screenshot_during_the_brick_walk() {
    let dir = std::env::temp_dir().join(format!("octopusd-console-shot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let driver = match Driver::start(&dir) {
        Ok(d) => d,
        Err(why) => {
            println!("SKIP screenshot_during_the_brick_walk: {why}");
            return;
        }
    };
    let daemon = start_daemon(&dir, "bricks-20cm");
    let url = format!("http://127.0.0.1:{}/", daemon.port);
    let a = driver.browser("shot", 1280, 1500);
    log_in(&a, &url, false);
    a.click("#cmd-enable");
    a.wait("enabled", Duration::from_secs(60), |p| {
        p["mode"] == json!("home") && p["holdsLease"] == json!(false)
    });
    a.click("#cmd-stand");
    a.wait("standing", Duration::from_secs(90), |p| {
        p["mode"] == json!("standing") && p["holdsLease"] == json!(false)
    });
    a.type_into("#walk-steps", "12");
    a.click("#cmd-walk");
    let steps = std::env::var("OCTOPUS_SHOT_AT_STEP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5u64);
    a.wait("the brick walk", Duration::from_secs(300), |p| {
        p["stepsDone"].as_u64() >= Some(steps)
    });
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/img/console-brick-walk.png");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    a.screenshot(&out);
    println!("screenshot: {}", out.display());
    a.quit();
    daemon.stop();
}
