//! Debug: per-pixel labels of one pair of a recording beside its truth.
use sflm_core::{CanopyEstimator, CanopyState, CanopyThreshold, GreenMask, LumaView, PixelLabel, SflmProfile};
use sflm_eval::Recording;

fn luma(img: &image::RgbImage) -> Vec<u8> {
    img.pixels()
        .map(|p| ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32 + 128) >> 8) as u8)
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let rec = Recording::open(std::path::Path::new(&args[1])).unwrap();
    let k: usize = args[2].parse().unwrap();
    let out = &args[3];
    let green = args.get(4).is_some_and(|s| s == "green");
    let meta = rec.meta();
    let (w, h) = (meta.camera.width_px, meta.camera.height_px);
    let mut profile = SflmProfile::standard();
    if green {
        profile.green = Some(GreenMask::default());
    }
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    let mut px = profile.pixel.unwrap();
    if let Some(v) = env("OPEN") {
        px.open_px = v as usize;
    }
    if let Some(v) = env("MARGIN") {
        px.margin = v as f32;
    }
    if let Some(v) = env("OCC") {
        px.occluded = v as f32;
    }
    if let Some(v) = env("RX") {
        px.radius_x = v as usize;
    }
    if let Some(v) = env("RY") {
        px.radius_y = v as usize;
    }
    if let Some(v) = env("TEX") {
        px.min_texture = v as f32;
    }
    profile.pixel = Some(px);
    if let Some(v) = env("EXG") {
        profile.green = Some(GreenMask {
            min_excess_green: v as i32,
            ..GreenMask::default()
        });
    }
    if env("NOSTAB").is_some() {
        profile.stabilise_px = None;
    }
    if env("FULL").is_some() {
        profile.refine = sflm_core::SflmProfile::full().refine;
    }
    let mut est = CanopyEstimator::new(profile, meta.scene.direction).unwrap();
    let th = CanopyThreshold::new(meta.scene.canopy_min_m, meta.scene.canopy_max_m).unwrap();
    let planner = est.planner(meta.camera.focal_px, th, w).unwrap();
    let traj = rec.trajectory();
    let plan = planner.plan(traj[k].speed_mps, 1.0 / meta.camera.fps).unwrap();
    let g = plan.gap_frames;
    let (fa, fb) = (rec.frame(k).unwrap(), rec.frame(k + g).unwrap());
    let (la, lb) = (luma(&fa), luma(&fb));
    let (a, b) = (LumaView::new(&la, w, h).unwrap(), LumaView::new(&lb, w, h).unwrap());
    est.match_pair(&a, &b, plan.search).unwrap();
    let base = traj[k + g].x_m - traj[k].x_m;
    est.classify(&a, &b, meta.camera.focal_px, base, th, Some(fa.as_raw()))
        .unwrap();
    println!(
        "search {:?} canopy px {:?}",
        plan.search,
        th.shift_band_px(meta.camera.focal_px, base)
    );
    let (labels, x0, bw, lh) = est.labels().unwrap();
    let truth = image::open(std::path::Path::new(&args[1]).join(format!("gt/{k:05}.png")))
        .unwrap()
        .to_luma8();
    let canopy = est.canopy();
    let geo = *canopy.geometry();
    let mut img = image::RgbImage::new(bw as u32 * 4, lh as u32);
    let (mut tp, mut fp, mut tn, mut fn_) = (0u64, 0u64, 0u64, 0u64);
    for y in 0..lh {
        for i in 0..bw {
            let x = x0 + i;
            img.put_pixel(i as u32, y as u32, *fa.get_pixel(x as u32, y as u32));
            let l = match labels[y * bw + i] {
                PixelLabel::Canopy => [255, 255, 255],
                PixelLabel::Clear => [0, 0, 0],
                PixelLabel::FromCell => [128, 128, 128],
            };
            img.put_pixel((bw + i) as u32, y as u32, image::Rgb(l));
            let t = truth.get_pixel(x as u32, y as u32)[0];
            img.put_pixel((2 * bw + i) as u32, y as u32, image::Rgb([t, t, t]));
            let col =
                (((x as f32 + 0.5 - geo.first_x_px) / geo.pitch_x_px).round().max(0.0) as usize).min(geo.cols - 1);
            let row =
                (((y as f32 + 0.5 - geo.first_y_px) / geo.pitch_y_px).round().max(0.0) as usize).min(geo.rows - 1);
            let on = canopy.state(col, row) == CanopyState::Canopy;
            match (on, t > 0) {
                (true, true) => tp += 1,
                (true, false) => fp += 1,
                (false, false) => tn += 1,
                (false, true) => fn_ += 1,
            }
            let c = if canopy.state(col, row) == CanopyState::Canopy {
                if t > 0 { [0, 200, 0] } else { [220, 0, 0] }
            } else if t > 0 {
                [0, 0, 220]
            } else {
                [40, 40, 40]
            };
            img.put_pixel((3 * bw + i) as u32, y as u32, image::Rgb(c));
        }
    }
    img.save(out).unwrap();
    let n = (tp + fp + tn + fn_) as f64;
    println!(
        "k {k} tpr {:.3} fpr {:.3} acc {:.3} corr {:?}",
        tp as f64 / (tp + fn_) as f64,
        fp as f64 / (fp + tn) as f64,
        (tp + tn) as f64 / n,
        est.correction()
    );
}
