//! The live signal path: the same resamplers as the offline pipeline, fed sample by sample,
//! and the sliding zero-phase filter; ticks come out `live_lag_ticks` behind the newest one.

use std::collections::BTreeMap;

use nalgebra::Vector3;

use crate::body::{BodyPose, JointPositions};
use crate::pipeline::Tick;
use crate::recording::{BoardSample, CameraPose, SkeletonFrame, JOINT_COUNT};
use crate::settings::AnalysisSettings;
use crate::signal::{
    centre_of_pressure, total_load_kg, GridResampler, SignalError, SlidingZeroPhase,
};

/// One channel group: its resampler, the values it gave ticks not fed yet, its live filter.
struct Channel<const N: usize> {
    resampler: GridResampler<N>,
    first_tick: Option<i64>,
    values: BTreeMap<i64, Option<[f64; N]>>,
    filter: SlidingZeroPhase<N>,
    scratch: Vec<(i64, Option<[f64; N]>)>,
}

impl<const N: usize> Channel<N> {
    fn new(settings: &AnalysisSettings) -> Result<Self, SignalError> {
        let s = &settings.signal;
        Ok(Channel {
            resampler: GridResampler::new(s.rate_hz, s.max_gap_s)?,
            first_tick: None,
            values: BTreeMap::new(),
            filter: SlidingZeroPhase::new(
                s.butterworth()?,
                s.live_window_ticks(),
                s.live_lag_ticks,
            )?,
            scratch: Vec::new(),
        })
    }

    fn collect(&mut self) {
        for (k, v) in self.scratch.drain(..) {
            self.values.insert(k, v);
        }
    }

    fn push(&mut self, t: f64, v: [f64; N]) {
        self.resampler.push(t, v, &mut self.scratch);
        if self.first_tick.is_none() {
            self.first_tick = self
                .resampler
                .next_tick()
                .map(|n| n - self.scratch.len() as i64);
        }
        self.collect();
    }

    fn expire(&mut self, now_s: f64) {
        self.resampler.expire(now_s, &mut self.scratch);
        self.collect();
    }

    /// The resampler has said all it will say about tick k (or never saw a sample).
    fn reached(&self, k: i64) -> bool {
        match (self.first_tick, self.resampler.next_tick()) {
            (Some(first), Some(next)) => k < first || k < next,
            _ => true,
        }
    }

    /// Has values up to at least tick k.
    fn ahead_of(&self, k: i64) -> bool {
        self.resampler.next_tick().is_some_and(|n| n > k)
    }

    /// Feeds tick k to the filter; filtered outputs go to `out` as (k, channel value).
    fn feed(&mut self, k: i64, out: &mut Vec<(i64, Option<[f64; N]>)>) {
        let v = self.values.remove(&k).flatten();
        // values for ticks already fed (a late source) are of no use any more
        while self
            .values
            .first_key_value()
            .is_some_and(|(&key, _)| key < k)
        {
            self.values.pop_first();
        }
        self.filter.push(k, v, out);
    }
}

/// A tick being assembled from the filtered channels.
#[derive(Default)]
struct Partial {
    channels: usize,
    load: Option<f64>,
    cop: Option<[f64; 2]>,
    joints: [Option<[f64; 3]>; JOINT_COUNT],
}

/// CoP, load and joints in, filtered 15 Hz [`Tick`]s out.
pub struct LiveSignalPath {
    rate_hz: f64,
    max_gap_s: f64,
    /// The newest sample time seen.
    latest_t: f64,
    min_load_kg: f64,
    spacing_mm: [f64; 2],
    camera: Option<CameraPose>,
    load: Channel<1>,
    cop: Channel<2>,
    joints: Vec<Channel<3>>,
    next_feed: Option<i64>,
    partial: BTreeMap<i64, Partial>,
}

const CHANNELS: usize = 2 + JOINT_COUNT;

impl LiveSignalPath {
    pub fn new(
        settings: &AnalysisSettings,
        spacing_mm: [f64; 2],
        camera: Option<CameraPose>,
    ) -> Result<Self, SignalError> {
        settings.signal.validate()?;
        Ok(LiveSignalPath {
            rate_hz: settings.signal.rate_hz,
            max_gap_s: settings.signal.max_gap_s,
            latest_t: 0.0,
            min_load_kg: settings.signal.min_load_kg,
            spacing_mm,
            camera,
            load: Channel::new(settings)?,
            cop: Channel::new(settings)?,
            joints: (0..JOINT_COUNT)
                .map(|_| Channel::new(settings))
                .collect::<Result<_, _>>()?,
            next_feed: None,
            partial: BTreeMap::new(),
        })
    }

    pub fn set_camera_pose(&mut self, pose: CameraPose) {
        self.camera = Some(pose);
    }

    pub fn camera_pose(&self) -> Option<CameraPose> {
        self.camera
    }

    pub fn set_sensor_spacing(&mut self, spacing_mm: [f64; 2]) {
        self.spacing_mm = spacing_mm;
    }

    pub fn push_board(&mut self, b: &BoardSample) {
        self.latest_t = self.latest_t.max(b.t);
        self.load.push(b.t, [total_load_kg(b.kg)]);
        if let Some(c) = centre_of_pressure(b.kg, self.spacing_mm, self.min_load_kg) {
            self.cop.push(b.t, [c.x_mm, c.y_mm]);
        }
    }

    /// Skeletons are ignored until a camera pose is known (they cannot be put in the board frame).
    pub fn push_skeleton(&mut self, s: &SkeletonFrame) -> bool {
        let Some(pose) = self.camera else {
            return false;
        };
        self.latest_t = self.latest_t.max(s.t);
        for (j, p) in s.joints.iter().enumerate() {
            if let Some(p) = p {
                self.joints[j].push(s.t, pose.camera_to_board(*p));
            }
        }
        true
    }

    /// Declares silent channels invalid up to `now_s`, then filters every tick all channels have
    /// reached and appends the finished ticks to `out`.
    pub fn advance(&mut self, now_s: f64, out: &mut Vec<Tick>) {
        self.load.expire(now_s);
        self.cop.expire(now_s);
        for j in self.joints.iter_mut() {
            j.expire(now_s);
        }
        if self.next_feed.is_none() {
            self.next_feed = std::iter::once(self.load.first_tick)
                .chain(std::iter::once(self.cop.first_tick))
                .chain(self.joints.iter().map(|j| j.first_tick))
                .flatten()
                .min();
        }
        let Some(mut k) = self.next_feed else { return };
        let mut o1 = Vec::new();
        let mut o2 = Vec::new();
        let mut o3 = Vec::new();
        loop {
            let all_reached = self.load.reached(k)
                && self.cop.reached(k)
                && self.joints.iter().all(|j| j.reached(k));
            let someone_there = self.load.ahead_of(k)
                || self.cop.ahead_of(k)
                || self.joints.iter().any(|j| j.ahead_of(k));
            if !(all_reached && someone_there) {
                break;
            }
            self.load.feed(k, &mut o1);
            for (kk, v) in o1.drain(..) {
                let p = self.partial.entry(kk).or_default();
                p.load = v.map(|a| a[0]);
                p.channels += 1;
            }
            self.cop.feed(k, &mut o2);
            for (kk, v) in o2.drain(..) {
                let p = self.partial.entry(kk).or_default();
                p.cop = v;
                p.channels += 1;
            }
            for (j, ch) in self.joints.iter_mut().enumerate() {
                ch.feed(k, &mut o3);
                for (kk, v) in o3.drain(..) {
                    let p = self.partial.entry(kk).or_default();
                    p.joints[j] = v;
                    p.channels += 1;
                }
            }
            k += 1;
        }
        self.next_feed = Some(k);
        self.emit_complete(out);
    }

    fn emit_complete(&mut self, out: &mut Vec<Tick>) {
        while let Some(entry) = self.partial.first_entry() {
            if entry.get().channels < CHANNELS {
                break;
            }
            let (k, p) = entry.remove_entry();
            out.push(self.tick(k, p));
        }
    }

    fn tick(&self, k: i64, p: Partial) -> Tick {
        let mut joints: JointPositions = [None; JOINT_COUNT];
        for (dst, src) in joints.iter_mut().zip(p.joints.iter()) {
            *dst = src.map(Vector3::from);
        }
        Tick {
            k,
            t: k as f64 / self.rate_hz,
            load_kg: p.load,
            cop_mm: p.cop,
            pose: BodyPose::from_joints(&joints).ok(),
            joints,
        }
    }

    /// Flushes every pending tick (end of a replay): the filters finish their runs.
    pub fn finish(&mut self, out: &mut Vec<Tick>) {
        // late enough that every silent channel expires
        self.advance(self.latest_t + self.max_gap_s + 1.0, out);
        let mut o1 = Vec::new();
        self.load.filter.flush(&mut o1);
        for (kk, v) in o1 {
            let p = self.partial.entry(kk).or_default();
            p.load = v.map(|a| a[0]);
            p.channels += 1;
        }
        let mut o2 = Vec::new();
        self.cop.filter.flush(&mut o2);
        for (kk, v) in o2 {
            let p = self.partial.entry(kk).or_default();
            p.cop = v;
            p.channels += 1;
        }
        for (j, ch) in self.joints.iter_mut().enumerate() {
            let mut o3 = Vec::new();
            ch.filter.flush(&mut o3);
            for (kk, v) in o3 {
                let p = self.partial.entry(kk).or_default();
                p.joints[j] = v;
                p.channels += 1;
            }
        }
        self.emit_complete(out);
    }
}

/// Test support: a session's records through the live path, each finished tick to `each`.
#[cfg(test)]
pub(crate) fn run_live(
    header: &crate::recording::Header,
    records: &[crate::recording::Record],
    settings: &AnalysisSettings,
    mut each: impl FnMut(Tick),
) {
    use crate::recording::Record;
    let mut live = LiveSignalPath::new(
        settings,
        header.board.sensor_spacing_mm,
        header.camera.pose_in_board,
    )
    .expect("valid settings");
    let mut ticks = Vec::new();
    for r in records {
        match r {
            Record::Board(b) => live.push_board(b),
            Record::Skeleton(f) => {
                live.push_skeleton(f);
            }
            _ => {}
        }
        live.advance(r.t(), &mut ticks);
        ticks.drain(..).for_each(&mut each);
    }
    live.finish(&mut ticks);
    ticks.drain(..).for_each(&mut each);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::process_records;
    use crate::simulate::{simulate, SimulationConfig};

    /// The live path gives the offline path's ticks, with the live filter's small difference.
    #[test]
    fn live_ticks_follow_the_offline_ticks() {
        let mut config = SimulationConfig::new(21);
        config.postures = 6;
        let s = simulate(&config).unwrap();
        let settings = AnalysisSettings::default();
        let offline = process_records(
            "sim",
            s.header.clone(),
            s.records.iter().cloned().map(Ok),
            &settings,
        )
        .unwrap();
        let mut ticks = Vec::new();
        run_live(&s.header, &s.records, &settings, |t| ticks.push(t));
        // the live path also declares the silent end of the stream invalid
        assert!(ticks.len() >= offline.ticks.len());
        for t in &ticks[offline.ticks.len()..] {
            assert!(t.cop_mm.is_none() && t.pose.is_none() && t.load_kg.is_none());
        }
        let (mut worst_cop, mut worst_joint) = (0.0f64, 0.0f64);
        for (a, b) in ticks.iter().zip(&offline.ticks) {
            assert_eq!(a.k, b.k);
            assert_eq!(a.cop_mm.is_some(), b.cop_mm.is_some(), "tick {}", a.k);
            assert_eq!(a.pose.is_some(), b.pose.is_some(), "tick {}", a.k);
            if let (Some(x), Some(y)) = (a.cop_mm, b.cop_mm) {
                worst_cop = worst_cop.max((x[0] - y[0]).abs()).max((x[1] - y[1]).abs());
            }
            for (p, q) in a.joints.iter().zip(b.joints.iter()) {
                if let (Some(p), Some(q)) = (p, q) {
                    worst_joint = worst_joint.max((p - q).norm());
                }
            }
        }
        eprintln!(
            "live vs offline: CoP {worst_cop:.3} mm, joints {:.3} mm",
            worst_joint * 1000.0
        );
        assert!(worst_cop < 1.0, "CoP differs by {worst_cop} mm");
        assert!(worst_joint < 0.002, "a joint differs by {worst_joint} m");
    }
}
