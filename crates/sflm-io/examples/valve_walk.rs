//! Bench test of a nozzle output without a camera: one nozzle open at a time, walking from
//! nozzle 1 up every half second, at the loop's 5 ms ticks in real time; or the board's side of
//! a UDP link, printing the frames it receives.
//!
//! ```text
//! cargo run -p sflm-io --example valve_walk -- send URI NOZZLES [SECONDS]
//! cargo run -p sflm-io --example valve_walk --features gpio -- send gpio:gpiochip0:5,6,13,19,26 5
//! cargo run -p sflm-io --example valve_walk -- listen-udp 0.0.0.0:8888
//! ```

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use sflm_io::valves::{BOARD_TIMEOUT_HEARTBEATS, DEFAULT_HEARTBEAT_S, StreamDecoder};
use sflm_io::{open_output, parse_output_uri};

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), sflm_control::SourceError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["send", uri, nozzles] => send(uri, nozzles.parse()?, 10.0),
        ["send", uri, nozzles, seconds] => send(uri, nozzles.parse()?, seconds.parse()?),
        ["listen-udp", addr] => listen(addr),
        _ => Err("usage: valve_walk send URI NOZZLES [SECONDS] | valve_walk listen-udp ADDR".into()),
    }
}

fn send(uri: &str, nozzles: usize, seconds: f64) -> Result<(), sflm_control::SourceError> {
    let mut sink = open_output(&parse_output_uri(uri)?, nozzles)?;
    let start = Instant::now();
    let mut states = vec![0.0f32; nozzles];
    for k in 0..(seconds / 0.005) as u64 {
        let t_s = k as f64 * 0.005;
        let open = (t_s / 0.5) as usize % nozzles;
        states
            .iter_mut()
            .enumerate()
            .for_each(|(i, s)| *s = f32::from(u8::from(i == open)));
        sink.apply(t_s, &states)?;
        std::thread::sleep((start + Duration::from_secs_f64(t_s + 0.005)).saturating_duration_since(Instant::now()));
    }
    states.fill(0.0);
    sink.apply(seconds, &states)?;
    Ok(())
}

fn listen(addr: &str) -> Result<(), sflm_control::SourceError> {
    let socket = UdpSocket::bind(addr)?;
    let timeout = Duration::from_secs_f64(DEFAULT_HEARTBEAT_S * f64::from(BOARD_TIMEOUT_HEARTBEATS));
    socket.set_read_timeout(Some(timeout))?;
    let mut decoder = StreamDecoder::new();
    let mut buf = [0; 512];
    loop {
        match socket.recv(&mut buf) {
            Ok(n) => decoder.feed(&buf[..n], |f| {
                let states: String = (0..f.nozzles())
                    .map(|i| if f.duty_of(i) >= 128 { '#' } else { '.' })
                    .collect();
                println!("seq {:3} {:?} |{states}|", f.seq(), f.mode());
            }),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                println!(
                    "no frame for {} ms: a board closes every valve now",
                    timeout.as_millis()
                );
            }
            Err(e) => return Err(e.into()),
        }
    }
}
