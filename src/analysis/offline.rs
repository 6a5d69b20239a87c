//! The whole-run path over a recording: every channel resampled onto t_k = k/15 s by the
//! [`Assembler`], each valid run filtered forward and backward (equal to `scipy.signal.filtfilt`),
//! and a [`Tick`] per grid tick. [`stream_records`] does it in constant memory, handing each
//! tick over once final; [`process_records_whole_run`] is the first, whole-session version,
//! kept as the reference the streamed one is tested against.

use std::collections::VecDeque;
use std::path::Path;

use super::assembler::{Assembler, GridChannel, COP_CHANNEL, JOINT_CHANNEL_0, LOAD_CHANNEL};
use super::Tick;
use crate::recording::{
    CameraPose, Header, Mark, Record, RecordingError, RecordingReader, JOINT_COUNT,
};
use crate::signal::{filtfilt_runs, Butterworth2, SignalError, SignalSettings, StreamingZeroPhase};

/// How many records of each kind went into the series.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordCounts {
    pub board: u64,
    pub skeleton: u64,
    pub accel: u64,
    pub mark: u64,
}

/// A processed recording.
#[derive(Debug, Clone)]
pub struct ProcessedRecording {
    pub header: Header,
    pub camera_pose: CameraPose,
    pub ticks: Vec<Tick>,
    pub marks: Vec<Mark>,
    pub counts: RecordCounts,
}

/// Why a recording could not be processed.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{0}: no camera pose: the header has no camera.pose_in_board and the settings give no [camera.pose_in_board]")]
    NoCameraPose(String),
    #[error("{0}: the signal settings are invalid: {1}")]
    Settings(String, String),
}

impl<const N: usize> GridChannel<N> {
    /// Dense over `k0..=k1`, each component filtered run by run.
    fn filtered(&self, filter: &Butterworth2, k0: i64, k1: i64) -> Vec<Option<[f64; N]>> {
        let len = (k1 - k0 + 1) as usize;
        let mut dense: Vec<Option<[f64; N]>> = vec![None; len];
        for &(k, v) in &self.out {
            if (k0..=k1).contains(&k) {
                dense[(k - k0) as usize] = v;
            }
        }
        let mut result = dense.clone();
        for c in 0..N {
            let component: Vec<Option<f64>> = dense.iter().map(|v| v.map(|a| a[c])).collect();
            for (r, f) in result.iter_mut().zip(filtfilt_runs(filter, &component)) {
                if let (Some(a), Some(f)) = (r.as_mut(), f) {
                    a[c] = f;
                }
            }
        }
        result
    }
}

/// What both offline paths start from: the camera pose (the header's, else the one given), the
/// one filter design and the assembler; errors name the recording.
fn prepare(
    name: &str,
    header: &Header,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
) -> Result<(CameraPose, Butterworth2, Assembler), ProcessError> {
    let camera_pose = header
        .camera
        .pose_in_board
        .or(camera)
        .ok_or_else(|| ProcessError::NoCameraPose(name.to_string()))?;
    let settings_error = |e: SignalError| ProcessError::Settings(name.to_string(), e.to_string());
    let filter = signal.butterworth().map_err(settings_error)?;
    let input = Assembler::new(signal, header.board.sensor_spacing_mm, Some(camera_pose))
        .map_err(settings_error)?;
    Ok((camera_pose, filter, input))
}

/// One record counted and taken: a sample into the assembler (then true), a mark kept. By
/// reference: a record is ~1 kB and stays where the reader put it.
fn take_record(
    record: &Record,
    input: &mut Assembler,
    counts: &mut RecordCounts,
    marks: &mut Vec<Mark>,
) -> bool {
    match record {
        Record::Board(b) => {
            counts.board += 1;
            input.push_board(b);
            true
        }
        Record::Skeleton(s) => {
            counts.skeleton += 1;
            input.push_skeleton(s);
            true
        }
        Record::Accel(_) => {
            counts.accel += 1;
            false
        }
        Record::Mark(m) => {
            counts.mark += 1;
            marks.push(m.clone());
            false
        }
    }
}

/// The reference: [`process_records`] as it was first written, every channel of the whole
/// recording held and each run filtered at once with [`filtfilt_runs`]. It holds the session in
/// memory (about 2.5 kB a tick); the tests check the streamed path against it.
pub fn process_records_whole_run(
    name: &str,
    header: Header,
    records: impl Iterator<Item = Result<Record, RecordingError>>,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
) -> Result<ProcessedRecording, ProcessError> {
    let (camera_pose, filter, mut input) = prepare(name, &header, signal, camera)?;
    let mut marks = Vec::new();
    let mut counts = RecordCounts::default();

    for record in records {
        take_record(&record?, &mut input, &mut counts, &mut marks);
    }

    let ticks = match input.k_range() {
        Some((k0, k1)) => filtered_ticks(&input, &filter, signal.rate_hz, k0, k1),
        None => Vec::new(),
    };
    Ok(ProcessedRecording {
        header,
        camera_pose,
        ticks,
        marks,
        counts,
    })
}

/// Every tick of `k0..=k1`, each channel filtered over the whole run.
fn filtered_ticks(
    input: &Assembler,
    filter: &Butterworth2,
    rate_hz: f64,
    k0: i64,
    k1: i64,
) -> Vec<Tick> {
    let load = input.load.filtered(filter, k0, k1);
    let cop = input.cop.filtered(filter, k0, k1);
    let joints: Vec<Vec<Option<[f64; 3]>>> = input
        .joints
        .iter()
        .map(|c| c.filtered(filter, k0, k1))
        .collect();
    (k0..=k1)
        .enumerate()
        .map(|(i, k)| {
            let jp: [Option<[f64; 3]>; JOINT_COUNT] = std::array::from_fn(|j| joints[j][i]);
            Tick::from_channels(k, rate_hz, load[i].map(|v| v[0]), cop[i], &jp)
        })
        .collect()
}

/// A processed recording but its ticks, which [`stream_records`] hands over one by one.
#[derive(Debug, Clone)]
pub struct RecordingSummary {
    pub header: Header,
    pub camera_pose: CameraPose,
    pub marks: Vec<Mark>,
    pub counts: RecordCounts,
}

/// How far behind the newest sample a channel that has gone silent is declared invalid (the
/// resampler's `expire`), so that the other channels' ticks need not wait for it. Records are
/// merged by `t`, so every later sample is at least this recent unless the file holds a record
/// more than this out of order across sources (the merge's window is 1 s); only then could the
/// streamed ticks differ from the whole-run ones.
pub const EXPIRY_LAG_S: f64 = 10.0;

/// Processes a recording file (plain or `.zst`). `camera` is the pose used when the header
/// gives none. Holds every tick; [`stream_recording`] does not.
pub fn process_recording(
    path: &Path,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
) -> Result<ProcessedRecording, ProcessError> {
    let mut ticks = Vec::new();
    let summary = stream_recording(path, signal, camera, |t| ticks.push(t))?;
    Ok(summary.with_ticks(ticks))
}

/// Processes records already merged by `t`. `camera` is the pose used when the header gives
/// none. Holds every tick; [`stream_records`] does not.
pub fn process_records(
    name: &str,
    header: Header,
    records: impl Iterator<Item = Result<Record, RecordingError>>,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
) -> Result<ProcessedRecording, ProcessError> {
    let mut ticks = Vec::new();
    let summary = stream_records(name, header, records, signal, camera, |t| ticks.push(t))?;
    Ok(summary.with_ticks(ticks))
}

impl RecordingSummary {
    fn with_ticks(self, ticks: Vec<Tick>) -> ProcessedRecording {
        ProcessedRecording {
            header: self.header,
            camera_pose: self.camera_pose,
            ticks,
            marks: self.marks,
            counts: self.counts,
        }
    }
}

/// [`process_recording`] in constant memory: each tick goes to `on_tick`, in order, as soon as
/// it is final; the ticks are those of [`process_records_whole_run`] (see [`stream_records`]).
pub fn stream_recording(
    path: &Path,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
    on_tick: impl FnMut(Tick),
) -> Result<RecordingSummary, ProcessError> {
    let reader = RecordingReader::open(path)?;
    let header = reader.header().clone();
    let name = path.display().to_string();
    let mut stream = Stream::new(&name, header, signal, camera)?;
    let mut on_tick = on_tick;
    // The file is read, parsed and merged on a second thread, the records handed over in
    // batches through a bounded channel: memory stays bounded, the records and any error come
    // in the same order as from the reader itself, and an error or the end of the analysis
    // stops the reader (its sends fail once the receiver is gone). The records are taken where
    // they lie in the batch, and the emptied batches go back to the reader to be filled again.
    let dispatch = tracing::dispatcher::get_default(|d| d.clone());
    std::thread::scope(|scope| {
        let (tx, rx) = crossbeam_channel::bounded::<Vec<RecordResult>>(READ_AHEAD_BATCHES);
        let (empty_tx, empty_rx) =
            crossbeam_channel::bounded::<Vec<RecordResult>>(READ_AHEAD_BATCHES + 1);
        let read = std::thread::Builder::new()
            .name("recording reader".into())
            .spawn_scoped(scope, move || {
                tracing::dispatcher::with_default(&dispatch, || read_ahead(reader, tx, empty_rx))
            });
        if let Err(e) = read {
            // No thread to be had: read here.
            tracing::debug!("no reader thread ({e}): reading on this one");
            for record in RecordingReader::open(path)?.merged() {
                stream.take(&record?, &mut on_tick);
            }
            return Ok(stream.finish(&mut on_tick));
        }
        for mut batch in rx.iter() {
            for i in 0..batch.len() {
                if batch[i].is_err() {
                    // the reader's last item: it stops after an error
                    if let Err(e) = batch.swap_remove(i) {
                        return Err(e.into());
                    }
                }
                if let Ok(record) = &batch[i] {
                    stream.take(record, &mut on_tick);
                }
            }
            batch.clear();
            // The reader allocates a new one if it finds none (or is gone).
            let _ = empty_tx.try_send(batch);
        }
        Ok(stream.finish(&mut on_tick))
    })
}

type RecordResult = Result<Record, RecordingError>;

/// Records per batch handed from the reader thread, and batches in flight: about 2 MB at most.
const READ_AHEAD_BATCH: usize = 512;
const READ_AHEAD_BATCHES: usize = 4;

/// The reader thread: the merged records in batches until the end, an error, or a receiver
/// that is gone; a batch the receiver gave back is filled before a new one is allocated.
fn read_ahead(
    reader: RecordingReader,
    tx: crossbeam_channel::Sender<Vec<RecordResult>>,
    empty: crossbeam_channel::Receiver<Vec<RecordResult>>,
) {
    let next_batch = || {
        empty
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(READ_AHEAD_BATCH))
    };
    let mut batch = next_batch();
    for record in reader.merged() {
        let failed = record.is_err();
        batch.push(record);
        if failed || batch.len() == READ_AHEAD_BATCH {
            let full = std::mem::replace(&mut batch, next_batch());
            if tx.send(full).is_err() || failed {
                return;
            }
        }
    }
    if !batch.is_empty() {
        let _ = tx.send(batch);
    }
}

/// The streamed analysis between its records and its ticks: the path, the marks and counts.
struct Stream {
    header: Header,
    camera_pose: CameraPose,
    path: StreamedPath,
    marks: Vec<Mark>,
    counts: RecordCounts,
}

impl Stream {
    fn new(
        name: &str,
        header: Header,
        signal: &SignalSettings,
        camera: Option<CameraPose>,
    ) -> Result<Stream, ProcessError> {
        let (camera_pose, filter, input) = prepare(name, &header, signal, camera)?;
        Ok(Stream {
            header,
            camera_pose,
            path: StreamedPath::new(input, filter, signal.rate_hz),
            marks: Vec::new(),
            counts: RecordCounts::default(),
        })
    }

    /// The next record (merged by `t`); gives every tick it made final.
    fn take(&mut self, record: &Record, on_tick: &mut impl FnMut(Tick)) {
        if take_record(
            record,
            &mut self.path.input,
            &mut self.counts,
            &mut self.marks,
        ) {
            self.path.advance(on_tick);
        }
    }

    /// The end of the records: every tick left is given.
    fn finish(mut self, on_tick: &mut impl FnMut(Tick)) -> RecordingSummary {
        self.path.finish(on_tick);
        RecordingSummary {
            header: self.header,
            camera_pose: self.camera_pose,
            marks: self.marks,
            counts: self.counts,
        }
    }
}

/// [`process_records`] in constant memory: the resampled channels go through
/// [`StreamingZeroPhase`] (the whole-run zero-phase filter to within 1e-17 of a value's size,
/// exact at the end of every run) and each tick to `on_tick` once every channel has given its
/// value. Held at any time: the records of the merge's window, the filters' settling ticks and
/// [`EXPIRY_LAG_S`] of ticks, whatever the recording's length. On an error, the ticks before
/// it have been given.
pub fn stream_records(
    name: &str,
    header: Header,
    records: impl Iterator<Item = Result<Record, RecordingError>>,
    signal: &SignalSettings,
    camera: Option<CameraPose>,
    mut on_tick: impl FnMut(Tick),
) -> Result<RecordingSummary, ProcessError> {
    let mut stream = Stream::new(name, header, signal, camera)?;
    for record in records {
        stream.take(&record?, &mut on_tick);
    }
    Ok(stream.finish(&mut on_tick))
}

/// One channel group between its resampler and the ticks: its filter and the filtered ticks
/// not yet in a tick.
struct FilteredChannel<const N: usize> {
    filter: StreamingZeroPhase<N>,
    ready: VecDeque<(i64, Option<[f64; N]>)>,
}

impl<const N: usize> FilteredChannel<N> {
    fn new(filter: Butterworth2) -> Self {
        FilteredChannel {
            filter: StreamingZeroPhase::new(filter),
            ready: VecDeque::new(),
        }
    }

    /// Moves the resampler's ticks through the filter.
    fn feed(&mut self, grid: &mut GridChannel<N>) {
        if grid.out.is_empty() {
            return;
        }
        for (k, v) in grid.out.drain(..) {
            self.filter.push(k, v, &mut self.ready);
        }
    }

    fn flush(&mut self) {
        self.filter.flush(&mut self.ready);
    }

    /// Every value before this tick is final: filtered, or the channel cannot give it (before
    /// its first tick); `None` for a channel without a sample yet.
    fn frontier(&self, grid: &GridChannel<N>) -> Option<i64> {
        self.filter.frontier().or(grid.first_tick())
    }

    /// The filtered value of tick `k`; ticks are taken in order.
    fn take(&mut self, k: i64) -> Option<[f64; N]> {
        while let Some(&(j, v)) = self.ready.front() {
            if j > k {
                break;
            }
            self.ready.pop_front();
            if j == k {
                return v;
            }
        }
        None
    }

    fn first_ready(&self) -> Option<i64> {
        self.ready.front().map(|(k, _)| *k)
    }
}

/// The first and last tick in a resampler's output, before it is drained.
fn out_range<const N: usize>(g: &GridChannel<N>) -> Option<(i64, i64)> {
    Some((g.out.first()?.0, g.out.last()?.0))
}

/// The channels, numbered as in [`Assembler::take_touched`]'s mask.
const CHANNELS: usize = JOINT_CHANNEL_0 + JOINT_COUNT;
const _: () = assert!(CHANNELS <= 32, "a channel's bit must fit the u32 mask");

/// The channel numbers whose bits are set in `mask`, lowest first.
fn channels_in(mask: u32) -> impl Iterator<Item = usize> {
    let mut rest = mask;
    std::iter::from_fn(move || {
        (rest != 0).then(|| {
            let i = rest.trailing_zeros() as usize;
            rest &= rest - 1;
            i
        })
    })
}

/// The assembler, a filter per channel group, and the ticks' bookkeeping.
struct StreamedPath {
    input: Assembler,
    load: FilteredChannel<1>,
    cop: FilteredChannel<2>,
    joints: Vec<FilteredChannel<3>>,
    rate_hz: f64,
    /// The first and last tick a resampler gave on a sample (not by expiry): the whole-run
    /// series spans these.
    pushed: Option<(i64, i64)>,
    /// The next tick to take from the channels.
    next_k: Option<i64>,
    /// Ticks taken after `pushed`'s end, all empty: given if a later sample reaches past them.
    held_empty_from: Option<i64>,
    /// Channels were expired up to here.
    expired_to_s: f64,
    /// Each channel's [`FilteredChannel::frontier`], `None` while it has no sample: it changes
    /// only when its channel is touched, so it is kept rather than asked of all 23 per record.
    frontiers: [Option<i64>; CHANNELS],
    /// The least of `frontiers`, and whether one of them is `None`.
    started_frontier: Option<i64>,
    any_unstarted: bool,
}

impl StreamedPath {
    fn new(input: Assembler, filter: Butterworth2, rate_hz: f64) -> Self {
        StreamedPath {
            input,
            load: FilteredChannel::new(filter),
            cop: FilteredChannel::new(filter),
            joints: (0..JOINT_COUNT)
                .map(|_| FilteredChannel::new(filter))
                .collect(),
            rate_hz,
            pushed: None,
            next_k: None,
            held_empty_from: None,
            expired_to_s: f64::NEG_INFINITY,
            frontiers: [None; CHANNELS],
            started_frontier: None,
            any_unstarted: true,
        }
    }

    /// After a sample: notes the ticks it gave, filters them, expires silent channels, and
    /// gives every tick now final. Only the channels the sample (or the expiry) touched are
    /// looked at: the others' ticks, filters and frontiers have not changed.
    fn advance(&mut self, on_tick: &mut impl FnMut(Tick)) {
        let given = self.input.take_touched();
        for i in channels_in(given) {
            if let Some((lo, hi)) = self.out_range(i) {
                self.pushed = Some(match self.pushed {
                    Some((a, b)) => (a.min(lo), b.max(hi)),
                    None => (lo, hi),
                });
            }
            self.feed(i);
        }
        let mut touched = given;
        let now_s = self.input.latest_t() - EXPIRY_LAG_S;
        if now_s - self.expired_to_s >= 1.0 / self.rate_hz {
            self.input.expire(now_s);
            self.expired_to_s = now_s;
            let expired = self.input.take_touched();
            for i in channels_in(expired) {
                self.feed(i);
            }
            touched |= expired;
        }
        if touched != 0 {
            for i in channels_in(touched) {
                self.frontiers[i] = self.frontier(i);
            }
            self.started_frontier = self.frontiers.iter().flatten().copied().min();
            self.any_unstarted = self.frontiers.iter().any(Option::is_none);
        }
        // A channel without a sample yet can only give ticks at or after `now_s`.
        let unstarted = (now_s * self.rate_hz).floor() as i64 - 1;
        let frontier = match (self.started_frontier, self.any_unstarted) {
            (Some(f), false) => f,
            (Some(f), true) => f.min(unstarted),
            (None, _) => unstarted,
        };
        self.take_ticks(frontier, on_tick);
    }

    /// Channel `i`'s resampled ticks, before they are fed.
    fn out_range(&self, i: usize) -> Option<(i64, i64)> {
        match i {
            LOAD_CHANNEL => out_range(&self.input.load),
            COP_CHANNEL => out_range(&self.input.cop),
            _ => out_range(&self.input.joints[i - JOINT_CHANNEL_0]),
        }
    }

    /// Channel `i`'s resampled ticks through its filter.
    fn feed(&mut self, i: usize) {
        match i {
            LOAD_CHANNEL => self.load.feed(&mut self.input.load),
            COP_CHANNEL => self.cop.feed(&mut self.input.cop),
            _ => {
                let j = i - JOINT_CHANNEL_0;
                self.joints[j].feed(&mut self.input.joints[j]);
            }
        }
    }

    /// Channel `i`'s frontier, `None` while it has no sample.
    fn frontier(&self, i: usize) -> Option<i64> {
        match i {
            LOAD_CHANNEL => self.load.frontier(&self.input.load),
            COP_CHANNEL => self.cop.frontier(&self.input.cop),
            _ => {
                let j = i - JOINT_CHANNEL_0;
                self.joints[j].frontier(&self.input.joints[j])
            }
        }
    }

    /// The end of the records: every filter ends its run, every tick left is given.
    fn finish(&mut self, on_tick: &mut impl FnMut(Tick)) {
        self.load.flush();
        self.cop.flush();
        for f in self.joints.iter_mut() {
            f.flush();
        }
        self.take_ticks(i64::MAX, on_tick);
    }

    fn first_ready(&self) -> Option<i64> {
        std::iter::once(self.load.first_ready())
            .chain(std::iter::once(self.cop.first_ready()))
            .chain(self.joints.iter().map(FilteredChannel::first_ready))
            .flatten()
            .min()
    }

    /// Takes every tick before `frontier` from the channels; gives those inside `pushed`.
    fn take_ticks(&mut self, frontier: i64, on_tick: &mut impl FnMut(Tick)) {
        loop {
            let Some(k) = self.next_k.or_else(|| self.first_ready()) else {
                return;
            };
            if k >= frontier {
                return;
            }
            if frontier == i64::MAX && self.first_ready().is_none() {
                return; // the end: nothing left
            }
            self.next_k = Some(k + 1);
            let load = self.load.take(k).map(|v| v[0]);
            let cop = self.cop.take(k);
            let joints: [Option<[f64; 3]>; JOINT_COUNT] =
                std::array::from_fn(|j| self.joints[j].take(k));
            let Some((lo, hi)) = self.pushed else {
                continue; // before any sample gave a tick: not part of the series
            };
            if k < lo {
                continue;
            }
            if k > hi {
                // Past every tick a sample gave: empty, and part of the series only if a later
                // sample reaches past it.
                self.held_empty_from.get_or_insert(k);
                continue;
            }
            if let Some(from) = self.held_empty_from.take() {
                let none = [None; JOINT_COUNT];
                for e in from..k {
                    on_tick(Tick::from_channels(e, self.rate_hz, None, None, &none));
                }
            }
            on_tick(Tick::from_channels(k, self.rate_hz, load, cop, &joints));
        }
    }
}
