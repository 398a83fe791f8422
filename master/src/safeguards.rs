//! Safeguards of a coupled run (issue 15): a detector of growing step-to-step (period-2)
//! oscillations of the coupled inputs, and the limit-cycle criterion over consecutive beats.
//!
//! Oscillation. With the accepted inputs p_k of consecutive steps, the second difference
//! d_k = p_{k+1} - 2 p_k + p_{k-1} of a smooth signal is h^2 p'' (small, of one sign over many
//! steps), while an interface mode with the eigenvalue lambda < 0 adds (-1)^k |lambda|^k, whose
//! second difference alternates in sign at every step and grows by |lambda| per step
//! (docs/verification-lv3d.md, "Mechanism"). An input is *oscillating* at step k when its last
//! four second differences alternate in sign; its alternating amplitude is the smallest |d| of
//! those four (a single kink, e.g. a valve opening, gives one large and two small ones).
//! The detector stops the run when, for any input,
//! * within a beat: over the last `window` steps d alternates at every step, every |d| is at
//!   least `floor`, and |d| grew by `growth` from the first to the last of them; or
//! * from beat to beat: the largest alternating amplitude of a beat is at least `beat_floor`
//!   and at least `beat_growth` times that of the beat before (which the slow, beat-to-beat
//!   growth of a weakly unstable mode shows before it takes over).
//!
//! Limit cycle. The circulation's criterion (|SV_diff| below its threshold at a cycle end) is
//! read at every beat end; the master declares the limit cycle at the end of the first beat at
//! which it has held for `consecutive` beat ends in a row and no input oscillated (alternating
//! amplitude above `floor_active`) during those beats.

/// Thresholds of the oscillation detector (in the inputs' unit, mmHg).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct OscillationOptions {
    pub window: usize,
    pub floor: f64,
    pub growth: f64,
    pub beat_floor: f64,
    pub beat_growth: f64,
    /// An alternating amplitude above this marks the beat as oscillating (limit cycle withheld).
    pub floor_active: f64,
}

impl Default for OscillationOptions {
    fn default() -> Self {
        Self {
            window: 6,
            floor: 5.0,
            growth: 4.0,
            beat_floor: 2.0,
            beat_growth: 1.5,
            floor_active: 2.0,
        }
    }
}

/// What the detector found.
#[derive(Debug, Clone, PartialEq)]
pub struct Oscillation {
    /// Index of the input.
    pub input: usize,
    /// Time of the step at which it fired.
    pub t: f64,
    /// Time of the first step of the current run of sign alternations.
    pub since: f64,
    /// The alternating amplitude (|second difference|) now and at the start of the evidence.
    pub amplitude: f64,
    pub amplitude_before: f64,
    /// "within a beat" or "from beat to beat".
    pub how: &'static str,
    /// Largest alternating amplitude per completed beat (oldest first).
    pub beat_amplitudes: Vec<f64>,
}

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct Track {
    /// last three accepted values and times
    p: Vec<(f64, f64)>,
    /// second differences of consecutive steps (value, time of the middle step), newest last
    d: Vec<(f64, f64)>,
    /// start time of the current alternation run
    since: Option<f64>,
    /// largest alternating amplitude in the current beat, and per completed beat
    beat_max: f64,
    beats: Vec<f64>,
}

/// Streaming detector over the accepted steps of a run (serializes for `crate::checkpoint`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct OscillationMonitor {
    pub opts: OscillationOptions,
    tracks: Vec<Track>,
    t0: f64,
    cycle: Option<f64>,
    beat: i64,
}

impl OscillationMonitor {
    pub fn new(n: usize, t0: f64, cycle: Option<f64>) -> Self {
        Self {
            opts: OscillationOptions::default(),
            tracks: vec![Track::default(); n],
            t0,
            cycle,
            beat: 0,
        }
    }

    fn beat_of(&self, t: f64) -> i64 {
        match self.cycle {
            // the beat of the step that ends at t
            Some(c) if c > 0.0 => ((t - self.t0) / c - 1e-9).floor() as i64,
            _ => 0,
        }
    }

    /// Whether an input oscillated (alternating amplitude above `floor_active`) in the current
    /// or the last completed beat.
    pub fn active(&self) -> bool {
        self.tracks.iter().any(|tr| {
            tr.beat_max > self.opts.floor_active
                || tr.beats.last().is_some_and(|&a| a > self.opts.floor_active)
        })
    }

    /// Largest alternating amplitude of each input in the current beat so far.
    pub fn current_amplitudes(&self) -> Vec<f64> {
        self.tracks.iter().map(|t| t.beat_max).collect()
    }

    /// Feed the accepted inputs at time t (the end of an accepted step).
    pub fn push(&mut self, t: f64, p: &[f64]) -> Option<Oscillation> {
        let beat = self.beat_of(t);
        let new_beat = beat != self.beat;
        self.beat = beat;
        let o = self.opts.clone();
        let mut found = None;
        for (i, tr) in self.tracks.iter_mut().enumerate() {
            if new_beat {
                tr.beats.push(tr.beat_max);
                tr.beat_max = 0.0;
                let nb = tr.beats.len();
                if found.is_none() && nb >= 2 {
                    let (a0, a1) = (tr.beats[nb - 2], tr.beats[nb - 1]);
                    if a1 >= o.beat_floor && a1 >= o.beat_growth * a0 {
                        found = Some(Oscillation {
                            input: i,
                            t,
                            since: tr.since.unwrap_or(t),
                            amplitude: a1,
                            amplitude_before: a0,
                            how: "from beat to beat",
                            beat_amplitudes: tr.beats.clone(),
                        });
                    }
                }
            }
            tr.p.push((t, p[i]));
            if tr.p.len() > 3 {
                tr.p.remove(0);
            }
            if tr.p.len() < 3 {
                continue;
            }
            let d = tr.p[2].1 - 2.0 * tr.p[1].1 + tr.p[0].1;
            tr.d.push((d, tr.p[1].0));
            if tr.d.len() > o.window.max(4) {
                tr.d.remove(0);
            }
            let nd = tr.d.len();
            let alternates = |k: usize| tr.d[k].0 * tr.d[k - 1].0 < 0.0;
            if nd >= 2 && alternates(nd - 1) {
                if tr.since.is_none() {
                    tr.since = Some(tr.d[nd - 2].1);
                }
            } else {
                tr.since = None;
            }
            if nd >= 4 && (nd - 3..nd).all(alternates) {
                let amp = tr.d[nd - 4..]
                    .iter()
                    .map(|x| x.0.abs())
                    .fold(f64::INFINITY, f64::min);
                tr.beat_max = tr.beat_max.max(amp);
            }
            if found.is_none()
                && nd >= o.window
                && (1..nd).all(alternates)
                && tr.d.iter().all(|x| x.0.abs() >= o.floor)
                && tr.d[nd - 1].0.abs() >= o.growth * tr.d[0].0.abs()
            {
                found = Some(Oscillation {
                    input: i,
                    t,
                    since: tr.since.unwrap_or(tr.d[0].1),
                    amplitude: d.abs(),
                    amplitude_before: tr.d[0].0.abs(),
                    how: "within a beat",
                    beat_amplitudes: tr.beats.clone(),
                });
            }
        }
        found
    }
}

impl Oscillation {
    /// One line for the diagnosis, with the input's label.
    pub fn describe(&self, label: &str, cycle: Option<f64>, t0: f64) -> String {
        let beat = |t: f64| match cycle {
            Some(c) if c > 0.0 => format!(
                " (beat {}, {:.3} s into it)",
                ((t - t0) / c + 1e-9).floor() as i64 + 1,
                (t - t0).rem_euclid(c)
            ),
            _ => String::new(),
        };
        let amps: Vec<String> = self
            .beat_amplitudes
            .iter()
            .map(|a| format!("{a:.3}"))
            .collect();
        format!(
            "growing step-to-step (period-2) oscillation of p_{label} ({}): |second difference| {:.3} -> {:.3} mmHg, alternating in sign at every step since t = {:.4} s{}; detected at t = {:.4} s{}; largest alternating amplitude per beat: [{}] mmHg",
            self.how,
            self.amplitude_before,
            self.amplitude,
            self.since,
            beat(self.since),
            self.t,
            beat(self.t),
            amps.join(", ")
        )
    }
}

/// The limit-cycle criterion over consecutive beat ends (serializes for `crate::checkpoint`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct LimitCycle {
    pub consecutive: usize,
    t0: f64,
    cycle: f64,
    /// criterion value at each beat end so far, with whether an oscillation was active
    ends: Vec<(bool, bool)>,
    last_beat: i64,
    pub declared: Option<(f64, usize)>,
}

impl LimitCycle {
    pub fn new(t0: f64, cycle: f64) -> Self {
        Self {
            consecutive: 2,
            t0,
            cycle,
            ends: Vec::new(),
            last_beat: 0,
            declared: None,
        }
    }

    /// Feed the criterion's value after an accepted step ending at t. Returns Some(beat) (1-based)
    /// the first time the limit cycle is declared.
    pub fn observe(&mut self, t: f64, criterion: bool, oscillating: bool) -> Option<usize> {
        let beat = ((t - self.t0) / self.cycle + 1e-9).floor() as i64;
        if beat <= self.last_beat {
            return None;
        }
        self.last_beat = beat;
        self.ends.push((criterion, oscillating));
        let n = self.ends.len();
        if self.declared.is_none()
            && n >= self.consecutive
            && self.ends[n - self.consecutive..]
                .iter()
                .all(|&(c, o)| c && !o)
        {
            self.declared = Some((t, n));
            return Some(n);
        }
        None
    }

    /// Criterion values at the beat ends so far.
    pub fn history(&self) -> Vec<bool> {
        self.ends.iter().map(|e| e.0).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(
        m: &mut OscillationMonitor,
        h: f64,
        n: usize,
        f: impl Fn(usize) -> f64,
    ) -> Option<Oscillation> {
        for k in 0..n {
            if let Some(o) = m.push((k + 1) as f64 * h, &[f(k)]) {
                return Some(o);
            }
        }
        None
    }

    /// A smooth beat (sine of 100 mmHg, 2 ms steps) with a kink each beat and a decaying
    /// alternation is not flagged; a mode growing by 1.5 per step is flagged within the beat,
    /// where it started.
    #[test]
    fn flags_growing_alternation_only() {
        let h = 2e-3;
        let smooth = |k: usize| {
            let t = k as f64 * h;
            60.0 + 50.0 * (2.0 * std::f64::consts::PI * t / 1.2).sin()
                + if (k % 600) > 300 { 10.0 } else { 0.0 }
        };
        let mut m = OscillationMonitor::new(1, 0.0, Some(1.2));
        assert!(feed(&mut m, h, 3000, smooth).is_none());
        let mut m = OscillationMonitor::new(1, 0.0, Some(1.2));
        let decaying = |k: usize| {
            smooth(k)
                + if k >= 100 {
                    20.0 * (-1f64).powi(k as i32) * 0.7f64.powi((k - 100) as i32)
                } else {
                    0.0
                }
        };
        assert!(feed(&mut m, h, 3000, decaying).is_none());
        assert!(!m.active());
        let mut m = OscillationMonitor::new(1, 0.0, Some(1.2));
        let growing = |k: usize| {
            smooth(k)
                + if k >= 200 {
                    0.01 * (-1f64).powi(k as i32) * 1.5f64.powi((k - 200) as i32)
                } else {
                    0.0
                }
        };
        let o = feed(&mut m, h, 3000, growing).expect("flagged");
        assert_eq!(o.how, "within a beat");
        assert!((o.since - 0.4).abs() < 0.01, "since {}", o.since);
        assert!(o.t < 0.45, "{}", o.t);
    }

    /// A short burst at the same phase of every beat, three times larger each beat (the
    /// observed mode of the 3D LV scenes), is flagged at the end of the beat where it first
    /// exceeds beat_floor with the growth.
    #[test]
    fn flags_beat_to_beat_growth() {
        let h = 2e-3;
        let burst = |k: usize| {
            let b = k / 600;
            let j = k % 600;
            let a = 0.1 * 3f64.powi(b as i32);
            if (340..346).contains(&j) {
                a * (-1f64).powi(j as i32)
            } else {
                0.0
            }
        };
        let mut m = OscillationMonitor::new(1, 0.0, Some(1.2));
        let o = feed(&mut m, h, 6000, burst).expect("flagged");
        assert_eq!(o.how, "from beat to beat");
        // amplitudes |d| = 4 a: 0.4, 1.2, 3.6 -> flagged at the end of beat 3
        assert!((o.t - 3.602).abs() < 1e-9, "{}", o.t);
        assert_eq!(o.beat_amplitudes.len(), 3);
        assert!(o.describe("LV", Some(1.2), 0.0).contains("p_LV"));
    }

    #[test]
    fn limit_cycle_needs_consecutive_beats_without_oscillation() {
        let mut lc = LimitCycle::new(0.0, 1.0);
        let mut got = None;
        // criterion at beat ends 1..6: F T F T T T; oscillating at beat 4
        let crit = [false, true, false, true, true, true];
        let osc = [false, false, false, true, false, false];
        for k in 0..600 {
            let t = (k + 1) as f64 * 0.01;
            let b = ((t + 1e-9).floor() as usize).saturating_sub(1).min(5);
            if let Some(n) = lc.observe(t, crit[b], osc[b]) {
                got.get_or_insert(n);
            }
        }
        assert_eq!(got, Some(6));
    }
}
