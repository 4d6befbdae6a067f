//! Settings of the asking ahead chosen by measurement as a run goes.
//!
//! Some hints pay on one machine and cost on another: whether a mixture's small spheres
//! should plan the big spheres' grid (`CellList::set_plan_coarse`) depends on whether that
//! grid's lists and records stay in the last-level cache. On an AMD EPYC (32 MiB L3) leaving
//! them out ran 1.046 ± 0.005 times as fast at N = 10⁶ (σ1/σ2 = 4); on an Intel Xeon whose
//! guest saw ~12 MiB of cache, not asking for their members ran 0.90 (docs/PERFORMANCE.md,
//! thirty-fourth and thirty-fifth sessions). A setting of this kind changes which lines are
//! asked for, never the dynamics, so the engine can time both and keep the faster.

/// Events per epoch: ~30–60 ms at N = 10⁶, long against the clock's resolution and short
/// against a run.
pub const EPOCH: u32 = 1 << 15;
/// Epochs of a trial, the two settings alternating (even: as many of each), so that a drift
/// of the machine's speed weighs on both alike.
pub const TRIAL: u32 = 16;
/// Epochs the faster setting is then kept before the next trial: the trials, half of whose
/// epochs run the slower setting, take 1/16 of the run. (With 8 and 120, one trial in six
/// chose the slower setting at N = 10⁶, the two 5 % apart.)
pub const HOLD: u32 = 240;

/// A yes/no setting chosen by timing (see the module's documentation).
#[derive(Clone, Debug)]
pub struct Switch {
    /// The setting in force.
    on: bool,
    /// Events left in this epoch.
    left: u32,
    /// Epochs done in this trial or hold.
    epochs: u32,
    /// In a trial (else holding).
    trial: bool,
    /// A trial's epochs' times with the setting off and on, seconds (`TRIAL / 2` each).
    secs: [[f64; (TRIAL / 2) as usize]; 2],
    /// The clock at the epoch's start (None before the first tick).
    mark: Option<f64>,
}

impl Switch {
    /// A switch that starts a trial with the setting `on`.
    pub fn new(on: bool) -> Self {
        Switch {
            on,
            left: EPOCH,
            epochs: 0,
            trial: true,
            secs: [[0.0; (TRIAL / 2) as usize]; 2],
            mark: None,
        }
    }

    /// The setting in force.
    pub fn on(&self) -> bool {
        self.on
    }

    /// Count one event. At an epoch's end the clock is read (`now`, in seconds) and the
    /// setting returned if it changes.
    #[inline(always)]
    pub fn tick(&mut self, now: impl FnOnce() -> f64) -> Option<bool> {
        self.left -= 1;
        if self.left > 0 {
            return None;
        }
        self.left = EPOCH;
        let was = self.on;
        self.epoch_ended(now());
        (self.on != was).then_some(self.on)
    }

    #[cold]
    fn epoch_ended(&mut self, t: f64) {
        let Some(mark) = self.mark.replace(t) else {
            // The first epoch is not timed (the switch starts with its first tick).
            return;
        };
        self.epochs += 1;
        if !self.trial {
            if self.epochs == HOLD {
                (self.trial, self.epochs) = (true, 0);
            }
            return;
        }
        // Epochs alternate, so the k-th of a trial is the (k / 2)-th of its setting.
        self.secs[self.on as usize][((self.epochs - 1) / 2) as usize] = t - mark;
        if self.epochs < TRIAL {
            self.on = !self.on;
        } else {
            // The median epoch of each (of equal events) decides, ties to on: an epoch that
            // took in a pause of the caller's (the benchmark's other states, a protocol's
            // sampling) is an outlier, which a total would let decide.
            let median = |v: &mut [f64]| {
                v.sort_by(f64::total_cmp);
                0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
            };
            let [mut off, mut on] = self.secs;
            self.on = median(&mut on) <= median(&mut off);
            (self.trial, self.epochs) = (false, 0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `epochs` epochs of a switch whose setting `on` costs `cost(on)` seconds an epoch,
    /// returning the setting in force during each.
    fn run(cost: impl Fn(bool) -> f64, epochs: u32) -> Vec<bool> {
        let mut s = Switch::new(true);
        let mut t = 0.0;
        let mut seen = Vec::new();
        for _ in 0..epochs {
            seen.push(s.on());
            for _ in 0..EPOCH {
                let on = s.on();
                s.tick(|| {
                    t += cost(on);
                    t
                });
            }
        }
        seen
    }

    #[test]
    fn a_pause_in_one_epoch_does_not_decide_a_trial() {
        // The faster setting's third epoch takes in a pause of 100 epochs' time (the caller
        // doing something else): the median still sees it as faster.
        let mut s = Switch::new(true);
        let (mut t, mut epoch) = (0.0, 0);
        for _ in 0..=TRIAL {
            let on = s.on();
            for k in 0..EPOCH {
                s.tick(|| {
                    t += if on { 1.0 } else { 1.05 };
                    if epoch == 5 && k == EPOCH - 1 {
                        t += 100.0;
                    }
                    t
                });
            }
            epoch += 1;
        }
        assert!(s.on(), "the pause decided the trial");
    }

    #[test]
    fn a_switch_keeps_the_faster_setting_between_trials_whichever_it_is() {
        for faster in [false, true] {
            // 5 % apart, as the settings it chooses between measure.
            let seen = run(|on| if on == faster { 1.0 } else { 1.05 }, 1 + 2 * (TRIAL + HOLD));
            // The untimed first epoch, then each trial alternating, then the hold.
            let first_hold = (1 + TRIAL) as usize;
            let trial = &seen[1..first_hold];
            assert_eq!(
                trial.iter().filter(|&&on| on).count(),
                (TRIAL / 2) as usize,
                "{trial:?}"
            );
            let hold = &seen[first_hold..first_hold + HOLD as usize];
            assert!(hold.iter().all(|&on| on == faster), "faster {faster}: held {hold:?}");
            // A second trial, then the faster again.
            let second = first_hold + (HOLD + TRIAL) as usize;
            assert!(seen[first_hold + HOLD as usize..second].contains(&!faster));
            assert!(seen[second..].iter().all(|&on| on == faster));
        }
    }
}
