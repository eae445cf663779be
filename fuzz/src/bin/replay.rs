//! Runs one target's harness over files outside AFL, with a backtrace on a panic:
//! `replay TARGET FILE…` (a crash AFL found, say, in `fuzz/out/TARGET/default/crashes/`).

fn main() {
    let mut args = std::env::args().skip(1);
    let target = args.next().expect("usage: replay TARGET FILE…");
    let (_, harness) = sflm_fuzz::TARGETS
        .iter()
        .find(|(name, _)| *name == target)
        .unwrap_or_else(|| panic!("unknown target {target:?}"));
    for file in args {
        let bytes = std::fs::read(&file).unwrap_or_else(|e| panic!("{file}: {e}"));
        eprintln!("{file}: {} bytes", bytes.len());
        harness(&bytes);
    }
}
