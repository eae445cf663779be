//! The leaf wall in wall coordinates: the map type every sensor and the truth are drawn into,
//! and the simulator's exact truth of a pass.
//!
//! * `map.rs` — [`WallGeometry`] (size, origin, resolution), [`WallMap`] (binary leaf map,
//!   with [`WallMap::fill_rect_m`] for sample footprints) and [`DepthWall`] (the nearest
//!   surface's depth at every cell, [`DepthWall::in_band`] the canopy a depth threshold sees).
//! * `draw.rs` — the orthographic drawing of the near row
//!   (`gt_wall.png`, `gt_zones.csv`, `gt_depth_wall.png`) and [`truth_wall`] /
//!   [`truth_walls`], the same maps in memory.

mod draw;
mod map;

pub(crate) use draw::{pass_raster, pass_truth};
pub use draw::{truth_wall, truth_walls};
pub use map::{DEFAULT_RESOLUTION_M, DepthWall, MAX_WALL_PX, WallGeometry, WallMap};
