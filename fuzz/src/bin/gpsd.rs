//! AFL++ target: [`sflm_fuzz::io::gpsd`].
fn main() {
    afl::fuzz!(|data: &[u8]| sflm_fuzz::io::gpsd(data));
}
