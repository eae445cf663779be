//! The command channel's tests: overrides over the plan on the synthetic wall of the loop's
//! tests, the checks of each command, and the queue from another thread.

use super::*;

/// What the tests read of a step, owned.
#[derive(Debug, Clone)]
struct Row {
    kind: StepKind,
    t_s: f64,
    states: Vec<f32>,
    fail_safe: Option<FailSafe>,
    master: Master,
    nozzles: Vec<NozzleMode>,
    active: bool,
    held_back: bool,
    changed: bool,
    band: CanopyThreshold,
}

fn row(s: &Step<'_>) -> Row {
    Row {
        kind: s.kind,
        t_s: s.t_s,
        states: s.states.to_vec(),
        fail_safe: s.fail_safe,
        master: s.overrides.master,
        nozzles: s.overrides.nozzles.to_vec(),
        active: s.overrides.active(),
        held_back: s.overrides.held_back,
        changed: s.overrides.changed,
        band: s.canopy_band,
    }
}

/// At `speed_mps` from odometer 0, time `t_s`.
fn at(speed_mps: f64, t_s: f64) -> SpeedSample {
    SpeedSample {
        speed_mps,
        odometer_m: speed_mps * t_s,
    }
}

/// Runs `c` over `wall` at its constant speed, frames and valve ticks in time order as the
/// run loop gives them, calling `before(c, t_s)` before each step (where the run loop drains
/// its commands).
fn drive(c: &mut Controller, wall: &mut Wall, before: &mut dyn FnMut(&mut Controller, f64)) -> Vec<Row> {
    drive_rows(c, wall, before, row)
}

/// [`config`] with the canopy above the edge's reach (nozzles 3 and 4 open, 1 and 2 not).
fn plan_opens_the_upper_half(wall: &Wall) -> ControllerConfig {
    let mut c = config(wall);
    c.decision.on_pct = 50.0;
    c.decision.off_pct = 40.0;
    c
}

/// The first step at or after `t_s`.
fn first_at(rows: &[Row], t_s: f64) -> &Row {
    rows.iter().find(|r| r.t_s >= t_s).expect("a step after t_s")
}

const UPPER: [f32; 4] = [0.0, 0.0, 1.0, 1.0];

#[test]
fn master_off_closes_every_nozzle_at_the_next_tick_whatever_the_plan() {
    let mut wall = Wall::new(60, 1.0);
    let mut c = Controller::new(plan_opens_the_upper_half(&wall)).unwrap();
    // Between frames (20 fps), so that the next step is a valve tick.
    let mut done = (false, false);
    let rows = drive(&mut c, &mut wall, &mut |c, t| {
        if t >= 1.51 && !done.0 {
            done.0 = true;
            c.apply(Command::Master(Master::Off), t).unwrap();
        }
        if t >= 2.51 && !done.1 {
            done.1 = true;
            c.apply(Command::Master(Master::Auto), t).unwrap();
        }
    });
    let before = rows.iter().rev().find(|r| r.t_s < 1.51).unwrap();
    assert_eq!(before.states, UPPER, "the plan opens the upper nozzles");
    // The very step the command came before (a tick) closes everything, and so on while off.
    let first = first_at(&rows, 1.51);
    assert_eq!(
        (first.kind, first.changed, first.master),
        (StepKind::Tick, true, Master::Off)
    );
    let off: Vec<_> = rows.iter().filter(|r| (1.51..2.51).contains(&r.t_s)).collect();
    assert!(off.len() > 400 && off.iter().all(|r| r.states == [0.0; 4] && r.active));
    assert!(off[1..].iter().all(|r| !r.changed), "changed once, at the first step");
    // Back to auto: the plan, kept up while off, is back at once.
    let back = first_at(&rows, 2.51);
    assert_eq!(
        (back.states.as_slice(), back.active, back.changed),
        (&UPPER[..], false, true)
    );
    assert_eq!(rows.last().unwrap().states, UPPER);
    assert_eq!(c.counters().commands, 2);
}

#[test]
fn master_all_on_opens_every_nozzle_but_not_below_the_minimum_speed() {
    let wall = Wall::new(1, 1.0);
    let mut config = config(&wall);
    config.min_speed_mps = 0.1;
    let mut c = Controller::new(config).unwrap();
    c.tick(0.0, at(1.0, 0.0)).unwrap();
    let a = c.apply(Command::Master(Master::AllOn), 0.001).unwrap();
    assert_eq!(a.to_string(), "0.001 s, 0.00 m: master all-on (was auto)");
    let s = row(&c.tick(0.002, at(1.0, 0.002)).unwrap());
    assert_eq!((s.states, s.held_back), (vec![1.0; 4], false));
    // Standing (and crawling below the minimum speed): nothing sprays, and the step says the
    // switch is held back.
    for v in [0.0, 0.05] {
        let s = row(&c
            .tick(
                0.004 + v,
                SpeedSample {
                    speed_mps: v,
                    odometer_m: 0.002,
                },
            )
            .unwrap());
        assert_eq!((s.states, s.held_back, s.master), (vec![0.0; 4], true, Master::AllOn));
    }
    let s = row(&c.tick(0.1, at(1.0, 0.1)).unwrap());
    assert_eq!((s.states, s.held_back), (vec![1.0; 4], false));
}

#[test]
fn the_fail_safes_win_over_master_all_on_and_master_off_wins_over_an_open_fail_safe() {
    let wall = Wall::new(1, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    c.tick(0.0, at(1.0, 0.0)).unwrap();
    c.apply(Command::Master(Master::AllOn), 0.0).unwrap();
    c.apply(
        Command::Nozzle {
            nozzle: 2,
            mode: NozzleMode::ForceOn,
        },
        0.0,
    )
    .unwrap();
    assert_eq!(c.tick(0.002, at(1.0, 0.002)).unwrap().states, [1.0; 4]);
    // A stalled camera closes everything at once (the default fail-safe), and at the ticks
    // after it until a frame comes.
    let s = row(&c.stall(0.6));
    assert_eq!(
        (s.states, s.fail_safe, s.held_back),
        (vec![0.0; 4], Some(FailSafe::Closed), true)
    );
    assert_eq!(c.tick(0.004, at(1.0, 0.004)).unwrap().states, [0.0; 4]);
    // No usable speed: its fail-safe closes them too.
    let s = row(&c.no_speed(0.006, 0, "every sensor silent"));
    assert_eq!((s.states, s.held_back), (vec![0.0; 4], true));

    // An open fail-safe: the operator's master off still closes everything, and a nozzle
    // forced off stays closed.
    let mut config = config(&wall);
    config.no_speed = FailSafe::Open;
    let mut c = Controller::new(config).unwrap();
    c.tick(0.0, at(1.0, 0.0)).unwrap();
    c.apply(
        Command::Nozzle {
            nozzle: 1,
            mode: NozzleMode::ForceOff,
        },
        0.0,
    )
    .unwrap();
    assert_eq!(c.no_speed(0.002, 0, "silent").states, [0.0, 1.0, 1.0, 1.0]);
    c.apply(Command::Master(Master::Off), 0.002).unwrap();
    assert_eq!(c.no_speed(0.004, 0, "silent").states, [0.0; 4]);
}

#[test]
fn nozzles_forced_on_and_off_override_the_plan_and_auto_gives_it_back() {
    let mut wall = Wall::new(60, 1.0);
    let mut c = Controller::new(plan_opens_the_upper_half(&wall)).unwrap();
    let force = |nozzle, mode| Command::Nozzle { nozzle, mode };
    let mut sent = 0;
    let rows = drive(&mut c, &mut wall, &mut |c, t| {
        let due = [1.5, 2.0, 2.5].iter().filter(|&&d| t >= d).count();
        while sent < due {
            let commands = match sent {
                0 => vec![force(1, NozzleMode::ForceOn), force(4, NozzleMode::ForceOff)],
                1 => vec![force(1, NozzleMode::Auto)],
                _ => vec![force(4, NozzleMode::Auto)],
            };
            for command in commands {
                c.apply(command, t).unwrap();
            }
            sent += 1;
        }
    });
    assert_eq!(rows.iter().rev().find(|r| r.t_s < 1.5).unwrap().states, UPPER);
    let forced: Vec<_> = rows.iter().filter(|r| (1.5..2.0).contains(&r.t_s)).collect();
    assert!(
        forced.iter().all(|r| r.states == [1.0, 0.0, 1.0, 0.0]),
        "{:?}",
        forced[0]
    );
    assert_eq!(
        forced[0].nozzles,
        [
            NozzleMode::ForceOn,
            NozzleMode::Auto,
            NozzleMode::Auto,
            NozzleMode::ForceOff
        ]
    );
    let one_back: Vec<_> = rows.iter().filter(|r| (2.0..2.5).contains(&r.t_s)).collect();
    assert!(one_back.iter().all(|r| r.states == [0.0, 0.0, 1.0, 0.0]));
    let all_back = first_at(&rows, 2.5);
    assert_eq!((all_back.states.as_slice(), all_back.active), (&UPPER[..], false));

    // A nozzle that does not exist is refused, naming the valid ones.
    let e = c.apply(force(5, NozzleMode::ForceOn), 3.0).unwrap_err();
    assert_eq!(e.to_string(), "nozzle refused: invalid nozzle 5 (expected 1 ..= 4)");
    assert!(c.apply(force(0, NozzleMode::ForceOn), 3.0).is_err());
    assert!(!c.overrides().active());
}

#[test]
fn spray_under_override_is_counted_apart_in_the_stats() {
    let wall = Wall::new(1, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    c.tick(0.0, at(2.0, 0.0)).unwrap();
    c.apply(Command::Master(Master::AllOn), 0.0).unwrap();
    // 2 s at 2 m/s all-on (the plan is empty: nothing would open), then 2 s on auto.
    for k in 1..=1000 {
        let t = k as f64 * 0.002;
        c.tick(t, at(2.0, t)).unwrap();
    }
    c.apply(Command::Master(Master::Auto), 2.0).unwrap();
    for k in 1001..=2000 {
        let t = k as f64 * 0.002;
        c.tick(t, at(2.0, t)).unwrap();
    }
    let stats = c.stats();
    let under = stats.total_under_override();
    // All-on took effect at the first tick after the command and held until the first tick
    // after auto: 1000 intervals of 2 ms and 4 mm, on 4 nozzles; nothing else sprayed.
    assert!((under.open_m - 4.0 * 4.0).abs() < 1e-6, "{under:?}");
    assert!((under.open_s - 4.0 * 2.0).abs() < 1e-6, "{under:?}");
    assert_eq!(stats.under_override(), stats.nozzles());
    assert!((stats.total_m() - 8.0).abs() < 1e-9);
    assert_eq!(stats.overall_by_distance(), 0.5);
}

#[test]
fn a_new_threshold_takes_effect_and_keeps_the_hysteresis_unless_given() {
    let mut wall = Wall::new(70, 1.0);
    let mut c = Controller::new(plan_opens_the_upper_half(&wall)).unwrap();
    let mut applied = None;
    let rows = drive(&mut c, &mut wall, &mut |c, t| {
        if t >= 1.5 && applied.is_none() {
            let command = Command::Threshold {
                on_pct: 12.0,
                off_pct: None,
            };
            applied = Some(c.apply(command, t).unwrap());
        }
    });
    let a = applied.unwrap();
    assert!(
        a.to_string()
            .ends_with("threshold 12 % (closes below 2 %) (was 50 % (closes below 40 %))"),
        "{a}"
    );
    assert_eq!((c.config().decision.on_pct, c.config().decision.off_pct), (12.0, 2.0));
    // Nozzle 2 sees the canopy's edge (about a fifth of its zone), under 50 % but over 12 %:
    // it never opened before the command, and opens within the 0.5 m from the camera to the
    // nozzles (at 1 m/s) of the first decision after it.
    let opened = rows.iter().find(|r| r.states[1] > 0.0).unwrap().t_s;
    assert!((1.5..2.0).contains(&opened), "{opened}");
    assert_eq!(rows.last().unwrap().states, [0.0, 1.0, 1.0, 1.0]);

    // Given both levels, both are used.
    c.apply(
        Command::Threshold {
            on_pct: 30.0,
            off_pct: Some(25.0),
        },
        10.0,
    )
    .unwrap();
    assert_eq!((c.config().decision.on_pct, c.config().decision.off_pct), (30.0, 25.0));
}

#[test]
fn an_out_of_range_threshold_is_refused_naming_the_parameter_and_range_and_changes_nothing() {
    let wall = Wall::new(1, 1.0);
    let mut c = Controller::new(plan_opens_the_upper_half(&wall)).unwrap();
    let before = c.config().decision;
    let threshold = |on_pct, off_pct| Command::Threshold { on_pct, off_pct };
    let cases = [
        (
            threshold(120.0, None),
            "threshold refused: invalid on_pct 120 (expected 0 ..= 100)",
        ),
        (
            threshold(-1.0, None),
            "threshold refused: invalid on_pct -1 (expected 0 ..= 100)",
        ),
        (
            threshold(f64::NAN, None),
            "threshold refused: invalid on_pct NaN (expected 0 ..= 100)",
        ),
        (
            threshold(20.0, Some(30.0)),
            "threshold refused: invalid off_pct 30 (expected 0 ..= 20)",
        ),
    ];
    for (command, message) in cases {
        let e = c.apply(command, 1.0).unwrap_err();
        assert_eq!(e.to_string(), message);
        assert!(matches!(
            e,
            CommandError::Refused {
                command: "threshold",
                ..
            }
        ));
    }
    assert_eq!(c.config().decision, before);
    let counters = c.counters();
    assert_eq!((counters.commands, counters.refused_commands), (0, 4));
    assert!(c.commands().is_empty());
}

#[test]
fn a_fixed_canopy_band_is_set_at_once_and_one_out_of_range_is_refused() {
    let mut wall = Wall::new(70, 1.0);
    let mut c = Controller::new(plan_opens_the_upper_half(&wall)).unwrap();
    let band = |near_m, far_m| Command::CanopyBand { near_m, far_m };
    let configured = c.canopy_band();
    for (command, message) in [
        (
            band(0.5, 0.3),
            "canopy band refused: invalid canopy_far_m 0.3 (expected >= 0.5)",
        ),
        // Positive, but nearer than the search planner plans for: refused as the configuration is.
        (
            band(0.0005, 2.0),
            "canopy band refused: invalid canopy_near_m 0.0005 (expected 0.001 ..= 2)",
        ),
        (
            band(1.0, f64::INFINITY),
            "canopy band refused: invalid canopy_far_m inf (expected >= 1)",
        ),
    ] {
        assert_eq!(c.apply(command, 0.0).unwrap_err().to_string(), message);
    }
    assert_eq!(c.canopy_band(), configured);
    // The row behind (4 m away, in the lower half) as the canopy from 1.5 s on.
    let mut set = false;
    let rows = drive(&mut c, &mut wall, &mut |c, t| {
        if t >= 1.5 && !set {
            set = true;
            let a = c.apply(band(3.0, 5.0), t).unwrap();
            assert!(a.to_string().ends_with("canopy band 3–5 m (was 0.7–1.5 m)"), "{a}");
        }
    });
    assert_eq!(first_at(&rows, 1.5).band, CanopyThreshold::new(3.0, 5.0).unwrap());
    assert_eq!(rows.iter().rev().find(|r| r.t_s < 1.5).unwrap().states, UPPER);
    assert_eq!(rows.last().unwrap().states, [1.0, 1.0, 0.0, 0.0]);
    assert_eq!(c.config().canopy, CanopyThreshold::new(3.0, 5.0).unwrap());
}

#[test]
fn canopy_auto_tracks_again_after_a_fixed_band_stopped_it() {
    let mut wall = Wall::new(80, 1.0);
    let mut cfg = plan_opens_the_upper_half(&wall);
    cfg.canopy = CanopyThreshold::new(0.6, 1.6).unwrap();
    cfg.auto_canopy = Some(AutoCanopyConfig::default());
    let mut c = Controller::new(cfg).unwrap();
    let fixed = CanopyThreshold::new(0.5, 2.0).unwrap();
    let mut sent = 0;
    let rows = drive(&mut c, &mut wall, &mut |c, t| {
        if t >= 1.0 && sent == 0 {
            sent = 1;
            c.apply(
                Command::CanopyBand {
                    near_m: fixed.near_m,
                    far_m: fixed.far_m,
                },
                t,
            )
            .unwrap();
            assert!(!c.canopy_tracked() && c.config().auto_canopy.is_none());
        }
        if t >= 2.0 && sent == 1 {
            sent = 2;
            let a = c.apply(Command::CanopyAuto, t).unwrap();
            assert!(a.to_string().ends_with("canopy band auto (was 0.5–2 m)"), "{a}");
        }
    });
    let tracked_before = rows.iter().rev().find(|r| r.t_s < 1.0).unwrap().band;
    assert_ne!(
        tracked_before,
        CanopyThreshold::new(0.6, 1.6).unwrap(),
        "tracked by 1 s"
    );
    // The fixed band holds while the tracker is paused.
    assert!(
        rows.iter()
            .filter(|r| (1.0..2.0).contains(&r.t_s))
            .all(|r| r.band == fixed)
    );
    // Then tracking starts again, from a fresh warm-up, and finds the near plane.
    assert!(c.canopy_tracked());
    let band = c.canopy_band();
    assert!(band != fixed && band.near_m < NEAR_M && band.far_m > NEAR_M, "{band:?}");
    assert_eq!(rows.last().unwrap().states, UPPER);

    // A run started with a fixed band gets the default tracker.
    let wall = Wall::new(1, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    c.apply(Command::CanopyAuto, 0.0).unwrap();
    assert_eq!(c.config().auto_canopy, Some(AutoCanopyConfig::default()));
}

#[test]
fn a_mark_is_recorded_and_a_too_long_or_multi_line_mark_refused() {
    let wall = Wall::new(1, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    c.tick(1.0, at(2.0, 1.0)).unwrap();
    let a = c
        .apply(Command::Mark("row 12 starts — missing vine".into()), 1.25)
        .unwrap();
    assert_eq!(a.to_string(), "1.250 s, 2.00 m: mark \"row 12 starts — missing vine\"");
    assert_eq!(c.commands(), [a]);
    let long = "é".repeat(MAX_MARK_CHARS + 1);
    assert_eq!(
        c.apply(Command::Mark(long), 1.5).unwrap_err(),
        CommandError::MarkTooLong {
            chars: 201,
            max: MAX_MARK_CHARS
        }
    );
    assert!(c.apply(Command::Mark("é".repeat(MAX_MARK_CHARS)), 1.5).is_ok());
    let e = c.apply(Command::Mark("two\nlines".into()), 1.5).unwrap_err();
    assert_eq!(
        e.to_string(),
        "mark refused: control character '\\n' at character 3 (a mark is one line of text)"
    );
    assert_eq!(
        c.apply(Command::Mark("  ".into()), 1.5).unwrap_err(),
        CommandError::MarkEmpty
    );
    assert_eq!(c.commands().len(), 2);
    assert_eq!(c.counters().refused_commands, 3);
}

#[test]
fn commands_sent_from_another_thread_are_applied_at_the_next_drain_in_order() {
    fn send_and_sync<T: Send + Sync>(_: &T) {}
    let wall = Wall::new(1, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    let (tx, queue) = command_queue(8).unwrap();
    send_and_sync(&tx);
    c.tick(0.0, at(1.0, 0.0)).unwrap();
    std::thread::scope(|s| {
        let tx = tx.clone();
        s.spawn(move || {
            for text in ["master all-on", "nozzle 3 off", "threshold 120", "mark from the phone"] {
                tx.send(text.parse().unwrap()).unwrap();
            }
        });
    });
    let mut outcomes = Vec::new();
    assert_eq!(c.drain_commands(&queue, 0.001, &mut |r| outcomes.push(r)), 4);
    let text: Vec<String> = outcomes
        .iter()
        .map(|r| match r {
            Ok(a) => a.to_string(),
            Err(e) => e.to_string(),
        })
        .collect();
    assert_eq!(
        text,
        [
            "0.001 s, 0.00 m: master all-on (was auto)",
            "0.001 s, 0.00 m: nozzle 3 force-off (was auto)",
            "threshold refused: invalid on_pct 120 (expected 0 ..= 100)",
            "0.001 s, 0.00 m: mark \"from the phone\"",
        ]
    );
    assert_eq!(c.tick(0.002, at(1.0, 0.002)).unwrap().states, [1.0, 1.0, 0.0, 1.0]);
    assert_eq!(c.drain_commands(&queue, 0.003, &mut |_| panic!("nothing queued")), 0);
}

#[test]
fn a_full_queue_refuses_at_once_and_a_drain_takes_at_most_its_capacity() {
    let wall = Wall::new(1, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    let (tx, queue) = command_queue(2).unwrap();
    let off = || Command::Master(Master::Off);
    tx.send(off()).unwrap();
    tx.send(off()).unwrap();
    // Nobody drains: the third is refused, without waiting.
    assert_eq!(tx.send(off()).unwrap_err(), CommandError::QueueFull { capacity: 2 });
    // A sender that refills the queue while the loop drains it does not hold the tick up.
    let refill = tx.clone();
    let taken = c.drain_commands(&queue, 0.0, &mut |r| {
        r.unwrap();
        refill.send(off()).unwrap();
    });
    assert_eq!(taken, 2);
    assert_eq!(queue.try_next(), Some(off()));
    drop(queue);
    assert_eq!(tx.send(off()).unwrap_err(), CommandError::QueueClosed);
    assert_eq!(
        command_queue(0).unwrap_err().to_string(),
        "invalid command queue capacity 0 (expected 1 ..= 4096)"
    );
}

#[test]
fn commands_read_from_their_text_form_and_print_back_to_it() {
    for (text, command) in [
        ("master off", Command::Master(Master::Off)),
        ("  master   all-on ", Command::Master(Master::AllOn)),
        (
            "nozzle 2 on",
            Command::Nozzle {
                nozzle: 2,
                mode: NozzleMode::ForceOn,
            },
        ),
        (
            "threshold 20 15",
            Command::Threshold {
                on_pct: 20.0,
                off_pct: Some(15.0),
            },
        ),
        (
            "canopy 0.8 1.6",
            Command::CanopyBand {
                near_m: 0.8,
                far_m: 1.6,
            },
        ),
        ("canopy auto", Command::CanopyAuto),
        ("mark end of  row 4", Command::Mark("end of  row 4".into())),
    ] {
        assert_eq!(text.parse::<Command>().unwrap(), command, "{text}");
    }
    assert_eq!(
        "master on".parse::<Command>().unwrap_err().to_string(),
        "invalid command \"master on\" (expected master off, auto or all-on)"
    );
    for bad in [
        "",
        "spray",
        "nozzle x on",
        "threshold",
        "canopy 1",
        "mark",
        "threshold ten",
    ] {
        assert!(bad.parse::<Command>().is_err(), "{bad:?}");
    }
    assert_eq!(
        Command::Threshold {
            on_pct: 20.0,
            off_pct: Some(15.0)
        }
        .to_string(),
        "threshold 20 % (closes below 15 %)"
    );
    // A band found from the shifts, or a closing level worked out, prints to 3 decimals.
    assert_eq!(
        Command::CanopyBand {
            near_m: 1.1562379270792007,
            far_m: 1.9
        }
        .to_string(),
        "canopy band 1.156–1.9 m"
    );
    assert_eq!(
        Command::Threshold {
            on_pct: 25.3,
            off_pct: Some(25.3 - 5.0)
        }
        .to_string(),
        "threshold 25.3 % (closes below 20.3 %)"
    );
    assert_eq!(
        Command::CanopyBand {
            near_m: 1.0,
            far_m: 2.0004
        }
        .to_string(),
        "canopy band 1–2 m"
    );
}
