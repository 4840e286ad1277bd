//! One error type for the whole SDK: a closed kind, a retry status, the operation, context and a source.
//!
//! Backends keep private error enums and map them into [`Error`] in one place; the engine reads
//! [`Error::kind`] and [`Error::status`] to decide. [`ErrorKind::HardwareFault`] and
//! [`ErrorKind::SafetyLimit`] are never retried, whatever their status says.

use std::fmt;

/// What went wrong, as a closed set the engine can decide on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum ErrorKind {
    /// A configuration file, key or value is wrong.
    ConfigInvalid,
    /// The backend cannot do this (feature not built, capability missing).
    Unsupported,
    /// The backend was used before `connect` or after it failed.
    NotReady,
    /// An operation did not finish in time.
    Timeout,
    /// A backend failed (server error, model error, I/O).
    Backend,
    /// Perception failed: nothing grounded, the track was lost, a mask is invalid.
    Perception,
    /// The robot reported a fault (servo status bits, a vanished port). Never retried.
    HardwareFault,
    /// A command would have left the safe envelope. Never retried.
    SafetyLimit,
    /// The run was cancelled (Ctrl-C, abort by the user).
    Cancelled,
    /// A bug or an unexpected state.
    Unexpected,
}

impl ErrorKind {
    /// The kind's stable kebab-case name, as used in logs and journals.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorKind::ConfigInvalid => "config-invalid",
            ErrorKind::Unsupported => "unsupported",
            ErrorKind::NotReady => "not-ready",
            ErrorKind::Timeout => "timeout",
            ErrorKind::Backend => "backend",
            ErrorKind::Perception => "perception",
            ErrorKind::HardwareFault => "hardware-fault",
            ErrorKind::SafetyLimit => "safety-limit",
            ErrorKind::Cancelled => "cancelled",
            ErrorKind::Unexpected => "unexpected",
        }
    }

    /// Whether errors of this kind may ever be retried. Faults of the robot, safety limits,
    /// cancellations, bad configs and bugs (a broken contract, such as masks of different
    /// sizes) never are: doing the same again cannot help, and may hurt.
    pub fn retryable(self) -> bool {
        !matches!(
            self,
            ErrorKind::HardwareFault
                | ErrorKind::SafetyLimit
                | ErrorKind::Cancelled
                | ErrorKind::ConfigInvalid
                | ErrorKind::Unexpected
        )
    }

    /// What may be done about an error of this kind and status: the one rule the engine's
    /// decision table and [`Error::is_retryable`] both read.
    pub fn recovery(self, status: ErrorStatus) -> Recovery {
        match (self.retryable(), status, self) {
            (false, _, _) => Recovery::Abort,
            (true, ErrorStatus::Temporary, _) => Recovery::Retry,
            // The world is not as the plan thought (nothing there to ground): plan again.
            (true, ErrorStatus::Permanent, ErrorKind::Perception) => Recovery::Replan,
            (true, ErrorStatus::Permanent, _) => Recovery::Abort,
        }
    }
}

/// What may be done about a failed operation, from its error alone (budgets aside).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Recovery {
    /// Do the same again: the cause may pass (a timeout, a lost frame).
    Retry,
    /// Doing the same again cannot help, but another plan may (a perception failure).
    Replan,
    /// Stop: a fault, a limit, a cancellation, a bad config or a bug.
    Abort,
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Whether retrying the same operation can succeed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorStatus {
    /// Retrying will fail the same way.
    Permanent,
    /// Retrying may succeed (a timeout, a 503, a dropped frame).
    Temporary,
}

/// The SDK's error: kind, status, operation, context pairs, message and an optional source.
pub struct Error {
    kind: ErrorKind,
    status: ErrorStatus,
    message: String,
    operation: &'static str,
    context: Vec<(&'static str, String)>,
    source: Option<Box<dyn std::error::Error + Send + Sync + 'static>>,
}

/// The SDK's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A new error of `kind` with a message; permanent unless marked otherwise.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Error {
            kind,
            status: ErrorStatus::Permanent,
            message: message.into(),
            operation: "",
            context: Vec::new(),
            source: None,
        }
    }

    /// Shorthand for [`ErrorKind::ConfigInvalid`].
    pub fn config(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::ConfigInvalid, message)
    }

    /// Shorthand for [`ErrorKind::Perception`].
    pub fn perception(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Perception, message)
    }

    /// Shorthand for [`ErrorKind::Backend`].
    pub fn backend(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Backend, message)
    }

    /// Shorthand for [`ErrorKind::Unexpected`].
    pub fn unexpected(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Unexpected, message)
    }

    /// Shorthand for [`ErrorKind::Unsupported`].
    pub fn unsupported(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Unsupported, message)
    }

    /// Marks the error temporary (a retry may succeed).
    pub fn temporary(mut self) -> Self {
        self.status = ErrorStatus::Temporary;
        self
    }

    /// Sets the operation that failed, e.g. `"Arm::send"`.
    pub fn with_operation(mut self, operation: &'static str) -> Self {
        self.operation = operation;
        self
    }

    /// Adds a context pair, e.g. `("joint", "elbow_flex")`.
    pub fn with_context(mut self, key: &'static str, value: impl fmt::Display) -> Self {
        self.context.push((key, value.to_string()));
        self
    }

    /// Attaches the underlying error.
    pub fn with_source(mut self, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        self.source = Some(Box::new(source));
        self
    }

    /// What went wrong.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// Whether a retry may help.
    pub fn status(&self) -> ErrorStatus {
        self.status
    }

    /// The message, without kind and context.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The failed operation, or `""` when unset.
    pub fn operation(&self) -> &'static str {
        self.operation
    }

    /// The context pairs in the order they were added.
    pub fn context(&self) -> &[(&'static str, String)] {
        &self.context
    }

    /// Whether the engine may retry: the status is temporary and the kind allows it.
    pub fn is_retryable(&self) -> bool {
        self.kind.recovery(self.status) == Recovery::Retry
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.kind)?;
        if !self.operation.is_empty() {
            write!(f, " in {}", self.operation)?;
        }
        write!(f, ": {}", self.message)?;
        if !self.context.is_empty() {
            f.write_str(" (")?;
            for (i, (k, v)) in self.context.iter().enumerate() {
                if i > 0 {
                    f.write_str(", ")?;
                }
                write!(f, "{k}: {v}")?;
            }
            f.write_str(")")?;
        }
        if let Some(source) = &self.source {
            write!(f, ": {source}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Error")
            .field("kind", &self.kind)
            .field("status", &self.status)
            .field("operation", &self.operation)
            .field("message", &self.message)
            .field("context", &self.context)
            .field("source", &self.source.as_ref().map(|s| s.to_string()))
            .finish()
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.source
            .as_ref()
            .map(|s| s.as_ref() as &(dyn std::error::Error + 'static))
    }
}

/// A serialisable summary of an [`Error`], for journals and step outcomes.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ErrorReport {
    /// The error's kind.
    pub kind: ErrorKind,
    /// Whether a retry may help.
    pub status: ErrorStatus,
    /// The full rendered message.
    pub message: String,
}

impl From<&Error> for ErrorReport {
    fn from(e: &Error) -> Self {
        ErrorReport {
            kind: e.kind,
            status: e.status,
            message: e.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_names_kind_operation_and_context() {
        let e = Error::new(ErrorKind::HardwareFault, "servo overload")
            .with_operation("Arm::send")
            .with_context("joint", "elbow_flex");
        assert_eq!(
            e.to_string(),
            "hardware-fault in Arm::send: servo overload (joint: elbow_flex)"
        );
    }

    #[test]
    fn hardware_faults_are_never_retryable() {
        let e = Error::new(ErrorKind::HardwareFault, "x").temporary();
        assert!(!e.is_retryable());
        let e = Error::new(ErrorKind::SafetyLimit, "x").temporary();
        assert!(!e.is_retryable());
        let e = Error::new(ErrorKind::Timeout, "x").temporary();
        assert!(e.is_retryable());
        assert!(!Error::new(ErrorKind::Timeout, "x").is_retryable());
    }
}
