//! The daemon under a (stand-in) service manager: `$NOTIFY_SOCKET` gets
//! READY=1 once the loop runs, WATCHDOG=1 while it cycles, and on SIGTERM
//! STOPPING=1 with EXTEND_TIMEOUT_USEC (the shutdown budget) before the
//! daemon exits cleanly.

use std::os::unix::net::UnixDatagram;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Receives datagrams until one contains `what` (bounded); all seen.
fn until(sock: &UnixDatagram, what: &str, seen: &mut Vec<String>) -> String {
    let t0 = Instant::now();
    let mut buf = [0u8; 512];
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no {what} in {seen:?}"
        );
        if let Ok(n) = sock.recv(&mut buf) {
            let msg = String::from_utf8_lossy(&buf[..n]).into_owned();
            seen.push(msg.clone());
            if msg.lines().any(|l| l == what || l.starts_with(what)) {
                return msg;
            }
        }
    }
}

/// Kills the daemon if the test fails before it exits on its own.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

#[test]
fn ready_watchdog_and_stopping_reach_the_service_manager() {
    let dir = std::env::temp_dir().join(format!("octopusd-notify-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    // systemd sets WATCHDOG_PID to the service's pid: a shell that execs
    // the daemon keeps its pid.
    let child = Command::new("sh")
        .args(["-c", "export WATCHDOG_PID=$$; exec \"$0\" \"$@\""])
        .arg(env!("CARGO_BIN_EXE_octopusd"))
        .args(["run", "--fast", "--rt-priority", "0", "--no-mlock"])
        .arg("--log-dir")
        .arg(&dir)
        .arg("--socket")
        .arg(dir.join("d.sock"))
        .env("NOTIFY_SOCKET", &path)
        .env("WATCHDOG_USEC", "200000")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    let mut seen = Vec::new();
    until(&sock, "READY=1", &mut seen);
    until(&sock, "WATCHDOG=1", &mut seen);
    // SAFETY: signalling our own child by its pid.
    assert_eq!(
        unsafe { libc::kill(child.0.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let stopping = until(&sock, "STOPPING=1", &mut seen);
    // 120 s budget + 10 s to close the log, in µs.
    assert!(
        stopping.contains("EXTEND_TIMEOUT_USEC=130000000"),
        "{stopping}"
    );
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the daemon did not exit"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "exit {status:?}");
    std::fs::remove_dir_all(&dir).ok();
}
