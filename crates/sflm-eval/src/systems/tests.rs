//! Each system mapped from small hand-made recordings with known answers.

use std::fs;
use std::path::Path;

use image::GrayImage;

use super::beams::receiver_cells;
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

/// [`recording`] with four IR receivers at the centres of the quarters of the evaluated
/// band 0.3..1.4 m (0.275 m each), as the simulator places them by default.
fn four_receivers(dir: &Path, ir_csv: &str) -> Recording {
    let meta = meta_json(2).replace("[0.5,1.0]", "[0.4375,0.7125,0.9875,1.2625]");
    recording_with(dir, &meta, ir_csv, "t_s,x_m,angle_deg,range_m\n")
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
fn ir_footprint_samples_cover_their_spot_at_the_receiver_height() {
    let tmp = tempfile::tempdir().unwrap();
    // Receivers at 0.5 and 1.0 m; one sample at x = 0.2: r1 blocked, r2 free.
    let rec = recording(
        tmp.path(),
        "t_s,x_m,r1,r2\n0.4,0.2,1,0\n",
        "t_s,x_m,angle_deg,range_m\n",
    );
    let g = evaluation_geometry(&rec).unwrap();
    let m = ir_map(&rec, g, Protocol::Footprint).unwrap();
    // Spot 3 cm: a 2.66 cm square over 0.1867..0.2133 m: 2×2 cells more than half covered.
    assert_eq!(m.map.leaf_count(), 4);
    let (c, r) = g.pixel_at_m(0.2, 0.5).unwrap();
    assert!(m.map.get(c, r));
    let (c, r) = g.pixel_at_m(0.2, 1.0).unwrap();
    assert!(!m.map.get(c, r), "a free line is no leaf");
    assert_eq!(m.vertical_res, 2.0);
    assert_eq!(m.horizontal_res_per_m, 2.0, "1 sample over 0.5 m");
}

/// Four receivers, samples at x = 0.1, 0.2, 0.3, 0.4 m with only the lowest line blocked.
const FOUR_SAMPLES: &str = "t_s,x_m,r1,r2,r3,r4\n0.2,0.1,1,0,0,0\n0.4,0.2,1,0,0,0\n0.6,0.3,1,0,0,0\n0.8,0.4,1,0,0,0\n";

#[test]
fn ir_paper_samples_cover_their_receivers_quarter_of_the_height() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = four_receivers(tmp.path(), FOUR_SAMPLES);
    let g = evaluation_geometry(&rec).unwrap();
    let m = ir_map(&rec, g, Protocol::Paper).unwrap();
    // Receiver 1's cell: the lowest quarter of the band, 0.300..0.575 m; the samples' cells
    // run from midpoint to midpoint, the ends mirrored: 0.05..0.45 m. 40 columns × 27 rows
    // (the row 0.57..0.58 m is half leaf, half receiver 2's free cell: a tie, no leaf).
    assert_eq!(m.map.leaf_count(), 40 * 27);
    for row in 0..g.height_px {
        for col in 0..g.width_px {
            let (x, y) = g.centre_m(col, row);
            let inside = (0.05..0.45).contains(&x) && (0.3..0.57).contains(&y);
            assert_eq!(m.map.get(col, row), inside, "cell at x {x:.3} m, height {y:.3} m");
        }
    }
    assert_eq!(
        (m.vertical_res, m.horizontal_res_per_m),
        (4.0, 8.0),
        "the same resolutions"
    );
    // The free lines cover their quarters too: receiver 2 at 0.7125 m, no leaf.
    let (c, r) = g.pixel_at_m(0.2, 0.7125).unwrap();
    assert!(!m.map.get(c, r));
}

#[test]
fn ir_footprint_covers_the_spots_only_where_the_paper_protocol_covers_the_cells() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = four_receivers(tmp.path(), FOUR_SAMPLES);
    let g = evaluation_geometry(&rec).unwrap();
    let m = ir_map(&rec, g, Protocol::Footprint).unwrap();
    // Four 2.7 cm squares centred on (x_k, 0.4375 m): a few cells each, nothing else.
    assert!((4..=4 * 9).contains(&m.map.leaf_count()), "{}", m.map.leaf_count());
    for row in 0..g.height_px {
        for col in 0..g.width_px {
            let (x, y) = g.centre_m(col, row);
            let near_spot = [0.1, 0.2, 0.3, 0.4].iter().any(|&xk| (x - xk).abs() < 0.02) && (y - 0.4375).abs() < 0.02;
            assert!(!m.map.get(col, row) || near_spot, "leaf at x {x:.3} m, height {y:.3} m");
        }
    }
    let paper = ir_map(&rec, g, Protocol::Paper).unwrap();
    assert!(paper.map.leaf_count() > 20 * m.map.leaf_count());
}

#[test]
fn receiver_cells_split_the_band_at_the_midpoints() {
    let cells = receiver_cells(&[1.0, 0.5, 1.5], (0.25, 2.0));
    assert_eq!(cells, vec![(0.75, 1.25), (0.25, 0.75), (1.25, 2.0)]);
    // A receiver outside the band keeps its own height as the outer edge.
    assert_eq!(receiver_cells(&[0.1], (0.25, 2.0)), vec![(0.1, 2.0)]);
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
