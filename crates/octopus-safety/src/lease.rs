//! Who may command motion (the lease and its deadman), how often anyone may
//! send requests (token bucket), and the pre-shared-key check. Times are
//! seconds on a monotonic clock, passed in by the caller.

use std::fmt;

/// Identifies one client connection (the server numbers them).
pub type ClientId = u64;

/// Why a lease operation was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LeaseError {
    /// Another client holds the motion lease.
    #[error("client {owner} holds the motion lease; this connection is read-only")]
    HeldByOther {
        /// The holder.
        owner: ClientId,
    },
    /// The client holds no lease (acquire it first).
    #[error("this connection does not hold the motion lease (acquire it first)")]
    NotHolder,
}

/// What the lease reports when its holder goes silent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LeaseEvent {
    /// The holder sent no heartbeat within the timeout (or disconnected):
    /// feed [`crate::FaultEvent::LinkLost`] to the fault machine.
    LinkLost {
        /// The client that held the lease.
        owner: ClientId,
    },
}

/// The single motion lease with a heartbeat deadman.
#[derive(Debug, Clone, Copy)]
pub struct Lease {
    timeout_s: f64,
    owner: Option<(ClientId, f64)>,
    pending: Option<LeaseEvent>,
}

impl Lease {
    /// A free lease that expires `timeout_s` after the last heartbeat.
    pub fn new(timeout_s: f64) -> Self {
        Lease {
            timeout_s,
            owner: None,
            pending: None,
        }
    }

    /// The holder, if its lease is still live at `now_s`.
    pub fn owner(&self, now_s: f64) -> Option<ClientId> {
        self.owner
            .filter(|&(_, t)| live(t, now_s, self.timeout_s))
            .map(|(c, _)| c)
    }

    fn expire(&mut self, now_s: f64) {
        if let Some((c, t)) = self.owner
            && !live(t, now_s, self.timeout_s)
        {
            self.owner = None;
            self.pending = Some(LeaseEvent::LinkLost { owner: c });
        }
    }

    /// Takes the lease for `client` (or renews it if it already holds it).
    pub fn acquire(&mut self, client: ClientId, now_s: f64) -> Result<(), LeaseError> {
        self.expire(now_s);
        match self.owner {
            Some((c, _)) if c != client => Err(LeaseError::HeldByOther { owner: c }),
            _ => {
                self.owner = Some((client, now_s));
                Ok(())
            }
        }
    }

    /// Gives the lease back deliberately (no link-lost event).
    pub fn release(&mut self, client: ClientId, now_s: f64) -> Result<(), LeaseError> {
        self.authorize(client, now_s)?;
        self.owner = None;
        Ok(())
    }

    /// The holder's heartbeat: extends the lease to `now_s + timeout`.
    pub fn heartbeat(&mut self, client: ClientId, now_s: f64) -> Result<(), LeaseError> {
        self.authorize(client, now_s)
    }

    /// Whether `client` may send a motion command at `now_s` (read-only
    /// requests need no lease). An authorized command counts as a heartbeat.
    pub fn authorize(&mut self, client: ClientId, now_s: f64) -> Result<(), LeaseError> {
        self.expire(now_s);
        match &mut self.owner {
            Some((c, t)) if *c == client => {
                if now_s > *t {
                    *t = now_s;
                }
                Ok(())
            }
            Some((c, _)) => Err(LeaseError::HeldByOther { owner: *c }),
            None => Err(LeaseError::NotHolder),
        }
    }

    /// The holder's connection closed: the link is lost at once.
    pub fn disconnected(&mut self, client: ClientId) -> Option<LeaseEvent> {
        match self.owner {
            Some((c, _)) if c == client => {
                self.owner = None;
                Some(LeaseEvent::LinkLost { owner: c })
            }
            _ => None,
        }
    }

    /// Call regularly: reports the expiry of a silent holder once.
    pub fn poll(&mut self, now_s: f64) -> Option<LeaseEvent> {
        self.expire(now_s);
        self.pending.take()
    }
}

/// Live unless `now − last > timeout`; a clock that is not finite counts as expired.
fn live(last_s: f64, now_s: f64, timeout_s: f64) -> bool {
    now_s.is_finite() && now_s - last_s <= timeout_s
}

/// A token bucket: `burst` requests at once, `rate_per_s` sustained.
#[derive(Debug, Clone, Copy)]
pub struct RateLimiter {
    burst: f64,
    rate_per_s: f64,
    tokens: f64,
    last_s: Option<f64>,
}

impl RateLimiter {
    /// A full bucket of `burst` tokens refilling at `rate_per_s`.
    pub fn new(burst: u32, rate_per_s: f64) -> Self {
        RateLimiter {
            burst: burst as f64,
            rate_per_s: rate_per_s.max(0.0),
            tokens: burst as f64,
            last_s: None,
        }
    }

    /// Takes one token at `now_s`; `false` means "refuse this request".
    /// A clock going backwards or not finite adds nothing.
    pub fn try_take(&mut self, now_s: f64) -> bool {
        if now_s.is_finite() {
            if let Some(last) = self.last_s
                && now_s > last
            {
                self.tokens = (self.tokens + (now_s - last) * self.rate_per_s).min(self.burst);
            }
            if self.last_s.is_none_or(|l| now_s > l) {
                self.last_s = Some(now_s);
            }
        }
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// Compares two byte strings in time that depends only on `presented.len()`
/// (not on where they differ, nor on the secret's content).
/// Built on `subtle`'s `Choice` (its optimisation barrier keeps the
/// compiler from turning the loop back into an early exit); the key is
/// indexed cyclically so that a presented string of another length costs
/// the same as one of the right length.
pub fn constant_time_eq(secret: &[u8], presented: &[u8]) -> bool {
    use subtle::ConstantTimeEq;
    if secret.is_empty() {
        return false;
    }
    let mut eq = (secret.len() as u64).ct_eq(&(presented.len() as u64));
    for (i, b) in presented.iter().enumerate() {
        eq &= b.ct_eq(&secret[i % secret.len()]);
    }
    bool::from(eq)
}

/// The pre-shared key for TCP authentication. Its `Debug` and `Display`
/// never show the key; it is wiped on drop.
pub struct AuthToken {
    key: Vec<u8>,
}

/// Why a key was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    /// The key is too short to resist guessing.
    #[error("the authentication token has {len} bytes; at least {min} are required")]
    TooShort {
        /// Its length.
        len: usize,
        /// The minimum.
        min: usize,
    },
}

impl AuthToken {
    /// Shortest key accepted (bytes).
    pub const MIN_BYTES: usize = 16;

    /// Wraps a key (surrounding whitespace, e.g. a file's newline, removed).
    pub fn new(key: &str) -> Result<Self, TokenError> {
        let k = key.trim().as_bytes();
        if k.len() < Self::MIN_BYTES {
            return Err(TokenError::TooShort {
                len: k.len(),
                min: Self::MIN_BYTES,
            });
        }
        Ok(AuthToken { key: k.to_vec() })
    }

    /// Whether `presented` is the key (constant time).
    pub fn verify(&self, presented: &str) -> bool {
        constant_time_eq(&self.key, presented.as_bytes())
    }
}

impl fmt::Debug for AuthToken {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("AuthToken(<redacted>)")
    }
}

impl fmt::Display for AuthToken {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("<redacted>")
    }
}

impl Drop for AuthToken {
    fn drop(&mut self) {
        zeroize::Zeroize::zeroize(&mut self.key);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_others_read_only() {
        let mut l = Lease::new(0.5);
        l.acquire(1, 0.0).unwrap();
        assert_eq!(l.acquire(2, 0.1), Err(LeaseError::HeldByOther { owner: 1 }));
        assert_eq!(
            l.authorize(2, 0.1),
            Err(LeaseError::HeldByOther { owner: 1 })
        );
        assert_eq!(
            l.heartbeat(2, 0.1),
            Err(LeaseError::HeldByOther { owner: 1 })
        );
        l.authorize(1, 0.2).unwrap();
        l.release(1, 0.3).unwrap();
        assert_eq!(l.authorize(1, 0.3), Err(LeaseError::NotHolder));
        assert_eq!(l.poll(0.3), None, "a deliberate release is no link loss");
        l.acquire(2, 0.4).unwrap();
    }

    #[test]
    fn heartbeats_keep_the_lease_and_silence_loses_it_once() {
        let mut l = Lease::new(0.5);
        l.acquire(7, 10.0).unwrap();
        for k in 1..=10 {
            let t = 10.0 + 0.4 * k as f64;
            l.heartbeat(7, t).unwrap();
            assert_eq!(l.poll(t), None);
        }
        // Last heartbeat at 14.0: live at 14.5, gone just after.
        assert_eq!(l.poll(14.5), None);
        assert_eq!(l.owner(14.5), Some(7));
        assert_eq!(l.poll(14.5001), Some(LeaseEvent::LinkLost { owner: 7 }));
        assert_eq!(l.poll(15.0), None);
        assert_eq!(l.heartbeat(7, 15.0), Err(LeaseError::NotHolder));
        // Someone else may take it now.
        l.acquire(8, 15.0).unwrap();
    }

    #[test]
    fn expiry_noticed_by_acquire_is_still_reported() {
        let mut l = Lease::new(1.0);
        l.acquire(1, 0.0).unwrap();
        l.acquire(2, 5.0).unwrap();
        assert_eq!(l.poll(5.0), Some(LeaseEvent::LinkLost { owner: 1 }));
    }

    #[test]
    fn disconnect_of_the_holder_is_link_lost() {
        let mut l = Lease::new(1.0);
        l.acquire(3, 0.0).unwrap();
        assert_eq!(l.disconnected(4), None);
        assert_eq!(l.disconnected(3), Some(LeaseEvent::LinkLost { owner: 3 }));
        assert_eq!(l.owner(0.1), None);
    }

    #[test]
    fn a_clock_that_is_nan_expires_the_lease() {
        let mut l = Lease::new(1.0);
        l.acquire(3, 0.0).unwrap();
        assert_eq!(l.poll(f64::NAN), Some(LeaseEvent::LinkLost { owner: 3 }));
    }

    #[test]
    fn token_bucket_by_hand() {
        let mut r = RateLimiter::new(3, 2.0);
        assert!(r.try_take(0.0) && r.try_take(0.0) && r.try_take(0.0));
        assert!(!r.try_take(0.0), "burst spent");
        assert!(!r.try_take(0.4), "0.8 token refilled");
        assert!(r.try_take(0.5), "1.0 token at 0.5 s");
        assert!(!r.try_take(0.5));
        // A long pause refills to the burst, not beyond.
        let ok = (0..10).filter(|_| r.try_take(100.0)).count();
        assert_eq!(ok, 3);
        // Clock going backwards gives nothing.
        assert!(!r.try_take(50.0));
        assert!(!r.try_take(f64::INFINITY));
    }

    #[test]
    fn sustained_rate_matches() {
        let mut r = RateLimiter::new(5, 10.0);
        // 100 requests per second for 10 s: 5 burst + 10/s · 10 s.
        let ok = (0..1000).filter(|k| r.try_take(*k as f64 * 0.01)).count();
        assert!((104..=106).contains(&ok), "{ok}");
    }

    #[test]
    fn constant_time_eq_is_equality() {
        assert!(constant_time_eq(b"secret-key-123456", b"secret-key-123456"));
        assert!(!constant_time_eq(
            b"secret-key-123456",
            b"secret-key-123457"
        ));
        assert!(!constant_time_eq(b"secret-key-123456", b"secret-key-12345"));
        assert!(!constant_time_eq(b"secret-key-123456", b""));
        assert!(
            !constant_time_eq(b"ab", b"abab"),
            "repeating the key is not the key"
        );
        assert!(!constant_time_eq(b"", b""));
    }

    #[test]
    fn token_never_shows_in_debug_or_display() {
        let t = AuthToken::new("correct horse battery staple\n").unwrap();
        assert!(t.verify("correct horse battery staple"));
        assert!(!t.verify("correct horse battery stapl"));
        let shown = format!("{t:?} {t} {:?}", Some(&t));
        assert!(!shown.contains("horse"), "{shown}");
        assert_eq!(
            AuthToken::new("short").unwrap_err(),
            TokenError::TooShort { len: 5, min: 16 }
        );
    }
}
