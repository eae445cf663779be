//! The GPIO work switch: one input line polled, debounced, its failures retried.
//!
//! The logic ([`Debounce`], [`run_line`]) works on any [`LineInput`]; the line of a real chip
//! ([`SwitchLine`]) needs the `gpio` cargo feature on Linux. Without it, [`SwitchLine::open`]
//! says how to rebuild (`gpio_enabled.rs` / `gpio_disabled.rs`).

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sflm_control::{SwitchReading, SwitchSender};

use super::{SwitchError, SwitchUri, send_change};

#[cfg(all(feature = "gpio", target_os = "linux"))]
#[path = "gpio_enabled.rs"]
mod imp;

#[cfg(not(all(feature = "gpio", target_os = "linux")))]
#[path = "gpio_disabled.rs"]
mod imp;

pub use imp::SwitchLine;

/// Whether this build can read a GPIO work switch (the `gpio` feature, on Linux).
pub const SWITCH_GPIO_SUPPORTED: bool = cfg!(all(feature = "gpio", target_os = "linux"));

/// After a failed read, the line is requested again this often.
const RETRY: Duration = Duration::from_secs(1);

/// One input line.
pub trait LineInput {
    /// True while the switch is on (the active level, with `active=low` the low one).
    fn is_active(&mut self) -> io::Result<bool>;

    /// Requests the line again after a failure (a chip that went away and came back).
    fn reopen(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// A level is taken once it held for the debounce time.
#[derive(Debug, Clone)]
pub struct Debounce {
    hold: Duration,
    candidate: Option<(bool, Instant)>,
}

impl Debounce {
    /// Levels must hold `hold` to count.
    pub fn new(hold: Duration) -> Self {
        Self { hold, candidate: None }
    }

    /// The level read at `now`: the level once it held for the debounce time, else `None`.
    pub fn feed(&mut self, level: bool, now: Instant) -> Option<bool> {
        match self.candidate {
            Some((l, since)) if l == level => (now.duration_since(since) >= self.hold).then_some(level),
            _ => {
                self.candidate = Some((level, now));
                self.hold.is_zero().then_some(level)
            }
        }
    }

    /// Forgets the level being held (after a failed read).
    pub fn reset(&mut self) {
        self.candidate = None;
    }
}

/// Reads `line` every `poll` until `stop` or the loop is gone, sending its debounced changes
/// to `tx`; a failed read is [`SwitchReading::Lost`] (once), then the line is requested again
/// every second and read again once it is back. `name` names it in messages.
pub fn run_line<L: LineInput>(
    mut line: L,
    name: &str,
    poll: Duration,
    debounce: Duration,
    tx: &SwitchSender,
    stop: &AtomicBool,
) {
    let mut last: Option<SwitchReading> = None;
    let mut debounce = Debounce::new(debounce);
    let mut failed_at: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        if let Some(at) = failed_at {
            if at.elapsed() < RETRY {
                std::thread::sleep(poll);
                continue;
            }
            match line.reopen() {
                Ok(()) => failed_at = None,
                Err(_) => {
                    failed_at = Some(Instant::now());
                    continue;
                }
            }
        }
        let reading = match line.is_active() {
            Ok(level) => debounce.feed(level, Instant::now()).map(|on| match on {
                true => SwitchReading::On,
                false => SwitchReading::Off,
            }),
            Err(e) => {
                debounce.reset();
                failed_at = Some(Instant::now());
                Some(SwitchReading::Lost(format!("reading {name}: {e}")))
            }
        };
        if let Some(r) = reading
            && !send_change(tx, &mut last, r, stop)
        {
            return;
        }
        std::thread::sleep(poll);
    }
}

/// Requests the line of `uri` (a [`SwitchUri::Gpio`]) and starts reading it.
pub(super) fn spawn(
    uri: &SwitchUri,
    name: &str,
    tx: SwitchSender,
    stop: Arc<AtomicBool>,
) -> Result<JoinHandle<()>, SwitchError> {
    let SwitchUri::Gpio {
        chip,
        line,
        active_low,
        debounce_ms,
        poll_ms,
    } = uri
    else {
        return Err(SwitchError::Uri {
            uri: name.to_string(),
            why: "not a gpio: switch".into(),
        });
    };
    let input = SwitchLine::open(chip, *line, *active_low).map_err(|e| match e {
        None => SwitchError::NoGpioSupport { uri: name.to_string() },
        Some(e) => SwitchError::Device {
            uri: name.to_string(),
            why: format!("cannot request line {line} of {chip}: {e}"),
        },
    })?;
    let (poll, debounce) = (
        Duration::from_millis(u64::from(*poll_ms)),
        Duration::from_millis(u64::from(*debounce_ms)),
    );
    let owned = name.to_string();
    std::thread::Builder::new()
        .name("sflm-switch".into())
        .spawn(move || run_line(input, &owned, poll, debounce, &tx, &stop))
        .map_err(|e| SwitchError::Device {
            uri: name.to_string(),
            why: format!("cannot start its thread: {e}"),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sflm_control::{SwitchQueue, work_switch_queue};
    use std::sync::Mutex;

    /// A line whose level and failure the test sets.
    #[derive(Debug, Clone, Default)]
    struct FakeLine(Arc<Mutex<(bool, bool, u32)>>);

    impl LineInput for FakeLine {
        fn is_active(&mut self) -> io::Result<bool> {
            let (level, unplugged, _) = *self.0.lock().unwrap();
            match unplugged {
                true => Err(io::Error::other("chip gone")),
                false => Ok(level),
            }
        }

        fn reopen(&mut self) -> io::Result<()> {
            let mut s = self.0.lock().unwrap();
            s.2 += 1;
            match s.1 {
                true => Err(io::Error::new(io::ErrorKind::NotFound, "no such chip")),
                false => Ok(()),
            }
        }
    }

    fn next(queue: &mut SwitchQueue) -> SwitchReading {
        let until = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(r) = queue.try_next() {
                return r;
            }
            assert!(Instant::now() < until, "no reading within 5 s");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn a_bounce_shorter_than_the_debounce_time_is_not_a_change() {
        let t0 = Instant::now();
        let ms = |m| t0 + Duration::from_millis(m);
        let mut d = Debounce::new(Duration::from_millis(20));
        assert_eq!(d.feed(true, ms(0)), None);
        assert_eq!(d.feed(false, ms(5)), None);
        assert_eq!(d.feed(true, ms(10)), None);
        assert_eq!(d.feed(true, ms(25)), None);
        assert_eq!(d.feed(true, ms(30)), Some(true));
        assert_eq!(Debounce::new(Duration::ZERO).feed(false, ms(0)), Some(false));
    }

    #[test]
    fn a_gpio_work_switch_that_cannot_be_read_is_lost_then_read_again_when_back() {
        let line = FakeLine::default();
        let state = line.0.clone();
        let (tx, mut queue) = work_switch_queue("gpio:/dev/gpiochip0:17");
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            run_line(
                line,
                "gpio:/dev/gpiochip0:17",
                Duration::from_millis(1),
                Duration::from_millis(5),
                &tx,
                &flag,
            )
        });
        assert_eq!(next(&mut queue), SwitchReading::Off, "the line reads off at start");
        state.lock().unwrap().0 = true;
        assert_eq!(next(&mut queue), SwitchReading::On);
        state.lock().unwrap().1 = true;
        let lost = next(&mut queue);
        assert!(
            matches!(&lost, SwitchReading::Lost(why) if why.contains("chip gone") && why.contains("gpiochip0:17")),
            "{lost:?}"
        );
        // Retried every second while gone; on again once it is back, with the level it reads.
        std::thread::sleep(Duration::from_millis(1100));
        state.lock().unwrap().1 = false;
        assert_eq!(next(&mut queue), SwitchReading::On);
        assert!(state.lock().unwrap().2 >= 1, "requested again");
        stop.store(true, Ordering::Relaxed);
        thread.join().unwrap();
        // The reader is gone: the loop hears it once.
        assert!(matches!(queue.try_next(), Some(SwitchReading::Lost(why)) if why.contains("stopped")));
    }
}
