//! AFL++ target: [`sflm_fuzz::cli::sprayer`].
fn main() {
    afl::fuzz!(|data: &[u8]| sflm_fuzz::cli::sprayer(data));
}
