//! A veth pair to run the virtual robot bus on: the EtherCAT backend on one
//! end, a [`crate::net::SegmentServer`] on the other. Made with iproute2
//! (needs root or CAP_NET_ADMIN) and deleted when dropped, so tests and
//! benchmarks leave no interface behind.

use std::process::Command;
use std::time::Duration;

/// Why a veth pair could not be made or switched.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VethError {
    /// An `ip` command failed or could not run.
    #[error("ip {args}: {message} (a veth pair needs root: CAP_NET_ADMIN, and iproute2)")]
    Ip {
        /// The arguments given to `ip`.
        args: String,
        /// What it said.
        message: String,
    },
}

fn ip(args: &[&str]) -> Result<(), VethError> {
    let fail = |message: String| VethError::Ip {
        args: args.join(" "),
        message,
    };
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| fail(e.to_string()))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(fail(
            String::from_utf8_lossy(&out.stderr).trim().to_string(),
        ))
    }
}

/// Both ends of a veth pair, up; deleted (both ends) on drop.
#[derive(Debug)]
pub struct VethPair {
    /// The MainDevice end (`<tag><pid>m`).
    pub main: String,
    /// The SubDevice end (`<tag><pid>s`).
    pub sub: String,
}

impl VethPair {
    /// Makes a pair named after `tag` (at most 8 characters, so the names
    /// fit the kernel's 15) and this process's id, brings both ends up and
    /// waits (up to 1 s) for carrier on both. A stale pair of the same name
    /// is deleted first.
    pub fn create(tag: &str) -> Result<VethPair, VethError> {
        let id = std::process::id() % 100_000;
        let pair = VethPair {
            main: format!("{tag}{id}m"),
            sub: format!("{tag}{id}s"),
        };
        let _ = ip(&["link", "del", &pair.main]);
        ip(&[
            "link", "add", &pair.main, "type", "veth", "peer", "name", &pair.sub,
        ])?;
        ip(&["link", "set", &pair.main, "up"])?;
        ip(&["link", "set", &pair.sub, "up"])?;
        let up = |n: &str| {
            std::fs::read_to_string(format!("/sys/class/net/{n}/operstate"))
                .is_ok_and(|s| s.trim() == "up")
        };
        for _ in 0..100 {
            if up(&pair.main) && up(&pair.sub) {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(pair)
    }

    /// Sets the MainDevice end down or up (a pulled cable, and back).
    pub fn set_main_up(&self, up: bool) -> Result<(), VethError> {
        ip(&["link", "set", &self.main, if up { "up" } else { "down" }])
    }
}

impl Drop for VethPair {
    fn drop(&mut self) {
        let _ = ip(&["link", "del", &self.main]);
    }
}
