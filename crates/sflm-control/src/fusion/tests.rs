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
    // Both jump together to 3 m/s: a real change the filter does not allow at once.
    drive(
        &mut f,
        4.0,
        &|t| if t < 1.0 { 1.0 } else { 3.0 },
        &|t| if t < 1.0 { 1.0 } else { 3.0 },
        |_, _, _| {},
    );
    let ev = kinds(&mut f);
    assert!(
        ev.iter().any(|e| matches!(e.1, FusionEventKind::ReferenceReset { .. })),
        "{ev:?}"
    );
    assert_eq!(f.active(), ActiveSource::Encoder(0));
    assert!((f.reference_mps().unwrap() - 3.0).abs() < 0.05);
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
}
