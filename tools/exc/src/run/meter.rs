//! The numbers of each cycle of `exc run`, from the channels as a log reader would compute
//! them (no I/O here: the run feeds the samples in).
//!
//! A cycle runs from the end of the previous one (step 0 for the first) to the
//! controller's `Done` for it: return to the plan's start, dig, raise, pour. Its
//! `payload_t` is the soil in the bucket when the tip is first 0.5 m above the ground as
//! it is then (after touching the soil), and `cycle_s` is the time from the plan's start
//! (the end of the return) to that point, as in `exc sim`; `total_cycle_s` runs from the
//! cycle's start to `Done`, and `dumped_t` is what reached the truck.
//! The estimate is judged (against the pattern and against the truth) up to the weighing,
//! as in `exc sim`; overload episodes and the peak contact force cover the whole cycle.
//! `max_depth_m` is the deepest tip below the original ground: the trench's depth so far.

use std::collections::BTreeMap;

use exc_messages::{ControllerStatus, CyclePhase, ForceEstimate, SimGroundTruth};
use exc_plant::scenario::TerrainSpec;
use exc_plant::weighing::Weighing;
use exc_plant::world::Overloads;

/// How many unpaired samples of each side are kept (4 s at 1 kHz).
const UNPAIRED: usize = 4000;

/// One finished (or interrupted) cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleNumbers {
    /// 1, 2, …
    pub cycle: u32,
    /// Soil in the bucket at the weighing (kg).
    pub payload_kg: f64,
    /// From the plan's start to the weighing (s).
    pub cycle_s: f64,
    /// From the cycle's start to its end (s).
    pub total_cycle_s: f64,
    /// Poured into the truck during the cycle (kg).
    pub dumped_kg: f64,
    /// Peak contact force (N).
    pub peak_force_n: f64,
    /// Deepest tip below the original ground (m).
    pub max_depth_m: f64,
    /// Lift, drag and stall episodes.
    pub episodes: [u32; 3],
    /// Time in lift, drag and stall, s.
    pub overload_kind_s: [f64; 3],
    /// Time with any overload on, s.
    pub overload_s: f64,
    /// RMS of the estimate minus the pattern where the pattern is defined (N).
    pub force_rmse_n: Option<f64>,
    /// RMS of the estimate minus the true external force (N).
    pub observer_rmse_n: Option<f64>,
    /// The controller's own weighing of what its cut swept (× rated load), as its last
    /// status of the cut said (`None` when none said it: the fill not followed).
    pub swept_fill_ratio: Option<f64>,
    /// The cycle reached `Done`.
    pub finished: bool,
}

/// The cycle being measured.
#[derive(Debug, Clone)]
struct Current {
    number: u32,
    start_step: u64,
    /// The step at which the plan began (the return over), and the status stamp that
    /// said so until a truth sample reaches it.
    plan_step: Option<u64>,
    plan_stamp_ns: Option<u64>,
    start_dumped_kg: f64,
    /// Payload (kg), step and stamp at the weighing (a contact force counts as digging).
    weighing: Weighing<(f64, u64, u64)>,
    peak_force_n: f64,
    max_depth_m: f64,
    overloads: Overloads,
    last_step: u64,
    soil_kg: f64,
    dumped_kg: f64,
    external: BTreeMap<u64, (f64, f64)>,
    estimated: BTreeMap<u64, (f64, f64)>,
    observer_sq: (f64, usize),
    pattern_sq: (f64, usize),
    swept_fill_ratio: Option<f64>,
}

impl Current {
    fn new(number: u32, start_step: u64, start_dumped_kg: f64) -> Self {
        Self {
            number,
            start_step,
            plan_step: None,
            plan_stamp_ns: None,
            start_dumped_kg,
            weighing: Weighing::new(),
            peak_force_n: 0.0,
            max_depth_m: 0.0,
            overloads: Overloads::default(),
            last_step: start_step,
            soil_kg: 0.0,
            dumped_kg: start_dumped_kg,
            external: BTreeMap::new(),
            estimated: BTreeMap::new(),
            observer_sq: (0.0, 0),
            pattern_sq: (0.0, 0),
            swept_fill_ratio: None,
        }
    }

    /// Whether a sample stamped `stamp_ns` is before the weighing (or there is none yet).
    fn before_weighing(&self, stamp_ns: u64) -> bool {
        self.weighing.weighed().is_none_or(|(_, _, w)| stamp_ns < w)
    }

    fn add_observer_error(&mut self, (ex, ez): (f64, f64), (x, z): (f64, f64)) {
        self.observer_sq.0 += (ex - x).powi(2) + (ez - z).powi(2);
        self.observer_sq.1 += 1;
    }

    fn numbers(&self, finished: bool) -> CycleNumbers {
        let rms = |(sum, n): (f64, usize)| (n > 0).then(|| (sum / n as f64).sqrt());
        let seconds = |step: u64| step.saturating_sub(self.start_step) as f64 * 1e-3;
        let (payload_kg, weighed_step, _) =
            (self.weighing.weighed()).unwrap_or((self.soil_kg, self.last_step, 0));
        let o = &self.overloads;
        CycleNumbers {
            cycle: self.number,
            payload_kg,
            cycle_s: weighed_step.saturating_sub(self.plan_step.unwrap_or(self.start_step)) as f64
                * 1e-3,
            total_cycle_s: seconds(self.last_step),
            dumped_kg: self.dumped_kg - self.start_dumped_kg,
            peak_force_n: self.peak_force_n,
            max_depth_m: self.max_depth_m,
            episodes: [o.lift, o.drag, o.stall].map(|e| e.episodes),
            overload_kind_s: [o.lift, o.drag, o.stall].map(|e| e.seconds),
            overload_s: o.any.seconds,
            force_rmse_n: rms(self.pattern_sq),
            observer_rmse_n: rms(self.observer_sq),
            swept_fill_ratio: self.swept_fill_ratio,
            finished,
        }
    }
}

fn keep(unpaired: &mut BTreeMap<u64, (f64, f64)>, stamp_ns: u64, value: (f64, f64)) {
    unpaired.insert(stamp_ns, value);
    while unpaired.len() > UNPAIRED {
        unpaired.pop_first();
    }
}

/// Cycle after cycle, from ground truth, force estimates and controller statuses.
#[derive(Debug, Clone)]
pub struct RunMeter {
    terrain: TerrainSpec,
    /// Steps after which a cycle that never rose to the weighing height is weighed.
    weigh_by_steps: u64,
    current: Current,
    /// The plan cycle the current cycle follows, once the controller has reported it.
    plan_cycle: Option<u64>,
    /// The stamp at which the controller reported the current cycle `Done`.
    done_stamp_ns: Option<u64>,
    finished: Vec<CycleNumbers>,
}

impl RunMeter {
    /// Measures cycles on ground that started as `terrain`; a cycle not weighed within
    /// `weigh_by_steps` of its start is weighed then (a plan made for other ground).
    pub fn new(terrain: TerrainSpec, weigh_by_steps: u64) -> Self {
        Self {
            terrain,
            weigh_by_steps,
            current: Current::new(1, 0, 0.0),
            done_stamp_ns: None,
            finished: Vec::new(),
            plan_cycle: None,
        }
    }

    /// A controller status: `Done` for the cycle being measured ends it at its stamp.
    /// Statuses must be given before the truth received with them.
    pub fn on_status(&mut self, status: &ControllerStatus) {
        // The plan cycle being measured is the first one the controller reports working
        // on (plan numbers need not follow ours: a planner that had no plan moves on to a
        // new number).
        let ours = match self.plan_cycle {
            Some(cycle) => cycle,
            None if status.phase != CyclePhase::Idle => {
                self.plan_cycle = Some(status.cycle);
                status.cycle
            }
            None => return,
        };
        if status.cycle != ours {
            return;
        }
        // The cut's swept fill only grows until the cut is over.
        if status.swept_fill_ratio > 0.0
            && matches!(
                status.phase,
                CyclePhase::Digging | CyclePhase::Finishing | CyclePhase::Dumping
            )
        {
            let seen = self.current.swept_fill_ratio.get_or_insert(0.0);
            *seen = seen.max(status.swept_fill_ratio);
        }
        match status.phase {
            CyclePhase::Done if self.done_stamp_ns.is_none() => {
                self.done_stamp_ns = Some(status.header.stamp_ns);
            }
            CyclePhase::Approach | CyclePhase::Digging
                if self.current.plan_stamp_ns.is_none() && self.current.number > 1 =>
            {
                self.current.plan_stamp_ns = Some(status.header.stamp_ns);
            }
            _ => {}
        }
    }

    /// One ground-truth sample.
    pub fn on_truth(&mut self, t: &SimGroundTruth) {
        if let Some(done) = self.done_stamp_ns
            && t.header.stamp_ns > done
        {
            let numbers = self.current.numbers(true);
            self.finished.push(numbers);
            let (next, step, dumped) = (
                self.current.number + 1,
                self.current.last_step,
                self.current.dumped_kg,
            );
            self.current = Current::new(next, step, dumped);
            self.done_stamp_ns = None;
            self.plan_cycle = None;
        }
        let c = &mut self.current;
        if c.plan_step.is_none() && c.plan_stamp_ns.is_some_and(|p| t.header.stamp_ns >= p) {
            c.plan_step = Some(t.step);
        }
        let dt_s = t.step.saturating_sub(c.last_step) as f64 * 1e-3;
        c.last_step = t.step;
        c.dumped_kg = t.dumped_soil_kg;
        c.soil_kg = t.bucket_soil_kg;
        let force = t.contact.force_norm_n();
        c.peak_force_n = c.peak_force_n.max(force);
        let original = self.terrain.ground_z_at_m(t.tip.x_m);
        c.max_depth_m = c.max_depth_m.max(original - t.tip.z_m);
        // The plant decides each episode (with its hysteresis); a cycle counts them.
        c.overloads
            .follow([t.base_lifted, t.base_dragged, t.relief_stalled], dt_s);
        let weighed = (t.bucket_soil_kg, t.step, t.header.stamp_ns);
        let height_m = t.tip.z_m - t.ground_z_m;
        if !c.weighing.sample(force > 0.0, height_m, || weighed) {
            // Counted from the plan's start, as `exc sim` does (not the return before it).
            let plan_start = c.plan_step.unwrap_or(c.start_step);
            if t.step.saturating_sub(plan_start) >= self.weigh_by_steps {
                c.weighing.force(|| weighed);
            }
        }
        if c.before_weighing(t.header.stamp_ns) {
            let truth = (t.external.force_x_n, t.external.force_z_n);
            match c.estimated.remove(&t.header.stamp_ns) {
                Some(estimate) => c.add_observer_error(estimate, truth),
                None => keep(&mut c.external, t.header.stamp_ns, truth),
            }
        }
    }

    /// One force estimate (judged only before the weighing, like `exc sim`: the one
    /// answering the step that reached it was published before that step was made).
    pub fn on_estimate(&mut self, e: &ForceEstimate) {
        let c = &mut self.current;
        if !e.valid || !c.before_weighing(e.header.stamp_ns) {
            return;
        }
        let estimate = (e.tip.force_x_n, e.tip.force_z_n);
        match c.external.remove(&e.header.stamp_ns) {
            Some(truth) => c.add_observer_error(estimate, truth),
            None => keep(&mut c.estimated, e.header.stamp_ns, estimate),
        }
        if e.pattern_force_n > 0.0 {
            c.pattern_sq.0 += (e.force_norm_n - e.pattern_force_n).powi(2);
            c.pattern_sq.1 += 1;
        }
    }

    /// The cycles finished so far, and the one under way when its `Done` is known (the
    /// truth after it has not arrived yet).
    pub fn finished(&self) -> Vec<CycleNumbers> {
        let mut all = self.finished.clone();
        if self.done_stamp_ns.is_some() {
            all.push(self.current.numbers(true));
        }
        all
    }

    /// The cycle under way, unfinished (for a run that stopped early).
    pub fn current(&self) -> CycleNumbers {
        self.current.numbers(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exc_messages::{Header, TipPose, TipWrench};

    fn truth(step: u64, x_m: f64, z_m: f64, contact_n: f64, soil_kg: f64) -> SimGroundTruth {
        SimGroundTruth {
            header: Header {
                stamp_ns: step * 1_000_000,
                ..Default::default()
            },
            step,
            tip: TipPose {
                x_m,
                z_m,
                phi_rad: 0.0,
            },
            contact: TipWrench {
                force_x_n: contact_n,
                ..Default::default()
            },
            bucket_soil_kg: soil_kg,
            ground_z_m: -2.0,
            ..Default::default()
        }
    }

    fn done(cycle: u64, step: u64) -> ControllerStatus {
        ControllerStatus {
            header: Header {
                stamp_ns: step * 1_000_000,
                ..Default::default()
            },
            cycle,
            phase: CyclePhase::Done,
            ..Default::default()
        }
    }

    fn flat() -> TerrainSpec {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
        exc_plant::scenario::Scenario::load(&dir, "flat-clay", &[])
            .unwrap()
            .terrain
    }

    #[test]
    fn cycles_are_weighed_at_half_a_metre_and_end_at_done() {
        let terrain = flat();
        let ground = terrain.ground_z_at_m(6.0);
        let mut m = RunMeter::new(terrain, 12_500);
        // Cycle 1: dig 0.4 m deep with 100 kN, rise, weigh at 0.5 m above, pour.
        for k in 1..=1000 {
            m.on_truth(&truth(k, 6.0, ground - 0.4, 100e3, k as f64));
            // The controller's own weighing of its cut, as its statuses say it; another
            // cycle's is not this one's.
            let (cycle, phase, swept) = match k {
                300 => (0, CyclePhase::Digging, 0.8),
                600 => (0, CyclePhase::Finishing, 1.1),
                700 => (5, CyclePhase::Digging, 9.9),
                900 => (0, CyclePhase::Dumping, 1.1),
                _ => continue,
            };
            m.on_status(&ControllerStatus {
                phase,
                swept_fill_ratio: swept,
                ..done(cycle, k)
            });
        }
        for k in 1001..=2000 {
            let z = ground - 0.4 + (k - 1000) as f64 * 1e-3;
            m.on_truth(&truth(k, 6.0, z, 0.0, 1000.0));
        }
        m.on_status(&done(0, 3000));
        for k in 2001..=3000 {
            m.on_truth(&truth(k, 6.0, ground + 1.0, 0.0, 0.0));
        }
        // Cycle 2 begins with the first sample after Done; its plan after a 1 s return.
        m.on_truth(&truth(3001, 8.0, ground + 0.4, 0.0, 0.0));
        m.on_status(&ControllerStatus {
            phase: CyclePhase::Approach,
            ..done(1, 4000)
        });
        for k in 3002..=4500 {
            let z = if k < 4400 { ground - 0.1 } else { ground + 0.6 };
            m.on_truth(&truth(k, 8.0, z, 1e3, 2000.0));
        }
        let cycles = m.finished();
        assert_eq!(cycles.len(), 1);
        let one = cycles[0];
        assert_eq!(one.cycle, 1);
        assert_eq!(one.payload_kg, 1000.0);
        // 0.5 m above the ground 0.9 m up from 0.4 m deep: step 1900.
        assert!((one.cycle_s - 1.9).abs() < 1e-9, "{}", one.cycle_s);
        assert!((one.total_cycle_s - 3.0).abs() < 1e-9);
        assert!((one.max_depth_m - 0.4).abs() < 1e-9);
        assert_eq!(one.peak_force_n, 100e3);
        assert!(one.finished);
        assert_eq!(one.swept_fill_ratio, Some(1.1));
        let two = m.current();
        assert_eq!((two.cycle, two.finished), (2, false));
        assert_eq!(two.swept_fill_ratio, None, "no cut yet");
        assert_eq!(two.peak_force_n, 1e3);
        assert_eq!(two.payload_kg, 2000.0);
        // Weighed at step 4400, 0.4 s after its plan began (the return is not digging).
        assert!((two.cycle_s - 0.4).abs() < 1e-9, "{}", two.cycle_s);
    }

    #[test]
    fn a_cycle_that_never_rises_is_weighed_when_its_time_is_up() {
        let terrain = flat();
        let ground = terrain.ground_z_at_m(6.0);
        let mut m = RunMeter::new(terrain, 500);
        for k in 1..=800 {
            m.on_truth(&truth(k, 6.0, ground - 0.2, 50e3, k as f64));
        }
        let c = m.current();
        assert_eq!(c.payload_kg, 500.0);
        assert!((c.cycle_s - 0.5).abs() < 1e-9);
    }
}
