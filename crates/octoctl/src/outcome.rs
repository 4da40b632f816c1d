//! How an `octoctl` command ended: its exit status, and the one error line
//! (or JSON object) it prints when it did not succeed.
//!
//! The exit statuses are part of the tool's interface (scripts branch on
//! them); docs/operator.md lists them and `octoctl --help` repeats them.

use std::io::Write;

use octopus_client::{ClientError, ErrorCode};

/// `octoctl`'s exit statuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The command did what was asked (a motion completed).
    Done = 0,
    /// The daemon refused the request (its error code says why), or the
    /// tool's own input was invalid (an unknown leg, an unreachable foot,
    /// an unreadable log).
    Refused = 1,
    /// The command line itself is wrong (clap's usage errors).
    Usage = 2,
    /// The daemon cannot be reached, or the connection broke.
    Unreachable = 3,
    /// A motion was accepted but did not complete as asked: the gait
    /// aborted or halted it, a `stop` (from any client) ended it early,
    /// Ctrl-C interrupted it, or the operator lease was lost.
    Incomplete = 4,
    /// The robot is in a fault or e-stop after the command.
    Fault = 5,
}

/// The table printed under `octoctl --help`.
pub const EXIT_HELP: &str = "\
Exit status:
  0  done: the command did what was asked (a motion completed)
  1  refused: the daemon refused the request, or the input is invalid
  2  usage: the command line is wrong
  3  unreachable: no daemon at the socket / address, or the connection broke
  4  incomplete: a motion did not complete (gait abort or halt, a stop from
     any client, Ctrl-C, the lease lost)
  5  fault: the robot is in a fault or e-stop";

/// A command that did not succeed: what to print and how to exit.
#[derive(Debug)]
pub struct Failure {
    /// The exit status.
    pub exit: Exit,
    /// Machine-readable code: the daemon's error code (`bad_parameter`,
    /// `not_owner`, …) or one of the tool's (`unreachable`, `incomplete`,
    /// `fault`, `invalid_input`, `usage`).
    pub code: String,
    /// The command concerned (`walk`, `kin`, …).
    pub cmd: String,
    /// One line saying what happened.
    pub message: String,
    /// What the operator can do about it, when there is something.
    pub hint: Option<String>,
    /// The daemon's last status, when the failure is about the robot's
    /// state (boxed: keeps the error small on the success path).
    pub status: Option<Box<serde_json::Value>>,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Failure {}

impl Failure {
    /// A failure with no hint and no status.
    pub fn new(exit: Exit, code: &str, cmd: &str, message: impl Into<String>) -> Self {
        Failure {
            exit,
            code: code.to_string(),
            cmd: cmd.to_string(),
            message: message.into(),
            hint: None,
            status: None,
        }
    }

    /// Adds a hint.
    pub fn hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(hint.into());
        self
    }

    /// Adds the daemon's status.
    pub fn with_status(mut self, status: serde_json::Value) -> Self {
        self.status = Some(Box::new(status));
        self
    }

    /// The daemon refused `cmd` with `error`.
    pub fn refused(cmd: &str, error: &octopus_client::ProtocolError) -> Self {
        let detail = error
            .message
            .strip_prefix(cmd)
            .and_then(|m| m.strip_prefix(": "))
            .unwrap_or(&error.message);
        let message = format!("{cmd} refused: {detail}");
        let f = Failure::new(Exit::Refused, &snake(error.code), cmd, message);
        match hint_for(error.code) {
            Some(h) => f.hint(h),
            None => f,
        }
    }

    /// A client-side error while running `cmd`.
    pub fn from_client(cmd: &str, e: &ClientError) -> Self {
        match e {
            ClientError::Connect { path, source } => Failure::new(
                Exit::Unreachable,
                "unreachable",
                cmd,
                format!("cannot connect to octopusd at {}: {source}", path.display()),
            )
            .hint(
                "is octopusd running? start it with `octopusd`, or pass --socket PATH / --tcp ADDR",
            ),
            ClientError::Io(source) => Failure::new(
                Exit::Unreachable,
                "unreachable",
                cmd,
                format!("{cmd}: the connection to octopusd broke: {source}"),
            )
            .hint("see the daemon's log (journalctl -u octopusd) for why it closed the connection"),
            ClientError::BadReply(what) => Failure::new(
                Exit::Unreachable,
                "bad_reply",
                cmd,
                format!("{cmd}: octopusd sent an invalid reply: {what}"),
            )
            .hint("octoctl and octopusd may be of different versions (octoctl --version)"),
            ClientError::Refused { cmd: which, error } => Failure::refused(which, error),
        }
    }

    /// Any error of the tool: a [`Failure`] as it is, a [`ClientError`]
    /// mapped by [`Failure::from_client`], anything else (a file, a
    /// kinematics error) as invalid input, its causes on the same line.
    pub fn from_anyhow(cmd: &str, e: anyhow::Error) -> Self {
        let e = match e.downcast::<Failure>() {
            Ok(f) => return f,
            Err(e) => e,
        };
        if let Some(c) = e.downcast_ref::<ClientError>() {
            return Failure::from_client(cmd, c);
        }
        Failure::new(Exit::Refused, "invalid_input", cmd, format!("{e:#}"))
    }

    /// Prints the failure: one JSON object on `out` (with `--json`), or
    /// one line and an optional hint line on `err`.
    pub fn print(&self, json: bool, out: &mut impl Write, err: &mut impl Write) {
        if json {
            let v = serde_json::json!({
                "ok": false,
                "cmd": self.cmd,
                "error": {
                    "code": self.code,
                    "message": self.message,
                    "hint": self.hint,
                },
                "exit": self.exit as i32,
                "data": self.status,
            });
            let _ = writeln!(out, "{v}");
            let _ = out.flush();
        } else {
            let _ = writeln!(err, "octoctl: {}", self.message);
            if let Some(h) = &self.hint {
                let _ = writeln!(err, "  hint: {h}");
            }
        }
    }
}

/// The wire name of a protocol error code (`bad_parameter`, …).
pub fn snake(code: ErrorCode) -> String {
    serde_json::to_value(code)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_else(|| "failed".to_string())
}

fn hint_for(code: ErrorCode) -> Option<&'static str> {
    Some(match code {
        ErrorCode::NotOwner => {
            "another operator holds the motion lease (`octoctl status` names it); \
             it is free once they release it or their link times out"
        }
        ErrorCode::NoLease => "the lease was not held or has lapsed: run the command again",
        ErrorCode::WrongState => "`octoctl status` shows the robot's mode and fault",
        ErrorCode::Unauthorized => "pass the daemon's pre-shared key with --token-file FILE",
        ErrorCode::BadParameter => "`octoctl help <command>` lists the allowed values",
        ErrorCode::Malformed | ErrorCode::UnknownCommand => {
            "octoctl and octopusd may be of different versions (octoctl --version)"
        }
        ErrorCode::Failed => return None,
    })
}
