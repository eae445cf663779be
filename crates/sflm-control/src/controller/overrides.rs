//! The operator's overrides of the plan: the master switch and each nozzle's forcing, and the
//! one rule of how they meet the plan, the fail-safes and the minimum-speed rule.
//!
//! **An override may always close, and never opens against a safety rule.** Over the delay
//! line's states, in this order:
//! 1. master *all-on* opens every nozzle fully (a blanket spray, as the AgOpenGPS and
//!    OpenWeedLocator master switches do);
//! 2. a nozzle forced *on* opens fully, one forced *off* closes, whatever the master's all-on;
//! 3. master *off* closes every nozzle, whatever the nozzles' forcing;
//! 4. the **work switch** (a tractor's spray switch: a GPIO line or a UDP message, see
//!    `switch.rs`), when the run has one, closes every nozzle while it is off, whatever the
//!    master switch and the nozzles' forcing say. It is a layer of its own, not a master
//!    setting, so that no command (from a cab page or a script) can undo it: it can only
//!    close. A switch that has not said *on* yet, or stopped answering, counts as off.
//!
//! Below the minimum speed every nozzle stays closed, all-on and forced-on included: a standing
//! or backing sprayer must not spray, and a blanket-spray switch left on at a headland stop
//! would otherwise empty the tank onto one spot. While a fail-safe is engaged its action applies
//! (closed, open or held), and only the closing overrides (master off, forced off) act on it.
//! An opening override so held back is reported ([`OverrideState::held_back`]) so that the
//! operator sees why the switch does nothing.

/// The master switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Master {
    /// The plan decides (each nozzle's own forcing still applies). The default.
    #[default]
    Auto,
    /// Every nozzle closed.
    Off,
    /// Every nozzle fully open (blanket spray) at a speed the nozzles may spray at, unless a
    /// nozzle is forced off or a fail-safe is engaged.
    AllOn,
}

impl Master {
    /// `auto`, `off`, `all-on`.
    pub fn as_str(self) -> &'static str {
        match self {
            Master::Auto => "auto",
            Master::Off => "off",
            Master::AllOn => "all-on",
        }
    }
}

/// The work switch's state in the overrides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WorkState {
    /// The run has no work switch (the default): it closes nothing.
    #[default]
    Absent,
    /// The switch says on: the other layers decide.
    On,
    /// Off, not heard from yet, or silent beyond its timeout: every nozzle closed.
    Off,
}

impl WorkState {
    /// `none`, `on`, `off`.
    pub fn as_str(self) -> &'static str {
        match self {
            WorkState::Absent => "none",
            WorkState::On => "on",
            WorkState::Off => "off",
        }
    }
}

/// One nozzle's forcing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NozzleMode {
    /// The plan (and the master switch) decides. The default.
    #[default]
    Auto,
    /// Fully open at a speed the nozzles may spray at, unless master is off or a fail-safe is
    /// engaged.
    ForceOn,
    /// Closed.
    ForceOff,
}

impl NozzleMode {
    /// `auto`, `force-on`, `force-off`.
    pub fn as_str(self) -> &'static str {
        match self {
            NozzleMode::Auto => "auto",
            NozzleMode::ForceOn => "force-on",
            NozzleMode::ForceOff => "force-off",
        }
    }
}

/// The overrides in force at a step, borrowed from the controller
/// ([`Step::overrides`](crate::Step::overrides)).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OverrideState<'a> {
    /// The master switch.
    pub master: Master,
    /// Each nozzle's forcing, index 0 for nozzle 1.
    pub nozzles: &'a [NozzleMode],
    /// The work switch: [`WorkState::Off`] closes every nozzle whatever the rest says.
    pub work: WorkState,
    /// An opening override (all-on, a forced-on nozzle) is in force but closed by the
    /// minimum-speed rule or held by a fail-safe at this step.
    pub held_back: bool,
    /// A command changed the overrides since the last step given out.
    pub changed: bool,
}

impl OverrideState<'_> {
    /// No override: master auto, no nozzle forced (for a [`Step`](crate::Step) made outside
    /// the controller, as in tests of outputs).
    pub const NONE: OverrideState<'static> = OverrideState {
        master: Master::Auto,
        nozzles: &[],
        work: WorkState::Absent,
        held_back: false,
        changed: false,
    };

    /// True when the master switch is not auto, a nozzle is forced, or the work switch is off.
    pub fn active(&self) -> bool {
        self.master != Master::Auto
            || self.work == WorkState::Off
            || self.nozzles.iter().any(|&m| m != NozzleMode::Auto)
    }
}

/// The master switch, each nozzle's forcing and the work switch.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Overrides {
    pub(super) master: Master,
    pub(super) nozzles: Vec<NozzleMode>,
    pub(super) work: WorkState,
}

impl Overrides {
    /// Everything on auto, for `nozzles` nozzles.
    pub(super) fn new(nozzles: usize) -> Self {
        Self {
            master: Master::Auto,
            nozzles: vec![NozzleMode::Auto; nozzles],
            work: WorkState::Absent,
        }
    }

    /// True when a closing layer closes nozzle index `n`: the work switch off, master off, the
    /// nozzle forced off.
    fn closes(&self, n: usize) -> bool {
        self.work == WorkState::Off || self.master == Master::Off || self.nozzles[n] == NozzleMode::ForceOff
    }

    /// True when an opening override would open nozzle index `n` (no closing layer closes it,
    /// and the nozzle is forced on, or master is all-on).
    fn would_open(&self, n: usize) -> bool {
        if self.work == WorkState::Off {
            return false;
        }
        match (self.master, self.nozzles[n]) {
            (Master::Off, _) | (_, NozzleMode::ForceOff) => false,
            (_, NozzleMode::ForceOn) | (Master::AllOn, NozzleMode::Auto) => true,
            (Master::Auto, NozzleMode::Auto) => false,
        }
    }

    /// True when an opening override would open a nozzle that `states` (what a safety rule
    /// left) does not hold fully open.
    pub(super) fn held_back(&self, states: &[f32]) -> bool {
        states
            .iter()
            .take(self.nozzles.len())
            .enumerate()
            .any(|(n, &s)| s < 1.0 && self.would_open(n))
    }

    /// Applies the overrides to `states` (the plan's, or a fail-safe's): the opening ones only
    /// with `may_open`. `overridden[n]` is set when an override decided nozzle `n`'s state.
    pub(super) fn apply(&self, states: &mut [f32], may_open: bool, overridden: &mut [bool]) {
        for (n, (s, o)) in states
            .iter_mut()
            .zip(overridden.iter_mut())
            .enumerate()
            .take(self.nozzles.len())
        {
            let value = match self.closes(n) {
                true => Some(0.0),
                false => (may_open && self.would_open(n)).then_some(1.0),
            };
            *o = value.is_some();
            if let Some(v) = value {
                *s = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The overrides over `plan`, and which nozzles they decided.
    fn over(o: &Overrides, plan: &[f32], may_open: bool) -> (Vec<f32>, Vec<bool>) {
        let mut states = plan.to_vec();
        let mut decided = vec![false; plan.len()];
        o.apply(&mut states, may_open, &mut decided);
        (states, decided)
    }

    #[test]
    fn master_off_beats_a_forced_on_nozzle_and_forced_off_beats_all_on() {
        let mut o = Overrides::new(3);
        o.nozzles = vec![NozzleMode::ForceOn, NozzleMode::ForceOff, NozzleMode::Auto];
        o.master = Master::Off;
        assert_eq!(over(&o, &[1.0, 1.0, 0.5], true), (vec![0.0; 3], vec![true; 3]));
        o.master = Master::AllOn;
        assert_eq!(
            over(&o, &[0.0, 1.0, 0.5], true),
            (vec![1.0, 0.0, 1.0], vec![true, true, true])
        );
        o.master = Master::Auto;
        assert_eq!(
            over(&o, &[0.0, 1.0, 0.5], true),
            (vec![1.0, 0.0, 0.5], vec![true, true, false])
        );
    }

    #[test]
    fn the_work_switch_off_closes_every_nozzle_even_with_master_all_on_and_forced_on_nozzles() {
        let mut o = Overrides::new(3);
        o.master = Master::AllOn;
        o.nozzles[0] = NozzleMode::ForceOn;
        o.work = WorkState::Off;
        assert_eq!(over(&o, &[1.0, 0.0, 0.5], true), (vec![0.0; 3], vec![true; 3]));
        // Closed by a closing layer, not held back by a safety rule.
        assert!(!o.held_back(&[0.0; 3]));
        // Under an open fail-safe too.
        assert_eq!(over(&o, &[1.0; 3], false), (vec![0.0; 3], vec![true; 3]));
        // On: the other layers decide again.
        o.work = WorkState::On;
        assert_eq!(over(&o, &[0.0, 0.0, 0.5], true), (vec![1.0; 3], vec![true; 3]));
        // No switch: the same.
        o.work = WorkState::Absent;
        assert_eq!(over(&o, &[0.0, 0.0, 0.5], true).0, vec![1.0; 3]);
    }

    #[test]
    fn opening_overrides_do_nothing_when_they_may_not_open() {
        let mut o = Overrides::new(2);
        o.master = Master::AllOn;
        o.nozzles[1] = NozzleMode::ForceOff;
        assert_eq!(over(&o, &[0.0, 1.0], false), (vec![0.0, 0.0], vec![false, true]));
        assert!(o.held_back(&[0.0, 0.0]));
        // An open fail-safe already opens what all-on would: nothing is held back.
        assert!(!o.held_back(&[1.0, 0.0]));
        o.master = Master::Off;
        assert!(!o.held_back(&[0.0, 0.0]));
    }
}
