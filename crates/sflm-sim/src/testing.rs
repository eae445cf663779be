//! Fixtures shared by this crate's tests and `sflm-eval`'s, so that both read one copy of each
//! hand-made input: a recording's `meta.json`, a wall map drawn in text and a one-nozzle truth.
//!
//! Hidden from the documentation and not part of the API: a malformed fixture is a bug in the
//! test that wrote it, so these functions panic on one (each says when under `# Panics`).

use crate::pass::ZoneTruth;
use crate::wall::{DEFAULT_RESOLUTION_M, WallGeometry, WallMap};

/// A minimal `meta.json` of a 40×30 recording of `frames` frames with every sensor (IR barrier
/// at 0.5 and 1.0 m, lidar, RGB-D) and the truth (`gt_wall.png`, 150×150 cells of 1 cm from
/// x = −0.5 m, top 1.5 m; canopy 0.3 ..= 1.4 m).
pub fn meta_json(frames: usize) -> String {
    format!(
        r#"{{"format":"sflm-recording","version":1,"preset":"lab","seed":3,"frames":{frames},
        "camera":{{"focal_px":100.0,"cx":20.0,"cy":15.0,"width":40,"height":30,"fps":10.0}},
        "extrinsics":{{"position_m":[0.0,1.0,0.0],"image_x_axis":[-1.0,0.0,0.0],"image_y_axis":[0.0,-1.0,0.0]}},
        "scene":{{"canopy_min_m":0.9,"canopy_max_m":1.1,"direction":"rightward","wall_distance_m":1.0,"wall_thickness_m":0.1}},
        "sensors":{{"ir_barrier":{{"heights_m":[0.5,1.0],"rate_hz":10.0,"spot_m":0.03}},
          "lidar":{{"position_m":[0.0,1.0,0.0],"rate_hz":5.0,"samples_per_rev":360,"divergence_deg":1.0}},
          "rgbd":{{"folder":"rgbd","baseline_m":0.05}}}},
        "truth":{{"wall_png":"gt_wall.png","x0_m":-0.5,"top_m":1.5,"cell_m":0.01,"width":150,"height":150,
          "canopy_bottom_m":0.3,"canopy_top_m":1.4}}}}"#
    )
}

/// A wall of `w`×`h` pixels at the origin, [`DEFAULT_RESOLUTION_M`] a pixel.
///
/// # Panics
///
/// When `w` or `h` is 0 or above [`crate::MAX_WALL_PX`].
pub fn geometry(w: usize, h: usize) -> WallGeometry {
    WallGeometry::new(w, h, 0.0, 0.0, DEFAULT_RESOLUTION_M).expect("a fixture's geometry is valid")
}

/// A wall map of [`geometry`]`(w, h)` drawn in text: one string a row, the top row first, `#` a
/// leaf and any other byte bare wall.
///
/// # Panics
///
/// When the rows do not hold `w × h` cells, or as [`geometry`].
pub fn wall_map(w: usize, h: usize, rows: &[&str]) -> WallMap {
    let leaves = rows.iter().flat_map(|r| r.bytes().map(|b| b == b'#')).collect();
    WallMap::from_leaves(geometry(w, h), leaves).expect("a fixture's rows hold w × h cells")
}

/// One nozzle, 10 cm tall (1.0 ..< 1.1 m), 1 cm columns over 0 ..< 3 m: half-leaf on
/// 1.00 ..< 2.00 m, bare elsewhere.
///
/// # Panics
///
/// Never: its inputs are constants that [`ZoneTruth::from_fractions`] accepts.
pub fn half_leaf_truth() -> ZoneTruth {
    let f = (0..300)
        .map(|c| if (100..200).contains(&c) { 0.5 } else { 0.0 })
        .collect();
    ZoneTruth::from_fractions(0.0, 0.01, vec![(1.0, 1.1)], vec![f]).expect("the fixture's fractions are valid")
}
