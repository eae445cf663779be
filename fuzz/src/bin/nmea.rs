//! AFL++ target: [`sflm_fuzz::io::nmea`].
fn main() {
    afl::fuzz!(|data: &[u8]| sflm_fuzz::io::nmea(data));
}
