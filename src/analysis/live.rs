//! The sliding path: the [`Assembler`] fed sample by sample and the sliding zero-phase filter of
//! `signal::sliding`; ticks come out `live_lag_ticks` behind the newest one.

use std::collections::BTreeMap;

use super::assembler::{Assembler, GridChannel};
use super::Tick;
use crate::recording::{BoardSample, CameraPose, SkeletonFrame, JOINT_COUNT};
use crate::signal::{Butterworth2, SignalError, SignalSettings, SlidingZeroPhase};

type Out<const N: usize> = Vec<(i64, Option<[f64; N]>)>;

/// One channel group's live filter and the resampled values not fed to it yet.
struct LiveChannel<const N: usize> {
    values: BTreeMap<i64, Option<[f64; N]>>,
    filter: SlidingZeroPhase<N>,
}

impl<const N: usize> LiveChannel<N> {
    fn new(filter: Butterworth2, signal: &SignalSettings) -> Result<Self, SignalError> {
        Ok(LiveChannel {
            values: BTreeMap::new(),
            filter: SlidingZeroPhase::new(
                filter,
                signal.live_window_ticks(),
                signal.live_lag_ticks,
            )?,
        })
    }

    /// Takes what the grid channel resampled.
    fn collect(&mut self, grid: &mut GridChannel<N>) {
        for (k, v) in grid.out.drain(..) {
            self.values.insert(k, v);
        }
    }

    /// Feeds tick k to the filter; filtered outputs go to `out` as (k, channel value).
    fn feed(&mut self, k: i64, out: &mut Out<N>) {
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

const CHANNELS: usize = 2 + JOINT_COUNT;

/// Files each filtered value of `out` (emptied) into its tick's [`Partial`] with `set`.
fn file<const N: usize>(
    partial: &mut BTreeMap<i64, Partial>,
    out: &mut Out<N>,
    mut set: impl FnMut(&mut Partial, Option<[f64; N]>),
) {
    for (k, v) in out.drain(..) {
        let p = partial.entry(k).or_default();
        set(p, v);
        p.channels += 1;
    }
}

/// CoP, load and joints in, filtered 15 Hz [`Tick`]s out.
pub struct LiveSignalPath {
    rate_hz: f64,
    max_gap_s: f64,
    input: Assembler,
    load: LiveChannel<1>,
    cop: LiveChannel<2>,
    joints: Vec<LiveChannel<3>>,
    next_feed: Option<i64>,
    partial: BTreeMap<i64, Partial>,
    /// Scratch buffers for the filters' outputs, reused.
    out1: Out<1>,
    out2: Out<2>,
    out3: Out<3>,
}

impl LiveSignalPath {
    /// A live path with the board's `spacing_mm` and, when known, the camera pose (skeletons
    /// are ignored until one is set).
    pub fn new(
        signal: &SignalSettings,
        spacing_mm: [f64; 2],
        camera: Option<CameraPose>,
    ) -> Result<Self, SignalError> {
        signal.validate()?;
        let filter = signal.butterworth()?;
        Ok(LiveSignalPath {
            rate_hz: signal.rate_hz,
            max_gap_s: signal.max_gap_s,
            input: Assembler::new(signal, spacing_mm, camera)?,
            load: LiveChannel::new(filter, signal)?,
            cop: LiveChannel::new(filter, signal)?,
            joints: (0..JOINT_COUNT)
                .map(|_| LiveChannel::new(filter, signal))
                .collect::<Result<_, _>>()?,
            next_feed: None,
            partial: BTreeMap::new(),
            out1: Vec::new(),
            out2: Vec::new(),
            out3: Vec::new(),
        })
    }

    pub fn set_camera_pose(&mut self, pose: CameraPose) {
        self.input.set_camera_pose(pose);
    }

    pub fn camera_pose(&self) -> Option<CameraPose> {
        self.input.camera_pose()
    }

    pub fn set_sensor_spacing(&mut self, spacing_mm: [f64; 2]) {
        self.input.set_sensor_spacing(spacing_mm);
    }

    pub fn push_board(&mut self, b: &BoardSample) {
        self.input.push_board(b);
        self.load.collect(&mut self.input.load);
        self.cop.collect(&mut self.input.cop);
    }

    /// Skeletons are ignored until a camera pose is known (they cannot be put in the board frame).
    pub fn push_skeleton(&mut self, s: &SkeletonFrame) -> bool {
        let used = self.input.push_skeleton(s);
        self.collect_joints();
        used
    }

    fn collect_joints(&mut self) {
        for (live, grid) in self.joints.iter_mut().zip(self.input.joints.iter_mut()) {
            live.collect(grid);
        }
    }

    /// Declares silent channels invalid up to `now_s`, then filters every tick all channels have
    /// reached and appends the finished ticks to `out`.
    pub fn advance(&mut self, now_s: f64, out: &mut Vec<Tick>) {
        self.input.expire(now_s);
        self.load.collect(&mut self.input.load);
        self.cop.collect(&mut self.input.cop);
        self.collect_joints();
        if self.next_feed.is_none() {
            self.next_feed = self.input.first_tick();
        }
        let Some(mut k) = self.next_feed else { return };
        while self.input.all_reached(k) && self.input.any_ahead_of(k) {
            self.load.feed(k, &mut self.out1);
            file(&mut self.partial, &mut self.out1, |p, v| {
                p.load = v.map(|a| a[0])
            });
            self.cop.feed(k, &mut self.out2);
            file(&mut self.partial, &mut self.out2, |p, v| p.cop = v);
            for (j, ch) in self.joints.iter_mut().enumerate() {
                ch.feed(k, &mut self.out3);
                file(&mut self.partial, &mut self.out3, |p, v| p.joints[j] = v);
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
            out.push(Tick::from_channels(
                k,
                self.rate_hz,
                p.load,
                p.cop,
                &p.joints,
            ));
        }
    }

    /// Flushes every pending tick (end of a replay): the filters finish their runs.
    pub fn finish(&mut self, out: &mut Vec<Tick>) {
        // late enough that every silent channel expires
        self.advance(self.input.latest_t() + self.max_gap_s + 1.0, out);
        self.load.filter.flush(&mut self.out1);
        file(&mut self.partial, &mut self.out1, |p, v| {
            p.load = v.map(|a| a[0])
        });
        self.cop.filter.flush(&mut self.out2);
        file(&mut self.partial, &mut self.out2, |p, v| p.cop = v);
        for (j, ch) in self.joints.iter_mut().enumerate() {
            ch.filter.flush(&mut self.out3);
            file(&mut self.partial, &mut self.out3, |p, v| p.joints[j] = v);
        }
        self.emit_complete(out);
    }
}

/// Test support: a session's records through the live path, each finished tick to `each`.
#[cfg(test)]
pub(crate) fn run_live(
    header: &crate::recording::Header,
    records: &[crate::recording::Record],
    signal: &SignalSettings,
    mut each: impl FnMut(Tick),
) {
    use crate::recording::Record;
    let mut live = LiveSignalPath::new(
        signal,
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
    use crate::analysis::process_records;
    use crate::simulate::{simulate, SimulationConfig};

    /// The live path gives the offline path's ticks, with the live filter's small difference.
    #[test]
    fn live_ticks_follow_the_offline_ticks() {
        let mut config = SimulationConfig::new(21);
        config.postures = 6;
        let s = simulate(&config).unwrap();
        let signal = SignalSettings::default();
        let offline = process_records(
            "sim",
            s.header.clone(),
            s.records.iter().cloned().map(Ok),
            &signal,
            None,
        )
        .unwrap();
        let mut ticks = Vec::new();
        run_live(&s.header, &s.records, &signal, |t| ticks.push(t));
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
