//! [`OutputError`]: why an output could not be parsed, opened or written, and the forms of
//! output URI its messages list ([`KNOWN_OUTPUTS`]). It depends on no other file of `valves/`,
//! so every one of them can use it.

/// The forms of output URI, for messages (the errors list them).
pub const KNOWN_OUTPUTS: &str = "serial:PORT[?baud=N], udp:HOST:PORT, gpio:CHIP:LINE,LINE,…, csv:FILE or terminal";

/// Why an output could not be parsed, opened or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The URI's scheme is none of the known ones.
    #[error("unknown output {uri:?} (expected {KNOWN_OUTPUTS})")]
    UnknownScheme {
        /// The URI.
        uri: String,
        /// Its scheme (before the first `:`).
        scheme: String,
    },
    /// A part the URI must have is missing.
    #[error("output {uri:?}: no {what} (expected e.g. {example})")]
    Missing {
        /// The URI.
        uri: String,
        /// What is missing.
        what: &'static str,
        /// An example of a whole URI.
        example: &'static str,
    },
    /// A parameter this output does not take.
    #[error("output {uri:?}: unknown parameter {name:?} ({})", expected_params(known))]
    UnknownParam {
        /// The URI.
        uri: String,
        /// The parameter.
        name: String,
        /// The parameters this output takes.
        known: &'static [&'static str],
    },
    /// A parameter given twice.
    #[error("output {uri:?}: parameter {name:?} given twice")]
    DuplicateParam {
        /// The URI.
        uri: String,
        /// The parameter.
        name: String,
    },
    /// A parameter or part of the URI with a value it cannot have.
    #[error("output {uri:?}: invalid {name} {value:?} (expected {expected})")]
    BadParam {
        /// The URI (or the output's name, for a value given in code).
        uri: String,
        /// The parameter.
        name: &'static str,
        /// Its value as written.
        value: String,
        /// The values accepted.
        expected: &'static str,
    },
    /// A nozzle count out of range.
    #[error("{output}: invalid nozzle count {nozzles} (expected 1 ..= 64)")]
    Nozzles {
        /// The output.
        output: String,
        /// The count given.
        nozzles: usize,
    },
    /// A GPIO output with another number of lines than nozzles.
    #[error("{output}: {lines} GPIO lines for {nozzles} nozzles (expected one line per nozzle)")]
    LineCount {
        /// The output.
        output: String,
        /// Lines listed.
        lines: usize,
        /// Nozzles of the controller.
        nozzles: usize,
    },
    /// States for another number of nozzles than the output was opened for.
    #[error("{output}: {got} nozzle states (expected {expected}, as opened)")]
    StateCount {
        /// The output.
        output: String,
        /// States given.
        got: usize,
        /// Nozzles of the output.
        expected: usize,
    },
    /// A GPIO output in a build without GPIO.
    #[error("this build has no GPIO support: rebuild with `--features gpio` (Linux only)")]
    NoGpio,
    /// The device, socket or file could not be opened.
    #[error("{output}: cannot open: {source}")]
    Open {
        /// The output.
        output: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// Writing to the output failed.
    #[error("{output}: write failed: {source}")]
    Write {
        /// The output.
        output: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

impl OutputError {
    /// `Ok` when `states` holds one state per nozzle of an output opened for `expected`,
    /// else [`OutputError::StateCount`] naming the output.
    pub fn check_state_count(output: &str, states: &[f32], expected: usize) -> Result<(), OutputError> {
        if states.len() == expected {
            return Ok(());
        }
        Err(OutputError::StateCount {
            output: output.to_string(),
            got: states.len(),
            expected,
        })
    }
}

fn expected_params(known: &[&str]) -> String {
    if known.is_empty() {
        "this output takes none".into()
    } else {
        format!("expected {}", known.join(", "))
    }
}
