//! AFL++ target: [`sflm_fuzz::io::valves`].
fn main() {
    afl::fuzz!(|data: &[u8]| sflm_fuzz::io::valves(data));
}
