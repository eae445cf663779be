//! The tables, the error maps and the plot, checked on known inputs.

use super::*;
use crate::{WallGeometry, WallMap};

/// Rows shaped like the paper's: IR and LIDAR lose accuracy with speed.
pub(crate) fn sample_rows() -> Vec<TableRow> {
    let mut rows = Vec::new();
    for (i, &speed) in [0.1, 0.6, 1.0, 2.0, 3.0].iter().enumerate() {
        for system in System::ALL {
            let loss = match system {
                System::Ir => 40 * i as u64,
                System::Lidar => 25 * i as u64,
                _ => 2 * i as u64,
            };
            rows.push(TableRow {
                system,
                speed_mps: speed,
                vertical_res: [4.0, 80.0, 600.0, 160.0][system as usize],
                horizontal_res_per_m: 35.0 / speed,
                counts: Confusion {
                    tp: 800 - loss,
                    fp: 100 + loss / 2,
                    tn: 900 - loss / 2,
                    fn_: 200 + loss,
                },
                protocol: Protocol::Paper,
            });
        }
    }
    rows
}

#[test]
fn csv_columns_are_what_they_say() {
    let mut rows = sample_rows();
    rows.push(TableRow {
        system: System::Sflm,
        speed_mps: 0.25,
        vertical_res: 160.0,
        horizontal_res_per_m: 100.0,
        counts: Confusion::default(),
        protocol: Protocol::Footprint,
    });
    let csv = csv_string(&rows);
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("system,speed_mps,vertical_res,horizontal_res_per_m,tp,fp,tn,fn,tpr,fpr,acc,protocol")
    );
    let header: Vec<&str> = CSV_HEADER.split(',').collect();
    let col = |name| header.iter().position(|&h| h == name).unwrap();
    let parsed: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(parsed.len(), rows.len());
    for (f, r) in parsed.iter().zip(&rows) {
        assert_eq!(f.len(), header.len());
        assert_eq!(System::from_name(f[col("system")]), Some(r.system));
        assert_eq!(f[col("speed_mps")].parse::<f64>().unwrap(), r.speed_mps);
        assert_eq!(f[col("vertical_res")].parse::<f64>().unwrap(), r.vertical_res);
        assert_eq!(
            f[col("horizontal_res_per_m")].parse::<f64>().unwrap(),
            r.horizontal_res_per_m
        );
        let n = |name| f[col(name)].parse::<u64>().unwrap();
        let c = Confusion {
            tp: n("tp"),
            fp: n("fp"),
            tn: n("tn"),
            fn_: n("fn"),
        };
        assert_eq!(c, r.counts);
        assert_eq!(Protocol::from_name(f[col("protocol")]), Some(r.protocol));
        for (name, want) in [("tpr", c.tpr()), ("fpr", c.fpr()), ("acc", c.accuracy())] {
            let got = f[col(name)];
            match want {
                Some(v) => {
                    let g: f64 = got.parse().unwrap();
                    assert!((0.0..=1.0).contains(&g), "{name} is a fraction: {g}");
                    assert!((g - v).abs() < 1e-6, "{name}: {g} vs {v}");
                }
                None => assert_eq!(got, "", "undefined {name} is an empty field"),
            }
        }
    }
    assert!(
        ["ir", "lidar", "rgbd", "sflm"]
            .iter()
            .all(|n| csv.contains(&format!("\n{n},")))
    );
}

#[test]
fn markdown_puts_the_papers_numbers_beside_ours() {
    let md = markdown(&sample_rows());
    let line = md.lines().find(|l| l.starts_with("| IR barrier | 0.6 ")).unwrap();
    assert!(line.contains("| 60 lines/m | 56% | 25% | 68% |"), "{line}");
    let line = md.lines().find(|l| l.starts_with("| SfLM | 0.1 ")).unwrap();
    assert!(line.contains("| 83% | 19% | 82% |"), "{line}");
    let line = md.lines().find(|l| l.starts_with("| RGB-D | 3 ")).unwrap();
    assert!(line.ends_with("| — | — | — | — | — |"), "{line}");
    // Ours: IR at 0.1 m/s is tp 800 fn 200 → 80.0 %.
    let line = md.lines().find(|l| l.starts_with("| IR barrier | 0.1 ")).unwrap();
    assert!(line.contains("| 80.0% |"), "{line}");
    assert!(
        md.contains("\nProtocol paper: each IR and LIDAR sample covers its cell"),
        "{md}"
    );
    assert!(!md.contains("Protocol footprint"), "only the rows' protocol: {md}");
    let columns = md.lines().next().unwrap().matches('|').count();
    assert!(
        md.lines()
            .take_while(|l| l.starts_with('|'))
            .all(|l| l.matches('|').count() == columns)
    );
}

#[test]
fn paper_table_is_the_published_one() {
    assert_eq!(PAPER_TABLE.len(), 8);
    let p = paper_row(System::Lidar, 0.6).unwrap();
    assert_eq!(
        (p.tpr_pct, p.fpr_pct, p.acc_pct, p.horizontal_res),
        (79, 29, 74, "8 lines/m")
    );
    assert_eq!(paper_row(System::Rgbd, 0.1).unwrap().acc_pct, 85);
    assert!(paper_row(System::Sflm, 3.0).is_none());
}

#[test]
fn error_map_colours_known_pixels() {
    let g = WallGeometry::new(4, 2, 0.0, 0.0, 0.01).unwrap();
    let truth = WallMap::from_leaves(g, vec![true, true, false, false, true, false, true, false]).unwrap();
    let est = WallMap::from_leaves(g, vec![true, false, true, false, false, false, true, true]).unwrap();
    let img = error_map(&est, &truth).unwrap();
    let want = [
        COLOUR_TP, COLOUR_FN, COLOUR_FP, COLOUR_TN, COLOUR_FN, COLOUR_TN, COLOUR_TP, COLOUR_FP,
    ];
    for (i, w) in want.iter().enumerate() {
        assert_eq!(&img.get_pixel(i as u32 % 4, i as u32 / 4).0, w, "pixel {i}");
    }
    // Through a PNG file and back.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("errors.png");
    save_png(&img, &path).unwrap();
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!(back, img);
    let other = WallMap::new(WallGeometry::new(3, 2, 0.0, 0.0, 0.01).unwrap());
    assert!(matches!(
        error_map(&other, &truth),
        Err(EvalError::GeometryMismatch { .. })
    ));
}

#[test]
fn error_map_within_colours_the_unscored_cells_apart() {
    let g = WallGeometry::new(4, 2, 0.0, 0.0, 0.01).unwrap();
    let truth = WallMap::from_leaves(g, vec![true, true, false, false, true, false, true, false]).unwrap();
    let est = WallMap::from_leaves(g, vec![true, false, true, false, false, false, true, true]).unwrap();
    // Only the top row is scored.
    let scored = WallMap::from_leaves(g, vec![true, true, true, true, false, false, false, false]).unwrap();
    let img = error_map_within(&est, &truth, Some(&scored)).unwrap();
    let want = [COLOUR_TP, COLOUR_FN, COLOUR_FP, COLOUR_TN];
    for (i, w) in want.iter().chain([COLOUR_UNSCORED; 4].iter()).enumerate() {
        assert_eq!(&img.get_pixel(i as u32 % 4, i as u32 / 4).0, w, "pixel {i}");
    }
    assert_eq!(
        error_map_within(&est, &truth, None).unwrap(),
        error_map(&est, &truth).unwrap()
    );
    let fig = error_map_figure(&est, &truth, Some(&scored), "top row scored").unwrap();
    assert!(fig.pixels().any(|p| p.0 == COLOUR_UNSCORED));
    let other = WallMap::new(WallGeometry::new(3, 2, 0.0, 0.0, 0.01).unwrap());
    assert!(matches!(
        error_map_within(&est, &truth, Some(&other)),
        Err(EvalError::GeometryMismatch { .. })
    ));
}

#[test]
fn error_map_figures_hold_the_map_and_a_legend_of_every_colour() {
    // A 60 × 20 wall: leaf in the left half of the truth, the estimate shifted 10 px right.
    let g = WallGeometry::new(60, 20, 1.0, 0.5, 0.01).unwrap();
    let half = |shift: usize| (0..60 * 20).map(move |i| (shift..30 + shift).contains(&(i % 60)));
    let truth = WallMap::from_leaves(g, half(0).collect()).unwrap();
    let est = WallMap::from_leaves(g, half(10).collect()).unwrap();
    let img = error_map_figure(&est, &truth, None, "a title").unwrap();
    // Enlarged to 900 px (15 × 60): each of the four classes covers its share of the map,
    // and its colour is also in the legend's swatch.
    assert!(img.width() >= 900 && img.height() > 300, "{:?}", img.dimensions());
    let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
    // A legend swatch is 28 × 14 px at this size.
    let cell = 15 * 15;
    for (colour, columns) in [(COLOUR_TP, 20), (COLOUR_FP, 10), (COLOUR_FN, 10)] {
        let n = count(colour);
        let want = columns * 20 * cell;
        assert!(
            n >= want && n <= want + 28 * 14,
            "{colour:?}: {n} pixels, {want} in the map"
        );
    }
    assert!(count(COLOUR_TN) > 20 * 20 * cell);
    let other = WallMap::new(WallGeometry::new(3, 2, 0.0, 0.0, 0.01).unwrap());
    assert!(matches!(
        error_map_figure(&other, &truth, None, "mismatch"),
        Err(EvalError::GeometryMismatch { .. })
    ));
}

#[test]
fn plot_renders_a_non_empty_png_of_the_requested_size() {
    let img = accuracy_plot(&sample_rows(), "sample rows", 800, 500).unwrap();
    assert_eq!(img.dimensions(), (800, 500));
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(non_white > 5_000, "{non_white} drawn pixels");
    // Every system's colour is on the plot.
    for s in System::ALL {
        let RGBColor(r, g, b) = s.colour();
        assert!(img.pixels().any(|p| p.0 == [r, g, b]), "{}", s.label());
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("accuracy.png");
    write_accuracy_plot(&path, &sample_rows(), "sample rows", 640, 400).unwrap();
    assert_eq!(image::open(&path).unwrap().to_rgb8().dimensions(), (640, 400));
    assert!(
        accuracy_plot(&[], "no rows", 640, 400).is_ok(),
        "no rows: axes and the paper's points"
    );
    assert!(matches!(
        accuracy_plot(&sample_rows(), "sample rows", 10, 400),
        Err(EvalError::Parameter(sflm_core::OutOfRange { .. }))
    ));
}

#[test]
fn unwritable_paths_name_the_file() {
    let e = write_csv(Path::new("/nonexistent-dir/table.csv"), &sample_rows()).unwrap_err();
    assert!(e.to_string().contains("/nonexistent-dir/table.csv"), "{e}");
}

/// Renders the sample plot and error map to `$SFLM_EVAL_SAMPLES` (a directory), to look at.
#[test]
fn render_samples_when_asked() {
    let Some(dir) = std::env::var_os("SFLM_EVAL_SAMPLES") else {
        return;
    };
    let dir = Path::new(&dir);
    write_accuracy_plot(
        &dir.join("accuracy.png"),
        &sample_rows(),
        "sample rows, lab preset, SfLM paper profile",
        900,
        560,
    )
    .unwrap();
    let g = WallGeometry::covering(0.0, 3.0, 0.0, 1.5, 0.01).unwrap();
    let blob = |cx: f64, cy: f64, r: f64| {
        let mut m = WallMap::new(g);
        for row in 0..g.height_px {
            for col in 0..g.width_px {
                let (x, y) = g.centre_m(col, row);
                let wave = 0.05 * (x * 9.0).sin();
                m.set(col, row, ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() < r + wave);
            }
        }
        m
    };
    let truth = blob(1.5, 0.8, 0.6);
    let est = blob(1.55, 0.75, 0.6);
    save_png(&error_map(&est, &truth).unwrap(), &dir.join("errors.png")).unwrap();
    write_error_map_figure(
        &dir.join("errors_figure.png"),
        &est,
        &truth,
        None,
        "SfLM error map: sample blob, 0.6 m/s",
    )
    .unwrap();
}
