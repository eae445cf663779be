//! AFL++ target: [`sflm_fuzz::cli::uris`].
fn main() {
    afl::fuzz!(|data: &[u8]| sflm_fuzz::cli::uris(data));
}
