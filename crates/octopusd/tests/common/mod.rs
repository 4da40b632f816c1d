//! Helpers shared by the daemon's end-to-end tests: talking to a running
//! `octopusd` through the client library and stopping it like systemd does.
// Each test binary uses its own subset.
#![allow(dead_code)]

use std::io::Read;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

use octopus_client::{Call, Reply, Request};

/// The daemon's `status` data (the request must succeed).
pub fn status(c: &mut impl Call) -> serde_json::Value {
    let r = c.call(&Request::Status).unwrap();
    assert!(r.ok, "{r:?}");
    r.data.unwrap()
}

/// Sends `r`, which must be accepted; the reply.
pub fn ok(c: &mut impl Call, r: Request) -> Reply {
    let name = r.name();
    let reply = c.call(&r).unwrap();
    assert!(reply.ok, "{name}: {reply:?}");
    reply
}

/// Waits (30 s at most) until the daemon accepts connections on `socket`.
pub fn wait_for_socket(socket: &Path) {
    let t0 = Instant::now();
    while UnixStream::connect(socket).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "octopusd did not open its socket {}",
            socket.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// SIGTERM to `child`, wait for it: whether it exited successfully, and its
/// stderr (which the caller piped).
pub fn sigterm(child: &mut Child) -> (bool, String) {
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let st = child.wait().unwrap();
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        e.read_to_string(&mut err).unwrap();
    }
    (st.success(), err)
}

/// [`sigterm`] for a daemon that must exit successfully; its stderr.
pub fn sigterm_ok(child: &mut Child) -> String {
    let (ok, err) = sigterm(child);
    assert!(ok, "octopusd failed: {err}");
    err
}
