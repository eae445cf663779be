//! The spray report as CSV ([`CSV_HEADER`]), JSON and a text table.

use std::fmt::Write as _;

use super::{Alignment, NozzleScore, SprayReport, SprayScore, WallSchedule};

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.1}", 100.0 * v))
}

fn cm(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.2}", 100.0 * v))
}

/// Header of [`csv_string`].
pub const CSV_HEADER: &str =
    "controller,nozzle,bottom_m,top_m,length_m,open_m,wasted_m,leaf_m2,missed_m2,missed_pct,wasted_pct,saving_pct";

/// The scores as CSV ([`CSV_HEADER`]): one row per controller (`sflm`, `sflm_planned`,
/// `oracle`, `footprint_oracle`, `depth_oracle`) and nozzle (1 the lowest), then `all` for the
/// boom; an undefined percentage is empty.
pub fn csv_string(report: &SprayReport) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    let p = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{:.3}", 100.0 * v));
    for (name, s) in [
        ("sflm", &report.sflm),
        ("sflm_planned", &report.sflm_planned),
        ("oracle", &report.oracle_score),
        ("footprint_oracle", &report.footprint_score),
        ("depth_oracle", &report.depth_oracle_score),
    ] {
        let all = s.overall();
        let (lo, hi) = (
            report.bands_m.first().map_or(0.0, |b| b.0),
            report.bands_m.last().map_or(0.0, |b| b.1),
        );
        let rows = s
            .nozzles
            .iter()
            .enumerate()
            .map(|(i, n)| {
                (
                    (i + 1).to_string(),
                    report.bands_m.get(i).copied().unwrap_or_default(),
                    n,
                )
            })
            .chain(std::iter::once(("all".to_string(), (lo, hi), &all)));
        for (nozzle, (b, t), n) in rows {
            let _ = writeln!(
                out,
                "{name},{nozzle},{b:.4},{t:.4},{:.4},{:.4},{:.4},{:.6},{:.6},{},{},{}",
                n.length_m,
                n.open_m,
                n.wasted_m,
                n.leaf_m2,
                n.missed_m2,
                p(n.missed()),
                p(n.wasted()),
                p(n.saving())
            );
        }
    }
    out
}

fn alignment_json(a: &Alignment) -> serde_json::Value {
    serde_json::json!({
        "edges": a.edges,
        "unmatched": a.unmatched,
        "median_m": a.median_m,
        "max_m": a.max_m,
        "mean_signed_m": a.mean_signed_m,
    })
}

fn score_json(s: &SprayScore) -> serde_json::Value {
    let one = |n: &NozzleScore| {
        serde_json::json!({
            "length_m": n.length_m,
            "open_m": n.open_m,
            "wasted_m": n.wasted_m,
            "leaf_m2": n.leaf_m2,
            "missed_m2": n.missed_m2,
            "missed": n.missed(),
            "wasted": n.wasted(),
            "saving": n.saving(),
        })
    };
    serde_json::json!({
        "overall": one(&s.overall()),
        "nozzles": s.nozzles.iter().map(one).collect::<Vec<_>>(),
    })
}

fn schedule_json(s: &WallSchedule) -> serde_json::Value {
    (0..s.len())
        .map(|n| s.edges(n).iter().map(|e| [e.x_m, e.value as f64]).collect::<Vec<_>>())
        .collect::<Vec<_>>()
        .into()
}

/// The report as JSON: the pass, the scores (fractions `0 ..= 1`, `null` when undefined), the
/// alignments (metres) and the four schedules (per nozzle, `[x_m, value]` edges).
pub fn to_json(report: &SprayReport) -> serde_json::Value {
    let c = &report.config;
    serde_json::json!({
        "schedules": {
            "applied": schedule_json(&report.applied),
            "planned": schedule_json(&report.planned),
            "oracle": schedule_json(&report.oracle),
            "depth_oracle": schedule_json(&report.depth_oracle),
        },
        "stretch_m": [report.stretch_m.0, report.stretch_m.1],
        "frames": report.frames,
        "steps": report.steps,
        "duration_s": report.duration_s,
        "travelled_m": report.travelled_m,
        "max_speed_mps": report.max_speed_mps,
        "counters": {
            "frames": report.counters.frames,
            "matched": report.counters.matched,
            "below_min_speed": report.counters.below_min_speed,
            "no_pair": report.counters.no_pair,
            "no_overlap": report.counters.no_overlap,
        },
        "zones_m": report.bands_m.iter().map(|b| [b.0, b.1]).collect::<Vec<_>>(),
        "decision": {
            "on_pct": c.decision.on_pct,
            "off_pct": c.decision.off_pct,
            "min_on_m": c.decision.min_on_m,
            "min_off_m": c.decision.min_off_m,
            "margin_before_m": c.decision.margin_before_m,
            "margin_after_m": c.decision.margin_after_m,
        },
        "delay": {
            "offset_m": c.delay.offset_m,
            "open_latency_s": c.delay.open_latency_s,
            "close_latency_s": c.delay.close_latency_s,
        },
        "sflm": score_json(&report.sflm),
        "sflm_planned": score_json(&report.sflm_planned),
        "oracle": score_json(&report.oracle_score),
        "depth_oracle": score_json(&report.depth_oracle_score),
        "band_width_m": report.band_width_m,
        "footprint_oracle": score_json(&report.footprint_score),
        "alignment": alignment_json(&report.alignment),
        "oracle_alignment": alignment_json(&report.oracle_alignment),
    })
}

/// The report as a text table: per nozzle (the highest first, as on the boom) missed, wasted
/// and saving for SfLM, the oracle and the depth oracle, the boom, and the alignment of the
/// valves' edges.
pub fn table(report: &SprayReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "nozzle  zone (m)      | SfLM missed %  wasted %  saving % | oracle missed %  wasted %  saving % \
         | depth oracle missed %  wasted %  saving %"
    );
    // One line a nozzle, the top one first, then the whole boom (the zone column blank).
    let overall = [
        report.sflm.overall(),
        report.oracle_score.overall(),
        report.depth_oracle_score.overall(),
    ];
    let rows = (report.sflm.nozzles.iter().copied())
        .zip(report.oracle_score.nozzles.iter().copied())
        .zip(report.depth_oracle_score.nozzles.iter().copied())
        .map(|((s, o), d)| [s, o, d])
        .enumerate()
        .rev()
        .map(|(i, scores)| {
            let (b, t) = report.bands_m.get(i).copied().unwrap_or_default();
            (format!("{:>6}  {b:.2}..{t:.2}    ", i + 1), scores)
        })
        .chain(std::iter::once(("   all                ".to_string(), overall)));
    for (zone, [s, o, d]) in rows {
        let _ = writeln!(
            out,
            "{zone}| {:>13} {:>9} {:>9} | {:>15} {:>9} {:>9} | {:>21} {:>9} {:>9}",
            pct(s.missed()),
            pct(s.wasted()),
            pct(s.saving()),
            pct(o.missed()),
            pct(o.wasted()),
            pct(o.saving()),
            pct(d.missed()),
            pct(d.wasted()),
            pct(d.saving())
        );
    }
    let f = report.footprint_score.overall();
    let _ = writeln!(
        out,
        "oracle over the camera band ({:.2} m of wall) at the matched frames: missed {} %, wasted {} %, saving {} %",
        report.band_width_m,
        pct(f.missed()),
        pct(f.wasted()),
        pct(f.saving())
    );
    let a = &report.alignment;
    let _ = writeln!(
        out,
        "valve edges against the controller's plan: {} edges ({} unmatched), |error| median {} cm, max {} cm, mean signed {} cm",
        a.edges,
        a.unmatched,
        cm(a.median_m),
        cm(a.max_m),
        cm(a.mean_signed_m)
    );
    out
}
