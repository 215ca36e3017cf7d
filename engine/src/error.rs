//! The one error a stage's code returns: what failed and where, in words a user can act on,
//! and what kind of fault it is, which decides what the supervisor does about it: a stage
//! whose configuration is at fault would fail the same way on every restart, so it is not
//! restarted; one that lost its device may find it again, and is.

use std::fmt;

/// What kind of fault an error is. A stage process ends with the kind's exit status (the
/// BSD sysexits codes), so the supervisor knows it without parsing words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// What arrived is not what it should be: a malformed message, a file cut short.
    Input,
    /// Where results go refused them: a file that cannot be written.
    Output,
    /// The stage's parameters, or the files they name, do not fit what arrived (a camera
    /// file of another image size): a restart would fail the same way.
    Config,
    /// A device or link went away (a camera, a serial port): a restart may find it again.
    Device,
    /// Anything else: the transport, the operating system.
    Internal,
}

/// The kinds with the exit status a stage process ends with for each.
const EXIT_CODES: [(ErrorKind, u8); 5] = [
    (ErrorKind::Input, 65),   // EX_DATAERR
    (ErrorKind::Output, 73),  // EX_CANTCREAT
    (ErrorKind::Config, 78),  // EX_CONFIG
    (ErrorKind::Device, 69),  // EX_UNAVAILABLE
    (ErrorKind::Internal, 1), // what every failure was before kinds
];

impl ErrorKind {
    /// The exit status of a stage process that failed so.
    pub fn exit_code(self) -> u8 {
        EXIT_CODES.iter().find(|(k, _)| *k == self).map_or(1, |(_, c)| *c)
    }

    /// The kind a stage process's exit status says, if it is one of them.
    pub fn of_exit_code(code: i32) -> Option<ErrorKind> {
        EXIT_CODES.iter().find(|(_, c)| i32::from(*c) == code).map(|(k, _)| *k)
    }

    /// What the kind says about the fault, as the supervisor reports it.
    pub fn words(self) -> &'static str {
        match self {
            ErrorKind::Input => "its input is at fault",
            ErrorKind::Output => "its output is at fault",
            ErrorKind::Config => "its configuration is at fault",
            ErrorKind::Device => "its device is at fault",
            ErrorKind::Internal => "it failed",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct StageError {
    pub kind: ErrorKind,
    pub message: String,
}

impl StageError {
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> StageError {
        StageError { kind, message: message.into() }
    }

    pub fn input(message: impl Into<String>) -> StageError {
        StageError::new(ErrorKind::Input, message)
    }

    pub fn output(message: impl Into<String>) -> StageError {
        StageError::new(ErrorKind::Output, message)
    }

    pub fn config(message: impl Into<String>) -> StageError {
        StageError::new(ErrorKind::Config, message)
    }

    pub fn device(message: impl Into<String>) -> StageError {
        StageError::new(ErrorKind::Device, message)
    }

    /// The same fault, its message preceded by where it happened.
    pub fn within(self, place: impl fmt::Display) -> StageError {
        StageError { message: format!("{place}: {}", self.message), ..self }
    }
}

impl fmt::Display for StageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for StageError {}

/// A message without a kind is an internal fault.
impl From<String> for StageError {
    fn from(message: String) -> Self {
        StageError::new(ErrorKind::Internal, message)
    }
}

impl From<&str> for StageError {
    fn from(message: &str) -> Self {
        StageError::new(ErrorKind::Internal, message)
    }
}

impl From<StageError> for String {
    fn from(e: StageError) -> String {
        e.message
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind has an exit status of its own that reads back as it, and 1, the status of
    /// every failure before kinds, is an internal one.
    #[test]
    fn each_kind_reads_back_from_its_exit_status() {
        let kinds = [ErrorKind::Input, ErrorKind::Output, ErrorKind::Config, ErrorKind::Device, ErrorKind::Internal];
        for k in kinds {
            assert_eq!(ErrorKind::of_exit_code(i32::from(k.exit_code())), Some(k));
        }
        let mut codes: Vec<u8> = kinds.iter().map(|k| k.exit_code()).collect();
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), kinds.len());
        assert_eq!(ErrorKind::of_exit_code(1), Some(ErrorKind::Internal));
        assert_eq!(ErrorKind::of_exit_code(2), None);
        let e = StageError::config("camera file").within("stage `pose`");
        assert_eq!((e.kind, e.message.as_str()), (ErrorKind::Config, "stage `pose`: camera file"));
    }
}
