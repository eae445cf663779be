//! The error of a run: what went wrong in the words a technician reads (the flag, the config
//! key, the file, the valid range), with the error that caused it underneath
//! ([`std::error::Error::source`]). Clients print the chain (`sflm` joins it with `: `).
//!
//! [`Context`] adds the sentence to any error or `None` the way `anyhow` does in the binary, so
//! the run's code reads the same; [`bail!`](crate::bail) returns one. The type is the crate's
//! own (not `anyhow::Error`) so that a library client — a cab monitor, bindings — gets a typed
//! error that implements [`std::error::Error`].
//!
//! An error is a *refusal* ([`Error::is_refusal`]) when a flag, the configuration or a setting
//! was refused before anything ran, and a failure otherwise; [`Exit`] is the one table of exit
//! codes every `sflm` command follows (`docs/TRACTOR.md`, "Exit codes").

use std::fmt::Display;

/// Boxed cause of an [`Error`].
type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What ended a run or refused its configuration. `{}` prints its own sentence, `{:#}` the
/// whole chain ([`Error::chain_text`]).
#[derive(Debug)]
#[non_exhaustive]
pub struct Error {
    what: String,
    source: Option<Cause>,
    /// A flag, the configuration or a setting was refused (exit 2), not a failure (exit 1).
    refusal: bool,
}

/// The exit codes of every `sflm` command, one table (`docs/TRACTOR.md`, "Exit codes").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Exit {
    /// 0: the command did all it was asked (`sflm run`: the input ended, everything written).
    Success,
    /// 1: an error stopped the command once it was running (named on standard error;
    /// `sflm run` closed the valves and wrote the records first).
    Failed,
    /// 2: a flag, the configuration (a `--config` file, its values, a combination of settings
    /// that cannot work) or an environment setting (`SFLM_CPU`) was refused before anything ran;
    /// also clap's usage errors.
    Refused,
    /// 3 (`sflm run`): the input ended, but something was not written or an output was still
    /// failing at the end (each named in a warning).
    Degraded,
    /// 128 + the signal (`sflm run`) after a clean stop: 130 SIGINT, 143 SIGTERM, 129 SIGHUP,
    /// 131 SIGQUIT.
    Signal(i32),
}

impl Exit {
    /// The process's exit code.
    pub fn code(self) -> u8 {
        match self {
            Exit::Success => 0,
            Exit::Failed => 1,
            Exit::Refused => 2,
            Exit::Degraded => 3,
            Exit::Signal(sig) => u8::try_from(128 + sig).unwrap_or(1),
        }
    }

    /// [`Exit::Refused`] for a refusal, else [`Exit::Failed`].
    pub fn of(error: &Error) -> Self {
        if error.is_refusal() {
            Exit::Refused
        } else {
            Exit::Failed
        }
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if f.alternate() {
            f.write_str(&self.chain_text())
        } else {
            f.write_str(&self.what)
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.source.as_deref().map(|e| e as &(dyn std::error::Error + 'static))
    }
}

impl Error {
    /// An error with this sentence and no cause.
    pub fn msg(what: impl Display) -> Self {
        Self {
            what: what.to_string(),
            source: None,
            refusal: false,
        }
    }

    /// `what`, caused by `source`.
    pub fn with_source(what: impl Display, source: impl Into<Cause>) -> Self {
        Self {
            what: what.to_string(),
            source: Some(source.into()),
            refusal: false,
        }
    }

    /// The same error, as a refusal: a flag, the configuration or a setting was refused
    /// ([`Exit::Refused`]).
    pub fn refused(mut self) -> Self {
        self.refusal = true;
        self
    }

    /// Whether this error, or one it was caused by, is a refusal ([`Error::refused`]).
    pub fn is_refusal(&self) -> bool {
        let mut next: Option<&(dyn std::error::Error + 'static)> = Some(self);
        while let Some(e) = next {
            if e.downcast_ref::<Error>().is_some_and(|e| e.refusal) {
                return true;
            }
            next = e.source();
        }
        false
    }

    /// The sentences from this error down to the first cause, each once: a sentence that
    /// already ends with its cause's text (`cannot open: No such file or directory`) is not
    /// repeated.
    pub fn chain_text(&self) -> String {
        let mut text = String::new();
        let mut next: Option<&(dyn std::error::Error + 'static)> = Some(self);
        while let Some(e) = next {
            let part = e.to_string();
            if !text.ends_with(&part) {
                if !text.is_empty() {
                    text.push_str(": ");
                }
                text.push_str(&part);
            }
            next = e.source();
        }
        text
    }
}

/// The result of the run's functions.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Adds the sentence that says what was being done to an error (or to `None`).
pub trait Context<T> {
    /// The error, under `what`.
    fn context(self, what: impl Display) -> Result<T>;
    /// The error, under the sentence `what()` makes (only built on an error).
    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T>;
}

impl<T, E: Into<Cause>> Context<T> for std::result::Result<T, E> {
    fn context(self, what: impl Display) -> Result<T> {
        self.map_err(|e| Error::with_source(what, e))
    }
    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T> {
        self.map_err(|e| Error::with_source(what(), e))
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: impl Display) -> Result<T> {
        self.ok_or_else(|| Error::msg(what))
    }
    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T> {
        self.ok_or_else(|| Error::msg(what()))
    }
}

/// Errors of the crates a run is made of, passed on with their own sentence.
macro_rules! from_errors {
    ($($t:ty),* $(,)?) => {
        $(impl From<$t> for Error {
            fn from(e: $t) -> Self {
                Error { what: e.to_string(), source: Some(Box::new(e)), refusal: false }
            }
        })*
    };
}

from_errors!(
    std::io::Error,
    sflm_core::Error,
    sflm_control::Error,
    sflm_io::Error,
    sflm_sim::SimError,
    image::ImageError,
    serde_json::Error,
    sflm_io::v4l2::V4l2Error,
    sflm_sim::pass::TruthError,
    sflm_sim::RecordingError,
);

impl From<Box<dyn std::error::Error + Send + Sync>> for Error {
    fn from(e: Box<dyn std::error::Error + Send + Sync>) -> Self {
        Error {
            what: e.to_string(),
            source: None,
            refusal: false,
        }
    }
}

/// Returns an [`Error`] with the formatted sentence.
#[macro_export]
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::Error::msg(format!($($arg)*)))
    };
}

/// Returns a refusal ([`Error::refused`]) with the formatted sentence: a flag, the
/// configuration or a setting that cannot be used.
#[macro_export]
macro_rules! refuse {
    ($($arg:tt)*) => {
        return Err($crate::Error::msg(format!($($arg)*)).refused())
    };
}

/// An [`Error`] with the formatted sentence.
#[macro_export]
macro_rules! err {
    ($($arg:tt)*) => {
        $crate::Error::msg(format!($($arg)*))
    };
}

/// Returns an [`Error`] with the formatted sentence unless `cond` holds.
#[macro_export]
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        if !$cond {
            $crate::bail!($($arg)*);
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_names_each_sentence_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory");
        let e: Result<()> = Err(io).context("cannot open x.toml");
        assert_eq!(
            e.unwrap_err().chain_text(),
            "cannot open x.toml: No such file or directory"
        );
        let inner = Error::msg("cannot open: No such file");
        let outer = Error::with_source("the config", inner);
        assert_eq!(outer.chain_text(), "the config: cannot open: No such file");
        let none: Option<u8> = None;
        assert_eq!(none.context("no frame").unwrap_err().chain_text(), "no frame");
    }

    #[test]
    fn a_refusal_stays_one_under_context_and_exits_2() {
        let refused: Result<()> = Err(Error::msg("invalid decision.threshold_pct = 120").refused());
        let e = refused.context("the config").unwrap_err();
        assert!(e.is_refusal());
        assert_eq!(Exit::of(&e), Exit::Refused);
        assert_eq!(Exit::of(&e).code(), 2);
        let failed: Result<()> = Err(std::io::Error::other("disk full")).context("the nozzle log");
        assert_eq!(Exit::of(&failed.unwrap_err()).code(), 1);
        assert_eq!(Exit::Degraded.code(), crate::run::EXIT_DEGRADED);
        assert_eq!([Exit::Success.code(), Exit::Signal(15).code()], [0, 143]);
    }
}
