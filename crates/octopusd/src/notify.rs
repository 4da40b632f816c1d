//! systemd `Type=notify` readiness, watchdog and stopping messages, through
//! the sd-notify crate (the sd_notify protocol: one datagram to
//! `$NOTIFY_SOCKET`). Without the variable every call does nothing.

use std::time::Duration;

use sd_notify::NotifyState;

/// Sends the daemon's state changes to systemd, if systemd asked for them.
pub struct Notifier {
    enabled: bool,
}

impl Notifier {
    /// Whether `$NOTIFY_SOCKET` is set (the service manager listens).
    pub fn from_env() -> Self {
        Notifier {
            enabled: std::env::var_os("NOTIFY_SOCKET").is_some_and(|s| !s.is_empty()),
        }
    }

    fn send(&self, state: &[NotifyState]) {
        if self.enabled {
            // Errors are ignored: systemd not listening must not stop the robot.
            let _ = sd_notify::notify(false, state);
        }
    }

    /// `READY=1`: the drives are reachable and the loop runs.
    pub fn ready(&self) {
        self.send(&[NotifyState::Ready]);
    }

    /// `WATCHDOG=1`: the loop is still cycling.
    pub fn watchdog(&self) {
        self.send(&[NotifyState::Watchdog]);
    }

    /// `STOPPING=1` and a status line: the safe shutdown has begun. With
    /// `budget`, also `EXTEND_TIMEOUT_USEC` so that the service manager
    /// waits for the whole shutdown budget whatever `TimeoutStopSec` says.
    pub fn stopping(&self, budget: Option<Duration>) {
        let usec = budget.map(|b| u32::try_from(b.as_micros()).unwrap_or(u32::MAX));
        let status =
            NotifyState::Status("stopping: finishing the motion, then disabling the drives");
        match usec {
            Some(u) => self.send(&[
                NotifyState::Stopping,
                status,
                NotifyState::ExtendTimeoutUsec(u),
            ]),
            None => self.send(&[NotifyState::Stopping, status]),
        }
    }

    /// The watchdog interval systemd asked for (`$WATCHDOG_USEC`, for this
    /// process), if any.
    pub fn watchdog_interval() -> Option<Duration> {
        let mut usec = 0u64;
        sd_notify::watchdog_enabled(false, &mut usec)
            .then(|| Duration::from_micros(usec))
            .filter(|d| !d.is_zero())
    }
}
