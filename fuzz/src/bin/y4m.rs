//! AFL++ target: [`sflm_fuzz::io::y4m`].
fn main() {
    afl::fuzz!(|data: &[u8]| sflm_fuzz::io::y4m(data));
}
