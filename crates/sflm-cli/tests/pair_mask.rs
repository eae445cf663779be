//! `sflm pair --canopy-shifts MIN..MAX --mask FILE.png`: the canopy mask of one pair, checked
//! against the demo pair's layers (leaves 24 px, background 6 px, textureless sky), and the
//! flags' errors. One function per case, named after what it guards.

mod common;
#[allow(dead_code)] // this binary uses only the demo scene
mod scene;

use std::path::{Path, PathBuf};

use common::{Run, run_in};
use scene::{Scene, Truth};
use tempfile::TempDir;

/// The workspace root, where `examples/pair` lies.
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(args: &[&str]) -> Run {
    run_in(&workspace_root(), args)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temp paths are UTF-8")
}

/// The demo pair's frame size and its centred 200 px band (`sflm pair`'s default).
const WIDTH: usize = 480;
const HEIGHT: usize = 640;
const BAND: (usize, usize) = (140, 340);

/// Runs `sflm pair` on the demo pair with `extra` flags and the mask written into `dir`;
/// returns the mask (row-major) and the CSV rows `(x, y, valid)`.
fn demo_mask(dir: &TempDir, extra: &[&str]) -> (Vec<u8>, Vec<(f64, f64, bool)>) {
    let (mask, csv) = (dir.path().join("mask.png"), dir.path().join("cells.csv"));
    let mut args = vec![
        "pair",
        "examples/pair/a.png",
        "examples/pair/b.png",
        "--mask",
        s(&mask),
        "--csv",
        s(&csv),
    ];
    args.extend_from_slice(extra);
    let r = run(&args);
    assert_eq!(r.code, 0, "sflm {args:?} failed:\n{}", r.stderr);
    assert!(
        r.stderr.contains("analysed pixels canopy"),
        "no mask summary:\n{}",
        r.stderr
    );
    let image = image::open(&mask).expect("mask is a PNG");
    assert_eq!(image.color(), image::ColorType::L8, "mask is 8-bit grey");
    let image = image.to_luma8();
    assert_eq!((image.width() as usize, image.height() as usize), (WIDTH, HEIGHT));
    let rows = std::fs::read_to_string(&csv)
        .expect("CSV written")
        .lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            (f[0].parse().unwrap(), f[1].parse().unwrap(), f[4] == "1")
        })
        .collect();
    (image.into_raw(), rows)
}

/// Per layer of the demo scene (cells judged as in `cli.rs`: footprint 16 × 16 widened by the
/// median's reach), how many cells there are and how many of their centre pixels read `want`.
fn layer_counts(mask: &[u8], rows: &[(f64, f64, bool)], truth: Truth, want: u8) -> (usize, usize) {
    let scene = Scene::demo();
    let pair = scene.render();
    let (mut cells, mut right) = (0, 0);
    for &(x, y, _) in rows {
        if scene.truth(&pair, x, y, 16.0, 16.0, 5.0) == truth {
            cells += 1;
            right += usize::from(mask[y as usize * WIDTH + x as usize] == want);
        }
    }
    (cells, right)
}

/// Every pixel outside the band reads 128 and every pixel in the band's analysed rows does not.
fn check_band(mask: &[u8], rows: &[(f64, f64, bool)]) {
    for y in 0..HEIGHT {
        for x in (0..BAND.0).chain(BAND.1..WIDTH) {
            assert_eq!(mask[y * WIDTH + x], 128, "pixel ({x}, {y}) outside the band");
        }
    }
    // Rows from the first strip's top to the last strip's bottom are analysed across the band.
    let last_y = rows.iter().map(|r| r.1).fold(0.0, f64::max);
    for y in 0..(last_y as usize + 8) {
        for x in BAND.0..BAND.1 {
            assert_ne!(mask[y * WIDTH + x], 128, "pixel ({x}, {y}) in the band not analysed");
        }
    }
}

#[test]
fn canopy_mask_is_255_on_the_near_layer_0_on_the_far_and_128_outside_the_band() {
    // The default profile (the canopy decided pixel by pixel) and the cells alone (`--full`).
    for profile in [&[][..], &["--full"][..]] {
        let dir = TempDir::new().unwrap();
        let (mask, rows) = demo_mask(&dir, &[&["--canopy-shifts", "20..30"][..], profile].concat());
        assert!(mask.iter().all(|&v| v == 0 || v == 128 || v == 255), "only 0, 128, 255");
        check_band(&mask, &rows);
        for (truth, want) in [(Truth::Leaf, 255), (Truth::Background, 0)] {
            let (cells, right) = layer_counts(&mask, &rows, truth, want);
            assert!(cells >= 300, "{truth:?}: only {cells} cells");
            assert!(
                right * 100 >= cells * 97,
                "{profile:?} {truth:?}: only {right} of {cells} read {want}"
            );
        }
        let (cells, right) = layer_counts(&mask, &rows, Truth::Sky, 0);
        if profile.is_empty() {
            // The sky is flat: its pixels are clear (too little texture to take a cell's
            // state), but for the few cells at the leaves' edges.
            assert!(
                cells >= 300 && right * 100 >= cells * 99,
                "sky: {right} of {cells} read 0"
            );
        } else {
            // The sky has no texture: its cells are invalid, and an invalid cell is not canopy.
            assert!(cells >= 300 && right == cells, "sky: {right} of {cells} read 0");
            assert!(
                rows.iter().filter(|r| r.1 < 60.0).all(|r| !r.2),
                "sky cells are invalid"
            );
        }
    }
}

#[test]
fn canopy_band_round_the_far_shift_marks_the_far_layer_instead() {
    let dir = TempDir::new().unwrap();
    let (mask, rows) = demo_mask(&dir, &["--canopy-shifts", "0..10"]);
    check_band(&mask, &rows);
    for (truth, want) in [(Truth::Leaf, 0), (Truth::Background, 255), (Truth::Sky, 0)] {
        let (cells, right) = layer_counts(&mask, &rows, truth, want);
        assert!(
            right * 100 >= cells * 97,
            "{truth:?}: only {right} of {cells} read {want}"
        );
    }
}

#[test]
fn fractional_band_ends_are_inclusive() {
    // The paper profile gives whole shifts: 24 is inside 23.5..24, 24.5..30 and 24..24.
    let dir = TempDir::new().unwrap();
    for (band, want) in [("23.5..24", 255), ("24..24", 255), ("24.5..30", 0), ("20..23.999", 0)] {
        let (mask, rows) = demo_mask(&dir, &["--paper", "--canopy-shifts", band]);
        let (cells, right) = layer_counts(&mask, &rows, Truth::Leaf, want);
        assert!(
            right * 100 >= cells * 97,
            "{band}: only {right} of {cells} leaf cells read {want}"
        );
    }
}

#[test]
fn block_mode_paints_its_own_grid() {
    let dir = TempDir::new().unwrap();
    let (mask, rows) = demo_mask(&dir, &["--mode", "block", "--canopy-shifts", "20..30"]);
    for y in 0..HEIGHT {
        for x in (0..BAND.0).chain(BAND.1..WIDTH) {
            assert_eq!(mask[y * WIDTH + x], 128, "pixel ({x}, {y}) outside the band");
        }
    }
    let (cells, right) = layer_counts(&mask, &rows, Truth::Leaf, 255);
    assert!(
        cells >= 50 && right * 100 >= cells * 95,
        "leaf: {right} of {cells} read 255"
    );
}

#[test]
fn canopy_shifts_alone_prints_the_share_and_writes_no_mask() {
    let r = run(&[
        "pair",
        "examples/pair/a.png",
        "examples/pair/b.png",
        "--csv",
        "-",
        "--canopy-shifts",
        "20..30",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("canopy shifts 20..30 px:") && !r.stderr.contains("wrote"),
        "{}",
        r.stderr
    );
}

/// Runs `sflm pair` on the demo pair with `extra`, expects a usage error, returns stderr.
fn usage_error(extra: &[&str]) -> String {
    let mut args = vec!["pair", "examples/pair/a.png", "examples/pair/b.png"];
    args.extend_from_slice(extra);
    let r = run(&args);
    assert_eq!(
        r.code, 2,
        "sflm {args:?}: expected a usage error, stderr:\n{}",
        r.stderr
    );
    assert!(r.stdout.is_empty(), "a failed run printed on stdout:\n{}", r.stdout);
    r.stderr
}

#[test]
fn bad_canopy_shifts_are_usage_errors_naming_the_flag_and_the_reason() {
    for (bad, why) in [
        ("30..20", "MIN 30 > MAX 20"),
        ("-1..20", "negative"),
        ("nan..20", "not finite"),
        ("5..inf", "not finite"),
        ("x..20", "not a number"),
        ("20", "expected MIN..MAX"),
        ("0..0", "MAX must be > 0"),
    ] {
        let err = usage_error(&["--canopy-shifts", bad, "--mask", "never.png"]);
        assert!(err.contains("--canopy-shifts") && err.contains(why), "{bad}: {err}");
        assert!(
            !workspace_root().join("never.png").exists(),
            "{bad}: a mask was written"
        );
    }
}

#[test]
fn mask_without_canopy_shifts_is_a_usage_error_naming_both_flags() {
    let err = usage_error(&["--mask", "never.png"]);
    assert!(err.contains("--canopy-shifts") && err.contains("--mask"), "{err}");
    assert!(!workspace_root().join("never.png").exists(), "a mask was written");
}
