//! The work switch's tests: its closing layer over the plan and the operator's commands on the
//! synthetic wall of the loop's tests, fail closed at start and when its reader goes away.

use super::*;
use std::sync::atomic::AtomicBool;

use crate::controller::{SwitchReading, WorkState, work_switch_queue};

/// A stop flag never set.
static RUN: AtomicBool = AtomicBool::new(false);

/// What the tests read of a step, owned.
#[derive(Debug, Clone)]
struct Row {
    t_s: f64,
    states: Vec<f32>,
    master: Master,
    work: WorkState,
    notes: Vec<String>,
}

/// Runs `c` over `wall`, frames and valve ticks in time order as the run loop gives them,
/// calling `before(c, t_s)` before each step.
fn drive(c: &mut Controller, wall: &mut Wall, before: &mut dyn FnMut(&mut Controller, f64)) -> Vec<Row> {
    let row = |s: &Step<'_>| Row {
        t_s: s.t_s,
        states: s.states.to_vec(),
        master: s.overrides.master,
        work: s.overrides.work,
        notes: s.commands.to_vec(),
    };
    drive_rows(c, wall, before, row)
}

fn between(rows: &[Row], from: f64, to: f64) -> Vec<&Row> {
    rows.iter().filter(|r| (from..to).contains(&r.t_s)).collect()
}

#[test]
fn the_work_switch_off_closes_every_nozzle_even_with_master_all_on() {
    let mut wall = Wall::new(60, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    let (switch, queue) = work_switch_queue("udp:test");
    c.attach_work_switch(queue);
    let (commands, command_queue) = command_queue(16).unwrap();
    c.attach_commands(command_queue);
    let mut done = [false; 4];
    let rows = drive(&mut c, &mut wall, &mut |_, t| {
        let mut once = |i: usize, at: f64| t >= at && !std::mem::replace(&mut done[i], true);
        if once(0, 0.5) {
            assert!(switch.send(SwitchReading::On, &RUN));
            commands.send(Command::Master(Master::AllOn)).unwrap();
        }
        if once(1, 1.5) {
            assert!(switch.send(SwitchReading::Off, &RUN));
        }
        // The operator's all-on again while the switch is off: it cannot open anything.
        if once(2, 1.8) {
            commands.send(Command::Master(Master::AllOn)).unwrap();
            commands
                .send(Command::Nozzle {
                    nozzle: 2,
                    mode: NozzleMode::ForceOn,
                })
                .unwrap();
        }
        if once(3, 2.5) {
            assert!(switch.send(SwitchReading::On, &RUN));
        }
    });
    let on = between(&rows, 0.5, 1.5);
    assert!(
        on.iter().all(|r| r.states == [1.0; 4] && r.work == WorkState::On),
        "all-on sprays"
    );
    let off = between(&rows, 1.5, 2.5);
    assert!(off.len() > 400, "{} steps", off.len());
    assert!(
        off.iter()
            .all(|r| r.states == [0.0; 4] && r.work == WorkState::Off && r.master == Master::AllOn),
        "the switch off closes every nozzle whatever master says"
    );
    assert!(
        off[0].notes.iter().any(|n| n.contains("work switch udp:test off")),
        "{:?}",
        off[0].notes
    );
    let back = between(&rows, 2.5, 9.0);
    assert!(back.iter().all(|r| r.states == [1.0; 4]), "back on: all-on again");
    let changes: Vec<String> = c.work_switch_changes().iter().map(|c| c.to_string()).collect();
    assert_eq!(changes.len(), 3, "{changes:?}");
    assert!(changes[1].starts_with("1.500 s") && changes[1].ends_with("off (every nozzle closed)"));
}

#[test]
fn no_nozzle_opens_before_the_work_switch_first_says_on() {
    let mut wall = Wall::new(40, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    let (switch, queue) = work_switch_queue("gpio:test");
    c.attach_work_switch(queue);
    c.apply(Command::Master(Master::AllOn), 0.0).unwrap();
    let mut sent = false;
    let rows = drive(&mut c, &mut wall, &mut |_, t| {
        if t >= 1.0 && !sent {
            sent = true;
            assert!(switch.send(SwitchReading::On, &RUN));
        }
    });
    assert!(
        between(&rows, 0.0, 1.0)
            .iter()
            .all(|r| r.states == [0.0; 4] && r.work == WorkState::Off)
    );
    assert!(between(&rows, 1.0, 9.0).iter().all(|r| r.states == [1.0; 4]));
}

#[test]
fn a_work_switch_whose_reader_is_lost_or_gone_closes_the_valves_and_says_why() {
    let mut wall = Wall::new(60, 1.0);
    let mut c = Controller::new(config(&wall)).unwrap();
    let (switch, queue) = work_switch_queue("udp:test");
    c.attach_work_switch(queue);
    c.apply(Command::Master(Master::AllOn), 0.0).unwrap();
    let mut switch = Some(switch);
    let mut step = 0;
    let rows = drive(&mut c, &mut wall, &mut |_, t| {
        match (step, &switch) {
            (0, Some(s)) if t >= 0.2 => {
                s.send(SwitchReading::On, &RUN);
                step = 1;
            }
            (1, Some(s)) if t >= 1.0 => {
                s.send(SwitchReading::Lost("no datagram for 0.5 s".into()), &RUN);
                step = 2;
            }
            (2, Some(s)) if t >= 1.5 => {
                s.send(SwitchReading::On, &RUN);
                step = 3;
            }
            (3, _) if t >= 2.0 => {
                // The reader's thread ends without a word.
                switch = None;
                step = 4;
            }
            _ => {}
        }
    });
    assert!(between(&rows, 0.2, 1.0).iter().all(|r| r.states == [1.0; 4]));
    let lost = between(&rows, 1.0, 1.5);
    assert!(lost.iter().all(|r| r.states == [0.0; 4]));
    assert!(
        lost[0].notes[0].contains("lost: no datagram for 0.5 s (fail closed"),
        "{:?}",
        lost[0].notes
    );
    assert!(between(&rows, 1.5, 2.0).iter().all(|r| r.states == [1.0; 4]));
    let gone = between(&rows, 2.0, 9.0);
    assert!(gone.iter().all(|r| r.states == [0.0; 4]), "a reader gone counts as off");
    assert!(gone[0].notes[0].contains("its reader stopped"), "{:?}", gone[0].notes);
    assert_eq!(gone.iter().filter(|r| !r.notes.is_empty()).count(), 1, "said once");
}
