//! Integration tests of the `sflm` binary: one binary, one function per case, named after what
//! it guards. No input may make the binary panic: every run goes through [`Sflm`], which checks.

mod common;
mod scene;

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Stdio;

use common::Sflm;
use scene::{Motion, Pair, Scene, Truth};
use tempfile::TempDir;

/// The workspace root, where the README's commands run.
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The demo pair shipped with the project.
fn demo_dir() -> PathBuf {
    workspace_root().join("examples/pair")
}

/// `sflm WORDS`, run in the workspace root.
fn sflm(words: &str) -> Sflm {
    Sflm::new(words).in_dir(&workspace_root())
}

/// `sflm pair A B`.
fn pair(a: impl AsRef<OsStr>, b: impl AsRef<OsStr>) -> Sflm {
    sflm("pair").arg(a).arg(b)
}

/// `sflm pair` on the demo pair shipped with the project.
fn demo() -> Sflm {
    pair("examples/pair/a.png", "examples/pair/b.png")
}

/// Runs `cmd`, expects exit code `code` and nothing on standard output, returns standard error.
fn fails(cmd: Sflm, code: i32) -> String {
    let r = cmd.fails(code);
    assert!(r.stdout.is_empty(), "a failed run printed on stdout:\n{}", r.stdout);
    r.stderr
}

fn save_grey(path: &Path, width: usize, height: usize, pixels: &[u8]) {
    image::GrayImage::from_raw(width as u32, height as u32, pixels.to_vec())
        .expect("buffer matches size")
        .save(path)
        .expect("test image written");
}

/// A 320×96 pair of one texture moving `shift_px` in `motion`, written into `dir`.
fn small_pair(dir: &TempDir, motion: Motion, shift_px: i64) -> (PathBuf, PathBuf) {
    let scene = Scene::plain(320, 96, motion, shift_px, 7);
    let pair = scene.render();
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    save_grey(&a, scene.width, scene.height, &pair.a);
    save_grey(&b, scene.width, scene.height, &pair.b);
    (a, b)
}

/// One CSV row.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Row {
    x: f64,
    y: f64,
    shift: f64,
    cost: f64,
    valid: bool,
}

fn parse_csv(text: &str) -> Vec<Row> {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,shift,cost,valid"), "CSV header");
    lines
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            assert_eq!(f.len(), 5, "row {line:?}");
            let num = |s: &str| s.parse::<f64>().unwrap_or_else(|_| panic!("number {s:?} in {line:?}"));
            let valid = match f[4] {
                "0" => false,
                "1" => true,
                v => panic!("valid {v:?} in {line:?}"),
            };
            Row {
                x: num(f[0]),
                y: num(f[1]),
                shift: num(f[2]),
                cost: num(f[3]),
                valid,
            }
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// The demo pair

/// Writes `pixels` as a grey PNG at `path` through a temporary file, so a reader never sees half.
fn save_atomically(path: &Path, width: usize, height: usize, pixels: &[u8]) {
    let tmp = path.with_extension("png.tmp");
    image::GrayImage::from_raw(width as u32, height as u32, pixels.to_vec())
        .expect("buffer matches size")
        .save_with_format(&tmp, image::ImageFormat::Png)
        .expect("demo frame written");
    std::fs::rename(&tmp, path).expect("demo frame moved into place");
}

#[test]
fn demo_pair_is_up_to_date() {
    let scene = Scene::demo();
    let pair = scene.render();
    let dir = demo_dir();
    let frames = [("a.png", &pair.a), ("b.png", &pair.b)];
    if std::env::var_os("REGENERATE").is_some_and(|v| v == "1") {
        std::fs::create_dir_all(&dir).expect("examples/pair created");
        for (name, pixels) in frames {
            save_atomically(&dir.join(name), scene.width, scene.height, pixels);
        }
        return;
    }
    let fix = "regenerate with `REGENERATE=1 cargo test -p sflm-cli --test cli demo_pair_is_up_to_date`";
    for (name, pixels) in frames {
        let path = dir.join(name);
        let img =
            image::open(&path).unwrap_or_else(|e| panic!("{} is missing or unreadable ({e}); {fix}", path.display()));
        assert_eq!(
            img.color(),
            image::ColorType::L8,
            "{} is not 8-bit grey; {fix}",
            path.display()
        );
        assert_eq!(
            (img.width() as usize, img.height() as usize),
            (scene.width, scene.height),
            "{}; {fix}",
            path.display()
        );
        let shipped = img.into_luma8().into_raw();
        let differ = shipped.iter().zip(pixels.iter()).filter(|(a, b)| a != b).count();
        assert_eq!(
            differ,
            0,
            "{}: {differ} pixels differ from the generator; {fix}",
            path.display()
        );
    }
}

/// Checks a demo-pair CSV against the scene: leaves 24 px, background 6 px, sky invalid.
///
/// Cells whose footprint, widened by `margin_px`, lies wholly in one layer are judged; each
/// layer must have at least `min_cells` of them, 80 % valid, and 98 % of those right.
fn check_demo_shifts(csv: &str, footprint_px: (f64, f64), margin_px: f64, min_cells: usize) {
    let scene = Scene::demo();
    let pair: Pair = scene.render();
    let rows = parse_csv(csv);
    let (mut sky, mut sky_valid) = (0, 0);
    let mut stats = [(Truth::Leaf, 24.0, 0, 0, 0), (Truth::Background, 6.0, 0, 0, 0)];
    for r in &rows {
        let truth = scene.truth(&pair, r.x, r.y, footprint_px.0, footprint_px.1, margin_px);
        if truth == Truth::Sky {
            sky += 1;
            sky_valid += usize::from(r.valid);
        }
        for (t, expected, cells, valid, right) in stats.iter_mut() {
            if truth == *t {
                *cells += 1;
                if r.valid {
                    *valid += 1;
                    *right += usize::from((r.shift - *expected).abs() <= 0.5);
                }
            }
        }
    }
    assert!(sky >= min_cells, "only {sky} sky cells");
    assert_eq!(sky_valid, 0, "{sky_valid} of {sky} sky cells are valid");
    for (t, expected, cells, valid, right) in stats {
        assert!(cells >= min_cells, "{t:?}: only {cells} cells to check");
        assert!(valid * 10 >= cells * 8, "{t:?}: only {valid} of {cells} cells valid");
        assert!(
            right * 100 >= valid * 98,
            "{t:?}: only {right} of {valid} valid cells read {expected} ± 0.5 px"
        );
    }
}

#[test]
fn demo_pair_reads_leaves_and_background_in_projection_mode() {
    // The cells with their confidence tests (`--full`), which refuse the flat sky.
    let r = demo().words("--full").ok();
    // Footprint 16×16; the median reads neighbours one pitch (4 px) away, plus a pixel of slack.
    check_demo_shifts(&r.stdout, (16.0, 16.0), 5.0, 300);
}

#[test]
fn demo_pair_reads_leaves_and_background_in_block_mode() {
    let r = demo().words("--mode block").ok();
    // Footprint 20×20, neighbours 10 px away.
    check_demo_shifts(&r.stdout, (20.0, 20.0), 11.0, 25);
}

// ---------------------------------------------------------------------------------------------
// Bad files

#[test]
fn missing_frame_a_is_named_and_exits_1() {
    let err = fails(pair("no/such/a.png", "examples/pair/b.png"), 1);
    assert!(err.starts_with("error: cannot read frame A 'no/such/a.png'"), "{err}");
}

#[test]
fn missing_frame_b_is_named_and_exits_1() {
    let err = fails(pair("examples/pair/a.png", "missing.png"), 1);
    assert!(err.starts_with("error: cannot read frame B 'missing.png'"), "{err}");
}

#[test]
fn corrupt_file_is_named_as_undecodable() {
    let dir = TempDir::new().unwrap();
    let bad = dir.path().join("garbage.png");
    std::fs::write(&bad, b"this is not a png at all \x00\x01\x02").unwrap();
    let err = fails(pair("examples/pair/a.png", &bad), 1);
    assert!(
        err.contains(&format!("cannot decode frame B '{}'", bad.display())),
        "{err}"
    );
}

#[test]
fn a_jpeg_the_decoder_panics_on_is_named_as_undecodable() {
    // Found by fuzzing the image directory's decoder: it trips an assertion of image's JPEG
    // decoder, which `sflm pair` catches too (exit 1 with the message, not a crash's 101).
    let crash = "fuzz/regressions/image/crash-jpeg-zune-upsampler-avx2-assert-scratch-space";
    let err = fails(pair(crash, "examples/pair/b.png"), 1);
    assert!(
        err.contains(&format!("cannot decode frame A '{crash}'")) && err.contains("corrupt image"),
        "{err}"
    );
}

#[test]
fn truncated_png_is_named_as_undecodable() {
    let dir = TempDir::new().unwrap();
    let bytes = std::fs::read(demo_dir().join("a.png")).unwrap();
    let cut = dir.path().join("cut.png");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = fails(pair(&cut, "examples/pair/b.png"), 1);
    assert!(
        err.contains(&format!("cannot decode frame A '{}'", cut.display())),
        "{err}"
    );
}

#[test]
fn empty_file_is_named_as_undecodable() {
    let dir = TempDir::new().unwrap();
    let empty = dir.path().join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    let err = fails(pair(&empty, &empty), 1);
    assert!(err.contains("cannot decode frame A"), "{err}");
}

#[test]
fn frames_of_different_sizes_name_both_files_and_sizes() {
    let dir = TempDir::new().unwrap();
    let b = dir.path().join("landscape.png");
    save_grey(&b, 640, 480, &vec![128; 640 * 480]);
    let err = fails(pair("examples/pair/a.png", &b), 1);
    let expected = format!(
        "frame A 'examples/pair/a.png' is 480x640 but frame B '{}' is 640x480",
        b.display()
    );
    assert!(err.contains(&expected), "{err}");
}

#[test]
fn frame_smaller_than_a_strip_gives_the_valid_range() {
    let dir = TempDir::new().unwrap();
    let tiny = dir.path().join("tiny.png");
    save_grey(&tiny, 1, 1, &[7]);
    let err = fails(pair(&tiny, &tiny), 1);
    assert!(err.contains("--strip-height 16 does not fit 1 px tall frames"), "{err}");
    assert!(err.contains("expected 1 ..= 1"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Parameters that do not fit the frames (checked by the core, named by the CLI)

#[test]
fn search_too_wide_for_the_band_gives_the_largest_shift_that_fits() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    // Centred 200 px band in 320 px: starts at column 60, so shifts up to 60 fit leftward.
    let err = fails(pair(&a, &b).words("--search 0..63"), 1);
    assert!(
        err.contains("--search 0..63 --direction leftward with --band-width 200 does not fit 320 px wide frames"),
        "{err}"
    );
    assert!(err.contains("the largest shift that fits is 60"), "{err}");
}

#[test]
fn band_wider_than_the_frame_gives_the_valid_range() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let err = fails(pair(&a, &b).words("--band-width 400"), 1);
    assert!(
        err.contains("--band-width 400 does not fit 320 px wide frames"),
        "{err}"
    );
    assert!(err.contains("expected 1 ..= 320"), "{err}");
}

#[test]
fn band_starting_outside_the_frame_gives_the_valid_range() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let err = fails(pair(&a, &b).words("--band-x 200 --band-width 160 --search 0..20"), 1);
    assert!(
        err.contains("--band-x 200 --band-width 160 does not fit 320 px wide frames"),
        "{err}"
    );
    assert!(err.contains("0 ..= 160"), "{err}");
}

#[test]
fn window_larger_than_the_band_is_refused() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let err = fails(pair(&a, &b).words("--search 0..20 --band-width 64 --window 65"), 1);
    assert!(
        err.contains("--window 65 is larger than the band (--band-width 64)"),
        "{err}"
    );
    assert!(err.contains("expected 1 ..= 64"), "{err}");
}

#[test]
fn block_larger_than_the_band_is_refused() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let err = fails(
        pair(&a, &b).words("--mode block --search 0..20 --band-width 32 --block 40"),
        1,
    );
    assert!(
        err.contains("--block 40 does not fit the band (--band-width 32)"),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------------
// Nonsense parameters (clap's usage errors, exit code 2)

#[test]
fn zero_for_any_size_flag_is_a_usage_error_naming_the_flag() {
    for flag in [
        "--strip-stride",
        "--strip-height",
        "--window",
        "--window-stride",
        "--block",
        "--grid",
        "--band-width",
        "--repeat",
    ] {
        let err = fails(demo().flag(flag, "0"), 2);
        assert!(
            err.contains(flag) && err.contains("expected a whole number"),
            "{flag}: {err}"
        );
    }
}

#[test]
fn strip_taller_than_the_column_sums_allow_is_a_usage_error() {
    let err = fails(demo().words("--strip-height 129"), 2);
    assert!(err.contains("--strip-height") && err.contains("1 ..= 128"), "{err}");
}

#[test]
fn malformed_search_range_is_a_usage_error() {
    for bad in ["5..4", "abc", "-1..4", "10", "0..5000"] {
        let err = fails(demo().flag("--search", bad), 2);
        assert!(err.contains("--search"), "{bad}: {err}");
    }
}

#[test]
fn unknown_mode_or_direction_is_a_usage_error() {
    let err = fails(demo().words("--mode optical-flow"), 2);
    assert!(err.contains("projection") && err.contains("block"), "{err}");
    let err = fails(demo().words("--direction up"), 2);
    assert!(err.contains("leftward") && err.contains("rightward"), "{err}");
}

#[test]
fn confidence_thresholds_out_of_range_are_usage_errors() {
    for (flag, bad) in [
        ("--min-texture", "-1"),
        ("--min-texture", "nan"),
        ("--uniqueness", "1.5"),
        ("--uniqueness", "x"),
    ] {
        let err = fails(demo().flag(flag, bad), 2);
        assert!(err.contains(flag), "{flag} {bad}: {err}");
    }
}

#[test]
fn thresholds_without_the_confidence_test_are_a_usage_error() {
    let err = fails(demo().words("--paper --min-texture 2"), 2);
    assert!(err.contains("--paper") && err.contains("--min-texture"), "{err}");
    fails(demo().words("--no-confidence --uniqueness 0.8"), 2);
}

#[test]
fn missing_arguments_are_a_usage_error() {
    fails(sflm(""), 2);
    fails(sflm("pair"), 2);
    fails(sflm("pair examples/pair/a.png"), 2);
}

// ---------------------------------------------------------------------------------------------
// Output

#[test]
fn csv_has_header_one_row_per_cell_in_row_major_order() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let r = pair(&a, &b).words("--search 0..20 --band-width 160").ok();
    assert!(
        r.stdout.starts_with("x,y,shift,cost,valid\n"),
        "{}",
        &r.stdout[..40.min(r.stdout.len())]
    );
    let rows = parse_csv(&r.stdout);
    // Band 80..240: (160 - 16) / 4 + 1 = 37 windows; (96 - 16) / 4 + 1 = 21 strips.
    let (cols, strips) = (37, 21);
    assert_eq!(rows.len(), cols * strips);
    for (i, row) in rows.iter().enumerate() {
        let (col, strip) = (i % cols, i / cols);
        assert_eq!(
            (row.x, row.y),
            (88.0 + 4.0 * col as f64, 8.0 + 4.0 * strip as f64),
            "row {i}"
        );
        assert!(row.cost >= 0.0);
    }
    // Integer centres are printed without decimals, shifts and costs with three.
    let first = r.stdout.lines().nth(1).unwrap();
    assert!(first.starts_with("88,8,"), "{first}");
    let fields: Vec<&str> = first.split(',').collect();
    assert!(fields[2].split_once('.').is_some_and(|(_, d)| d.len() == 3), "{first}");
    assert!(fields[3].split_once('.').is_some_and(|(_, d)| d.len() == 3), "{first}");
}

#[test]
fn half_pixel_centres_print_one_decimal() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let r = pair(&a, &b)
        .words("--search 0..20 --band-width 160 --window 15 --strip-height 15")
        .ok();
    let first = r.stdout.lines().nth(1).unwrap();
    assert!(first.starts_with("87.5,7.5,"), "{first}");
}

#[test]
fn csv_to_a_file_matches_stdout_and_prints_a_summary() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let csv = dir.path().join("shifts.csv");
    let small = pair(&a, &b).words("--search 0..20 --band-width 160");
    let to_stdout = small.clone().ok();
    assert!(
        to_stdout.stderr.is_empty(),
        "no summary when the CSV goes to stdout: {}",
        to_stdout.stderr
    );
    let to_file = small.flag("--csv", &csv).ok();
    assert!(to_file.stdout.is_empty());
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), to_stdout.stdout);
    let rows = parse_csv(&to_stdout.stdout);
    let valid = rows.iter().filter(|r| r.valid).count();
    let summary = to_file.stderr.trim_end();
    assert_eq!(summary.lines().count(), 1, "{summary}");
    assert!(
        summary.contains(&format!("{} cells, {valid} valid", rows.len())),
        "{summary}"
    );
    assert!(summary.contains("median shift 9.0"), "{summary}");
    assert!(summary.contains("mode projection, search 0..20 leftward"), "{summary}");
}

#[test]
fn csv_to_an_unwritable_path_is_an_error_naming_it() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let csv = dir.path().join("no/such/dir/out.csv");
    let err = fails(pair(&a, &b).words("--search 0..20").flag("--csv", &csv), 1);
    assert!(
        err.contains(&format!("cannot create CSV file '{}'", csv.display())),
        "{err}"
    );
}

#[test]
fn closed_stdout_is_an_error_not_a_panic() {
    let mut child = demo().command().stdout(Stdio::piped()).spawn().expect("sflm starts");
    // Close the reading end before sflm writes: the demo CSV is far larger than a pipe buffer.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("sflm ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("cannot write CSV to standard output"), "{stderr}");
}

#[test]
fn png_is_the_size_of_frame_a_and_its_legend_is_printed() {
    let dir = TempDir::new().unwrap();
    let png = dir.path().join("map.png");
    let r = demo().flag("--png", &png).ok();
    let img = image::open(&png).expect("a valid PNG");
    assert_eq!((img.width(), img.height()), (480, 640));
    assert_eq!(img.color(), image::ColorType::Rgb8);
    assert!(
        r.stderr.contains("png: blue = 0 px … green … red = 63 px"),
        "{}",
        r.stderr
    );
    assert!(parse_csv(&r.stdout).len() > 1000, "the CSV still goes to stdout");
}

#[test]
fn png_to_an_unwritable_path_is_an_error_naming_it() {
    let dir = TempDir::new().unwrap();
    let png = dir.path().join("no/such/dir/map.png");
    let err = demo()
        .flag("--png", &png)
        .flag("--csv", dir.path().join("x.csv"))
        .fails(1);
    assert!(
        err.stderr
            .contains(&format!("cannot write PNG file '{}'", png.display())),
        "{}",
        err.stderr
    );
}

#[test]
fn repeat_prints_one_timing_line_in_the_exact_format() {
    let dir = TempDir::new().unwrap();
    let csv = dir.path().join("out.csv");
    let r = demo().words("--repeat 3").flag("--csv", &csv).ok();
    let timing: Vec<&str> = r.stderr.lines().filter(|l| l.starts_with("pair_time_us")).collect();
    assert_eq!(timing.len(), 1, "{}", r.stderr);
    let rest = timing[0].strip_prefix("pair_time_us median=").expect("median first");
    let (median, min) = rest.split_once(" min=").expect("then min");
    for v in [median, min] {
        let (int, frac) = v.split_once('.').unwrap_or_else(|| panic!("{v:?} has one decimal"));
        assert!(
            int.bytes().all(|c| c.is_ascii_digit()) && !int.is_empty() && frac.len() == 1,
            "{}",
            timing[0]
        );
        assert!(frac.bytes().all(|c| c.is_ascii_digit()), "{}", timing[0]);
    }
    assert!(min.parse::<f64>().unwrap() <= median.parse::<f64>().unwrap());
    // The CSV is written once.
    let once = demo().ok();
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), once.stdout);
}

#[test]
fn no_timing_line_without_repeat() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let r = pair(&a, &b).words("--search 0..20 --band-width 160").ok();
    assert!(!r.stderr.contains("pair_time_us"), "{}", r.stderr);
}

// ---------------------------------------------------------------------------------------------
// Matching behaviour

#[test]
fn rightward_pair_reads_its_shift_with_direction_rightward() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Rightward, 9);
    let small = pair(&a, &b).words("--search 0..20 --band-width 160");
    let rows = parse_csv(&small.clone().words("--direction rightward").ok().stdout);
    let valid: Vec<&Row> = rows.iter().filter(|r| r.valid).collect();
    assert!(
        valid.len() * 10 >= rows.len() * 9,
        "{} of {} valid",
        valid.len(),
        rows.len()
    );
    assert!(valid.iter().all(|r| (r.shift - 9.0).abs() <= 0.5), "{valid:?}");
    // The same pair read leftward finds no such shift.
    let wrong = parse_csv(&small.ok().stdout);
    let right = wrong.iter().filter(|r| r.valid && (r.shift - 9.0).abs() <= 0.5).count();
    assert!(
        right * 10 < wrong.len(),
        "{right} of {} cells read 9 px leftward",
        wrong.len()
    );
}

#[test]
fn the_default_profile_keeps_every_cell_with_integer_shifts_and_decides_canopy_per_pixel() {
    let dir = TempDir::new().unwrap();
    let mask = dir.path().join("mask.png");
    let r = demo().words("--canopy-shifts 20..30").flag("--mask", &mask).ok();
    let rows = parse_csv(&r.stdout);
    assert!(rows.iter().all(|r| r.valid && r.shift.fract() == 0.0));
    // The flat sky matches every shift: its cells take the search's first shift, never the
    // leaves', and the per-pixel decision calls it clear.
    let m = image::open(&mask).unwrap().to_luma8();
    assert_eq!(
        m.get_pixel(10, 300)[0],
        128,
        "the columns left of the band are not analysed"
    );
    let in_band = m.pixels().filter(|p| p[0] != 128).count();
    let canopy = m.pixels().filter(|p| p[0] == 255).count();
    assert!(canopy > 0 && canopy < in_band, "{canopy} of {in_band}");
}

#[test]
fn paper_profile_keeps_every_cell_with_integer_shifts() {
    let r = demo().words("--paper").ok();
    let rows = parse_csv(&r.stdout);
    assert!(rows.iter().all(|r| r.valid), "--paper keeps every cell");
    assert!(
        rows.iter().all(|r| r.shift.fract() == 0.0),
        "--paper gives integer shifts"
    );
}

#[test]
fn no_subpixel_gives_integer_shifts_and_keeps_the_confidence_test() {
    let r = demo().words("--full --no-subpixel").ok();
    let rows = parse_csv(&r.stdout);
    assert!(rows.iter().all(|r| r.shift.fract() == 0.0));
    assert!(rows.iter().any(|r| !r.valid), "the sky stays invalid");
}

#[test]
fn confidence_thresholds_change_what_is_valid() {
    let count = |extra: &str| {
        let rows = parse_csv(&demo().words("--full").words(extra).ok().stdout);
        rows.iter().filter(|r| r.valid).count()
    };
    let (default, strict, none) = (count(""), count("--min-texture 1000"), count("--no-confidence"));
    assert_eq!(strict, 0);
    assert!(default < none, "{default} < {none}");
}

#[test]
fn colour_frames_are_converted_to_luma() {
    let dir = TempDir::new().unwrap();
    let scene = Scene::plain(320, 96, Motion::Leftward, 9, 7);
    let frames = scene.render();
    let mut paths = Vec::new();
    for (name, grey) in [("a.png", &frames.a), ("b.png", &frames.b)] {
        // Equal channels: Rec. 601 luma gives the grey back exactly.
        let rgb: Vec<u8> = grey.iter().flat_map(|&g| [g, g, g]).collect();
        let path = dir.path().join(name);
        image::RgbImage::from_raw(320, 96, rgb).unwrap().save(&path).unwrap();
        paths.push(path);
    }
    let grey_dir = TempDir::new().unwrap();
    let (ga, gb) = small_pair(&grey_dir, Motion::Leftward, 9);
    let flags = "--search 0..20 --band-width 160";
    let colour = pair(&paths[0], &paths[1]).words(flags).ok();
    let grey = pair(&ga, &gb).words(flags).ok();
    assert_eq!(colour.stdout, grey.stdout);
}

#[test]
fn jpeg_frames_are_read() {
    let dir = TempDir::new().unwrap();
    let scene = Scene::plain(320, 96, Motion::Leftward, 9, 7);
    let frames = scene.render();
    let (a, b) = (dir.path().join("a.jpg"), dir.path().join("b.jpg"));
    save_grey(&a, 320, 96, &frames.a);
    save_grey(&b, 320, 96, &frames.b);
    let rows = parse_csv(&pair(&a, &b).words("--search 0..20 --band-width 160").ok().stdout);
    let right = rows.iter().filter(|r| r.valid && (r.shift - 9.0).abs() <= 0.5).count();
    assert!(
        right * 10 >= rows.len() * 8,
        "{right} of {} cells read 9 px",
        rows.len()
    );
}

#[test]
fn png_named_jpg_is_decoded_by_its_content() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 9);
    let misnamed = dir.path().join("really-a-png.jpg");
    std::fs::copy(&a, &misnamed).unwrap();
    pair(&misnamed, &b).words("--search 0..20 --band-width 160").ok();
}

#[test]
fn an_unknown_sflm_cpu_is_refused_and_a_known_one_runs() {
    let out = demo()
        .command()
        .env("SFLM_CPU", "sclar")
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("SFLM_CPU") && stderr.contains("sclar") && stderr.contains("scalar"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty());
    let out = demo().command().env("SFLM_CPU", "scalar").output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Reads a `--disparity` PNG: 16-bit grey, returned as shifts (`None`: 0, not measured).
fn read_disparity(path: &Path) -> (usize, usize, Vec<Option<f64>>) {
    let img = image::open(path).expect("a valid PNG");
    assert_eq!(img.color(), image::ColorType::L16, "16-bit grey");
    let img = img.into_luma16();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let shifts = img
        .as_raw()
        .iter()
        .map(|&v| (v != 0).then(|| v as f64 / 256.0))
        .collect();
    (w, h, shifts)
}

#[test]
fn disparity_png_holds_each_pixels_shift_times_256_and_zero_where_not_measured() {
    for (motion, measured) in [(Motion::Leftward, 31..320), (Motion::Rightward, 0..320 - 31)] {
        let dir = TempDir::new().unwrap();
        let (a, b) = small_pair(&dir, motion, 12);
        let png = dir.path().join("disparity.png");
        let r = pair(&a, &b)
            .words("--search 0..31")
            .words(if motion == Motion::Leftward {
                "--direction leftward"
            } else {
                "--direction rightward"
            })
            .flag("--disparity", &png)
            .flag("--csv", dir.path().join("cells.csv"))
            .ok();
        let (w, h, shifts) = read_disparity(&png);
        assert_eq!((w, h), (320, 96));
        let mut near = 0;
        for y in 0..h {
            for x in 0..w {
                let s = shifts[y * w + x];
                if !measured.contains(&x) {
                    assert_eq!(s, None, "{motion:?} ({x}, {y}) has no match for every candidate");
                } else if s.is_some_and(|s| (s - 12.0).abs() < 0.5) {
                    near += 1;
                }
            }
        }
        // Within the box of the frame's edges the box leaves the texture: not every pixel.
        let share = near as f64 / (measured.len() * h) as f64;
        assert!(
            share > 0.95,
            "{motion:?}: {share} of the measured pixels within 0.5 px of 12"
        );
        assert!(
            r.stderr.contains("pixels measured") && r.stderr.contains(&format!("wrote '{}'", png.display())),
            "{}",
            r.stderr
        );
    }
}

#[test]
fn disparity_search_beyond_what_16_bits_hold_is_refused() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 12);
    let err = pair(&a, &b)
        .words("--search 0..256 --band-width 60")
        .flag("--disparity", dir.path().join("d.png"))
        .flag("--csv", dir.path().join("cells.csv"))
        .fails(1);
    assert!(
        err.stderr.contains("--search 0..256 must end at 255 or below"),
        "{}",
        err.stderr
    );
}

#[test]
fn disparity_to_an_unwritable_path_is_an_error_naming_it() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 12);
    let png = dir.path().join("no/such/dir/d.png");
    let err = pair(&a, &b)
        .words("--search 0..31")
        .flag("--disparity", &png)
        .flag("--csv", dir.path().join("cells.csv"))
        .fails(1);
    assert!(
        err.stderr
            .contains(&format!("cannot write disparity file '{}'", png.display())),
        "{}",
        err.stderr
    );
}

#[test]
fn repeat_times_the_disparity_too() {
    let dir = TempDir::new().unwrap();
    let (a, b) = small_pair(&dir, Motion::Leftward, 12);
    let r = pair(&a, &b)
        .words("--search 0..31 --repeat 3")
        .flag("--disparity", dir.path().join("d.png"))
        .flag("--csv", dir.path().join("cells.csv"))
        .ok();
    let lines: Vec<&str> = r
        .stderr
        .lines()
        .filter(|l| l.starts_with("disparity_time_us median="))
        .collect();
    assert_eq!(lines.len(), 1, "{}", r.stderr);
    let once = pair(&a, &b)
        .words("--search 0..31")
        .flag("--disparity", dir.path().join("d1.png"))
        .flag("--csv", dir.path().join("cells1.csv"))
        .ok();
    assert!(!once.stderr.contains("disparity_time_us"), "{}", once.stderr);
}
