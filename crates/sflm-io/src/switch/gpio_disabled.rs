//! A GPIO work switch in a build without the `gpio` feature (or not on Linux): opening one
//! says how to rebuild.

use std::io;

use super::LineInput;

/// The input line of a GPIO chip: this build has none, so [`SwitchLine::open`] always fails
/// with `None` (no GPIO support: rebuild with `--features gpio`).
#[derive(Debug)]
pub struct SwitchLine {
    never: std::convert::Infallible,
}

impl SwitchLine {
    /// Always `Err(None)`: this build has no GPIO support.
    pub fn open(_chip: &str, _line: u32, _active_low: bool) -> Result<Self, Option<io::Error>> {
        Err(None)
    }
}

impl LineInput for SwitchLine {
    fn is_active(&mut self) -> io::Result<bool> {
        match self.never {}
    }
}
