//! Writes a short recording of a preset, to look at.
//!
//! `cargo run -p sflm-sim --release --example preview -- june /tmp/sim-june 1.0`

use std::error::Error;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let preset = args.next().unwrap_or_else(|| "june".into());
    let out = PathBuf::from(args.next().unwrap_or_else(|| format!("/tmp/sim-{preset}")));
    let mut config = sflm_sim::SimConfig::preset(&preset)?;
    if let Some(length) = args.next() {
        config.length_m = length.parse()?;
    }
    let t = std::time::Instant::now();
    let summary = sflm_sim::write_recording(&config, &out, &mut |_, _| {})?;
    println!("{summary:?} in {:.2} s", t.elapsed().as_secs_f64());
    Ok(())
}
