//! One pass of the comparison bench: the four systems of Table 1 and the paper-style ground
//! truth, each against the simulator's exact wall ground truth (`gt_wall.png`).
//!
//! [`evaluate`] maps the four systems ([`crate::systems`]) over the evaluation geometry
//! ([`crate::systems::evaluation_geometry`]: the pass's travel × the canopy band), counts
//! TP/FP/TN/FN against the exact truth over the cells each system is scored on
//! ([`crate::systems::SystemMap::scored`]: the whole geometry, or the IR barrier's receiver
//! rows under the paper's protocol) and returns one [`TableRow`] per system. The camera systems
//! and the panorama run on two threads.

use crate::recording::Recording;
use crate::report::{System, TableRow};
use crate::systems::{
    self, Protocol, SflmOptions, SflmStats, SystemError, SystemMap, evaluation_geometry, exact_truth, paper_truth,
};
use crate::{Confusion, WallMap};

/// What [`evaluate`] does besides the four systems.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchOptions {
    /// How SfLM runs.
    pub sflm: SflmOptions,
    /// Also build the paper's ground truth (panorama + segmentation) and compare it with the
    /// exact one.
    pub paper_truth: bool,
    /// What area of the wall an IR or LIDAR sample stands for.
    pub protocol: Protocol,
}

impl Default for BenchOptions {
    /// The paper's SfLM profile, paper-style ground truth on, the paper's protocol.
    fn default() -> Self {
        Self {
            sflm: SflmOptions::paper(),
            paper_truth: true,
            protocol: Protocol::Paper,
        }
    }
}

/// Everything one pass gave.
#[derive(Debug, Clone)]
pub struct PassReport {
    /// The exact ground truth over the evaluation geometry.
    pub truth: WallMap,
    /// Each system's map (and the cells it is scored on), in [`System::ALL`] order.
    pub maps: Vec<(System, SystemMap)>,
    /// Table 1's rows, in [`System::ALL`] order; `speed_mps` is the pass's mean speed.
    pub rows: Vec<TableRow>,
    /// The paper-style ground truth and its counts against the exact one (as the estimate).
    pub paper_truth: Option<(WallMap, Confusion)>,
    /// SfLM's counters.
    pub sflm: SflmStats,
}

/// Units of work [`evaluate`] reports through `progress` for `rec`: one per frame for RGB-D,
/// SfLM and (when on) the panorama.
pub fn work_units(rec: &Recording, options: &BenchOptions) -> usize {
    rec.frames() * if options.paper_truth { 3 } else { 2 }
}

/// Runs the bench on one recording; `progress(n)` adds `n` of [`work_units`].
pub fn evaluate(
    rec: &Recording,
    options: &BenchOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<PassReport, SystemError> {
    let geometry = evaluation_geometry(rec)?;
    let truth = exact_truth(rec, geometry)?;
    type Camera = Result<(SystemMap, SflmStats), SystemError>;
    type Others = Result<(SystemMap, SystemMap, SystemMap, Option<WallMap>), SystemError>;
    let (sflm, others): (Camera, Others) = std::thread::scope(|scope| {
        let sflm = scope.spawn(|| systems::sflm_map(rec, geometry, &options.sflm, progress));
        let others = (|| {
            let ir = systems::ir_map(rec, geometry, options.protocol)?;
            let lidar = systems::lidar_map(rec, geometry, options.protocol)?;
            let rgbd = systems::rgbd_map(rec, geometry, progress)?;
            let paper = if options.paper_truth {
                Some(paper_truth(rec, geometry, progress)?.0)
            } else {
                None
            };
            Ok((ir, lidar, rgbd, paper))
        })();
        let sflm = sflm.join().unwrap_or_else(|_| {
            Err(SystemError::Unusable {
                what: "the SfLM thread panicked".into(),
            })
        });
        (sflm, others)
    });
    let (sflm, stats) = sflm?;
    let (ir, lidar, rgbd, paper) = others?;
    let speed = mean_speed(rec);
    let mut maps = Vec::new();
    let mut rows = Vec::new();
    for (system, m) in [
        (System::Ir, ir),
        (System::Lidar, lidar),
        (System::Rgbd, rgbd),
        (System::Sflm, sflm),
    ] {
        rows.push(TableRow {
            system,
            speed_mps: speed,
            vertical_res: m.vertical_res,
            horizontal_res_per_m: m.horizontal_res_per_m,
            counts: match &m.scored {
                Some(scored) => Confusion::compare_within(&m.map, &truth, scored)?,
                None => Confusion::compare(&m.map, &truth)?,
            },
            protocol: options.protocol,
        });
        maps.push((system, m));
    }
    let paper_truth = match paper {
        Some(p) => {
            let c = Confusion::compare(&p, &truth)?;
            Some((p, c))
        }
        None => None,
    };
    Ok(PassReport {
        truth,
        maps,
        rows,
        paper_truth,
        sflm: stats,
    })
}

/// Mean speed of the pass, m/s (travel over duration; 0 for a pass of one frame).
pub fn mean_speed(rec: &Recording) -> f64 {
    let t = rec.trajectory();
    match (t.first(), t.last()) {
        (Some(a), Some(b)) if b.t_s > a.t_s => (b.x_m - a.x_m) / (b.t_s - a.t_s),
        _ => 0.0,
    }
}
