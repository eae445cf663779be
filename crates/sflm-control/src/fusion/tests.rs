//! The fusion's unit tests: each rule on hand-made readings.

use super::*;

fn reading(sensor: usize, t_s: f64, speed: Option<f64>, odo: Option<f64>) -> SensorMessage {
    SensorMessage {
        sensor,
        t_s,
        event: SensorEvent::Reading(SpeedReading {
            t_s,
            speed_mps: speed,
            odometer_m: odo,
            fix: None,
        }),
    }
}

fn fusion(sensors: Vec<SensorConfig>) -> SpeedFusion {
    SpeedFusion::new(FusionConfig::default(), sensors, None).unwrap()
}

fn kinds(f: &mut SpeedFusion) -> Vec<(Option<usize>, FusionEventKind)> {
    f.drain_events().into_iter().map(|e| (e.sensor, e.kind)).collect()
}

/// Encoder (sensor 0) at `v_enc(t)` integrated, GPS (sensor 1) at the true `v(t)`, every
/// 10 ms and 200 ms; asks every 20 ms; returns the fused odometer at the end.
fn drive(
    f: &mut SpeedFusion,
    t_end: f64,
    v: &dyn Fn(f64) -> f64,
    v_enc: &dyn Fn(f64) -> f64,
    mut each: impl FnMut(f64, &SpeedSample, &SpeedFusion),
) -> f64 {
    let (mut enc, mut k, mut last) = (0.0, 0, 0.0);
    while (k as f64) * 0.01 <= t_end + 1e-9 {
        let t = k as f64 * 0.01;
        if k > 0 {
            enc += 0.01 * v_enc(t - 0.005);
        }
        f.push(reading(0, t, Some(v_enc(t)), Some(enc)));
        if k % 20 == 0 {
            f.push(reading(1, t, Some(v(t)), None));
        }
        if k % 2 == 0 {
            let s = f.at(t).unwrap();
            each(t, &s, f);
            last = s.odometer_m;
        }
        k += 1;
    }
    last
}

#[test]
fn an_encoder_alone_gives_its_increments_and_extrapolates_boundedly() {
    let mut f = fusion(vec![SensorConfig::encoder("enc")]);
    f.push(reading(0, 0.0, Some(2.0), Some(10.0)));
    f.push(reading(0, 0.1, Some(2.0), Some(10.2)));
    assert_eq!(f.at(0.0).unwrap().odometer_m, 0.0);
    assert!((f.at(0.1).unwrap().odometer_m - 0.2).abs() < 1e-12);
    // Between readings at the last speed, at most for the timeout (0.5 s) …
    assert!((f.at(0.3).unwrap().odometer_m - 0.6).abs() < 1e-12);
    // … and a reading that shows it overshot holds the odometer, never takes it back.
    f.push(reading(0, 0.35, Some(0.0), Some(10.5)));
    let s = f.at(0.4).unwrap();
    assert!((s.odometer_m - 0.6).abs() < 1e-12 && s.speed_mps == 0.0, "{s:?}");
    assert!((f.at(0.5).unwrap().odometer_m - 0.6).abs() < 1e-12);
    // A time before the last one is answered with the last sample.
    assert!((f.at(0.1).unwrap().odometer_m - 0.6).abs() < 1e-12);
    assert_eq!(f.active(), ActiveSource::Encoder(0));
}

#[test]
fn a_silent_sensor_drops_out_and_no_sensor_is_no_speed() {
    let mut f = fusion(vec![SensorConfig::encoder("enc")]);
    let e = f.at(0.0).unwrap_err();
    assert!(e.downcast_ref::<NoSpeed>().is_some(), "{e}");
    assert!(e.to_string().contains("no reading yet"), "{e}");
    f.push(reading(0, 0.0, Some(1.0), Some(0.0)));
    f.at(0.0).unwrap();
    let e = f.at(0.6).unwrap_err();
    assert!(e.to_string().contains("silent beyond its timeout"), "{e}");
    let ev = kinds(&mut f);
    assert!(ev.contains(&(Some(0), FusionEventKind::Dropped)), "{ev:?}");
    f.push(reading(0, 0.7, Some(1.0), Some(0.7)));
    let s = f.at(0.7).unwrap();
    // Back, and the encoder's own odometer covers the silence.
    assert!((s.odometer_m - 0.7).abs() < 1e-9, "{s:?}");
    assert!(kinds(&mut f).contains(&(Some(0), FusionEventKind::Restored)));
}

#[test]
fn messages_wait_for_their_time_and_come_through_the_channel() {
    let (tx, rx) = std::sync::mpsc::channel();
    let mut f = SpeedFusion::new(FusionConfig::default(), vec![SensorConfig::encoder("enc")], Some(rx)).unwrap();
    tx.send(reading(0, 0.0, Some(1.0), Some(0.0))).unwrap();
    tx.send(reading(0, 1.0, Some(1.0), Some(1.0))).unwrap();
    // The second is not applied at 0.5 s: the fusion does not know the future.
    assert!((f.at(0.5).unwrap().odometer_m - 0.0).abs() < 1e-12);
    assert_eq!(f.counters(0).unwrap().readings, 1);
    assert!((f.at(1.0).unwrap().odometer_m - 0.5).abs() < 1e-12);
}

#[test]
fn a_gps_alone_integrates_its_speed_shifted_by_its_latency() {
    let mut gps = SensorConfig::gps("gps");
    gps.latency_s = 0.2;
    let mut f = fusion(vec![gps]);
    for k in 0..=10 {
        f.push(reading(0, 0.2 + k as f64 * 0.2, Some(1.5), None));
    }
    f.at(0.2).unwrap();
    let s = f.at(2.2).unwrap();
    assert!(
        (s.odometer_m - 3.0).abs() < 1e-9 && (s.speed_mps - 1.5).abs() < 1e-9,
        "{s:?}"
    );
    assert_eq!(f.active(), ActiveSource::Reference);
    // The reading stamped 0.2 s described 0.0 s.
    assert_eq!(f.sensors[0].last.map(|l| l.0), Some(2.0));
}

#[test]
fn of_three_sensors_the_one_that_disagrees_is_outvoted() {
    let mut f = fusion(vec![
        SensorConfig::encoder("enc"),
        SensorConfig::gps("gps"),
        SensorConfig::optical("cam"),
    ]);
    for k in 0..=300 {
        let t = k as f64 * 0.01;
        f.push(reading(0, t, Some(2.0), Some(2.0 * t)));
        if k % 20 == 0 {
            f.push(reading(1, t, Some(2.0), None));
        }
        if k % 5 == 0 {
            f.push(reading(2, t, Some(if t > 1.0 { 2.6 } else { 2.0 }), None));
        }
        let s = f.at(t).unwrap();
        assert!((s.odometer_m - 2.0 * t).abs() < 1e-9);
    }
    let ev = kinds(&mut f);
    assert!(
        ev.iter()
            .any(|e| e.0 == Some(2) && matches!(e.1, FusionEventKind::OutVoted { .. })),
        "{ev:?}"
    );
    assert!(f.status(2).unwrap().outvoted && !f.status(0).unwrap().outvoted);
    assert_eq!(f.counters(2).unwrap().outvoted, 1);
    assert!(f.counters(2).unwrap().gated >= 1);
}

#[test]
fn an_encoder_step_is_slip_and_the_gps_carries_the_odometer_until_it_ends() {
    let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
    let mut gps = SensorConfig::gps("gps");
    gps.latency_s = 0.0;
    f.sensors[1].config = gps;
    let slip = |t: f64| if (2.0..4.0).contains(&t) { 1.15 } else { 1.0 };
    let mut slipping_seen = false;
    let odo = drive(&mut f, 6.0, &|_| 2.0, &|t| 2.0 * slip(t), |t, s, f| {
        if (2.3..3.9).contains(&t) {
            slipping_seen |= f.status(0).unwrap().slipping;
            assert_eq!(f.active(), ActiveSource::Reference, "t {t}");
        }
        assert!((s.odometer_m - 2.0 * t).abs() < 0.02, "t {t}: {s:?}");
    });
    assert!(slipping_seen);
    assert!((odo - 12.0).abs() < 0.02, "{odo}");
    let ev = kinds(&mut f);
    let slip_begins = ev
        .iter()
        .filter(|e| matches!(e.1, FusionEventKind::SlipBegins { .. }))
        .count();
    assert_eq!(slip_begins, 1, "{ev:?}");
    assert!(ev.contains(&(Some(0), FusionEventKind::SlipEnds)), "{ev:?}");
    assert_eq!(f.active(), ActiveSource::Encoder(0));
}

#[test]
fn a_slip_too_small_for_the_gate_is_caught_against_the_gps() {
    // 12 % at 1 m/s is 0.12 m/s: inside the gate (0.08 + 0.05 + the filter's spread),
    // beyond the slip test (0.05 + 5 %).
    let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
    f.sensors[1].config.latency_s = 0.0;
    let mut first = None;
    drive(
        &mut f,
        5.0,
        &|_| 1.0,
        &|t| if t >= 2.0 { 1.12 } else { 1.0 },
        |t, _, f| {
            if first.is_none() && f.status(0).unwrap().slipping {
                first = Some(t);
            }
        },
    );
    // The smoothed excess needs about five fixes to pass 0.10 m/s, then slip_confirm_s.
    let t = first.expect("slip flagged");
    assert!((2.0..4.5).contains(&t), "{t}");
    assert_eq!(f.counters(0).unwrap().slips, 1);
}

#[test]
fn the_encoder_scale_follows_the_gps_slowly_and_within_bounds() {
    let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
    f.sensors[1].config.latency_s = 0.0;
    // A wrong ticks_per_m: the encoder reads 4 % short; within the gate and the slip test.
    drive(&mut f, 120.0, &|_| 2.0, &|_| 1.92, |_, _, _| {});
    let scale = f.status(0).unwrap().scale;
    assert!((scale - 2.0 / 1.92).abs() < 0.005, "{scale}");
    // Learnt slowly: after 1 s it has moved less than a fifth of the way.
    let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
    f.sensors[1].config.latency_s = 0.0;
    drive(&mut f, 1.0, &|_| 2.0, &|_| 1.92, |_, _, _| {});
    assert!(f.status(0).unwrap().scale < 1.0 + 0.2 * (2.0 / 1.92 - 1.0));
    // Bounded: never beyond scale_max, whatever the GPS says.
    let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
    f.sensors[1].config.latency_s = 0.0;
    f.config.tolerance_rel = 1.0;
    f.config.slip_rel = 1.0;
    drive(&mut f, 200.0, &|_| 2.0, &|_| 1.0, |_, _, _| {});
    assert!(f.status(0).unwrap().scale <= 1.25 + 1e-12);
}

#[test]
fn backend_events_are_counted_and_a_lost_device_drops_at_once() {
    let mut f = fusion(vec![SensorConfig::encoder("enc")]);
    f.push(reading(0, 0.0, Some(1.0), Some(0.0)));
    f.at(0.0).unwrap();
    let ev = |event| SensorMessage {
        sensor: 0,
        t_s: 0.05,
        event,
    };
    f.push(ev(SensorEvent::Rejected {
        reason: "bad edge".into(),
    }));
    f.push(ev(SensorEvent::Lost {
        reason: "chip gone".into(),
    }));
    assert!(f.at(0.1).is_err());
    f.push(SensorMessage {
        sensor: 0,
        t_s: 0.2,
        event: SensorEvent::Restored,
    });
    f.push(reading(0, 0.2, Some(1.0), Some(0.2)));
    assert!(f.at(0.2).is_ok());
    let c = f.counters(0).unwrap();
    assert_eq!((c.rejected, c.lost, c.restored, c.readings), (1, 1, 1, 2));
    let log = f.drain_events();
    let text: Vec<&str> = log.iter().map(|e| e.text.as_str()).collect();
    assert!(
        text.contains(&"t = 0.050 s: encoder \"enc\" input rejected: bad edge"),
        "{text:?}"
    );
    assert!(text.iter().any(|t| t.contains("device lost: chip gone")), "{text:?}");
    assert!(log.iter().any(|e| e.kind == FusionEventKind::Dropped));
}

#[test]
fn bad_readings_are_dropped_and_counted() {
    let mut f = fusion(vec![SensorConfig::encoder("enc")]);
    f.push(reading(0, 0.1, Some(1.0), Some(1.0)));
    f.push(reading(0, 0.05, Some(1.0), Some(1.1)));
    f.push(reading(0, 0.15, Some(1.0), Some(0.5)));
    f.push(reading(0, 0.16, Some(f64::NAN), Some(1.2)));
    f.push(reading(0, 0.2, Some(-3.0), Some(1.1)));
    let s = f.at(0.2).unwrap();
    assert_eq!(f.counters(0).unwrap().bad, 3);
    // A negative speed reads as zero.
    assert_eq!(s.speed_mps, 0.0);
}

#[test]
fn when_every_sensor_disagrees_with_the_filter_it_restarts() {
    let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::gps("gps")]);
    f.sensors[1].config.latency_s = 0.0;
    // Both step to 3 m/s together: beyond the bound, so the GPS is refused; the encoder, which
    // the bound does not judge (it counts the wheel), is then alone and restarts the filter at
    // its next reading; the GPS agrees again. No speed only for the tick in between.
    let (v, mut none) = (|t: f64| if t < 1.0 { 1.0 } else { 3.0 }, Vec::new());
    let (mut enc, mut k) = (0.0, 0);
    while k as f64 * 0.01 <= 4.0 + 1e-9 {
        let t = k as f64 * 0.01;
        if k > 0 {
            enc += 0.01 * v(t - 0.005);
        }
        f.push(reading(0, t, Some(v(t)), Some(enc)));
        if k % 20 == 0 {
            f.push(reading(1, t, Some(v(t)), None));
        }
        if f.at(t).is_err() {
            none.push(t);
        }
        k += 1;
    }
    let ev = kinds(&mut f);
    assert!(
        ev.iter().any(|e| matches!(e.1, FusionEventKind::ReferenceReset { .. })),
        "{ev:?}"
    );
    assert!(
        ev.iter()
            .any(|e| e == &(Some(1), FusionEventKind::BackWithinBound { speed_mps: 3.0 })),
        "{ev:?}"
    );
    assert_eq!(none, [1.0]);
    assert_eq!(f.active(), ActiveSource::Encoder(0));
    assert!((f.reference_mps().unwrap() - 3.0).abs() < 0.05);
}

/// A deterministic noise in `-a ..= a` for reading `k`.
fn noise(k: u64, a: f64) -> f64 {
    let x = k
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407)
        >> 11;
    (x as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * a
}

/// A lone GPS (no latency, `hz` readings a second) saying `said(t)`, asked every 20 ms up to
/// `t_end`: each answer (`None` for no speed) with its time.
fn lone_gps(
    cfg: FusionConfig,
    hz: f64,
    t_end: f64,
    said: &dyn Fn(f64) -> f64,
) -> (SpeedFusion, Vec<(f64, Option<SpeedSample>)>) {
    let mut gps = SensorConfig::gps("gps");
    gps.latency_s = 0.0;
    let mut f = SpeedFusion::new(cfg, vec![gps], None).unwrap();
    let (mut next, mut k, mut out) = (0.0, 0, Vec::new());
    let mut n = 0;
    while (k as f64) * 0.02 <= t_end + 1e-9 {
        let t = k as f64 * 0.02;
        while next <= t + 1e-9 {
            f.push(reading(0, next, Some(said(next)), None));
            n += 1;
            next = n as f64 / hz;
        }
        out.push((t, f.at(t).ok()));
        k += 1;
    }
    (f, out)
}

#[test]
fn lone_gps_jump_beyond_the_acceleration_bound_is_never_adopted() {
    // The hostile test: a lone GPS at 2 m/s jumps to a plausible 8 m/s and stays there for
    // 20 s, then comes back to 2 m/s.
    let said = |t: f64| if (5.0..25.0).contains(&t) { 8.0 } else { 2.0 };
    let (mut f, out) = lone_gps(FusionConfig::default(), 5.0, 28.0, &said);
    for (t, s) in &out {
        match s {
            Some(s) => {
                assert!(s.speed_mps < 2.3, "t {t}: {s:?}");
                assert!(s.odometer_m <= 2.0 * t + 0.3, "t {t}: {s:?}");
            }
            // No speed from the first reading beyond the bound, until well after it is back.
            None => assert!((5.0..25.8).contains(t), "t {t}"),
        }
        if (5.0..25.0).contains(t) {
            assert!(s.is_none(), "t {t}: {s:?} adopted");
        }
    }
    assert!(out.iter().any(|(t, s)| *t > 26.0 && s.is_some()), "back at 2 m/s");
    assert!(f.reference_mps().unwrap() < 2.3);
    assert_eq!(f.counters(0).unwrap().beyond_bound, 1);
    let ev = kinds(&mut f);
    assert!(
        !ev.iter()
            .any(|e| matches!(e.1, FusionEventKind::ReferenceReset { speed_mps } if speed_mps > 2.5)),
        "{ev:?}"
    );
    assert!(
        ev.iter().any(|e| matches!(
            e.1,
            FusionEventKind::BeyondBound {
                speed_mps: 8.0,
                max_accel_mps2: 2.0,
                ..
            }
        )),
        "{ev:?}"
    );
    assert!(
        ev.iter()
            .any(|e| e.1 == FusionEventKind::BackWithinBound { speed_mps: 2.0 }),
        "{ev:?}"
    );
}

#[test]
fn real_acceleration_within_the_bound_is_followed() {
    // From a standstill: 0.5 m/s² to 3 m/s, then 1.5 m/s² down to 1 m/s and 1.5 m/s² up to
    // 3 m/s again, each with ±0.04 m/s of noise on a 5 Hz GPS: followed throughout, no
    // fail-safe, nothing refused.
    let v = |t: f64| match t {
        t if t < 2.0 => 0.0,
        t if t < 8.0 => 0.5 * (t - 2.0),
        t if t < 10.0 => 3.0,
        t if t < 10.0 + 4.0 / 3.0 => 3.0 - 1.5 * (t - 10.0),
        t if t < 13.0 => 1.0,
        t if t < 13.0 + 4.0 / 3.0 => 1.0 + 1.5 * (t - 13.0),
        _ => 3.0,
    };
    let said = |t: f64| (v(t) + noise((t * 5.0).round() as u64, 0.04)).max(0.0);
    let (mut f, out) = lone_gps(FusionConfig::default(), 5.0, 18.0, &said);
    let mut distance = 0.0;
    for w in out.windows(2) {
        let (t, s) = (w[1].0, w[1].1.unwrap_or_else(|| panic!("no speed at {}", w[1].0)));
        distance += 0.5 * (v(w[0].0) + v(t)) * 0.02;
        // The filter's own lag (and overshoot) where the acceleration changes, which its gate
        // restarts: up to about 0.35 m/s on a lone 5 Hz GPS.
        assert!((s.speed_mps - v(t)).abs() < 0.4, "t {t}: {s:?} against {}", v(t));
        assert!(
            (s.odometer_m - distance).abs() < 0.05 * distance + 0.2,
            "t {t}: {s:?} against {distance}"
        );
    }
    assert_eq!(f.counters(0).unwrap().beyond_bound, 0);
    let ev = kinds(&mut f);
    assert!(
        !ev.iter().any(|e| matches!(e.1, FusionEventKind::BeyondBound { .. })),
        "{ev:?}"
    );
}

#[test]
fn every_sensor_jumping_beyond_the_bound_is_never_adopted() {
    // A GPS and the camera, both fed from outside the machine, jump together from 2 to 8 m/s
    // for 10 s: neither out-votes the other and no restart takes their median.
    let mut gps = SensorConfig::gps("gps");
    gps.latency_s = 0.0;
    let mut f = fusion(vec![gps, SensorConfig::optical("cam")]);
    let v = |t: f64| if (3.0..13.0).contains(&t) { 8.0 } else { 2.0 };
    for k in 0..=800 {
        let t = k as f64 * 0.02;
        if k % 10 == 0 {
            f.push(reading(0, t, Some(v(t)), None));
        }
        if k % 4 == 0 {
            f.push(reading(1, t, Some(v(t)), None));
        }
        let s = f.at(t);
        // The camera's last 2 m/s reading carries until its first 8 m/s one (every 80 ms).
        if (3.1..13.0).contains(&t) {
            assert!(s.is_err(), "t {t}: {s:?} adopted");
        } else if !(3.0..=14.0).contains(&t) {
            assert!(
                s.as_ref().is_ok_and(|s| (s.speed_mps - 2.0).abs() < 0.1),
                "t {t}: {s:?}"
            );
        }
    }
    assert_eq!(
        (f.counters(0).unwrap().beyond_bound, f.counters(1).unwrap().beyond_bound),
        (1, 1)
    );
    let ev = kinds(&mut f);
    assert!(
        !ev.iter()
            .any(|e| matches!(e.1, FusionEventKind::ReferenceReset { speed_mps } if speed_mps > 2.5)),
        "{ev:?}"
    );
}

#[test]
fn a_ramp_faster_than_the_bound_is_refused_however_fine_its_steps() {
    // 6 m/s² from 2 m/s in steps of 10 ms (0.06 m/s each, well inside one reading's margin of
    // 0.28 m/s): the band of reachable speeds moves at 2 m/s² only, so the ramp is refused
    // once it leads the band by its margin (the band's own half-width is one more: 0.56 m/s of
    // lead, reached after 0.15 s) and never adopted.
    let said = |t: f64| if t < 2.0 { 2.0 } else { (2.0 + 6.0 * (t - 2.0)).min(8.0) };
    let (f, out) = lone_gps(FusionConfig::default(), 100.0, 6.0, &said);
    let first_none = out.iter().find(|(_, s)| s.is_none()).map(|(t, _)| *t).expect("refused");
    assert!((2.14..2.18).contains(&first_none), "{first_none}");
    assert!(out.iter().filter(|(t, _)| *t >= first_none).all(|(_, s)| s.is_none()));
    // What was admitted is followed (2 m/s + 0.15 s at the bound + the lead), nothing more.
    assert!(f.reference_mps().unwrap() < 2.9, "{:?}", f.reference_mps());
}

#[test]
fn a_stop_beyond_the_bound_ends_the_fail_safe_at_the_standstill() {
    // An emergency stop at 4 m/s² from 3 m/s: refused (no speed) from the first reading
    // beyond the bound until a standstill is reachable at 2 m/s² (1.5 s after the last
    // accepted reading); then a gentle start is followed.
    let v = |t: f64| match t {
        t if t < 3.0 => 3.0,
        t if t < 3.75 => 3.0 - 4.0 * (t - 3.0),
        t if t < 6.0 => 0.0,
        t => (0.5 * (t - 6.0)).min(2.0),
    };
    let (mut f, out) = lone_gps(FusionConfig::default(), 5.0, 12.0, &v);
    let none: Vec<f64> = out.iter().filter(|(_, s)| s.is_none()).map(|(t, _)| *t).collect();
    let (first, last) = (none[0], none[none.len() - 1]);
    assert!(
        (3.3..3.5).contains(&first) && (4.7..5.0).contains(&last),
        "{first} {last}"
    );
    let (t, s) = out.last().unwrap();
    assert!((s.unwrap().speed_mps - v(*t)).abs() < 0.2, "{s:?}");
    let ev = kinds(&mut f);
    assert!(
        ev.iter()
            .any(|e| e.1 == FusionEventKind::BackWithinBound { speed_mps: 0.0 }),
        "{ev:?}"
    );
}

#[test]
fn a_constant_is_the_last_resort() {
    let mut f = fusion(vec![SensorConfig::encoder("enc"), SensorConfig::constant("fixed", 1.0)]);
    assert_eq!(f.at(0.0).unwrap().speed_mps, 1.0);
    assert_eq!(f.active(), ActiveSource::Constant(1));
    f.at(0.5).unwrap();
    // The encoder's first reading: it knows nothing before, so the interval since the
    // last answer adds nothing; from then on its increments count.
    f.push(reading(0, 1.0, Some(2.0), Some(0.0)));
    f.push(reading(0, 1.5, Some(2.0), Some(1.0)));
    assert!((f.at(1.0).unwrap().odometer_m - 0.5).abs() < 1e-12);
    assert!((f.at(1.5).unwrap().odometer_m - 1.5).abs() < 1e-12);
    assert_eq!(f.active(), ActiveSource::Encoder(0));
    let ev = kinds(&mut f);
    assert!(ev.iter().any(|e| e.1
        == FusionEventKind::ActiveSource {
            from: ActiveSource::Constant(1),
            to: ActiveSource::Encoder(0)
        }));
}

#[test]
fn the_most_trusted_encoder_carries_the_odometer_and_the_median_is_weighted() {
    let mut a = SensorConfig::encoder("front");
    a.weight = 1.0;
    let mut f = fusion(vec![a, SensorConfig::encoder("rear")]);
    for k in 0..=10 {
        let t = k as f64 * 0.1;
        f.push(reading(0, t, Some(2.0), Some(2.0 * t)));
        f.push(reading(1, t, Some(2.0), Some(100.0 + 2.02 * t)));
    }
    f.at(0.0).unwrap();
    let s = f.at(1.0).unwrap();
    assert_eq!(f.active(), ActiveSource::Encoder(1));
    assert!((s.odometer_m - 2.02).abs() < 1e-9, "{s:?}");
    assert_eq!(weighted_median(&mut [(1.0, 2.0), (2.0, 3.0)]), 2.0);
    assert_eq!(weighted_median(&mut [(1.0, 3.0), (2.0, 2.0), (9.0, 1.0)]), 1.0);
    assert_eq!(weighted_median(&mut []), 0.0);
}

#[test]
fn configurations_out_of_range_are_refused_by_name() {
    let e = SpeedFusion::new(FusionConfig::default(), vec![], None).unwrap_err();
    assert_eq!(e.to_string(), "invalid sensors 0 (expected 1 ..= 64)");
    let mut s = SensorConfig::gps("gps");
    s.timeout_s = 0.0;
    let e = SpeedFusion::new(FusionConfig::default(), vec![s], None).unwrap_err();
    assert_eq!(e.to_string(), "invalid timeout_s 0 (expected 0.01 ..= 60)");
    let c = FusionConfig {
        scale_min: 1.5,
        ..FusionConfig::default()
    };
    assert!(SpeedFusion::new(c, vec![SensorConfig::gps("g")], None).is_err());
    let c = FusionConfig {
        max_accel_mps2: 0.0,
        ..FusionConfig::default()
    };
    let e = SpeedFusion::new(c, vec![SensorConfig::gps("g")], None).unwrap_err();
    assert_eq!(e.to_string(), "invalid max_accel_mps2 0 (expected 0.1 ..= 20)");
}
