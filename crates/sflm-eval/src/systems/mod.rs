//! The four systems of Table 1 mapped into the leaf wall, in wall coordinates (paper §3.1–§3.5).
//!
//! Every system's measurements are placed on the wall by the cart position of
//! `trajectory.csv` (the paper's "reference positions defined by the cart position"), each
//! measurement covering an area of the wall set by the [`Protocol`], and binarised by the
//! paper's rule for that system.
//!
//! # Two protocols for the IR barrier and the LIDAR
//!
//! The paper (§3.1) gives each IR or LIDAR sample "a suitable size of the light beam
//! intercepting the vineyard plan" without saying which, and reports resolutions in the sensor's
//! own grid (Table 1: IR 4 points × 350 lines/m, LIDAR 80 points × 50 lines/m). Its IR figures
//! (83 % TPR from four receivers) are out of reach of four spots scored over a 1.5 m wall, so
//! they were counted where the barrier looks (its Fig. 4 draws the readings as points on the
//! panorama); the bench offers both readings:
//!
//! * [`Protocol::Paper`] (the default): each sample stands for **its cell of the sensor's grid**.
//!   IR: the grid is the receivers' rows of the map (the row holding each line of sight and
//!   every row whose centre lies within half the spot's diameter of it: one row for the 1 cm
//!   spot), and the map is **scored on those rows only**, over the whole travel. Along the row
//!   a reading is the paper's point (its Fig. 4; "the resolution with which the maps have been
//!   defined is about 1 cm per pixel"): the one map cell holding the line of sight at the middle
//!   of its pulse train (from `trajectory.csv`), the cell leaf when most readings in it are
//!   blocked. Readings 33 ms apart land in every cell up to 0.3 m/s and in fewer above; a cell
//!   no reading lands in is "no leaf". LIDAR: beam `b` (angle `b · 360° / samples_per_rev`) covers the wall height between
//!   the midpoints of its and its neighbour beams' crossings of the wall mid-plane
//!   (`height = scanner height + D·tan θ`), times the distance travelled between revolutions
//!   (from the midpoint to the same beam's previous sample's position to the midpoint to its
//!   next one's; the first and last mirrored). A return in the double threshold is a leaf over
//!   its whole cell; any other sample is "no leaf" over it.
//! * [`Protocol::Footprint`]: each sample covers only its physical footprint, below, and every
//!   system is scored over the whole evaluated band.
//!
//! RGB-D pixels and SfLM cells already stand for their pitch: both protocols map them the same.
//!
//! # Footprint model
//!
//! * **IR barrier** (§3.2): each reading of receiver `i` covers the square with the area of the
//!   spot it is drawn as (side `spot_m · √π / 2`, 0.89 cm for the 1 cm spot), swept along the
//!   row from its first pulse's position to its last's, on the receiver's rows (as under
//!   [`Protocol::Paper`], so that a receiver on a row boundary still fills a row). Blocked =
//!   leaf, free = no leaf. The beam the receiver integrates is wider (about 11 cm at the lab wall's
//!   mid-plane, `sflm-sim`'s IR barrier); the paper draws its readings "almost point-like".
//! * **2-D LIDAR** (§3.3): each sample covers the cross-section of a cone whose aperture is the
//!   scanning resolution (`360° / samples_per_rev`, 1°), `r·α` along the row and `r·α / cos θ`
//!   up the wall (the beam meets the wall obliquely at elevation `θ`). A return whose distance
//!   along z, `r·cos θ`, lies in `canopy_min_m ..= canopy_max_m` (the double threshold) is a leaf
//!   placed where it was hit, at height `r·sin θ` above the scanner, `r` the measured range;
//!   any other sample (nearer, farther, or no return) is "no leaf" where the beam crosses the
//!   wall mid-plane, at the range to that plane. Samples looking away from the wall
//!   (`cos θ ≤ 0.05`) are not used.
//! * **RGB-D** (§3.4) and **SfLM** (§3.5): the panorama strategy of the ground truth. Frame
//!   `k` owns the wall strip between the midpoints of its camera position and its neighbours'
//!   (`[(x_{k−1} + x_k)/2, (x_k + x_{k+1})/2)`, the first and last frame open-ended), that is the
//!   central band of each frame. Each pixel (RGB-D) or cell (SfLM: its pitch, 4 × 4 px, not
//!   its 16 × 16 window) of frame `k` is projected to the wall mid-plane through the pinhole
//!   (`x = x_k + s_x·(u − c_x)·D/f`, `height = y_cam + s_y·(v − c_y)·D/f`, `D =
//!   wall_distance_m`) and clipped to the strip. RGB-D: a depth in the double threshold is a leaf;
//!   no value (0) is no leaf. SfLM: the canopy map's canopy cells are leaves.
//!
//! A wall cell is leaf when leaf footprints cover more than half of it *and* more than half of
//! the footprint area on it (overlapping footprints vote; the uncovered part of a cell counts as
//! no leaf; ties are no leaf). **Where nothing was measured the map says "no leaf"**, as on the paper's
//! bench, so sparse sampling shows up as missed leaves (FN), not as guesses.
//!
//! # Resolutions (Table 1's columns)
//!
//! Over the evaluated band of heights `truth.canopy_bottom_m ..= canopy_top_m`: IR — receivers in
//! the band, samples per metre travelled; LIDAR — samples of one revolution whose wall-plane
//! crossing lies in the band, revolutions per metre travelled; RGB-D — `band · f / D` pixels,
//! `f / D` pixels per metre; SfLM — strips whose centre lies in the band, `f / (D · pitch_x)`
//! cells per metre.
//!
//! # Files
//!
//! * `votes.rs` — [`Votes`], the area-weighted leaf votes a map is drawn with.
//! * `wall.rs` — [`evaluation_geometry`], [`crop`], and the positions along the row that
//!   every sensor's samples are placed by.
//! * `beams.rs` — the IR barrier ([`ir_map`]) and the LIDAR ([`lidar_map`]).
//! * `camera.rs` — the pinhole to the wall mid-plane, RGB-D ([`rgbd_map`]) and SfLM
//!   ([`sflm_map`]).
//! * `truth.rs` — the exact ground truth ([`exact_truth`]) and the paper's ([`paper_truth`]).

mod beams;
mod camera;
mod truth;
mod votes;
mod wall;

use thiserror::Error;

use crate::EvalError;
use crate::WallMap;
use crate::recording::RecordingError;

pub use beams::{ir_map, lidar_map};
pub use camera::{SflmOptions, SflmStats, rgbd_map, sflm_map};
pub use truth::{exact_truth, paper_truth};
pub use votes::Votes;
pub use wall::{crop, evaluation_geometry};

/// What can go wrong while mapping a system.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SystemError {
    /// The recording cannot be read.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A map, panorama or segmentation step failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// The matcher refused a pair.
    #[error("SfLM on frames {frame_a} and {frame_b}")]
    Core {
        /// Frame A (earlier).
        frame_a: usize,
        /// Frame B.
        frame_b: usize,
        /// The cause.
        source: sflm_core::Error,
    },
    /// The recording lacks something the bench needs.
    #[error("{what}")]
    Unusable {
        /// What is missing or wrong.
        what: String,
    },
}

impl From<sflm_sim::SimError> for SystemError {
    fn from(e: sflm_sim::SimError) -> Self {
        SystemError::Eval(e.into())
    }
}

/// What area of the wall one IR or LIDAR sample stands for (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Protocol {
    /// Each sample covers its cell of the sensor's own grid (Table 1's resolution columns).
    #[default]
    Paper,
    /// Each sample covers its physical footprint: the IR spot, the LIDAR's 1° cone.
    Footprint,
}

impl Protocol {
    /// Both protocols, the default first.
    pub const ALL: [Protocol; 2] = [Protocol::Paper, Protocol::Footprint];

    /// The name on the command line and in `table.csv`: `paper`, `footprint`.
    pub fn as_str(self) -> &'static str {
        match self {
            Protocol::Paper => "paper",
            Protocol::Footprint => "footprint",
        }
    }

    /// The protocol called `name` ([`Protocol::as_str`]), if any.
    pub fn from_name(name: &str) -> Option<Protocol> {
        Protocol::ALL.into_iter().find(|p| p.as_str() == name)
    }

    /// One sentence saying what a sample covers under this protocol.
    pub fn description(self) -> &'static str {
        match self {
            Protocol::Paper => {
                "each IR and LIDAR sample covers its cell of the sensor's grid (IR: the 1 cm cell of the receiver's \
                 row at its pulse train's middle, scored on the receivers' rows only; LIDAR: the wall height \
                 between its neighbour beams' midpoints × the travel between revolutions)"
            }
            Protocol::Footprint => {
                "each IR and LIDAR sample covers its physical footprint only (IR: the square of its spot on its \
                 receiver's row, swept during its pulse train; LIDAR: the cone of the 1° scan resolution at its range)"
            }
        }
    }
}

/// One system's map of the pass and its resolutions.
#[derive(Debug, Clone, PartialEq)]
pub struct SystemMap {
    /// Leaf map in the evaluation geometry.
    pub map: WallMap,
    /// Points per wall height (Table 1's "Vertical Res").
    pub vertical_res: f64,
    /// Samples per metre along the row (Table 1's "Horizontal Res").
    pub horizontal_res_per_m: f64,
    /// The cells the system is scored on (leaf = scored), when it describes only part of the
    /// wall (the IR barrier under [`Protocol::Paper`]: its receivers' rows); `None` = the whole
    /// evaluation geometry.
    pub scored: Option<WallMap>,
}

#[cfg(test)]
mod tests;
