//! The corpus and regression files of a fuzz target, for the replay tests of the crates
//! (`crates/*/tests/fuzz_corpus.rs` include this file beside the harnesses).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Every file of `fuzz/corpus/TARGET/` and `fuzz/regressions/TARGET/`, sorted. Both directories
/// must exist and the corpus must hold at least one file: a corpus that went missing fails the
/// test instead of replaying nothing. Names starting with `.` (`.gitkeep`, keeping an empty
/// regressions directory in git) are not inputs.
pub fn inputs(target: &str) -> Vec<PathBuf> {
    let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut files = Vec::new();
    for kind in ["corpus", "regressions"] {
        let dir = fuzz.join(kind).join(target);
        let entries = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e} (the fuzz {kind} of {target} must be there)", dir.display()));
        let before = files.len();
        for entry in entries {
            let path = entry.expect("a directory entry").path();
            let hidden = path.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'));
            if path.is_file() && !hidden {
                files.push(path);
            }
        }
        assert!(
            kind == "regressions" || files.len() > before,
            "{}: no input in the corpus (run scripts/fuzz --targets {target}, or restore it from git)",
            dir.display()
        );
    }
    files.sort();
    files
}

/// The longest one input may take, as AFL++'s `-t 1000` in `scripts/fuzz`: longer is a hang.
/// Every input of the corpus takes well under 10 ms in a release build, so this is no race
/// with a loaded machine. (A hang fixed in the product also has a test that does not time it.)
pub const MAX_RUN: Duration = Duration::from_secs(1);

/// Runs `harness` on every input of `target`, naming the file whose input panicked or hung.
pub fn replay(target: &str, harness: impl Fn(&[u8]) + std::panic::RefUnwindSafe) -> usize {
    let files = inputs(target);
    for path in &files {
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let start = Instant::now();
        if std::panic::catch_unwind(|| harness(&bytes)).is_err() {
            panic!("the {target} harness panicked on {}", path.display());
        }
        let took = start.elapsed();
        assert!(
            took <= MAX_RUN,
            "the {target} harness took {took:?} on {} (at most {MAX_RUN:?}: a hang)",
            path.display()
        );
    }
    files.len()
}
