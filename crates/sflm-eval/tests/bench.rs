//! The bench on a short simulated lab pass: every system maps the wall, the table's columns are
//! what they say.

use std::sync::atomic::{AtomicUsize, Ordering};

use sflm_eval::bench::{self, BenchOptions};
use sflm_eval::report::System;
use sflm_eval::systems::{self, evaluation_geometry, exact_truth};
use sflm_eval::{Confusion, Protocol, Recording, SflmOptions};
use sflm_sim::{MotionProfile, SimConfig, write_recording};

fn lab_pass(dir: &std::path::Path, speed_mps: f64) -> Recording {
    let mut c = SimConfig::preset("lab").unwrap();
    c.length_m = 0.8;
    c.motion = MotionProfile::Constant { speed_mps };
    write_recording(&c, dir, &mut |_, _| {}).unwrap();
    Recording::open(dir).unwrap()
}

#[test]
fn simulated_lab_pass_gives_table_columns_that_say_what_they_are() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = lab_pass(tmp.path(), 0.8);
    let options = BenchOptions {
        sflm: SflmOptions::paper(),
        paper_truth: true,
        protocol: Protocol::Footprint,
    };
    let done = AtomicUsize::new(0);
    let pass = bench::evaluate(&rec, &options, &|n| {
        done.fetch_add(n, Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(done.into_inner(), bench::work_units(&rec, &options));
    let systems: Vec<System> = pass.rows.iter().map(|r| r.system).collect();
    assert_eq!(systems, System::ALL);
    let meta = rec.meta();
    let f_over_d = meta.camera.focal_px / meta.scene.wall_distance_m;
    for r in &pass.rows {
        let c = r.counts;
        assert_eq!(c.total(), pass.truth.geometry().len() as u64);
        assert_eq!(c.positives(), pass.truth.leaf_count() as u64);
        assert!((r.speed_mps - 0.8).abs() < 1e-6);
        let (v, h) = (r.vertical_res, r.horizontal_res_per_m);
        let ok = match r.system {
            System::Ir => v == 4.0 && (h - 30.0 / 0.8).abs() < 1.5,
            System::Lidar => (50.0..=90.0).contains(&v) && (h - 5.0 / 0.8).abs() < 0.1,
            System::Rgbd => (h - f_over_d).abs() < 1e-9 && (v - 1.5 * f_over_d).abs() < 1.0,
            System::Sflm => (h - f_over_d / 4.0).abs() < 1e-9 && (v - 1.5 * f_over_d / 4.0).abs() < 2.0,
        };
        assert!(ok, "{}: vertical {v}, horizontal {h}", r.system.as_str());
    }
    let tpr = |s: System| pass.rows.iter().find(|r| r.system == s).unwrap().counts.tpr().unwrap();
    assert!(tpr(System::Rgbd) > 0.85, "RGB-D TPR {}", tpr(System::Rgbd));
    assert!(tpr(System::Sflm) > 0.85, "SfLM TPR {}", tpr(System::Sflm));
    assert!(tpr(System::Ir) < 0.2, "4 spots of 1 cm cannot cover a 1.5 m wall");
    // The paper's protocol: the IR is scored on its receivers' rows, the LIDAR's samples stand
    // for their cells of the scan grid over the whole band.
    let geometry = evaluation_geometry(&rec).unwrap();
    let truth = exact_truth(&rec, geometry).unwrap();
    for (system, paper) in [
        (System::Ir, systems::ir_map(&rec, geometry, Protocol::Paper).unwrap()),
        (
            System::Lidar,
            systems::lidar_map(&rec, geometry, Protocol::Paper).unwrap(),
        ),
    ] {
        let c = match &paper.scored {
            Some(scored) => Confusion::compare_within(&paper.map, &truth, scored).unwrap(),
            None => Confusion::compare(&paper.map, &truth).unwrap(),
        };
        assert!(
            c.tpr().unwrap() > 0.3 && c.tpr().unwrap() > tpr(system),
            "{}: {c:?}",
            system.as_str()
        );
    }
    let (_, paper) = pass.paper_truth.unwrap();
    assert!(paper.accuracy().unwrap() > 0.85, "paper-style truth {paper:?}");
    assert!(pass.sflm.pairs > 0);
}

/// The green mask removes canopy cells over the magenta backdrop (the window fattening around
/// every leaf) and nothing the depth band missed: fewer false positives, no more true ones.
#[test]
fn green_mask_removes_false_positives_over_the_backdrop() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = lab_pass(tmp.path(), 0.8);
    let run = |green| {
        let options = BenchOptions {
            sflm: SflmOptions {
                green,
                ..SflmOptions::paper()
            },
            paper_truth: false,
            ..BenchOptions::default()
        };
        let pass = bench::evaluate(&rec, &options, &|_| {}).unwrap();
        pass.rows.iter().find(|r| r.system == System::Sflm).unwrap().counts
    };
    let plain = run(None);
    let green = run(Some(sflm_core::GreenMask::default()));
    assert!(
        green.fp * 2 < plain.fp,
        "FP {} with the mask, {} without",
        green.fp,
        plain.fp
    );
    assert!(green.tp <= plain.tp);
    assert!(green.accuracy().unwrap() > plain.accuracy().unwrap());
}

/// The IR barrier's TPR on its receivers' rows (the paper's protocol) over 2 m of the lab
/// bench passed at `speed_mps`, the camera shrunk and slowed (the IR does not use it).
fn ir_tpr_on_the_lab_bench(speed_mps: f64) -> f64 {
    let tmp = tempfile::tempdir().unwrap();
    let mut c = SimConfig::preset("lab").unwrap();
    c.length_m = 2.0;
    c.motion = MotionProfile::Constant { speed_mps };
    (c.camera.width_px, c.camera.height_px, c.camera.fps) = (64, 48, 2.0);
    (c.sensors.lidar.enabled, c.sensors.rgbd.enabled) = (false, false);
    write_recording(&c, tmp.path(), &mut |_, _| {}).unwrap();
    let rec = Recording::open(tmp.path()).unwrap();
    let geometry = evaluation_geometry(&rec).unwrap();
    let truth = exact_truth(&rec, geometry).unwrap();
    let ir = systems::ir_map(&rec, geometry, Protocol::Paper).unwrap();
    let c = Confusion::compare_within(&ir.map, &truth, ir.scored.as_ref().unwrap()).unwrap();
    assert_eq!(c.total(), 4 * geometry.width_px as u64, "one row a receiver");
    c.tpr().unwrap()
}

/// Paper §3.2: "a continuous description of the wall at a speed over about half a meter per
/// second is not possible". The default barrier's readings tile the row up to 0.45 m/s.
#[test]
fn ir_tpr_falls_with_speed_on_the_lab_bench() {
    let tpr: Vec<f64> = [0.1, 0.6, 1.5].into_iter().map(ir_tpr_on_the_lab_bench).collect();
    assert!(tpr[0] > 0.9, "{tpr:?}");
    assert!(tpr[1] < tpr[0] && tpr[2] < tpr[1] - 0.2, "{tpr:?}");
}
