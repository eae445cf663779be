//! The leaf wall in wall coordinates: the map type every sensor and the truth are drawn into,
//! and the simulator's exact truth of a pass.
//!
//! * `map.rs` — [`WallGeometry`] (size, origin, resolution) and [`WallMap`] (binary leaf map,
//!   with [`WallMap::fill_rect_m`] for sample footprints).
//! * `draw.rs` — the orthographic drawing of the near row
//!   (`gt_wall.png`, `gt_zones.csv`) and [`truth_wall`], the same map in memory.

mod draw;
mod map;

pub use draw::truth_wall;
pub(crate) use draw::{pass_raster, pass_truth};
pub use map::{DEFAULT_RESOLUTION_M, MAX_WALL_PX, WallGeometry, WallMap};
