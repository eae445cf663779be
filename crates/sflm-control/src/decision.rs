//! Spray decisions along the wall: threshold with hysteresis, minimum on and off lengths, and a
//! conservative margin, all in metres of wall so that they hold through stops.
//!
//! The camera sees the wall at positions `x` (metres along the row, growing with travel). For
//! each nozzle the [`Decider`] turns the leaf fractions seen at successive positions into a
//! *plan*: a sequence of [`Transition`]s "from wall position `from_m` on, the nozzle is open
//! (or closed)". A transition replaces whatever was planned at or after its position, so a
//! later observation can still revise the part of the plan the nozzle has not reached
//! ([`crate::DelayLine::plan`] applies that rule).
//!
//! The stages, per nozzle, in wall position:
//! 1. **Threshold with hysteresis** (paper §4.1: open when the leaf area exceeds a user
//!    threshold in percent): a closed nozzle opens when the leaf percentage exceeds `on_pct`,
//!    an open one closes when it falls below `off_pct`. The state changes at the position of
//!    the sample that crossed the threshold.
//! 2. **Margin**: the open intervals are dilated along the travel, opening `margin_before_m`
//!    before and closing `margin_after_m` after the canopy (conservative spraying, §4.2).
//! 3. **Minimum lengths**: an open interval lasts at least `min_on_m`; a closed gap shorter than
//!    `min_off_m` is not made (the nozzle stays open through it), so valves do not chatter.
//!    Both are metres of wall, not seconds: at a stop nothing expires.

use sflm_core::check_range;

use crate::error::Error;

/// The decision parameters; see the [module documentation](self) for the stages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecisionConfig {
    /// A closed nozzle opens when its zone's leaf percentage exceeds this, `0 ..= 100`.
    pub on_pct: f64,
    /// An open nozzle closes when its zone's leaf percentage falls below this, `0 ..= on_pct`.
    pub off_pct: f64,
    /// Shortest open interval, metres of wall.
    pub min_on_m: f64,
    /// Shortest closed gap between two open intervals, metres of wall.
    pub min_off_m: f64,
    /// Opening this far before the canopy, metres of wall.
    pub margin_before_m: f64,
    /// Closing this far after the canopy, metres of wall.
    pub margin_after_m: f64,
}

impl Default for DecisionConfig {
    /// A 15 % threshold with 5 points of hysteresis (the paper's "order of a dozen" percent
    /// for young leaves, §4.1), 10 cm minimum lengths and 5 cm margins (a few centimetres
    /// against a nozzle's few decimetres of coverage, §4).
    fn default() -> Self {
        Self {
            on_pct: 15.0,
            off_pct: 10.0,
            min_on_m: 0.10,
            min_off_m: 0.10,
            margin_before_m: 0.05,
            margin_after_m: 0.05,
        }
    }
}

/// Longest length (minimum on/off, margins) accepted, metres.
const MAX_LENGTH_M: f64 = 100.0;

/// The hysteresis when none is given, points of leaf percentage (at most half the threshold,
/// see [`DecisionConfig::with_threshold`]).
pub const DEFAULT_HYSTERESIS_PCT: f64 = 5.0;

impl DecisionConfig {
    /// The defaults with a nozzle opening above `threshold_pct` (`0 ..= 100`) and closing
    /// `hysteresis_pct` points below it; the one rule of `sflm run` and `sflm eval spray`.
    ///
    /// Without a hysteresis given it is [`DEFAULT_HYSTERESIS_PCT`], but at most half the
    /// threshold: `off_pct = threshold − min(5, threshold / 2)`. A fixed 5 points clamped at 0
    /// (`max(threshold − 5, 0)`) would put the closing point at 0 % for any threshold up to 5 %,
    /// and a zone never holds less than 0 % leaf, so an open nozzle would never close; half the
    /// threshold keeps the closing point above 0 for every threshold above 0, and from 10 % up
    /// both rules agree. A hysteresis given must be 0 or below the threshold, for the same reason
    /// (else `Error::Parameter` naming `hysteresis_pct`, with the threshold as the bound).
    ///
    /// ```
    /// use sflm_control::DecisionConfig;
    /// assert_eq!(DecisionConfig::with_threshold(15.0, None)?.off_pct, 10.0);
    /// assert_eq!(DecisionConfig::with_threshold(4.0, None)?.off_pct, 2.0);
    /// assert_eq!(DecisionConfig::with_threshold(4.0, Some(1.0))?.off_pct, 3.0);
    /// assert!(DecisionConfig::with_threshold(4.0, Some(4.0)).is_err());
    /// # Ok::<(), sflm_control::Error>(())
    /// ```
    pub fn with_threshold(threshold_pct: f64, hysteresis_pct: Option<f64>) -> Result<Self, Error> {
        check_range("threshold_pct", threshold_pct, 0.0, 100.0)?;
        let h = match hysteresis_pct {
            None => DEFAULT_HYSTERESIS_PCT.min(threshold_pct / 2.0),
            Some(h) if h == 0.0 || (h > 0.0 && h < threshold_pct) => h,
            Some(h) => {
                return Err(Error::Parameter(sflm_core::OutOfRange {
                    name: "hysteresis_pct",
                    value: h,
                    min: 0.0,
                    max: threshold_pct,
                }));
            }
        };
        let config = Self {
            on_pct: threshold_pct,
            off_pct: threshold_pct - h,
            ..Self::default()
        };
        config.validate()?;
        Ok(config)
    }

    /// Checks every parameter against its range.
    pub fn validate(&self) -> Result<(), Error> {
        check_range("on_pct", self.on_pct, 0.0, 100.0)?;
        check_range("off_pct", self.off_pct, 0.0, self.on_pct)?;
        check_range("min_on_m", self.min_on_m, 0.0, MAX_LENGTH_M)?;
        check_range("min_off_m", self.min_off_m, 0.0, MAX_LENGTH_M)?;
        check_range("margin_before_m", self.margin_before_m, 0.0, MAX_LENGTH_M)?;
        check_range("margin_after_m", self.margin_after_m, 0.0, MAX_LENGTH_M)?;
        Ok(())
    }

    /// How far ahead of a nozzle a transition may be planned: the margin before the canopy
    /// plus the closed gap that a late opening can still cancel. A camera-to-nozzle offset
    /// shorter than this (plus the latency compensation) applies some transitions late.
    pub fn lookahead_m(&self) -> f64 {
        self.margin_before_m + self.margin_after_m + self.min_off_m
    }
}

/// One change of plan: from wall position `from_m` on, nozzle `nozzle` is `value`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Nozzle index, 0 for nozzle 1 (the lowest).
    pub nozzle: usize,
    /// Wall position from which the value holds, metres.
    pub from_m: f64,
    /// 0 closed, 1 open; a duty `0 ..= 1` in proportional mode.
    pub value: f32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct NozzleState {
    /// The hysteresis state of the last sample.
    open: bool,
    /// Where the current (or last) planned open interval starts.
    open_from_m: f64,
    /// Where the last planned open interval ends, if any.
    closed_from_m: Option<f64>,
}

/// The on/off decision of every nozzle, sample by sample along the wall.
#[derive(Debug, Clone, PartialEq)]
pub struct Decider {
    config: DecisionConfig,
    nozzles: Vec<NozzleState>,
    last_position_m: Option<f64>,
}

impl Decider {
    /// A decider for `nozzles` nozzles, all closed.
    pub fn new(config: DecisionConfig, nozzles: usize) -> Result<Self, Error> {
        config.validate()?;
        check_range("nozzles", nozzles as f64, 1.0, crate::MAX_NOZZLES as f64)?;
        let closed = NozzleState {
            open: false,
            open_from_m: f64::NEG_INFINITY,
            closed_from_m: None,
        };
        Ok(Self {
            config,
            nozzles: vec![closed; nozzles],
            last_position_m: None,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &DecisionConfig {
        &self.config
    }

    /// Replaces the configuration (an operator's new threshold), checked as
    /// [`Decider::new`] checks it; on a refusal nothing changes. The nozzles keep their state:
    /// the next samples are compared with the new thresholds, and the plan already made stands.
    pub fn set_config(&mut self, config: DecisionConfig) -> Result<(), Error> {
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// True when nozzle index `nozzle`'s zone is above threshold at the last sample (the
    /// hysteresis state, before margins and minimum lengths).
    ///
    /// # Panics
    /// If `nozzle` is not below the number of nozzles.
    pub fn is_above_threshold(&self, nozzle: usize) -> bool {
        self.nozzles[nozzle].open
    }

    /// The camera saw wall position `position_m` with leaf fractions `fractions` (`0 ..= 1`,
    /// `fractions[0]` for nozzle 1): appends the resulting changes of plan to `out`.
    ///
    /// Positions must not decrease (a repeated position, at a stop, is fine).
    pub fn update(&mut self, position_m: f64, fractions: &[f64], out: &mut Vec<Transition>) -> Result<(), Error> {
        check_range("wall_position_m", position_m, f64::MIN, f64::MAX)?;
        if let Some(last) = self.last_position_m
            && position_m < last
        {
            return Err(Error::Reversing {
                what: "wall_position_m",
                from_m: last,
                to_m: position_m,
            });
        }
        if fractions.len() != self.nozzles.len() {
            return Err(Error::Length {
                what: "leaf_fractions",
                got: fractions.len(),
                expected: self.nozzles.len(),
            });
        }
        for &f in fractions {
            check_range("leaf_fraction", f, 0.0, 1.0)?;
        }
        self.last_position_m = Some(position_m);
        let c = self.config;
        for (i, (state, &f)) in self.nozzles.iter_mut().zip(fractions).enumerate() {
            let pct = f * 100.0;
            if !state.open && pct > c.on_pct {
                state.open = true;
                let from = position_m - c.margin_before_m;
                match state.closed_from_m {
                    // The gap since the last interval would be too short: stay open through it.
                    // The open interval keeps its start, for the minimum length.
                    Some(closed) if from < closed + c.min_off_m => {
                        out.push(Transition {
                            nozzle: i,
                            from_m: closed,
                            value: 1.0,
                        });
                    }
                    _ => {
                        state.open_from_m = from;
                        out.push(Transition {
                            nozzle: i,
                            from_m: from,
                            value: 1.0,
                        });
                    }
                }
                state.closed_from_m = None;
            } else if state.open && pct < c.off_pct {
                state.open = false;
                let from = (position_m + c.margin_after_m).max(state.open_from_m + c.min_on_m);
                state.closed_from_m = Some(from);
                out.push(Transition {
                    nozzle: i,
                    from_m: from,
                    value: 0.0,
                });
            }
        }
        Ok(())
    }
}

/// Proportional mode (beyond the paper, its §4.4 future work): a duty cycle `0 ..= 1` for a PWM
/// valve from the leaf fraction, 0 up to `zero_pct`, 1 from `full_pct`, linear in between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proportional {
    /// Leaf percentage at and below which the duty is 0.
    pub zero_pct: f64,
    /// Leaf percentage at and above which the duty is 1.
    pub full_pct: f64,
}

impl Proportional {
    /// A mapping with `0 <= zero_pct < full_pct <= 100`.
    pub fn new(zero_pct: f64, full_pct: f64) -> Result<Self, Error> {
        check_range("zero_pct", zero_pct, 0.0, 100.0)?;
        check_range("full_pct", full_pct, zero_pct + 1e-9, 100.0)?;
        Ok(Self { zero_pct, full_pct })
    }

    /// The duty for leaf fraction `fraction` (`0 ..= 1`; values outside, or NaN, are clamped
    /// into it: NaN gives 0).
    pub fn duty(&self, fraction: f64) -> f64 {
        let pct = if fraction.is_nan() { 0.0 } else { fraction * 100.0 };
        ((pct - self.zero_pct) / (self.full_pct - self.zero_pct)).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reference plan, as simple as possible: "from `from_m` on" replaces what follows.
    fn state_at(plan: &[Transition], x_m: f64) -> f32 {
        let mut kept: Vec<&Transition> = Vec::new();
        for t in plan {
            kept.retain(|k| k.from_m < t.from_m);
            kept.push(t);
        }
        kept.iter().rev().find(|t| t.from_m <= x_m).map_or(0.0, |t| t.value)
    }

    fn bare() -> DecisionConfig {
        DecisionConfig {
            on_pct: 15.0,
            off_pct: 10.0,
            min_on_m: 0.0,
            min_off_m: 0.0,
            margin_before_m: 0.0,
            margin_after_m: 0.0,
        }
    }

    /// Runs one nozzle over `(position, fraction)` samples.
    fn run(config: DecisionConfig, samples: &[(f64, f64)]) -> Vec<Transition> {
        let mut d = Decider::new(config, 1).unwrap();
        let mut out = Vec::new();
        for &(x, f) in samples {
            d.update(x, &[f], &mut out).unwrap();
        }
        out
    }

    #[test]
    fn hysteresis_opens_above_on_and_closes_below_off() {
        let fractions = [0.05, 0.20, 0.12, 0.08, 0.12, 0.16, 0.14];
        let samples: Vec<(f64, f64)> = fractions.iter().enumerate().map(|(i, &f)| (i as f64, f)).collect();
        let plan = run(bare(), &samples);
        let want = [(1.0, 1.0), (3.0, 0.0), (5.0, 1.0)];
        let got: Vec<(f64, f32)> = plan.iter().map(|t| (t.from_m, t.value)).collect();
        assert_eq!(got, want);
        // Exactly at the thresholds nothing changes: "exceeds" and "falls below" are strict.
        assert!(run(bare(), &[(0.0, 0.15)]).is_empty());
    }

    #[test]
    fn minimum_on_extends_a_short_interval() {
        let config = DecisionConfig {
            min_on_m: 0.30,
            ..bare()
        };
        let plan = run(config, &[(1.00, 0.5), (1.05, 0.0)]);
        assert_eq!(plan[1].from_m, 1.30);
        assert_eq!(state_at(&plan, 1.29), 1.0);
        assert_eq!(state_at(&plan, 1.30), 0.0);
        // A long interval is not touched.
        let plan = run(config, &[(1.0, 0.5), (2.0, 0.0)]);
        assert_eq!(plan[1].from_m, 2.0);
    }

    #[test]
    fn minimum_off_keeps_a_short_gap_open() {
        let config = DecisionConfig {
            min_off_m: 0.30,
            ..bare()
        };
        let plan = run(config, &[(1.0, 0.5), (2.0, 0.0), (2.1, 0.5), (3.0, 0.0), (3.5, 0.5)]);
        for x in [1.0, 1.99, 2.0, 2.05, 2.1, 2.99] {
            assert_eq!(state_at(&plan, x), 1.0, "x = {x}");
        }
        // A gap of 0.5 m >= 0.3 m is made.
        assert_eq!(state_at(&plan, 3.2), 0.0);
        assert_eq!(state_at(&plan, 3.5), 1.0);
    }

    #[test]
    fn margin_dilates_the_open_interval_along_the_travel() {
        let config = DecisionConfig {
            margin_before_m: 0.2,
            margin_after_m: 0.3,
            ..bare()
        };
        // Canopy on 1.00 ..< 2.00 m, sampled every centimetre.
        let samples: Vec<(f64, f64)> = (0..400)
            .map(|i| {
                let x = i as f64 * 0.01;
                (
                    x,
                    if (1.0 - 1e-9..2.0 - 1e-9).contains(&x) {
                        1.0
                    } else {
                        0.0
                    },
                )
            })
            .collect();
        let plan = run(config, &samples);
        assert!(
            (plan[0].from_m - 0.8).abs() < 1e-9 && (plan[1].from_m - 2.3).abs() < 1e-9,
            "{plan:?}"
        );
        // Two canopies 0.4 m apart: the dilated intervals overlap and merge.
        let plan = run(config, &[(1.0, 1.0), (2.0, 0.0), (2.4, 1.0), (3.0, 0.0)]);
        for x in [0.8, 2.0, 2.3, 2.35, 3.29] {
            assert_eq!(state_at(&plan, x), 1.0, "x = {x}");
        }
        assert_eq!(state_at(&plan, 3.3), 0.0);
    }

    #[test]
    fn a_stop_holds_and_a_reversal_is_refused() {
        let config = DecisionConfig {
            min_on_m: 0.5,
            ..bare()
        };
        let mut d = Decider::new(config, 1).unwrap();
        let mut out = Vec::new();
        d.update(1.0, &[0.5], &mut out).unwrap();
        // Standing still for many frames does not use up the minimum length.
        for _ in 0..1000 {
            d.update(1.0, &[0.5], &mut out).unwrap();
        }
        d.update(1.0, &[0.0], &mut out).unwrap();
        assert_eq!(out.last().map(|t| t.from_m), Some(1.5));
        assert_eq!(
            d.update(0.9, &[0.0], &mut out),
            Err(Error::Reversing {
                what: "wall_position_m",
                from_m: 1.0,
                to_m: 0.9
            })
        );
    }

    #[test]
    fn inputs_and_parameters_are_checked() {
        let mut d = Decider::new(bare(), 2).unwrap();
        let mut out = Vec::new();
        assert!(matches!(d.update(0.0, &[0.1], &mut out), Err(Error::Length { .. })));
        assert!(matches!(
            d.update(0.0, &[0.1, f64::NAN], &mut out),
            Err(Error::Parameter(sflm_core::OutOfRange {
                name: "leaf_fraction",
                ..
            }))
        ));
        assert!(matches!(
            d.update(0.0, &[0.1, 1.5], &mut out),
            Err(Error::Parameter(sflm_core::OutOfRange {
                name: "leaf_fraction",
                ..
            }))
        ));
        let bad = DecisionConfig {
            off_pct: 20.0,
            ..bare()
        };
        assert!(matches!(
            Decider::new(bad, 1),
            Err(Error::Parameter(sflm_core::OutOfRange { name: "off_pct", .. }))
        ));
        assert!(Decider::new(bare(), 0).is_err());
        assert!(
            DecisionConfig {
                min_on_m: -0.1,
                ..bare()
            }
            .validate()
            .is_err()
        );
        DecisionConfig::default().validate().unwrap();
    }

    #[test]
    fn proportional_duty_from_the_leaf_fraction() {
        let p = Proportional::new(10.0, 60.0).unwrap();
        assert_eq!(p.duty(0.0), 0.0);
        assert_eq!(p.duty(0.10), 0.0);
        assert!((p.duty(0.35) - 0.5).abs() < 1e-12);
        assert_eq!(p.duty(0.60), 1.0);
        assert_eq!(p.duty(1.0), 1.0);
        assert_eq!(p.duty(f64::NAN), 0.0);
        assert!(Proportional::new(60.0, 10.0).is_err());
        assert!(Proportional::new(-1.0, 10.0).is_err());
    }
}
