//! AFL++ target: [`sflm_fuzz::io::image`].
fn main() {
    afl::fuzz!(|data: &[u8]| sflm_fuzz::io::image(data));
}
