//! Requests, replies and their parsing.

use serde::{Deserialize, Serialize};

/// Longest request line accepted (bytes, without the newline).
pub const MAX_REQUEST_BYTES: usize = 4096;

/// An operator request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Request {
    /// Report the daemon's state.
    Status,
    /// Loop statistics (wake-up latency, compute time, overruns).
    Stats,
    /// The daemon's effective configuration: the robot, estimator, gait,
    /// safety and backend settings it runs with (files and defaults merged).
    Config,
    /// Enable the drives (CiA 402 to operation enabled), holding position.
    Enable,
    /// Disable the drives (only when sitting or at home).
    Disable,
    /// Move the legs to home (all actuators at minimum stroke).
    Home,
    /// Stand up from home.
    Stand,
    /// Sit down to home.
    Sit,
    /// Walk `steps` tripod steps of `stride_m` towards `heading_deg`
    /// (0 = forward, 90 = left, 180 = backward, -90 = right: counter-clockwise
    /// seen from above, like `turn`).
    Walk {
        /// Number of tripod steps (each moves one tripod).
        steps: u32,
        /// Stride per step (m); default from the gait config.
        #[serde(default)]
        stride_m: Option<f64>,
        /// Heading in the horizontal plane (degrees).
        #[serde(default)]
        heading_deg: f64,
    },
    /// Turn in place by `angle_deg` (positive = left).
    Turn {
        /// Angle (degrees).
        angle_deg: f64,
    },
    /// Finish the current step and stand on all six legs.
    Stop,
    /// Quick stop of every drive now.
    Estop,
    /// Clear a fault after its cause is gone.
    ResetFault,
    /// Capture the force estimator's bias reference (robot at rest).
    Calibrate,
    /// Stream live state every `every_cycles` cycles on this connection.
    Subscribe {
        /// Decimation (cycles between messages), at least 10.
        #[serde(default = "default_decimation")]
        every_cycles: u32,
    },
    /// Take (or renew) the motion lease for this connection. Only the holder
    /// may send the commands of [`Request::needs_lease`].
    Lease,
    /// The lease holder's deadman heartbeat: renews the lease. Without one
    /// (or a leased command) within the lease timeout the link counts as
    /// lost and the robot finishes its step and stops.
    Heartbeat,
    /// Give the lease back deliberately: no link-lost event; a walk or turn
    /// in progress finishes its step and the robot stands.
    Release,
    /// Authenticate this connection with the pre-shared key (required first
    /// on a TCP listener bound to a non-loopback address).
    Auth {
        /// The key; redacted in `Debug`.
        token: Secret,
    },
}

/// A secret string (the authentication key): serialized as a plain JSON
/// string, but never shown by `Debug`, and wiped from memory on drop.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Secret(String);

impl Secret {
    /// Wraps a key.
    pub fn new(key: impl Into<String>) -> Self {
        Secret(key.into())
    }

    /// The key itself (for the one place that checks it).
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(<redacted>)")
    }
}

impl Drop for Secret {
    fn drop(&mut self) {
        zeroize::Zeroize::zeroize(&mut self.0);
    }
}

fn default_decimation() -> u32 {
    100
}

impl Request {
    /// The command's name as sent on the wire.
    pub fn name(&self) -> &'static str {
        match self {
            Request::Status => "status",
            Request::Stats => "stats",
            Request::Config => "config",
            Request::Enable => "enable",
            Request::Disable => "disable",
            Request::Home => "home",
            Request::Stand => "stand",
            Request::Sit => "sit",
            Request::Walk { .. } => "walk",
            Request::Turn { .. } => "turn",
            Request::Stop => "stop",
            Request::Estop => "estop",
            Request::ResetFault => "reset-fault",
            Request::Calibrate => "calibrate",
            Request::Subscribe { .. } => "subscribe",
            Request::Lease => "lease",
            Request::Heartbeat => "heartbeat",
            Request::Release => "release",
            Request::Auth { .. } => "auth",
        }
    }

    /// Whether only the motion-lease holder may send this request: every
    /// command that moves the robot or changes what it may do next (drive
    /// power, motion, fault recovery, the force calibration). `stop` and
    /// `estop` need no lease (stopping must never wait for authority), nor do
    /// the read-only requests and the lease and authentication requests
    /// themselves.
    pub fn needs_lease(&self) -> bool {
        matches!(
            self,
            Request::Enable
                | Request::Disable
                | Request::Home
                | Request::Stand
                | Request::Sit
                | Request::Walk { .. }
                | Request::Turn { .. }
                | Request::ResetFault
                | Request::Calibrate
        )
    }

    /// All command names, for help and error messages.
    pub const NAMES: &'static [&'static str] = &[
        "status",
        "stats",
        "config",
        "enable",
        "disable",
        "home",
        "stand",
        "sit",
        "walk",
        "turn",
        "stop",
        "estop",
        "reset-fault",
        "calibrate",
        "subscribe",
        "lease",
        "heartbeat",
        "release",
        "auth",
    ];

    /// Range checks that do not need the robot's state: the daemon applies
    /// them to every request it parses, and [`Client::call`](crate::Client::call)
    /// before sending (JSON has no NaN: serde_json would send a NaN stride
    /// as `null`, which reads as "the default stride").
    pub fn validate(&self) -> Result<(), ProtocolError> {
        let bad = |m: String| Err(ProtocolError::new(ErrorCode::BadParameter, m));
        match self {
            Request::Walk {
                steps,
                stride_m,
                heading_deg,
            } => {
                if *steps == 0 || *steps > 1000 {
                    return bad(format!("walk.steps must be 1 to 1000 (got {steps})"));
                }
                if let Some(s) = stride_m
                    && !(s.is_finite() && *s > 0.0 && *s <= 0.5)
                {
                    return bad(format!("walk.stride_m must be > 0 and <= 0.5 m (got {s})"));
                }
                if !(heading_deg.is_finite() && heading_deg.abs() <= 180.0) {
                    return bad(format!(
                        "walk.heading_deg must be within -180 to 180 (got {heading_deg})"
                    ));
                }
            }
            Request::Turn { angle_deg }
                if !(angle_deg.is_finite() && *angle_deg != 0.0 && angle_deg.abs() <= 360.0) =>
            {
                return bad(format!(
                    "turn.angle_deg must be non-zero and within -360 to 360 (got {angle_deg})"
                ));
            }
            Request::Subscribe { every_cycles } if *every_cycles < 10 => {
                return bad(format!(
                    "subscribe.every_cycles must be at least 10 (got {every_cycles})"
                ));
            }
            _ => {}
        }
        Ok(())
    }
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not JSON, not an object, too long, or not UTF-8.
    Malformed,
    /// `cmd` missing or not a known command.
    UnknownCommand,
    /// A field is unknown, missing, of the wrong type or out of range.
    BadParameter,
    /// The command is not allowed in the daemon's current state.
    WrongState,
    /// Another client holds the motion lease (the reply's `data.holder`
    /// names it).
    NotOwner,
    /// This connection does not hold the motion lease (send `lease` first),
    /// or lost it (no heartbeat within the timeout).
    NoLease,
    /// The request needs authentication.
    Unauthorized,
    /// The daemon could not carry it out.
    Failed,
}

/// A refused request: a code and a message naming what was wrong.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[error("{code:?}: {message}")]
pub struct ProtocolError {
    /// Machine-readable reason.
    pub code: ErrorCode,
    /// Human-readable detail.
    pub message: String,
}

impl ProtocolError {
    /// A new error.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        ProtocolError {
            code,
            message: message.into(),
        }
    }
}

/// Parses one request line, with errors that say exactly what was wrong.
pub fn parse_request(line: &str) -> Result<Request, ProtocolError> {
    if line.len() > MAX_REQUEST_BYTES {
        return Err(ProtocolError::new(
            ErrorCode::Malformed,
            format!(
                "request is {} bytes; the limit is {MAX_REQUEST_BYTES}",
                line.len()
            ),
        ));
    }
    let value: serde_json::Value = serde_json::from_str(line)
        .map_err(|e| ProtocolError::new(ErrorCode::Malformed, format!("not valid JSON: {e}")))?;
    let obj = value.as_object().ok_or_else(|| {
        ProtocolError::new(ErrorCode::Malformed, "a request must be a JSON object")
    })?;
    let cmd = match obj.get("cmd") {
        Some(serde_json::Value::String(s)) => s.as_str(),
        Some(_) => {
            return Err(ProtocolError::new(
                ErrorCode::UnknownCommand,
                "\"cmd\" must be a string",
            ));
        }
        None => {
            return Err(ProtocolError::new(
                ErrorCode::UnknownCommand,
                format!("missing \"cmd\"; one of: {}", Request::NAMES.join(", ")),
            ));
        }
    };
    if !Request::NAMES.contains(&cmd) {
        return Err(ProtocolError::new(
            ErrorCode::UnknownCommand,
            format!(
                "unknown command {cmd:?}; one of: {}",
                Request::NAMES.join(", ")
            ),
        ));
    }
    let req: Request = serde_json::from_value(value.clone())
        .map_err(|e| ProtocolError::new(ErrorCode::BadParameter, format!("{cmd}: {e}")))?;
    // serde ignores extra keys on unit variants of a tagged enum: compare
    // against the canonical form so that no unknown key is ever accepted.
    let canonical = serde_json::to_value(&req).expect("requests always serialize");
    if let Some(extra) = obj.keys().find(|k| canonical.get(k.as_str()).is_none()) {
        return Err(ProtocolError::new(
            ErrorCode::BadParameter,
            format!("{cmd}: unknown field `{extra}`"),
        ));
    }
    req.validate()?;
    Ok(req)
}

/// The daemon's state as reported by `status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Status {
    /// Daemon mode (`disabled`, `enabling`, `holding`, `standing`, `walking`, `fault`, `estop`, …).
    pub mode: String,
    /// Control cycles run.
    pub cycle: u64,
    /// Control time (s).
    pub time_s: f64,
    /// Per leg (1–6), the gait phase.
    pub legs: Vec<String>,
    /// Active fault, if any, with its cause.
    pub fault: Option<String>,
    /// Motion command in progress, if any.
    pub motion: Option<String>,
    /// Steps completed in the current walk.
    pub steps_done: u32,
    /// Telemetry records dropped so far.
    pub telemetry_dropped: u64,
    /// Simulated ground truth (body position in the world, m), when simulated.
    pub body_position_m: Option<[f64; 3]>,
}

/// One reply line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    /// Whether the request was accepted.
    pub ok: bool,
    /// The command this answers.
    #[serde(default)]
    pub cmd: String,
    /// The refusal, when `ok` is false.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<ProtocolError>,
    /// Command-specific data (status, stats, live state).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<serde_json::Value>,
}

impl Reply {
    /// An acceptance with optional data.
    pub fn ok(cmd: &str, data: Option<serde_json::Value>) -> Self {
        Reply {
            ok: true,
            cmd: cmd.to_string(),
            error: None,
            data,
        }
    }

    /// A refusal.
    pub fn err(cmd: &str, error: ProtocolError) -> Self {
        Reply {
            ok: false,
            cmd: cmd.to_string(),
            error: Some(error),
            data: None,
        }
    }

    /// The reply as one JSON line (with the newline).
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).expect("replies always serialize");
        s.push('\n');
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn code(line: &str) -> ErrorCode {
        parse_request(line).unwrap_err().code
    }

    #[test]
    fn every_command_parses() {
        assert_eq!(parse_request(r#"{"cmd":"status"}"#), Ok(Request::Status));
        assert_eq!(
            parse_request(r#"{"cmd":"walk","steps":4,"stride_m":0.2,"heading_deg":0}"#),
            Ok(Request::Walk {
                steps: 4,
                stride_m: Some(0.2),
                heading_deg: 0.0
            })
        );
        assert_eq!(
            parse_request(r#"{"cmd":"turn","angle_deg":-90}"#),
            Ok(Request::Turn { angle_deg: -90.0 })
        );
        assert_eq!(
            parse_request(r#"{"cmd":"reset-fault"}"#),
            Ok(Request::ResetFault)
        );
        assert_eq!(
            parse_request(r#"{"cmd":"subscribe"}"#),
            Ok(Request::Subscribe { every_cycles: 100 })
        );
        for name in Request::NAMES {
            let line = match *name {
                "walk" => r#"{"cmd":"walk","steps":1}"#.to_string(),
                "turn" => r#"{"cmd":"turn","angle_deg":10}"#.to_string(),
                "auth" => r#"{"cmd":"auth","token":"0123456789abcdef"}"#.to_string(),
                n => format!(r#"{{"cmd":"{n}"}}"#),
            };
            assert_eq!(parse_request(&line).unwrap().name(), *name);
        }
    }

    #[test]
    fn bad_requests_get_the_right_code_and_a_message() {
        assert_eq!(code("garbage"), ErrorCode::Malformed);
        assert_eq!(code("[1,2]"), ErrorCode::Malformed);
        assert_eq!(
            code(&"x".repeat(MAX_REQUEST_BYTES + 1)),
            ErrorCode::Malformed
        );
        assert_eq!(code(r#"{"steps":4}"#), ErrorCode::UnknownCommand);
        assert_eq!(code(r#"{"cmd":"fly"}"#), ErrorCode::UnknownCommand);
        assert_eq!(code(r#"{"cmd":7}"#), ErrorCode::UnknownCommand);
        assert_eq!(code(r#"{"cmd":"walk"}"#), ErrorCode::BadParameter);
        assert_eq!(
            code(r#"{"cmd":"walk","steps":4,"speed":9}"#),
            ErrorCode::BadParameter
        );
        assert_eq!(
            code(r#"{"cmd":"walk","steps":-1}"#),
            ErrorCode::BadParameter
        );
        assert_eq!(code(r#"{"cmd":"walk","steps":0}"#), ErrorCode::BadParameter);
        assert_eq!(
            code(r#"{"cmd":"walk","steps":2,"stride_m":3.0}"#),
            ErrorCode::BadParameter
        );
        assert_eq!(
            code(r#"{"cmd":"walk","steps":2,"heading_deg":1e309}"#),
            ErrorCode::Malformed
        );
        assert_eq!(
            code(r#"{"cmd":"turn","angle_deg":0}"#),
            ErrorCode::BadParameter
        );
        assert_eq!(
            code(r#"{"cmd":"status","extra":1}"#),
            ErrorCode::BadParameter
        );
        let e = parse_request(r#"{"cmd":"walk","steps":2,"stride_m":3.0}"#).unwrap_err();
        assert!(e.message.contains("walk.stride_m"), "{}", e.message);
        let e = parse_request(r#"{"cmd":"fly"}"#).unwrap_err();
        assert!(
            e.message.contains("\"fly\"") && e.message.contains("walk"),
            "{}",
            e.message
        );
    }

    #[test]
    fn lease_requests_parse_and_the_token_is_never_shown() {
        assert_eq!(parse_request(r#"{"cmd":"lease"}"#), Ok(Request::Lease));
        assert_eq!(
            parse_request(r#"{"cmd":"heartbeat"}"#),
            Ok(Request::Heartbeat)
        );
        assert_eq!(parse_request(r#"{"cmd":"release"}"#), Ok(Request::Release));
        let r = parse_request(r#"{"cmd":"auth","token":"correct horse battery"}"#).unwrap();
        let Request::Auth { token } = &r else {
            panic!("{r:?}")
        };
        assert_eq!(token.expose(), "correct horse battery");
        assert!(!format!("{r:?}").contains("horse"), "{r:?}");
        assert_eq!(code(r#"{"cmd":"auth"}"#), ErrorCode::BadParameter);
        assert_eq!(code(r#"{"cmd":"auth","token":7}"#), ErrorCode::BadParameter);
        assert_eq!(code(r#"{"cmd":"lease","for":1}"#), ErrorCode::BadParameter);
        // Serialized, the token is the plain string the daemon expects.
        let line = serde_json::to_string(&r).unwrap();
        assert_eq!(line, r#"{"cmd":"auth","token":"correct horse battery"}"#);
    }

    #[test]
    fn stop_estop_and_reads_need_no_lease_motion_does() {
        for r in [
            Request::Stop,
            Request::Estop,
            Request::Status,
            Request::Stats,
            Request::Subscribe { every_cycles: 100 },
            Request::Lease,
            Request::Heartbeat,
            Request::Release,
            Request::Auth {
                token: Secret::new("x"),
            },
        ] {
            assert!(!r.needs_lease(), "{}", r.name());
        }
        for r in [
            Request::Enable,
            Request::Disable,
            Request::Home,
            Request::Stand,
            Request::Sit,
            Request::Walk {
                steps: 1,
                stride_m: None,
                heading_deg: 0.0,
            },
            Request::Turn { angle_deg: 10.0 },
            Request::ResetFault,
            Request::Calibrate,
        ] {
            assert!(r.needs_lease(), "{}", r.name());
        }
    }

    #[test]
    fn replies_round_trip() {
        let r = Reply::err("walk", ProtocolError::new(ErrorCode::WrongState, "sitting"));
        let back: Reply = serde_json::from_str(r.to_line().trim_end()).unwrap();
        assert_eq!(back, r);
    }
}
