//! The per-sample ingestion both paths share: board samples become the total load and the
//! centre of pressure, skeletons have their joints moved into the board frame, and every channel
//! group is resampled onto the tick grid.

use crate::recording::{BoardSample, CameraPose, SkeletonFrame, JOINT_COUNT};
use crate::signal::{
    centre_of_pressure, total_load_kg, GridResampler, SignalError, SignalSettings,
};

/// One channel group on the grid: its resampler and the ticks it gave that nobody took yet.
pub(crate) struct GridChannel<const N: usize> {
    resampler: GridResampler<N>,
    /// The first tick this channel can give (known from its first sample on).
    first_tick: Option<i64>,
    /// Resampled ticks, in order, until a path takes them.
    pub(crate) out: Vec<(i64, Option<[f64; N]>)>,
}

impl<const N: usize> GridChannel<N> {
    fn new(signal: &SignalSettings) -> Result<Self, SignalError> {
        Ok(GridChannel {
            resampler: GridResampler::new(signal.rate_hz, signal.max_gap_s)?,
            first_tick: None,
            out: Vec::new(),
        })
    }

    /// True when the sample gave ticks or was the channel's first.
    fn push(&mut self, t: f64, v: [f64; N]) -> bool {
        let before = self.out.len();
        self.resampler.push(t, v, &mut self.out);
        let given = self.out.len() - before;
        if self.first_tick.is_none() {
            self.first_tick = self.resampler.next_tick().map(|n| n - given as i64);
            return self.first_tick.is_some();
        }
        given > 0
    }

    /// True when ticks were declared invalid.
    fn expire(&mut self, now_s: f64) -> bool {
        let before = self.out.len();
        self.resampler.expire(now_s, &mut self.out);
        self.out.len() > before
    }

    pub(crate) fn first_tick(&self) -> Option<i64> {
        self.first_tick
    }

    /// The resampler has said all it will say about tick k (or never saw a sample).
    pub(crate) fn reached(&self, k: i64) -> bool {
        match (self.first_tick, self.resampler.next_tick()) {
            (Some(first), Some(next)) => k < first || k < next,
            _ => true,
        }
    }

    /// Has given values up to at least tick k.
    pub(crate) fn ahead_of(&self, k: i64) -> bool {
        self.resampler.next_tick().is_some_and(|n| n > k)
    }

    /// The first and last tick in `out`.
    pub(crate) fn k_range(&self) -> Option<(i64, i64)> {
        Some((self.out.first()?.0, self.out.last()?.0))
    }
}

/// The channels' numbers in [`Assembler::take_touched`]'s mask: the load, the CoP, then the
/// joints from [`JOINT_CHANNEL_0`].
pub(crate) const LOAD_CHANNEL: usize = 0;
pub(crate) const COP_CHANNEL: usize = 1;
pub(crate) const JOINT_CHANNEL_0: usize = 2;

/// CoP, load and joints into the board frame, resampled: the 2 + [`JOINT_COUNT`] channels.
pub(crate) struct Assembler {
    min_load_kg: f64,
    spacing_mm: [f64; 2],
    camera: Option<CameraPose>,
    /// The newest sample time seen.
    latest_t: f64,
    pub(crate) load: GridChannel<1>,
    pub(crate) cop: GridChannel<2>,
    pub(crate) joints: Vec<GridChannel<3>>,
    /// Bit `i` set: channel `i` gave ticks or its first sample since the last
    /// [`Assembler::take_touched`]. A record touches one to 21 of the 23 channels, and most
    /// records give no tick at all: the paths look only at these.
    touched: u32,
}

impl Assembler {
    pub(crate) fn new(
        signal: &SignalSettings,
        spacing_mm: [f64; 2],
        camera: Option<CameraPose>,
    ) -> Result<Self, SignalError> {
        Ok(Assembler {
            min_load_kg: signal.min_load_kg,
            spacing_mm,
            camera,
            latest_t: 0.0,
            load: GridChannel::new(signal)?,
            cop: GridChannel::new(signal)?,
            joints: (0..JOINT_COUNT)
                .map(|_| GridChannel::new(signal))
                .collect::<Result<_, _>>()?,
            touched: 0,
        })
    }

    /// The channels touched since the last call (see `touched`), and a fresh start.
    pub(crate) fn take_touched(&mut self) -> u32 {
        std::mem::take(&mut self.touched)
    }

    pub(crate) fn set_camera_pose(&mut self, pose: CameraPose) {
        self.camera = Some(pose);
    }

    pub(crate) fn camera_pose(&self) -> Option<CameraPose> {
        self.camera
    }

    pub(crate) fn set_sensor_spacing(&mut self, spacing_mm: [f64; 2]) {
        self.spacing_mm = spacing_mm;
    }

    pub(crate) fn latest_t(&self) -> f64 {
        self.latest_t
    }

    pub(crate) fn push_board(&mut self, b: &BoardSample) {
        self.latest_t = self.latest_t.max(b.t);
        if self.load.push(b.t, [total_load_kg(b.kg)]) {
            self.touched |= 1 << LOAD_CHANNEL;
        }
        if let Some(c) = centre_of_pressure(b.kg, self.spacing_mm, self.min_load_kg) {
            if self.cop.push(b.t, [c.x_mm, c.y_mm]) {
                self.touched |= 1 << COP_CHANNEL;
            }
        }
    }

    /// False (and the skeleton ignored) while no camera pose is known: its joints cannot be put
    /// in the board frame.
    pub(crate) fn push_skeleton(&mut self, s: &SkeletonFrame) -> bool {
        let Some(pose) = self.camera else {
            return false;
        };
        self.latest_t = self.latest_t.max(s.t);
        for (j, p) in s.joints.iter().enumerate() {
            if let Some(p) = p {
                if self.joints[j].push(s.t, pose.camera_to_board(*p)) {
                    self.touched |= 1 << (JOINT_CHANNEL_0 + j);
                }
            }
        }
        true
    }

    /// Declares every channel silent for longer than the gap invalid up to `now_s`.
    pub(crate) fn expire(&mut self, now_s: f64) {
        if self.load.expire(now_s) {
            self.touched |= 1 << LOAD_CHANNEL;
        }
        if self.cop.expire(now_s) {
            self.touched |= 1 << COP_CHANNEL;
        }
        for (j, g) in self.joints.iter_mut().enumerate() {
            if g.expire(now_s) {
                self.touched |= 1 << (JOINT_CHANNEL_0 + j);
            }
        }
    }

    /// The earliest first tick of any channel.
    pub(crate) fn first_tick(&self) -> Option<i64> {
        std::iter::once(self.load.first_tick())
            .chain(std::iter::once(self.cop.first_tick()))
            .chain(self.joints.iter().map(GridChannel::first_tick))
            .flatten()
            .min()
    }

    /// Every channel has said all it will say about tick k.
    pub(crate) fn all_reached(&self, k: i64) -> bool {
        self.load.reached(k) && self.cop.reached(k) && self.joints.iter().all(|j| j.reached(k))
    }

    /// Some channel has values up to at least tick k.
    pub(crate) fn any_ahead_of(&self, k: i64) -> bool {
        self.load.ahead_of(k) || self.cop.ahead_of(k) || self.joints.iter().any(|j| j.ahead_of(k))
    }

    /// The first and last tick any channel gave (over what is still in the channels' `out`).
    pub(crate) fn k_range(&self) -> Option<(i64, i64)> {
        std::iter::once(self.load.k_range())
            .chain(std::iter::once(self.cop.k_range()))
            .chain(self.joints.iter().map(GridChannel::k_range))
            .flatten()
            .reduce(|(a, b), (lo, hi)| (a.min(lo), b.max(hi)))
    }
}
