//! Each system mapped from small hand-made recordings with known answers.

use std::fs;
use std::path::Path;

use image::GrayImage;

use super::wall::travel_cells;
use super::*;
use crate::Confusion;
use crate::recording::Recording;
use sflm_sim::testing::meta_json;

/// A 2-frame recording (meta of `meta_json`) with a wall map whose cells are leaf
/// for heights 0.45..1.05 m, and the given sensor files.
fn recording(dir: &Path, ir_csv: &str, lidar_csv: &str) -> Recording {
    recording_with(dir, &meta_json(2), ir_csv, lidar_csv)
}

fn recording_with(dir: &Path, meta: &str, ir_csv: &str, lidar_csv: &str) -> Recording {
    fs::write(dir.join("meta.json"), meta).unwrap();
    fs::write(
        dir.join("trajectory.csv"),
        "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n1.0,0.5,0.5,100\n",
    )
    .unwrap();
    fs::write(dir.join("ir_barrier.csv"), ir_csv).unwrap();
    fs::write(dir.join("lidar.csv"), lidar_csv).unwrap();
    // 150×150 at 1 cm, top 1.5 m: rows 45..105 are heights 1.05 down to 0.45.
    let mut img = GrayImage::new(150, 150);
    for y in 45..105 {
        for x in 0..150 {
            img.put_pixel(x, y, image::Luma([255]));
        }
    }
    img.save(dir.join("gt_wall.png")).unwrap();
    Recording::open(dir).unwrap()
}

#[test]
fn evaluation_window_is_the_travel_times_the_canopy_band() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", "t_s,x_m,angle_deg,range_m\n");
    let g = evaluation_geometry(&rec).unwrap();
    assert_eq!((g.width_px, g.height_px), (50, 110));
    assert!((g.origin_x_m - 0.0).abs() < 1e-9 && (g.origin_y_m - 0.3).abs() < 1e-9);
    let truth = exact_truth(&rec, g).unwrap();
    assert_eq!(truth.leaf_count(), 50 * 60);
}

#[test]
fn a_sensor_that_samples_nothing_scores_tpr_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", "t_s,x_m,angle_deg,range_m\n");
    let g = evaluation_geometry(&rec).unwrap();
    let truth = exact_truth(&rec, g).unwrap();
    for p in Protocol::ALL {
        for m in [ir_map(&rec, g, p).unwrap(), lidar_map(&rec, g, p).unwrap()] {
            let c = Confusion::compare(&m.map, &truth).unwrap();
            assert_eq!(c.tpr(), Some(0.0));
            assert_eq!(c.fpr(), Some(0.0));
        }
    }
}

#[test]
fn the_default_protocol_is_the_papers() {
    assert_eq!(Protocol::default(), Protocol::Paper);
    assert_eq!(crate::BenchOptions::default().protocol, Protocol::Paper);
    for p in Protocol::ALL {
        assert_eq!(Protocol::from_name(p.as_str()), Some(p));
    }
    assert_eq!(Protocol::from_name("spot"), None);
}

#[test]
fn ir_footprint_readings_fill_their_receivers_row_even_on_a_row_boundary() {
    let tmp = tempfile::tempdir().unwrap();
    // Receivers at 0.5 m (the boundary of two map rows) and 1.0 m, an 8 mm spot (its square,
    // 7.1 mm, is 3.5 mm in each row: less than half of either); trains of 5 pulses over 20 ms,
    // 8 mm at 0.5 m/s. One reading at x = 0.2 m: r1 blocked, r2 free.
    let meta = meta_json(2).replace("\"spot_m\":0.03", "\"spot_m\":0.008,\"train_s\":0.02,\"pulses\":5");
    let rec = recording_with(
        tmp.path(),
        &meta,
        "t_s,x_m,r1,r2\n0.4,0.2,1,0\n",
        "t_s,x_m,angle_deg,range_m\n",
    );
    let g = evaluation_geometry(&rec).unwrap();
    let m = ir_map(&rec, g, Protocol::Footprint).unwrap();
    // Along the row 0.19645..0.21155 m: the cell 0.20..0.21 m more than half covered; up the
    // wall the receiver's own row.
    assert_eq!(m.map.leaf_count(), 1);
    let (c, r) = g.pixel_at_m(0.205, 0.5).unwrap();
    assert!(m.map.get(c, r));
    let (c, r) = g.pixel_at_m(0.205, 1.0).unwrap();
    assert!(!m.map.get(c, r), "a free line is no leaf");
    assert!(m.scored.is_none());
    assert_eq!(m.vertical_res, 2.0);
    assert_eq!(m.horizontal_res_per_m, 2.0, "1 sample over 0.5 m");
}

/// Four receivers, samples at x = 0.1, 0.2, 0.3, 0.4 m with only the lowest line blocked.
const FOUR_SAMPLES: &str = "t_s,x_m,r1,r2,r3,r4\n0.2,0.1,1,0,0,0\n0.4,0.2,1,0,0,0\n0.6,0.3,1,0,0,0\n0.8,0.4,1,0,0,0\n";

#[test]
fn receiver_rows_are_those_the_spot_crosses_and_at_least_the_receivers_own() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", "t_s,x_m,angle_deg,range_m\n");
    let g = evaluation_geometry(&rec).unwrap();
    let near = |(a, b): (f64, f64), (c, d): (f64, f64)| (a - c).abs() < 1e-9 && (b - d).abs() < 1e-9;
    // A 3 cm spot at 0.4375 m: the rows centred at 0.425, 0.435 and 0.445 m.
    assert!(near(
        super::beams::receiver_rows(g, 0.4375, 0.03).unwrap(),
        (0.42, 0.45)
    ));
    // A spot smaller than a cell: the row holding the line of sight.
    assert!(near(
        super::beams::receiver_rows(g, 0.4875, 0.001).unwrap(),
        (0.48, 0.49)
    ));
    assert_eq!(super::beams::receiver_rows(g, 2.0, 0.01), None, "above the map");
}

#[test]
fn ir_paper_paints_each_reading_on_the_cell_of_its_trains_middle_on_the_receivers_rows_and_scores_them() {
    let tmp = tempfile::tempdir().unwrap();
    // Trains of 5 pulses over 20 ms: the last pulse 16 ms after the first, 8 mm further at
    // the trajectory's 0.5 m/s; the train's middle 4 mm after the first pulse.
    let meta = meta_json(2)
        .replace("[0.5,1.0]", "[0.4375,0.7125,0.9875,1.2625]")
        .replace("\"spot_m\":0.03", "\"spot_m\":0.03,\"train_s\":0.02,\"pulses\":5");
    let rec = recording_with(tmp.path(), &meta, FOUR_SAMPLES, "t_s,x_m,angle_deg,range_m\n");
    let g = evaluation_geometry(&rec).unwrap();
    let paper = ir_map(&rec, g, Protocol::Paper).unwrap();
    let footprint = ir_map(&rec, g, Protocol::Footprint).unwrap();
    // Paper: reading k is the cell holding x_k + 4 mm (x_k .. x_k + 1 cm). Footprint: the 3 cm
    // spot's 2.66 cm square swept 8 mm, x_k − 1.33 cm ..= x_k + 2.13 cm, so the cells
    // x_k − 1 cm .. x_k + 2 cm more than half. Both on the rows 0.42..0.45 m.
    for row in 0..g.height_px {
        for col in 0..g.width_px {
            let (x, y) = g.centre_m(col, row);
            let near = |lo: f64, hi: f64| [0.1, 0.2, 0.3, 0.4].iter().any(|&xk| (xk + lo..xk + hi).contains(&x));
            let on_rows = (0.42..0.45).contains(&y);
            let at = format!("x {x:.3} m, height {y:.3} m");
            assert_eq!(paper.map.get(col, row), near(0.0, 0.01) && on_rows, "paper, {at}");
            assert_eq!(
                footprint.map.get(col, row),
                near(-0.01, 0.02) && on_rows,
                "footprint, {at}"
            );
        }
    }
    // Scored: three rows a receiver over the whole travel.
    let scored = paper.scored.as_ref().unwrap();
    assert_eq!(scored.leaf_count(), 12 * g.width_px);
    for row in 0..g.height_px {
        let (_, y) = g.centre_m(0, row);
        let on = [0.42, 0.70, 0.97, 1.25].iter().any(|&y0| (y0..y0 + 0.03).contains(&y));
        assert_eq!(scored.get(0, row), on, "row at {y:.3} m");
    }
    // The truth's leaves (0.45..1.05 m) fill the second and third receivers' rows, missed
    // (free lines); the first receiver's 12 painted cells are below them.
    let truth = exact_truth(&rec, g).unwrap();
    let c = Confusion::compare_within(&paper.map, &truth, scored).unwrap();
    assert_eq!((c.tp, c.fp, c.fn_, c.tn), (0, 12, 300, 288));
    assert_eq!((paper.vertical_res, paper.horizontal_res_per_m), (4.0, 8.0));
    assert!(footprint.scored.is_none());
}

#[test]
fn ir_receivers_off_the_map_keep_the_others_in_their_columns() {
    let tmp = tempfile::tempdir().unwrap();
    // r1 at 2.5 m lies above the map; r2 at 1.0 m is blocked.
    let meta = meta_json(2).replace("[0.5,1.0]", "[2.5,1.0]");
    let rec = recording_with(
        tmp.path(),
        &meta,
        "t_s,x_m,r1,r2\n0.4,0.2,0,1\n",
        "t_s,x_m,angle_deg,range_m\n",
    );
    let g = evaluation_geometry(&rec).unwrap();
    let m = ir_map(&rec, g, Protocol::Paper).unwrap();
    let (c, r) = g.pixel_at_m(0.2, 1.0).unwrap();
    assert!(m.map.get(c, r), "r2's reading on r2's row");
    assert_eq!(m.scored.unwrap().leaf_count() % g.width_px, 0);
    assert_eq!(m.vertical_res, 1.0);
}

#[test]
fn an_ir_train_longer_than_its_period_is_refused_with_its_key() {
    let tmp = tempfile::tempdir().unwrap();
    let meta = meta_json(2).replace("\"spot_m\":0.03", "\"spot_m\":0.03,\"train_s\":0.5,\"pulses\":10");
    let rec = recording_with(tmp.path(), &meta, "t_s,x_m,r1,r2\n", "t_s,x_m,angle_deg,range_m\n");
    let g = evaluation_geometry(&rec).unwrap();
    let e = ir_map(&rec, g, Protocol::Paper).unwrap_err().to_string();
    assert!(
        e.contains("sensors.ir_barrier.train_s 0.5") && e.contains("expected 0 ..= 1 / rate_hz"),
        "{e}"
    );
}

/// Receivers at 0.505 and 1.005 m, in the truth's leaf band (0.45..1.05 m), always blocked,
/// read at 30 Hz with the default train (10 pulses over 15.3 ms) and a 1 cm spot while the
/// cart moves at `speed_mps` over the 0.5 m of travel: the TPR on the receivers' rows.
fn ir_tpr_at(speed_mps: f64) -> f64 {
    let tmp = tempfile::tempdir().unwrap();
    let meta = meta_json(2).replace("[0.5,1.0]", "[0.505,1.005]").replace(
        "\"rate_hz\":10.0,\"spot_m\":0.03",
        "\"rate_hz\":30.0,\"spot_m\":0.01,\"train_s\":0.015333,\"pulses\":10",
    );
    let mut csv = String::from("t_s,x_m,r1,r2\n");
    for k in 0.. {
        let x = k as f64 * speed_mps / 30.0;
        if x > 0.5 {
            break;
        }
        csv.push_str(&format!("{},{x},1,1\n", k as f64 / 30.0));
    }
    recording_with(tmp.path(), &meta, &csv, "t_s,x_m,angle_deg,range_m\n");
    fs::write(
        tmp.path().join("trajectory.csv"),
        format!(
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,{speed_mps},0\n{},0.5,{speed_mps},100\n",
            0.5 / speed_mps
        ),
    )
    .unwrap();
    let rec = Recording::open(tmp.path()).unwrap();
    let g = evaluation_geometry(&rec).unwrap();
    let truth = exact_truth(&rec, g).unwrap();
    let m = ir_map(&rec, g, Protocol::Paper).unwrap();
    let c = Confusion::compare_within(&m.map, &truth, m.scored.as_ref().unwrap()).unwrap();
    assert_eq!(c.fp + c.tn, 0, "every scored cell is leaf in this truth");
    assert_eq!(c.total(), 2 * 50, "one row a receiver");
    c.tpr().unwrap()
}

#[test]
fn ir_tpr_falls_with_the_share_of_cells_a_reading_lands_in() {
    // A reading is one 1 cm cell; readings v · 33.3 ms apart land in every cell up to 0.3 m/s,
    // in one of 2 at 0.6 m/s, one of 3.3 at 1 m/s and one of 6.7 at 2 m/s.
    let tpr: Vec<f64> = [0.1, 0.6, 1.0, 2.0].into_iter().map(ir_tpr_at).collect();
    assert_eq!(tpr[0], 1.0, "{tpr:?}");
    for (t, share) in tpr[1..].iter().zip([0.5, 0.3, 0.15]) {
        assert!((t - share).abs() <= 0.05, "about the share of cells read: {tpr:?}");
    }
}

#[test]
fn travel_cells_run_from_midpoint_to_midpoint() {
    assert_eq!(
        travel_cells(&[0.0, 0.25, 0.75], 1.0),
        vec![(-0.125, 0.125), (0.125, 0.5), (0.5, 1.0)]
    );
    assert_eq!(travel_cells(&[2.0], 0.5), vec![(1.75, 2.25)]);
}

#[test]
fn lidar_returns_are_binarised_by_the_double_threshold() {
    let tmp = tempfile::tempdir().unwrap();
    // Scanner at height 1.0; canopy band 0.9..1.1 m; wall plane 1.0 m.
    let lidar = "t_s,x_m,angle_deg,range_m\n0,0.1,0.0,1.0\n0,0.3,0.0,2.0\n0,0.4,20.0,0\n";
    let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", lidar);
    let g = evaluation_geometry(&rec).unwrap();
    let m = lidar_map(&rec, g, Protocol::Footprint).unwrap();
    let (c, r) = g.pixel_at_m(0.1, 1.0).unwrap();
    assert!(m.map.get(c, r), "a return at 1.0 m is a leaf");
    // 1° at 1 m: 1.7 cm, 2×2 cells at most.
    assert!((0..=4).contains(&m.map.leaf_count()), "{}", m.map.leaf_count());
    // 360 samples per revolution; the band 0.3..1.4 m seen from 1.0 m high, 1.0 m away:
    // elevations from -35° to +21.8°: -34° ..= 21°, 56 samples.
    assert_eq!(m.vertical_res, 56.0);
    assert!((m.horizontal_res_per_m - 10.0).abs() < 1e-9, "5 Hz over 1 s and 0.5 m");
}

#[test]
fn lidar_paper_returns_cover_their_beam_cell_between_revolutions() {
    let tmp = tempfile::tempdir().unwrap();
    // Beam 0 (towards the wall, crossing the 1.0 m plane at the scanner's 1.0 m height) on
    // two revolutions, 0.2 m apart: a return at 1.0 m (leaf), then one at 2.0 m (beyond).
    let lidar = "t_s,x_m,angle_deg,range_m\n0,0.1,0.0,1.0\n0.2,0.3,0.0,2.0\n";
    let rec = recording(tmp.path(), "t_s,x_m,r1,r2\n", lidar);
    let g = evaluation_geometry(&rec).unwrap();
    let m = lidar_map(&rec, g, Protocol::Paper).unwrap();
    // Its cell: heights between the midpoints to beams ±1° (1 ± tan 1° / 2 = 0.9913 ..
    // 1.0087 m: two rows of cells, each 87 % covered) × 0.0 .. 0.2 m (the first
    // revolution's cell, mirrored at the start): 20 columns.
    assert_eq!(m.map.leaf_count(), 2 * 20);
    for row in 0..g.height_px {
        for col in 0..g.width_px {
            let (x, y) = g.centre_m(col, row);
            let inside = x < 0.2 && (y - 1.0).abs() < 0.01;
            assert_eq!(m.map.get(col, row), inside, "cell at x {x:.3} m, height {y:.3} m");
        }
    }
    let f = lidar_map(&rec, g, Protocol::Footprint).unwrap();
    assert!(
        (1..=4).contains(&f.map.leaf_count()),
        "the 1° spot only: {}",
        f.map.leaf_count()
    );
    assert_eq!(
        (m.vertical_res, m.horizontal_res_per_m),
        (f.vertical_res, f.horizontal_res_per_m)
    );
}
