//! Integration tests of `sflm run`: one function per case, named after what it guards.
//! No input may make the binary panic: every run to its end goes through [`run`] or [`Sflm`],
//! which check.

mod common;

use std::fs;

use common::{Sflm, json, logged_masks, recording, run, y4m_of, y4m_sizes};
use tempfile::TempDir;

#[test]
fn default_run_prints_savings_and_exits_0() {
    let r = run(&["run"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("simulated june pass"), "{}", r.stdout);
    assert!(
        r.stdout.contains("overall saving against continuous spraying:"),
        "{}",
        r.stdout
    );
    // One line per nozzle, 10 by default.
    let rows = r
        .stdout
        .lines()
        .filter(|l| l.trim_end().ends_with('%') && l.contains(" % "))
        .count();
    assert_eq!(rows, 10, "{}", r.stdout);
    // Standard error is not a terminal here: no live line.
    assert!(!r.stderr.contains("frame "), "{}", r.stderr);
}

/// The default run's headline saving includes nozzle 10, above the June canopy, which never
/// opens: the end table and summary.json put the missed canopy and the oracle's saving beside
/// it, the same figures `sflm eval spray` gives on the same pass.
#[test]
fn the_default_run_prints_the_oracles_saving_and_the_missed_canopy_beside_its_own() {
    let dir = TempDir::new().unwrap();
    let report = dir.path().join("report");
    let r = Sflm::new("run").report(&report).ok();
    assert!(
        r.stdout
            .contains("saving_by_time   missed_canopy   oracle_saving   depth_oracle_saving\n"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains(
            "against the truth (the simulator's wall map of the pass, wall 0.50..19.50 m at the nozzles): saving "
        ),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("\noracle (the same rule on the true leaf fraction"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("no leaf in the zone of nozzle 10: 10.0 points"),
        "{}",
        r.stdout
    );
    let line = |start: &str| {
        let l = r.stdout.lines().find(|l| l.starts_with(start));
        l.unwrap_or_else(|| panic!("no line {start:?} in\n{}", r.stdout))
            .to_string()
    };
    // "…: saving X %, missed canopy Y % of the leaf area" → (X, Y), percent.
    let figures = |l: &str| -> (f64, f64) {
        let number = |after: &str| {
            let rest = &l[l.find(after).unwrap_or_else(|| panic!("{after:?} in {l:?}")) + after.len()..];
            rest.split(' ').next().unwrap().parse::<f64>().unwrap()
        };
        (number(": saving "), number("missed canopy "))
    };
    let printed_oracle = figures(&line("oracle (the same rule on the true leaf fraction"));
    let printed_depth = figures(&line(
        "depth oracle (the same rule on everything at canopy depth, perfect timing): saving ",
    ));
    let summary = common::summary(&report);
    let overall = &summary["overall"];
    let (own, missed, oracle, depth) = (
        overall["saving_by_distance"].as_f64().unwrap(),
        overall["missed_canopy"].as_f64().unwrap(),
        overall["oracle_saving"].as_f64().unwrap(),
        overall["depth_oracle_saving"].as_f64().unwrap(),
    );
    assert!((0.0..0.02).contains(&missed), "the 2 % target: {missed}");
    assert!((0.1..0.5).contains(&oracle) && (0.05..0.5).contains(&own), "{overall}");
    // Everything at canopy depth holds every leaf and some wood: the depth oracle sprays more
    // than the leaf oracle, and misses no more.
    assert!((0.0..oracle).contains(&depth), "{overall}");
    let depth_side = &summary["truth"]["depth_oracle"];
    assert!(
        depth_side["missed_canopy"].as_f64().unwrap() <= summary["truth"]["oracle"]["missed_canopy"].as_f64().unwrap()
    );
    assert!(summary["truth"]["depth_oracle_note"].is_null(), "{}", summary["truth"]);
    // The printed figures are the summary's, to their last printed digit.
    let near = |printed: f64, v: f64, digit: f64| (printed - 100.0 * v).abs() <= digit / 2.0 + 1e-9;
    assert!(
        near(printed_oracle.0, oracle, 0.1) && near(printed_depth.0, depth, 0.1),
        "{}",
        r.stdout
    );
    assert!(
        near(printed_depth.1, depth_side["missed_canopy"].as_f64().unwrap(), 0.01),
        "{}",
        r.stdout
    );
    let truth = &summary["truth"];
    assert_eq!(truth["available"], true);
    assert_eq!(truth["leafless_nozzles"], serde_json::json!([10]));
    let (run_saving, oracle_missed) = (
        truth["run"]["saving"].as_f64().unwrap(),
        truth["oracle"]["missed_canopy"].as_f64().unwrap(),
    );
    assert!(oracle > run_saving && oracle_missed < 0.02, "{truth}");
    let nozzles = summary["per_nozzle"].as_array().unwrap();
    assert_eq!(nozzles[9]["oracle_saving"], 1.0, "nozzle 10 never needs to open");
    // Nozzle 9's row ends with its depth oracle's saving, the summary's.
    let row = line("     9 ");
    let last = row.trim_end().trim_end_matches('%').split_whitespace().last().unwrap();
    let n9 = nozzles[8]["depth_oracle_saving"].as_f64().unwrap();
    assert!(near(last.parse().unwrap(), n9, 0.1), "{row} against {n9}");
    assert!(nozzles[9]["missed_canopy"].is_null(), "no leaf to miss");
    for n in nozzles {
        for key in ["oracle_saving", "depth_oracle_saving", "missed_canopy"] {
            assert!(
                n[key].is_null() || (0.0..=1.0).contains(&n[key].as_f64().unwrap()),
                "{n}"
            );
        }
    }
    // `sflm eval spray`'s defaults are the same pass, controller and stretch.
    let spray = dir.path().join("spray");
    Sflm::new("eval spray").flag("--out", &spray).ok();
    let eval = json(&spray.join("spray.json"));
    assert_eq!(eval["stretch_m"], truth["stretch_m"]);
    let close = |a: &serde_json::Value, b: f64| (a.as_f64().unwrap() - b).abs() < 1e-9;
    assert!(close(&eval["oracle"]["overall"]["saving"], oracle), "{eval}");
    assert!(close(&eval["depth_oracle"]["overall"]["saving"], depth), "{eval}");
    assert!(close(&eval["sflm"]["overall"]["saving"], run_saving), "{eval}");
    assert!(close(&eval["sflm"]["overall"]["missed"], missed), "{eval}");
}

#[test]
fn nozzle_log_has_the_contract_header_and_one_row_per_frame() {
    let dir = TempDir::new().unwrap();
    let csv = dir.path().join("nozzles.csv");
    let report = dir.path().join("report");
    Sflm::new("run --nozzles 4 --threshold 20 --green-mask")
        .nozzles_out(&csv)
        .report(&report)
        .ok();
    let text = fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t_s,frame,odometer_m,speed_mps,n1,n2,n3,n4"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let summary = common::summary(&report);
    // A row per frame, and a row per valve tick between frames where a state changed (same
    // frame number, later time, different states).
    let frames = frame_numbers(&rows);
    assert_eq!(frames.len() as u64, summary["frames"].as_u64().unwrap());
    // 20 m at 2 m/s and 15 fps: 151 frames, frame numbers in order, states 0 or 1.
    assert_eq!(frames, (0..151).collect::<Vec<u64>>());
    assert!(rows.len() > 151, "valve ticks log their changes too");
    // The last row is the end of the run: every valve sent all-closed, at the last step's time.
    let (closing, rows) = rows.split_last().unwrap();
    assert_eq!(closing[1..4], rows.last().unwrap()[1..4], "{closing:?}");
    assert!(closing[4..].iter().all(|s| *s == "0"), "{closing:?}");
    let mut last_t = f64::NEG_INFINITY;
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), 8);
        let t: f64 = row[0].parse().unwrap();
        assert!(t > last_t, "row {i}: {row:?}");
        last_t = t;
        assert!(row[4..].iter().all(|s| *s == "0" || *s == "1"), "{row:?}");
        if i > 0 && row[1] == rows[i - 1][1] {
            assert_ne!(row[4..], rows[i - 1][4..], "a tick row without a change: {row:?}");
        }
    }
    assert_eq!(summary["per_nozzle"].as_array().unwrap().len(), 4);
    let overall = summary["overall"]["saving_by_distance"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&overall));
}

#[test]
fn a_recording_plays_with_its_trajectory() {
    let dir = TempDir::new().unwrap();
    let (rec, _, _) = recording(dir.path(), "2");
    let csv = dir.path().join("n.csv");
    let r = Sflm::new("run").flag("--input", &rec).nozzles_out(&csv).ok();
    assert!(r.stdout.contains("recording"), "{}", r.stdout);
    // A recording of `sflm simulate` has its wall map: the run is scored against it.
    assert!(
        r.stdout
            .contains("against the truth (the recording's wall map (gt_wall.png), wall 0.50.."),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("missed_canopy   oracle_saving"), "{}", r.stdout);
    // …and beside the oracles: its depth map (gt_depth_wall.png) gives the depth oracle.
    assert!(
        r.stdout
            .contains("\ndepth oracle (the same rule on everything at canopy depth, perfect timing): saving "),
        "{}",
        r.stdout
    );
    let text = fs::read_to_string(&csv).unwrap();
    let frames = fs::read_dir(rec.join("frames")).unwrap().count();
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(frame_numbers(&rows).len(), frames);
}

/// A recording written before `sflm simulate` drew the depth map (no `truth.depth_wall_png`,
/// no `gt_depth_wall.png`) is scored against its leaves as before; the depth oracle is said to
/// be unavailable, which is no error.
#[test]
fn a_recording_without_a_depth_map_is_scored_without_the_depth_oracle() {
    let dir = TempDir::new().unwrap();
    let (rec, _, _) = recording(dir.path(), "2");
    // A depth map that cannot be read is said so, and the leaves are scored without it.
    image::GrayImage::new(4, 4).save(rec.join("gt_depth_wall.png")).unwrap();
    let r = Sflm::new("run").flag("--input", &rec).ok();
    let note = "\ndepth oracle: unavailable (the recording's depth map: ";
    assert!(
        r.stdout.contains(note) && r.stdout.contains("16-bit grey"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("\noracle (the same rule on the true leaf fraction"),
        "{}",
        r.stdout
    );
    // One from before the depth map: neither the file nor its key.
    let mut meta = json(&rec.join("meta.json"));
    meta["truth"].as_object_mut().unwrap().remove("depth_wall_png").unwrap();
    fs::write(rec.join("meta.json"), serde_json::to_string_pretty(&meta).unwrap()).unwrap();
    fs::remove_file(rec.join("gt_depth_wall.png")).unwrap();
    let report = dir.path().join("report");
    let r = Sflm::new("run").flag("--input", &rec).report(&report).ok();
    assert!(!r.stdout.contains("depth_oracle_saving"), "no column: {}", r.stdout);
    assert!(
        r.stdout.contains("\noracle (the same rule on the true leaf fraction"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains(
            "\ndepth oracle: unavailable (the recording has no depth map: meta.json → truth.depth_wall_png is absent)"
        ),
        "{}",
        r.stdout
    );
    let summary = common::summary(&report);
    assert!(summary["overall"]["oracle_saving"].is_f64(), "{}", summary["overall"]);
    assert!(
        summary["overall"]["depth_oracle_saving"].is_null(),
        "{}",
        summary["overall"]
    );
    assert!(summary["truth"]["depth_oracle"].is_null());
    assert!(
        summary["truth"]["depth_oracle_note"]
            .as_str()
            .is_some_and(|n| n.contains("no depth map")),
        "{}",
        summary["truth"]
    );
}

/// The frame numbers of a nozzle log's rows, each once, in order.
fn frame_numbers(rows: &[Vec<&str>]) -> Vec<u64> {
    let mut frames: Vec<u64> = Vec::new();
    for row in rows {
        let k: u64 = row[1].parse().unwrap();
        assert!(frames.last().is_none_or(|&last| k >= last), "{row:?}");
        if frames.last() != Some(&k) {
            frames.push(k);
        }
    }
    frames
}

/// Asserts a bad flag fails cleanly, naming the flag and the valid range.
fn assert_rejected(args: &[&str], flag: &str, range: &str) {
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    let r = run(&all);
    assert_ne!(r.code, 0, "sflm {all:?} was accepted");
    assert!(r.stderr.contains(flag), "sflm {all:?}: {}", r.stderr);
    assert!(r.stderr.contains(range), "sflm {all:?}: {}", r.stderr);
}

#[test]
fn bad_flags_name_the_flag_and_range() {
    assert_rejected(&["--threshold", "150"], "--threshold", "0 ..= 100");
    assert_rejected(&["--nozzles", "0"], "--nozzles", "1 ..= 64");
    assert_rejected(&["--nozzles", "100"], "--nozzles", "1 ..= 64");
    assert_rejected(&["--canopy", "2..1"], "--canopy", "0 < MIN < MAX <= 100");
    assert_rejected(&["--canopy", "near"], "--canopy", "MIN..MAX");
    assert_rejected(&["--speed", "-1"], "--speed", "0 ..= 10");
    assert_rejected(&["--speed", "0"], "--speed", "> 0 and <= 10");
    let r = run(&["run", "--input", "/nonexistent/recording"]);
    assert_eq!(r.code, 1);
    assert!(
        r.stderr.starts_with("error: --input /nonexistent/recording: no such"),
        "{}",
        r.stderr
    );
}

#[test]
fn ctrl_c_stops_cleanly_and_writes_the_logs_and_the_report() {
    let dir = TempDir::new().unwrap();
    let csv = dir.path().join("nozzles.csv");
    let report = dir.path().join("report");
    // The default pass, paced at its frame rate: 10 s of stream, interrupted after about 2.
    let child = Sflm::new("run --realtime")
        .nozzles_out(&csv)
        .report(&report)
        .command()
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the log has rows (the scene is generated first), then interrupt.
    let start = std::time::Instant::now();
    while fs::read_to_string(&csv).map_or(0, |t| t.lines().count()) < 5 {
        assert!(start.elapsed().as_secs() < 60, "no rows after 60 s");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // The log is on disk while the run goes on (written line by line).
    let status = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains("stopped by SIGINT: the valves were sent all-closed, the logs and the report written"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("overall saving"), "{stdout}");
    // Every row whole, the report written and saying so.
    let text = fs::read_to_string(&csv).unwrap();
    assert!(text.ends_with('\n'));
    assert!(text.lines().all(|l| l.split(',').count() == 14), "{text}");
    assert!(text.lines().last().unwrap().ends_with(",0,0,0,0,0,0,0,0,0,0"), "{text}");
    let summary = common::summary(&report);
    assert_eq!(summary["interrupted"], true);
    assert_eq!(summary["stopped_by"], "SIGINT");
    let frames = summary["frames"].as_u64().unwrap();
    assert!(frames > 0 && frames < 151, "{frames} frames");
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(frame_numbers(&rows).len() as u64, frames);
    // Paced: no more stream time than wall time went by (the valve ticks up to the next frame
    // run unpaced once Ctrl-C is seen: at most one frame interval, 1/15 s).
    let stream_s = summary["total_s"].as_f64().unwrap();
    assert!(
        stream_s <= summary["wall_time_s"].as_f64().unwrap() + 1.0 / 15.0,
        "{summary}"
    );
    assert!(report.join("events.log").is_file());
}

#[test]
fn a_config_file_sets_the_run_and_flags_override_it() {
    let dir = TempDir::new().unwrap();
    let config = dir.path().join("sprayer.toml");
    fs::write(
        &config,
        "[nozzles]\ncount = 4\noffset_m = 0.8\n[decision]\nthreshold_pct = 30\n[safety]\nfail_safe = \"open\"\n\
         [matcher]\nprofile = \"paper\"\n",
    )
    .unwrap();
    let report = dir.path().join("r");
    let with_config = Sflm::new("run").flag("--config", &config);
    let r = with_config.clone().report(&report).ok();
    assert!(r.stdout.contains("4 nozzles, threshold 30 %"), "{}", r.stdout);
    let summary = common::summary(&report);
    assert_eq!(summary["nozzle_offset_m"], 0.8);
    assert_eq!(summary["fail_safe"], "open");
    assert_eq!(summary["paper_profile"], true);
    let r = with_config.words("--nozzles 6 --fail-safe hold").report(&report).ok();
    assert!(r.stdout.contains("6 nozzles, threshold 30 %"), "{}", r.stdout);
    let summary = common::summary(&report);
    assert_eq!(summary["fail_safe"], "hold");
    // Without the file: the default profile, the paper's sizes with the refinements; the
    // decisions per cell column, or on the whole band.
    Sflm::new("run --nozzles 4").report(&report).ok();
    let summary = common::summary(&report);
    assert_eq!(summary["paper_profile"], false);
    assert_eq!(summary["slice"], true);
    Sflm::new("run --nozzles 4 --whole-band").report(&report).ok();
    assert_eq!(common::summary(&report)["slice"], false);
}

#[test]
fn a_bad_config_file_names_the_file_the_key_and_the_range() {
    let dir = TempDir::new().unwrap();
    let config = dir.path().join("sprayer.toml");
    for (text, want) in [
        (
            "[decision]\nthreshold_pct = 120\n",
            "invalid decision.threshold_pct = 120",
        ),
        ("[nozzles]\ncont = 4\n", "cont"),
        ("[safety\n", "invalid config"),
    ] {
        fs::write(&config, text).unwrap();
        let r = run(&["run", "--config", config.to_str().unwrap()]);
        assert_eq!(r.code, 2, "{text}");
        assert!(r.stderr.contains(want), "{text}: {}", r.stderr);
        assert!(r.stderr.contains("sprayer.toml"), "{text}: {}", r.stderr);
    }
    let r = run(&["run", "--config", "/nonexistent/sprayer.toml"]);
    assert_eq!(r.code, 2);
    assert!(
        r.stderr.contains("cannot read the config /nonexistent/sprayer.toml"),
        "{}",
        r.stderr
    );
}

#[test]
fn missing_frames_of_a_recording_are_skipped_and_counted() {
    let dir = TempDir::new().unwrap();
    let (rec, _, _) = recording(dir.path(), "3");
    // Frame 10 deleted, frames 20 to 25 corrupt: 6 in a row engage the fail-safe.
    fs::remove_file(rec.join("frames/00010.png")).unwrap();
    for k in 20..26 {
        fs::write(rec.join(format!("frames/{k:05}.png")), b"not a png").unwrap();
    }
    let report = dir.path().join("r");
    let r = Sflm::new("run").flag("--input", &rec).report(&report).ok();
    assert!(r.stderr.contains("warning: frame 10 skipped"), "{}", r.stderr);
    assert!(r.stderr.contains("warning: frame 22 skipped"), "{}", r.stderr);
    assert!(r.stderr.contains("fail-safe engaged"), "{}", r.stderr);
    assert!(r.stderr.contains("fail-safe released at frame 26"), "{}", r.stderr);
    let summary = common::summary(&report);
    assert_eq!(summary["frames_skipped"], 7);
    assert_eq!(summary["fail_safes"], 1);
    let events = fs::read_to_string(report.join("events.log")).unwrap();
    assert_eq!(events.lines().filter(|l| l.contains("skipped")).count(), 7, "{events}");
}

#[test]
fn a_directory_of_images_plays_with_the_camera_from_the_flags() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "3");
    let frames = rec.join("frames");
    let (masks, overlays) = (dir.path().join("masks"), dir.path().join("overlays"));
    let footage = Sflm::new("run")
        .footage(&frames, focal, &band)
        .flag("--mask-out", &masks)
        .flag("--overlay", &overlays);
    let r = footage.clone().ok();
    assert!(r.stdout.contains("images"), "{}", r.stdout);
    assert!(
        r.stdout
            .contains("against the truth: no truth for this input (an image directory"),
        "{}",
        r.stdout
    );
    let n = fs::read_dir(&frames).unwrap().count();
    // A mask and an overlay per frame, under the frame's name, the frame's size.
    for k in [0, n / 2, n - 1] {
        let name = format!("{k:05}.png");
        let frame = image::open(frames.join(&name)).unwrap();
        let mask = image::open(masks.join(&name)).unwrap();
        assert_eq!((mask.width(), mask.height()), (frame.width(), frame.height()));
        let mask = mask.as_luma8().expect("8-bit grey").clone();
        assert!(mask.pixels().all(|p| [0, 128, 255].contains(&p.0[0])));
        // The first frame has no pair; the last is never decided (the default profile decides
        // a frame against the one after it): both "not analysed".
        if k > 0 && k < n - 1 {
            assert!(mask.pixels().any(|p| p.0[0] == 255), "frame {k} has canopy");
        } else {
            assert!(mask.pixels().all(|p| p.0[0] == 128), "frame {k} is not analysed");
        }
        let overlay = image::open(overlays.join(&name)).unwrap();
        assert_eq!((overlay.width(), overlay.height()), (frame.width(), frame.height()));
    }
    assert_eq!(fs::read_dir(&masks).unwrap().count(), n);
    // Footage needs its frame rate, its focal length and its speed: each missing one is named.
    for (drop, want) in [
        ("--fps", "needs --fps"),
        ("--focal-px", "--focal-px or --hfov-deg"),
        ("--speed", "give --speed"),
    ] {
        let fewer = footage.without(drop);
        let args = fewer.args().join(" ");
        let r = fewer.fails(2);
        assert!(r.stderr.contains(want), "{args}: {}", r.stderr);
    }
}

#[test]
fn y4m_plays_from_a_file_and_from_standard_input() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "3");
    let bytes = y4m_of(&rec);
    let file = dir.path().join("pass.y4m");
    fs::write(&file, &bytes).unwrap();
    let csv = dir.path().join("a.csv");
    let r = Sflm::new("run")
        .flag("--input", &file)
        .nozzles_out(&csv)
        .camera(focal, &band)
        .ok();
    assert!(
        r.stdout
            .contains("against the truth: no truth for this input (a Y4M stream"),
        "{}",
        r.stdout
    );
    assert!(
        !r.stdout.contains("oracle_saving"),
        "no oracle column without a truth: {}",
        r.stdout
    );
    let from_file = fs::read_to_string(&csv).unwrap();
    // The same stream on standard input gives the same nozzle log.
    let csv2 = dir.path().join("b.csv");
    Sflm::new("run")
        .stream(focal, &band)
        .nozzles_out(&csv2)
        .stdin(bytes.clone())
        .ok();
    assert_eq!(fs::read_to_string(&csv2).unwrap(), from_file);
    let n = fs::read_dir(rec.join("frames")).unwrap().count();
    let rows: Vec<Vec<&str>> = from_file.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(frame_numbers(&rows).len(), n);
}

#[test]
fn a_y4m_stream_cut_off_mid_frame_ends_cleanly_with_the_report() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "2");
    let bytes = y4m_of(&rec);
    let n = fs::read_dir(rec.join("frames")).unwrap().count();
    // Cut in the middle of the last frame.
    let (_, frame_bytes) = y4m_sizes(&bytes, n);
    let cut = &bytes[..bytes.len() - frame_bytes / 2];
    let report = dir.path().join("r");
    let r = Sflm::new("run")
        .stream(focal, &band)
        .report(&report)
        .stdin(cut.to_vec())
        .ok();
    assert!(
        r.stderr.contains(&format!("warning: frame {} skipped", n - 1)),
        "{}",
        r.stderr
    );
    let summary = common::summary(&report);
    assert_eq!(summary["frames"].as_u64().unwrap() as usize, n - 1);
    assert_eq!(summary["frames_skipped"], 1);
    assert!(report.join("nozzles.png").is_file() && report.join("events.log").is_file());
}

#[test]
fn a_y4m_stream_with_a_frame_cut_short_and_garbage_in_it_runs_to_its_end() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "2");
    let whole = y4m_of(&rec);
    let n = fs::read_dir(rec.join("frames")).unwrap().count();
    let (header_len, frame_len) = y4m_sizes(&whole, n);
    // Frame 3 loses 1000 bytes of its planes; a line of text lands before frame 6.
    let mut bytes = whole.clone();
    let garbage = b"[warning] something else wrote into the pipe\n";
    let at = header_len + 6 * frame_len;
    bytes.splice(at..at, garbage.iter().copied());
    let from = header_len + 3 * frame_len + 500;
    bytes.drain(from..from + 1000);
    let (report, csv) = (dir.path().join("r"), dir.path().join("n.csv"));
    let stream = Sflm::new("run").stream(focal, &band);
    let stderr = stream
        .clone()
        .report(&report)
        .nozzles_out(&csv)
        .stdin(bytes)
        .ok()
        .stderr;
    assert!(
        stderr.contains("warning: frame 3 skipped") && stderr.contains("the frame is short"),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("{} bytes of garbage", garbage.len())),
        "{stderr}"
    );
    assert!(!stderr.contains("Some(") && !stderr.contains("panicked"), "{stderr}");
    let summary = common::summary(&report);
    // Every frame but the short one; the garbage is reported as a skip of its own.
    assert_eq!(summary["frames"].as_u64().unwrap() as usize, n - 1);
    assert_eq!(summary["frames_skipped"], 2);
    // The frames after the damage are at their own times, as in the whole stream.
    let clean = dir.path().join("clean.csv");
    stream.nozzles_out(&clean).stdin(whole).ok();
    let frame_times = |p: &std::path::Path| -> Vec<(u64, String)> {
        let text = fs::read_to_string(p).unwrap();
        let mut firsts: Vec<(u64, String)> = Vec::new();
        for row in text.lines().skip(1).map(|l| l.split(',').collect::<Vec<_>>()) {
            let k: u64 = row[1].parse().unwrap();
            if k > 6 && firsts.last().is_none_or(|(last, _)| *last != k) {
                firsts.push((k, row[0].to_owned()));
            }
        }
        firsts
    };
    let after = frame_times(&csv);
    assert_eq!(after.len(), n - 7);
    assert_eq!(after, frame_times(&clean));
}

#[test]
fn a_frame_of_another_size_mid_stream_is_skipped_naming_both_sizes_and_the_run_goes_on() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "2");
    let frames = rec.join("frames");
    let small = image::RgbImage::from_pixel(320, 240, image::Rgb([10, 200, 10]));
    small.save(frames.join("00005.png")).unwrap();
    let report = dir.path().join("r");
    let csv = dir.path().join("n.csv");
    let r = Sflm::new("run")
        .footage(&frames, focal, &band)
        .report(&report)
        .nozzles_out(&csv)
        .ok();
    assert!(
        r.stderr
            .contains("frame 5 skipped: 320×240 px, expected the camera's 640×480 px"),
        "{}",
        r.stderr
    );
    let summary = common::summary(&report);
    let frames = fs::read_dir(&frames).unwrap().count() as u64;
    assert_eq!(summary["frames"].as_u64(), Some(frames - 1));
    assert_eq!(summary["frames_skipped"], 1);
    assert_eq!(summary["fail_safes"], 0);
    assert!(summary["error"].is_null());
    assert_eq!(
        fs::read_to_string(&csv)
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .split(',')
            .count(),
        14
    );
}

#[test]
fn the_overlay_can_be_a_y4m_video_and_proportional_mode_logs_duties() {
    let dir = TempDir::new().unwrap();
    let video = dir.path().join("overlay.y4m");
    let csv = dir.path().join("n.csv");
    Sflm::new("run --speed 4 --proportional")
        .flag("--overlay", &video)
        .nozzles_out(&csv)
        .ok();
    let bytes = fs::read(&video).unwrap();
    assert!(bytes.starts_with(b"YUV4MPEG2 W640 H480 F15:1"), "{:?}", &bytes[..40]);
    // 20 m at 4 m/s and 15 fps: 76 frames.
    let frames = bytes.windows(6).filter(|w| w == b"FRAME\n").count();
    assert_eq!(frames, 76);
    let text = fs::read_to_string(&csv).unwrap();
    let duties: Vec<f64> = text
        .lines()
        .skip(1)
        .flat_map(|l| {
            l.split(',')
                .skip(4)
                .map(|v| v.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(duties.iter().all(|d| (0.0..=1.0).contains(d)));
    assert!(duties.iter().any(|&d| d > 0.0 && d < 1.0), "some duty in between");
}

#[test]
fn canopy_auto_finds_the_band_of_a_recording_and_of_footage() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "6");
    let (near, far): (f64, f64) = {
        let (a, b) = band.split_once("..").unwrap();
        (a.parse().unwrap(), b.parse().unwrap())
    };
    let report = dir.path().join("r");
    let summary = |run: Sflm| -> serde_json::Value {
        let r = run.report(&report).ok();
        assert!(r.stdout.contains("canopy auto, tracked at"), "{}", r.stdout);
        common::summary(&report)
    };
    let within = |s: &serde_json::Value| {
        assert_eq!(s["canopy_tracked"], true, "{s}");
        let (n, f) = (s["canopy_min_m"].as_f64().unwrap(), s["canopy_max_m"].as_f64().unwrap());
        assert!(
            (n - near).abs() <= 0.1 * near && (f - far).abs() <= 0.1 * far,
            "{n}..{f} against {near}..{far}"
        );
    };
    within(&summary(Sflm::new("run").flag("--input", &rec).words("--canopy auto")));
    // Footage: no meta.json, the wall distance roughly known (1.5 m in the simulation).
    let footage = Sflm::new("run").footage(&rec.join("frames"), focal, "auto");
    within(&summary(footage.words("--wall-distance 1.4")));
}

#[test]
fn what_a_stalled_stream_gave_is_on_disk_before_it_ends() {
    use std::io::Write as _;
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "2");
    let bytes = y4m_of(&rec);
    let n = fs::read_dir(rec.join("frames")).unwrap().count();
    let (csv, events) = (dir.path().join("n.csv"), dir.path().join("r/events.log"));
    let mut child = Sflm::new("run")
        .stream(focal, &band)
        .nozzles_out(&csv)
        .report(&dir.path().join("r"))
        .command()
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Every frame sent, and half a frame more: the stream stalls mid-frame, the pipe open.
    let mut stdin = child.stdin.take().unwrap();
    let (_, frame) = y4m_sizes(&bytes, n);
    stdin.write_all(&bytes).unwrap();
    stdin
        .write_all(&bytes[bytes.len() - frame..bytes.len() - frame / 2])
        .unwrap();
    stdin.flush().unwrap();
    let start = std::time::Instant::now();
    loop {
        let text = fs::read_to_string(&csv).unwrap_or_default();
        let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
        if rows.last().is_some_and(|r| r[1] == (n - 1).to_string()) {
            break;
        }
        assert!(
            start.elapsed().as_secs() < 60,
            "the last frame's row is not on disk: {text}"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(events.is_file());
    // The stream ends cut off: the half frame is skipped, the run ends cleanly.
    drop(stdin);
    assert!(child.wait().unwrap().success());
    assert!(
        fs::read_to_string(&events)
            .unwrap()
            .contains(&format!("frame {n} skipped"))
    );
}

/// Valve frames received on a UDP socket until the sender is quiet for 2 s.
fn receive_frames(socket: &std::net::UdpSocket) -> Vec<sflm_io::valves::ValveFrame> {
    socket
        .set_read_timeout(Some(std::time::Duration::from_secs(2)))
        .unwrap();
    let mut frames = Vec::new();
    let mut buf = [0u8; 128];
    while let Ok(n) = socket.recv(&mut buf) {
        frames.push(sflm_io::valves::decode(&buf[..n]).expect("every datagram is a valve frame"));
    }
    frames
}

#[test]
fn valve_frames_go_out_over_udp_and_an_output_failure_engages_its_fail_safe() {
    let dir = TempDir::new().unwrap();
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let uri = format!("udp:{}", socket.local_addr().unwrap());
    let csv = dir.path().join("n.csv");
    let child = Sflm::new("run --nozzles 4")
        .flag("--output", &uri)
        .nozzles_out(&csv)
        .spawn();
    let frames = receive_frames(&socket);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The masks sent, in order and without repeats, are the nozzle log's states.
    let mut sent: Vec<u64> = frames.iter().map(|f| f.mask_bits().unwrap()).collect();
    sent.dedup();
    let logged = logged_masks(&csv);
    assert!(logged.len() >= 2, "the pass opens nozzles: {logged:?}");
    assert_eq!(sent, logged);
    // Heartbeats: far more frames than changes (100 ms over a 10 s pass), sequence numbers
    // counting up.
    assert!(frames.len() >= 90, "{} frames", frames.len());
    assert!(frames.windows(2).all(|w| w[1].seq() == w[0].seq().wrapping_add(1)));

    // An output that opens but fails later (a serial board unplugged: the far end of a
    // pseudo-terminal pair goes away): logged, and the other outputs are closed.
    let pty = dir.path().join("pty");
    let mut socat = std::process::Command::new("socat")
        .arg(format!("pty,raw,echo=0,link={}", pty.display()))
        .arg("pty,raw,echo=0")
        .spawn()
        .expect("socat runs (apt-get install socat; .ci/run installs it)");
    let start = std::time::Instant::now();
    while !pty.exists() {
        assert!(start.elapsed().as_secs() < 10, "socat made no pty");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let report = dir.path().join("r");
    let serial = format!("serial:{}", pty.display());
    let child = Sflm::new("run --realtime --nozzles 4")
        .flag("--output", &uri)
        .flag("--output", &serial)
        .report(&report)
        .spawn();
    let events = report.join("events.log");
    // Once frames flow, unplug the board.
    socket
        .set_read_timeout(Some(std::time::Duration::from_secs(60)))
        .unwrap();
    let mut buf = [0u8; 128];
    socket.recv(&mut buf).expect("frames flow");
    let _ = socat.kill();
    let _ = socat.wait();
    let start = std::time::Instant::now();
    while !fs::read_to_string(&events).unwrap_or_default().contains("failed") {
        assert!(start.elapsed().as_secs() < 30, "no output failure logged");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // From then on the UDP board is told to close everything.
    let mut closed = 0;
    for _ in 0..5 {
        let n = socket.recv(&mut buf).unwrap();
        closed += (sflm_io::valves::decode(&buf[..n]).unwrap().mask_bits() == Some(0)) as usize;
    }
    assert!(closed >= 4, "{closed} of 5 frames closed after the failure");
    std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains(&format!("output {serial}")) && stderr.contains("failed"),
        "{stderr}"
    );
}

/// `$body*XX\r\n` with its checksum.
fn nmea(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\r\n")
}

#[test]
fn a_gps_over_udp_is_fused_with_the_optical_speed_and_places_the_as_applied_map() {
    let dir = TempDir::new().unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let (applied, report) = (dir.path().join("applied.geojson"), dir.path().join("r"));
    // The simulated pass at 4 m/s (5 s), paced: its speed from a GPS and from the camera.
    let mut child = Sflm::new("run --speed 4 --realtime")
        .flag("--speed-source", format!("nmea-udp:127.0.0.1:{port}"))
        .words("--speed-source optical")
        .flag("--applied", &applied)
        .report(&report)
        .command()
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A GPS driving east at 4 m/s (7.775 knots) along 43° N, 10 fixes a second.
    let sender = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let deg_per_m = 1.0 / (111_320.0 * 43f64.to_radians().cos());
    let mut k = 0u32;
    while child.try_wait().unwrap().is_none() {
        let lon = 3.0 + 4.0 * 0.1 * k as f64 * deg_per_m;
        let (mins, secs) = (k / 600, (k % 600) as f64 / 10.0);
        let body = format!(
            "GPRMC,12{mins:02}{secs:05.2},A,4300.0000,N,{:03}{:07.4},E,7.775,90.0,121226,,,A",
            lon.trunc() as u32,
            lon.fract() * 60.0
        );
        let _ = sender.send_to(nmea(&body).as_bytes(), ("127.0.0.1", port));
        k += 1;
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(k < 600, "the run did not end");
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("speed from fusion of nmea-udp"), "{stdout}");
    let summary = common::summary(&report);
    let events = fs::read_to_string(report.join("events.log")).unwrap();
    assert!(
        summary["optical_readings"].as_u64().unwrap() > 20,
        "{summary}\n{events}"
    );
    // The pass is travelled: the fused odometer covers most of the 20 m (the GPS needs a
    // moment to be heard, the first frames wait for it).
    let total_m = summary["total_m"].as_f64().unwrap();
    assert!((15.0..21.0).contains(&total_m), "{total_m} m");
    // Every segment is a line along 43° N, east of 3° E, in the pass's 20 m.
    let map = json(&applied);
    assert!(map["sflm"]["positions"].as_str().unwrap().starts_with("WGS 84"));
    let features = map["features"].as_array().unwrap();
    assert!(!features.is_empty());
    for f in features {
        assert_eq!(f["geometry"]["type"], "LineString", "{f}");
        for p in f["geometry"]["coordinates"].as_array().unwrap() {
            let (lon, lat) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            assert!((lat - 43.0).abs() < 1e-9, "{p}");
            assert!(lon >= 3.0 - 1e-9 && lon < 3.0 + 25.0 * deg_per_m, "{p}");
        }
        let n = f["properties"]["nozzle"].as_u64().unwrap();
        assert!((1..=10).contains(&n));
    }
}

#[test]
fn speed_sources_by_uri_a_trajectory_file_and_a_constant() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "3");
    let report = dir.path().join("r");
    // The speed from the source alone.
    let base = Sflm::new("run")
        .footage(&rec.join("frames"), focal, &band)
        .without("--speed");
    let total = |source: &str| -> serde_json::Value {
        base.clone().flag("--speed-source", source).report(&report).ok();
        common::summary(&report)
    };
    let s = total(&format!("csv:{}", rec.join("trajectory.csv").display()));
    assert!(s["speed_source"].as_str().unwrap().starts_with("csv:"), "{s}");
    // The recording's 3 m at 1.5 m/s, its first frame at 0 m.
    assert!((s["total_m"].as_f64().unwrap() - 3.0).abs() < 0.11, "{s}");
    let c = total("const:1.5");
    assert_eq!(c["speed_source"], "const:1.5");
    assert!((c["total_m"].as_f64().unwrap() - s["total_m"].as_f64().unwrap()).abs() < 1e-6);
    // Bad URIs are usage errors naming the scheme and what is expected.
    for (uri, want) in [
        ("radar:1", "unknown speed source"),
        ("const:fast", "0 ..= 10 m/s"),
        ("gpsd:", "gpsd"),
        ("encoder:gpiochip0:17", "ticks_per_m"),
    ] {
        let r = base.clone().flag("--speed-source", uri).fails(2);
        assert!(r.stderr.contains(want), "{uri}: {}", r.stderr);
    }
    // A device without a live camera or --realtime would run faster than its clock.
    let r = base.clone().words("--speed-source nmea-udp:127.0.0.1:0").fails(2);
    assert!(
        r.stderr.contains("need a live camera (--input v4l2:…) or --realtime"),
        "{}",
        r.stderr
    );
}

#[test]
fn the_mounting_flags_place_the_zones_as_the_config_keys_do() {
    let dir = TempDir::new().unwrap();
    let (rec, focal, band) = recording(dir.path(), "3");
    let report = dir.path().join("r");
    let per_nozzle = |extra: &str, config: &str| -> serde_json::Value {
        let cfg = dir.path().join("sprayer.toml");
        fs::write(&cfg, config).unwrap();
        Sflm::new("run")
            .footage(&rec.join("frames"), focal, &band)
            .flag("--config", &cfg)
            .report(&report)
            .words(extra)
            .ok();
        common::summary(&report)["per_nozzle"].clone()
    };
    let heights = "[row]\ncanopy_bottom_m = 0.8\ncanopy_top_m = 2.1\n";
    let by_keys = per_nozzle(
        "",
        &format!("[camera]\nheight_m = 1.25\n{heights}wall_distance_m = 1.5\n"),
    );
    let by_flags = per_nozzle("--camera-height 1.25 --wall-distance 1.5", heights);
    let without = per_nozzle("", heights);
    assert_eq!(by_flags, by_keys);
    // Without the mounting the zones split the image height instead: another spray.
    assert_ne!(without, by_keys);
}
