//! GPIO in a build without the `gpio` feature (or not on Linux): every open says how to rebuild.

use std::io;

use super::LineOutput;
use crate::valves::error::OutputError;

/// The lines of a GPIO chip: this build has none (no `gpio` feature, or not Linux), so
/// [`GpioLines::open`] always returns [`OutputError::NoGpio`].
#[derive(Debug)]
pub struct GpioLines {
    never: std::convert::Infallible,
}

impl GpioLines {
    /// Always [`OutputError::NoGpio`]: "this build has no GPIO support: rebuild with
    /// `--features gpio`".
    pub fn open(_chip: &str, _lines: &[u32], _active_low: bool) -> Result<Self, OutputError> {
        Err(OutputError::NoGpio)
    }
}

impl LineOutput for GpioLines {
    fn set_lines(&mut self, _active: &[bool]) -> io::Result<()> {
        match self.never {}
    }
}
