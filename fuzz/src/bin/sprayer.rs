//! AFL++ target: [`sflm_fuzz::app::sprayer`].
//!
//! `fuzz_nohook!`: a panic that escapes the harness aborts (a crash for AFL++), but one the
//! product catches on purpose (the JPEG decoder's, in `sflm_io::decode_frame_bytes`) does not.
fn main() {
    afl::fuzz_nohook!(|data: &[u8]| sflm_fuzz::app::sprayer(data));
}
