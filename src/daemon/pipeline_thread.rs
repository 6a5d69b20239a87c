//! The pipeline thread: source events in, the live signal path, the state machine, and what
//! its effects ask for (messages to clients, the store, the session recording).
//!
//! One thread owns all of this, so nothing here needs a lock; clients reach it through the
//! command channel, the sources through the event channel, both bounded. The store is written
//! by its own thread (`store_thread`), fed in order from here.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{select, Receiver};
use serde_json::{json, Value};

use crate::analysis::{LiveSignalPath, Tick};
use crate::assessment::{self, Assessment, Audience, LoadSample, TickSample};
use crate::daemon::clock::{Clock, ManualClock};
use crate::daemon::config::DaemonConfig;
use crate::daemon::recorder::SessionRecorder;
use crate::daemon::sources::{SourceEvent, SubjectCue, TareRequest};
use crate::daemon::state::{Effect, StateMachine};
use crate::daemon::status::{
    CameraStatus, MachineStatus, PipelineCounters, Reply, SessionEnd, SessionSummary, SourceState,
    SourceStatus, Status,
};
use crate::daemon::store_thread::{
    AssessmentStored, CalibrationToken, SessionToken, StoreCommand, StoreThread,
};
use crate::protocol::{
    AssessmentEvent, AssessmentKind, AssessmentOptions, Command, DaemonState, ProtocolError,
    ServerMessage, Stream,
};
use crate::recording::CameraPoseEstimate;
use crate::recording::{Header, RecordingError, Subject};
use crate::server::{CommandRequest, Publisher};
use crate::store::{Store, SubjectRecord};
use crate::subject_id::SubjectId;

/// Messages from the daemon's main thread.
#[derive(Debug)]
pub enum Control {
    /// Finish the session, flush the recording, close the store, return.
    Stop,
    /// SIGHUP: new settings for what can change while running.
    Reload(Box<DaemonConfig>),
}

pub struct DaemonPipeline {
    config: DaemonConfig,
    clock: Arc<dyn Clock>,
    /// Replays: the clock is the newest sample's time (queued samples must not look late).
    event_clock: Option<ManualClock>,
    signal: LiveSignalPath,
    machine: StateMachine,
    publisher: Arc<dyn Publisher>,
    store: Option<StoreThread>,
    header: Header,
    recorder: Option<SessionRecorder>,
    /// Recording started by a command (kept across sessions until stop_recording).
    recording_on_demand: bool,
    pre_roll: VecDeque<SourceEvent>,
    session_id: Option<SessionToken>,
    /// The calibration the store is keeping postures for (its subject's, while it is open).
    calibration: Option<CalibrationToken>,
    /// The selected subject's calibration cut short, loaded from the store, not yet resumed.
    resumable_calibration: Option<i64>,
    /// When the recording retention last ran.
    last_prune: Option<Instant>,
    /// The subject chosen by a command: a recording's header does not override it.
    subject_selected: bool,
    counters: PipelineCounters,
    ticks: Vec<Tick>,
    effects: Vec<Effect>,
    sources: Vec<SourceStatus>,
    /// The board source's tare request, when a board is configured.
    tare: Option<TareRequest>,
    /// The configuration or a recording gave the camera pose (estimates are then ignored).
    camera_pose_given: bool,
    /// The latest pose a skeleton source worked out from the scene.
    camera_estimate: Option<CameraPoseEstimate>,
    /// The guided assessment running, and when it started (wall clock, RFC 3339).
    assessment: Option<(Assessment, String)>,
    assessment_events: Vec<assessment::Event>,
    /// Where the assessment's prompts reach a simulated subject that follows them.
    subject_cue: Option<SubjectCue>,
}

/// The parts of an `assessment` message that differ by event.
struct AssessmentMessage {
    t: f64,
    event: AssessmentEvent,
    trial: usize,
    condition: assessment::Condition,
    phase: Option<assessment::Phase>,
    remaining_s: Option<f64>,
    audience: Option<Audience>,
    text: Option<String>,
    cue: Option<assessment::Cue>,
    result: Option<Box<assessment::AssessmentResult>>,
}

/// How often the recording retention runs while the daemon is up (also at start and after
/// each recording).
const PRUNE_INTERVAL: Duration = Duration::from_secs(3600);

fn now_rfc3339() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()
}

fn raw_message(event: &SourceEvent) -> Option<ServerMessage> {
    let (source, t, sample) = match event {
        SourceEvent::Board(b) => ("board", b.t, json!({ "kg": b.kg })),
        SourceEvent::Skeleton(s) => {
            let joints: serde_json::Map<String, Value> = crate::recording::Joint::ALL
                .iter()
                .filter_map(|j| s.joint(*j).map(|p| (j.name().to_string(), json!(p))))
                .collect();
            ("skeleton", s.t, json!({ "joints": joints }))
        }
        SourceEvent::Accel(a) => ("accel", a.t, json!({ "mps2": a.mps2 })),
        _ => return None,
    };
    Some(ServerMessage::Raw {
        source: source.to_string(),
        t,
        sample,
    })
}

impl DaemonPipeline {
    /// A pipeline on the host's monotonic `clock` (devices), or with `clock = None` on a clock
    /// its own sample events advance (replayed and simulated sources).
    pub fn new(
        config: DaemonConfig,
        clock: Option<Arc<dyn Clock>>,
        publisher: Arc<dyn Publisher>,
        store: Option<Store>,
    ) -> Result<DaemonPipeline, crate::signal::SignalError> {
        let (clock, event_clock): (Arc<dyn Clock>, Option<ManualClock>) = match clock {
            Some(c) => (c, None),
            None => {
                let m = ManualClock::new();
                (Arc::new(m.clone()), Some(m))
            }
        };
        let analysis = config.analysis();
        let camera = analysis.camera.pose_in_board;
        let header = Header {
            camera: crate::recording::CameraInfo {
                pose_in_board: camera,
            },
            ..Header::new()
        };
        let signal = LiveSignalPath::new(&analysis.signal, header.board.sensor_spacing_mm, camera)?;
        let machine = StateMachine::new(
            analysis,
            config.presence.clone(),
            config.calibration.clone(),
        );
        let store = store.and_then(|s| match StoreThread::spawn(s) {
            Ok(t) => Some(t),
            Err(e) => {
                tracing::error!("cannot start the store thread, running without the store: {e}");
                None
            }
        });
        let mut p = DaemonPipeline {
            calibration: None,
            resumable_calibration: None,
            last_prune: None,
            recording_on_demand: false,
            config,
            clock,
            event_clock,
            signal,
            machine,
            publisher,
            store,
            header,
            recorder: None,
            pre_roll: VecDeque::new(),
            session_id: None,
            subject_selected: false,
            counters: PipelineCounters::default(),
            ticks: Vec::new(),
            effects: Vec::new(),
            sources: Vec::new(),
            tare: None,
            camera_pose_given: camera.is_some(),
            camera_estimate: None,
            assessment: None,
            assessment_events: Vec::new(),
            subject_cue: None,
        };
        if let Some(id) = p.config.daemon.subject.clone() {
            p.select_subject(id.as_str(), None);
        }
        Ok(p)
    }

    /// Lets the `tare` command reach the board source.
    pub(crate) fn set_tare_request(&mut self, tare: TareRequest) {
        self.tare = Some(tare);
    }

    /// Lets the assessments' prompts reach a simulated subject that follows them.
    pub(crate) fn set_subject_cue(&mut self, cue: SubjectCue) {
        // the next tick needs samples up to its live lag ahead, and the grid's next point
        let signal = &self.config.analysis().signal;
        cue.set_lead_s((signal.live_lag_ticks + 2) as f64 / signal.rate_hz);
        self.subject_cue = Some(cue);
    }

    /// Tells a simulated subject whether the daemon waits for a person's command: tracked and
    /// no assessment running, or one awaiting the therapist's confirmation.
    fn tell_subject_waiting(&self) {
        let Some(c) = &self.subject_cue else { return };
        let tracked = matches!(
            self.machine.state(),
            DaemonState::Tracking | DaemonState::Identified
        );
        let waiting = tracked && self.assessment.as_ref().is_none_or(|(a, _)| waits(a));
        c.set_waiting(waiting.then(|| self.machine.status().t));
    }

    /// Looks the subject up in the store (profile, body data) and hands it to the machine;
    /// `from_header` adds what a recording says about them.
    fn select_subject(&mut self, id: &str, from_header: Option<&Subject>) {
        let mut info = Subject {
            id: Some(id.to_string()),
            ..Subject::default()
        };
        let mut profile = None;
        if let Some(store) = self.store.as_ref() {
            if let Some(h) = from_header {
                let now = now_rfc3339();
                store.send(StoreCommand::UpsertSubject(SubjectRecord {
                    id: id.to_string(),
                    height_m: h.height_m,
                    mass_kg: h.mass_kg,
                    sex: h.sex,
                    birth_year: h.birth_year,
                    created_at: now.clone(),
                    updated_at: now,
                }));
            }
            // Answered after the upsert above: the store's view includes it.
            let loaded = store.load_subject(id);
            // Another subject: their own calibration cut short, if any, is the one to resume
            // (the previous subject's stays open in the store for their return).
            if self.machine.subject() != Some(id) {
                self.calibration = None;
                let open = loaded.calibration.map(|c| (c.id, c.postures));
                if let Some((cal, postures)) = &open {
                    tracing::info!(
                        "subject {id}: calibration {cal} was cut short after {} postures; the next calibration resumes it",
                        postures.len()
                    );
                }
                self.resumable_calibration = open.as_ref().map(|(cal, _)| *cal);
                self.machine
                    .set_resumable_calibration(open.map(|(_, p)| p).unwrap_or_default());
            }
            if let Some(s) = loaded.record {
                info.height_m = s.height_m;
                info.mass_kg = s.mass_kg;
                info.sex = s.sex;
                info.birth_year = s.birth_year;
            }
            profile = loaded.profile;
        } else if let Some(h) = from_header {
            info = h.clone();
            info.id = Some(id.to_string());
        }
        tracing::info!(
            "subject {id}: {}",
            if profile.is_some() {
                "stored SESC profile found"
            } else {
                "no profile yet"
            }
        );
        let mut effects = std::mem::take(&mut self.effects);
        self.machine
            .set_subject(Some(id.to_string()), info, profile, &mut effects);
        self.effects = effects;
        self.apply_effects();
    }

    pub(crate) fn handle_event(&mut self, event: SourceEvent) {
        if self.publisher.wants(Stream::Raw) {
            if let Some(m) = raw_message(&event) {
                self.publisher.publish(&m);
            }
        }
        if let (Some(c), Some(t)) = (&self.event_clock, event.sample_t()) {
            c.advance_to(t);
        }
        match &event {
            SourceEvent::Board(b) => {
                self.counters.board_samples += 1;
                self.signal.push_board(b);
                if let Some((a, _)) = self.assessment.as_mut() {
                    a.on_load(LoadSample { t_s: b.t, kg: b.kg });
                }
            }
            SourceEvent::Skeleton(s) => {
                self.counters.skeleton_frames += 1;
                if !self.signal.push_skeleton(s) {
                    self.counters.skeletons_without_camera_pose += 1;
                    if self.counters.skeletons_without_camera_pose == 1 {
                        tracing::warn!(
                            "skeletons ignored: no camera pose (set [camera.pose_in_board])"
                        );
                    }
                }
            }
            SourceEvent::Accel(_) => self.counters.accel_samples += 1,
            SourceEvent::CameraPose(c) => self.estimated_camera_pose(c),
            SourceEvent::Header(h) => {
                if let Some(pose) = h.camera.pose_in_board {
                    self.camera_pose_given = true;
                    self.signal.set_camera_pose(pose);
                    self.header.camera.pose_in_board = Some(pose);
                }
                self.signal.set_sensor_spacing(h.board.sensor_spacing_mm);
                self.header.board = h.board.clone();
                if let (Some(id), false) = (h.subject.id.as_deref(), self.subject_selected) {
                    // the header is a file's: its id is checked like a client's
                    match SubjectId::parse(id) {
                        Ok(id) if self.machine.subject() != Some(id.as_str()) => {
                            self.select_subject(id.as_str(), Some(&h.subject));
                        }
                        Ok(_) => {}
                        Err(e) => tracing::warn!("recording header: subject ignored: {e}"),
                    }
                }
            }
            SourceEvent::Connected { source, detail } => {
                tracing::info!("{source}: connected ({detail})");
                self.set_source(source, SourceState::Connected, detail);
            }
            SourceEvent::Disconnected { source, reason } => {
                tracing::warn!("{source}: disconnected ({reason})");
                self.set_source(source, SourceState::Disconnected, reason);
            }
            SourceEvent::Loading { source, detail } => {
                tracing::info!("{source}: {detail}");
                self.set_source(source, SourceState::Loading, detail);
            }
            SourceEvent::Tare { source, detail } => {
                tracing::info!("{source}: {detail}");
                self.set_source_detail(source, detail);
            }
            SourceEvent::Ended { source } => {
                tracing::info!("{source}: ended");
                self.set_source(source, SourceState::Ended, "ended");
            }
            SourceEvent::Counters { source, counters } => {
                if !self.sources.iter().any(|s| &s.source == source) {
                    self.set_source(source, SourceState::Listening, "listening");
                }
                self.source_status(source).counters = Some(counters.clone());
            }
        }
        if event.sample_t().is_some() {
            if let Some(r) = self.recorder.as_mut() {
                r.write_event(&event);
            } else {
                self.keep_pre_roll(event);
            }
        }
    }

    /// A pose worked out from the scene is used unless the configuration (or a recording's
    /// header) gave one: a measured pose beats an estimate.
    fn estimated_camera_pose(&mut self, c: &CameraPoseEstimate) {
        if self.camera_pose_given {
            tracing::debug!("camera pose estimate ignored: the configuration gives one");
            return;
        }
        if self.header.camera.pose_in_board.is_none() {
            tracing::info!(
                "camera pose from the scene: {:.2} m above the floor, pitch {:.1}°, roll {:.1}°, board {}",
                c.height_above_floor_m,
                c.pitch_degs,
                c.roll_degs,
                if c.board_found { "found" } else { "not found (placement from settings)" }
            );
        }
        self.signal.set_camera_pose(c.pose);
        self.header.camera.pose_in_board = Some(c.pose);
        self.camera_estimate = Some(*c);
    }

    /// The status entry of source `name` (added, connected, on its first event).
    fn source_status(&mut self, name: &str) -> &mut SourceStatus {
        let i = match self.sources.iter().position(|s| s.source == name) {
            Some(i) => i,
            None => {
                self.sources.push(SourceStatus {
                    source: name.to_string(),
                    state: SourceState::Connected,
                    connected: true,
                    detail: String::new(),
                    counters: None,
                });
                self.sources.len() - 1
            }
        };
        &mut self.sources[i]
    }

    fn set_source(&mut self, name: &str, state: SourceState, detail: &str) {
        let s = self.source_status(name);
        s.state = state;
        s.connected = state == SourceState::Connected;
        s.detail = detail.to_string();
    }

    /// A note from a source that does not change whether it streams (a tare's outcome).
    fn set_source_detail(&mut self, name: &str, detail: &str) {
        self.source_status(name).detail = detail.to_string();
    }

    fn keep_pre_roll(&mut self, event: SourceEvent) {
        let Some(t) = event.sample_t() else { return };
        self.pre_roll.push_back(event);
        let horizon = t - self.config.recording.pre_roll_s;
        while self
            .pre_roll
            .front()
            .and_then(SourceEvent::sample_t)
            .is_some_and(|ft| ft < horizon)
        {
            self.pre_roll.pop_front();
        }
    }

    /// Runs the signal path up to the clock's now and the machine over the new ticks.
    pub(crate) fn advance(&mut self) {
        let now = self.clock.now_s();
        self.signal.advance(now, &mut self.ticks);
        self.process_ticks();
        if let Some(r) = self.recorder.as_mut() {
            r.maybe_flush(now);
        }
        if self
            .last_prune
            .is_none_or(|t| t.elapsed() >= PRUNE_INTERVAL)
        {
            self.prune_recordings();
        }
    }

    /// Asks the store thread to apply the recording retention (never to the recording open).
    fn prune_recordings(&mut self) {
        self.last_prune = Some(Instant::now());
        if let Some(store) = &self.store {
            store.send(StoreCommand::Prune {
                dir: self.config.recording_dir(),
                retention: self.config.retention(),
                keep: self.recorder.as_ref().map(|r| r.path().to_path_buf()),
            });
        }
    }

    /// Flushes the signal path (a replay ended and nothing more will come).
    pub(crate) fn finish_signal(&mut self) {
        self.signal.finish(&mut self.ticks);
        self.process_ticks();
    }

    fn process_ticks(&mut self) {
        let ticks = std::mem::take(&mut self.ticks);
        let mut effects = std::mem::take(&mut self.effects);
        let mut assessment_events = std::mem::take(&mut self.assessment_events);
        for t in &ticks {
            self.counters.ticks += 1;
            let n = effects.len();
            self.machine.on_tick(t, &mut effects);
            if let Some((a, _)) = self.assessment.as_mut() {
                // the CoM the machine published for this tick (the model it tracks with)
                let com_mm = effects[n..].iter().find_map(|e| match e {
                    Effect::Publish(ServerMessage::Com { com_board_mm, .. }) => Some(*com_board_mm),
                    _ => None,
                });
                let foot = |j: crate::recording::Joint| t.joints[j as usize].map(|p| [p.x, p.y]);
                a.on_tick(
                    TickSample {
                        t_s: t.t,
                        com_mm,
                        feet_m: [
                            foot(crate::recording::Joint::LeftFoot),
                            foot(crate::recording::Joint::RightFoot),
                        ],
                    },
                    &mut assessment_events,
                );
            }
            // from the tick it began (a batch's length depends on the wall clock)
            if let Some(c) = &self.subject_cue {
                let tracked = matches!(
                    self.machine.state(),
                    DaemonState::Tracking | DaemonState::Identified
                );
                let waiting = tracked && self.assessment.as_ref().is_none_or(|(a, _)| waits(a));
                c.set_waiting(waiting.then_some(t.t));
            }
        }
        let last_t = ticks.last().map(|t| t.t);
        self.ticks = ticks;
        self.ticks.clear();
        self.effects = effects;
        self.apply_effects();
        self.assessment_events = assessment_events;
        self.apply_assessment_events();
        let state = self.machine.state();
        if self.assessment.is_some()
            && !matches!(state, DaemonState::Tracking | DaemonState::Identified)
        {
            let reason = format!(
                "the subject left the board (state {})",
                serde_json::to_value(state)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default()
            );
            self.cancel_assessment(&reason);
        }
        // after the prompts of these ticks were said: a subject that sees them processed has
        // heard those prompts too
        if let (Some(c), Some(t)) = (&self.subject_cue, last_t) {
            c.processed(t);
        }
    }

    fn cancel_assessment(&mut self, reason: &str) {
        let t = self.machine.status().t;
        if let Some((a, _)) = self.assessment.as_mut() {
            tracing::warn!("assessment {} cancelled: {reason}", a.kind().name());
            a.cancel(t, reason, &mut self.assessment_events);
        }
        self.apply_assessment_events();
    }

    /// Publishes what the assessment said, cues a simulated subject, stores a result.
    fn apply_assessment_events(&mut self) {
        let events = std::mem::take(&mut self.assessment_events);
        for e in events {
            let Some((a, started_at)) = self.assessment.as_ref() else {
                break;
            };
            let p = a.progress();
            let mut m = AssessmentMessage {
                t: p.started_t,
                event: AssessmentEvent::Phase,
                trial: p.trial,
                condition: p.condition,
                phase: None,
                remaining_s: None,
                audience: None,
                text: None,
                cue: None,
                result: None,
            };
            let mut done = false;
            match e {
                assessment::Event::Prompt {
                    t,
                    audience,
                    text,
                    cue,
                } => {
                    tracing::info!(
                        "assessment {} prompt to the {}: {text}",
                        p.kind.name(),
                        if audience == Audience::Subject {
                            "subject"
                        } else {
                            "therapist"
                        }
                    );
                    if let (Audience::Subject, Some(c)) = (audience, &self.subject_cue) {
                        c.say(t, cue);
                    }
                    m.t = t;
                    m.event = AssessmentEvent::Prompt;
                    m.audience = Some(audience);
                    m.text = Some(text);
                    m.cue = Some(cue);
                }
                assessment::Event::Phase {
                    t,
                    phase,
                    trial,
                    condition,
                    remaining_s,
                } => {
                    m.t = t;
                    m.phase = Some(phase);
                    m.remaining_s = remaining_s;
                    m.trial = trial;
                    m.condition = condition;
                }
                assessment::Event::Finished(result) => {
                    done = true;
                    m.t = result.t_to_s;
                    m.event = AssessmentEvent::Finished;
                    m.result = Some(result);
                }
                assessment::Event::Cancelled { t, reason } => {
                    done = true;
                    m.t = t;
                    m.event = AssessmentEvent::Cancelled;
                    m.text = Some(reason);
                }
            }
            let m = ServerMessage::Assessment {
                t: m.t,
                event: m.event,
                kind: p.kind,
                subject: p.subject,
                trial: m.trial,
                trials: p.trials,
                condition: Some(m.condition),
                phase: m.phase,
                remaining_s: m.remaining_s,
                audience: m.audience,
                text: m.text,
                cue: m.cue,
                result: m.result,
                id: None,
            };
            self.publisher.publish(&m);
            if let ServerMessage::Assessment {
                result: Some(result),
                ..
            } = &m
            {
                let started_at = started_at.clone();
                self.store_assessment(result, started_at, &m);
            }
            if done {
                self.assessment = None;
            }
        }
    }

    /// Stores the result off the 15 Hz path; the store thread then publishes `stored` with
    /// the row's id (or `not_stored`), `finished` (the message just published) its template.
    fn store_assessment(
        &self,
        result: &assessment::AssessmentResult,
        started_at: String,
        finished: &ServerMessage,
    ) {
        let recording = self
            .recorder
            .as_ref()
            .map(|r| r.path().display().to_string());
        tracing::info!(
            "assessment {} of {} finished: {} measures, {} not computed",
            result.kind.name(),
            result.subject,
            result.measures.values.len(),
            result.measures.errors.len()
        );
        let publisher = Arc::clone(&self.publisher);
        let mut told = finished.clone();
        let stored: AssessmentStored = Box::new(move |row| {
            if let ServerMessage::Assessment {
                event,
                result,
                id,
                text,
                ..
            } = &mut told
            {
                *result = None;
                match row {
                    Ok(row) => {
                        *event = AssessmentEvent::Stored;
                        *id = Some(row);
                    }
                    Err(why) => {
                        *event = AssessmentEvent::NotStored;
                        *text = Some(why);
                    }
                }
            }
            publisher.publish(&told);
        });
        let Some(store) = &self.store else {
            stored(Err("this daemon runs without a store".into()));
            return;
        };
        store.send(StoreCommand::AddAssessment {
            stored,
            assessment: Box::new(crate::store::NewAssessment {
                subject_id: result.subject.clone(),
                started_at,
                ended_at: now_rfc3339(),
                kind: result.kind.name().to_string(),
                conditions: json!({
                    "options": result.options,
                    "trials": result.trials,
                }),
                measures: json!({
                    "values": result.measures.values,
                    "errors": result.measures.errors,
                    "los_polygon_mm": result.los_polygon_mm,
                }),
                recording,
                t_from_s: result.t_from_s,
                t_to_s: result.t_to_s,
            }),
        });
    }

    fn assess_start(
        &mut self,
        kind: AssessmentKind,
        options: AssessmentOptions,
    ) -> Result<Reply, ProtocolError> {
        let wrong = |m: String| Err(ProtocolError::new("wrong_state", m));
        if let Some((a, _)) = &self.assessment {
            return wrong(format!(
                "assessment {} is running: assess_cancel it first",
                a.kind().name()
            ));
        }
        // the options first: a bad one is the client's mistake whatever the state
        options
            .resolve(kind)
            .map_err(|e| ProtocolError::new("bad_argument", format!("assess_start: {e}")))?;
        let state = self.machine.state();
        match state {
            DaemonState::Tracking | DaemonState::Identified => {}
            DaemonState::Idle => {
                return wrong(
                    "nobody is on the board: an assessment starts once the subject stands on \
                     the board and is tracked"
                        .into(),
                )
            }
            DaemonState::SubjectPresent => {
                return wrong("the subject has just stepped on: wait until they are tracked".into())
            }
            DaemonState::Calibrating => {
                return wrong(
                    "the subject is calibrating: finish or cancel_calibration first".into(),
                )
            }
        }
        let Some(subject) = self.machine.subject().map(str::to_string) else {
            return wrong(
                "no subject is selected: select_subject first (the result is stored under \
                 their id)"
                    .into(),
            );
        };
        let setup = assessment::Setup {
            kind,
            options,
            subject,
            height_m: self.machine.subject_height_m(),
            sensor_spacing_mm: self.header.board.sensor_spacing_mm,
            min_load_kg: self.config.presence.min_load_kg,
        };
        let t = self.machine.status().t;
        let mut events = std::mem::take(&mut self.assessment_events);
        let started = Assessment::start(setup, t, &mut events);
        self.assessment_events = events;
        match started {
            Ok(a) => {
                tracing::info!("assessment {} started at t = {t:.1} s", kind.name());
                self.assessment = Some((a, now_rfc3339()));
                self.apply_assessment_events();
                Ok(self.assessment_reply())
            }
            Err(e) if e.starts_with("options.") => Err(ProtocolError::new(
                "bad_argument",
                format!("assess_start: {e}"),
            )),
            Err(e) => wrong(e),
        }
    }

    fn assessment_reply(&self) -> Reply {
        Reply::Assessment {
            assessment: self.assessment.as_ref().map(|(a, _)| a.progress()),
        }
    }

    fn start_recording(&mut self, t0_hint: f64) -> Result<std::path::PathBuf, RecordingError> {
        if let Some(r) = &self.recorder {
            return Ok(r.path().to_path_buf());
        }
        let t0 = self
            .pre_roll
            .front()
            .and_then(SourceEvent::sample_t)
            .unwrap_or(t0_hint)
            .min(t0_hint);
        let mut header = self.header.clone();
        header.subject = Subject {
            id: self.machine.subject().map(str::to_string),
            ..Subject::default()
        };
        let mut r = SessionRecorder::start(
            &self.config.recording_dir(),
            self.machine.subject(),
            &header,
            t0,
            self.config.recording.flush_interval_s,
        )?;
        for e in self.pre_roll.drain(..) {
            r.write_event(&e);
        }
        let path = r.path().to_path_buf();
        self.recorder = Some(r);
        Ok(path)
    }

    fn stop_recording(&mut self) -> Option<(std::path::PathBuf, u64)> {
        let finished = self.recorder.take().map(|r| r.finish());
        if finished.is_some() {
            // A finished recording may take the directory over its size limit.
            self.prune_recordings();
        }
        finished
    }

    fn apply_effects(&mut self) {
        let effects = std::mem::take(&mut self.effects);
        for e in effects {
            match e {
                Effect::Publish(m) => {
                    log_milestone(&m);
                    self.publisher.publish(&m)
                }
                Effect::Mark { t, label } => {
                    if let Some(r) = self.recorder.as_mut() {
                        r.mark(t, &label);
                    }
                }
                Effect::SessionStarted { t, subject } => {
                    tracing::info!(
                        "session started at t = {t:.1} s, subject {}",
                        subject.as_deref().unwrap_or("-")
                    );
                    let recording = if self.config.recording.sessions || self.recording_on_demand {
                        match self.start_recording(t) {
                            Ok(p) => Some(p.display().to_string()),
                            Err(e) => {
                                tracing::error!("cannot record the session: {e}");
                                None
                            }
                        }
                    } else {
                        self.recorder
                            .as_ref()
                            .map(|r| r.path().display().to_string())
                    };
                    if let Some(store) = self.store.as_mut() {
                        let token = store.new_token();
                        store.send(StoreCommand::StartSession {
                            token,
                            subject,
                            started_at: now_rfc3339(),
                            recording,
                        });
                        self.session_id = Some(token);
                    }
                }
                Effect::SessionEnded { summary, .. } => {
                    tracing::info!(
                        "session ended: subject {} left after {:.1} s, {} ticks ({} with a CoM, \
model {}), mean CoM ({:.1}, {:.1}) mm, CoP path {:.0} mm",
                        summary.subject.as_deref().unwrap_or("-"),
                        summary.duration_s,
                        summary.ticks,
                        summary.com_ticks,
                        summary.model.name(),
                        summary.mean_com_board_mm[0],
                        summary.mean_com_board_mm[1],
                        summary.cop_path_mm
                    );
                    self.end_session(SessionEnd::Left(summary))
                }
                Effect::CalibrationStarted { resumed } => self.calibration_started(resumed),
                Effect::PostureAccepted { index, posture } => {
                    if let (Some(store), Some(token)) = (&self.store, self.calibration) {
                        store.send(StoreCommand::AddCalibrationPosture {
                            token,
                            index,
                            posture,
                        });
                    }
                }
                Effect::CalibrationEnded { outcome } => {
                    if let (Some(store), Some(token)) = (&self.store, self.calibration.take()) {
                        store.send(StoreCommand::EndCalibration { token, outcome });
                    }
                }
                Effect::Identified { mut profile } => {
                    let recording = self
                        .recorder
                        .as_ref()
                        .map(|r| r.path().display().to_string());
                    profile.recordings.extend(recording.clone());
                    let subject = self.machine.subject().unwrap_or("unnamed").to_string();
                    if let Some(store) = self.store.as_ref() {
                        store.send(StoreCommand::AddIdentification {
                            subject,
                            profile,
                            recording,
                        });
                    }
                }
            }
        }
    }

    /// Keeps the store's calibration in step with the machine's: a resumed one goes on with the
    /// stored row; a new one ends whatever was open for this subject (`restarted`) and opens one.
    /// Without a subject nothing is kept: resuming needs to know it is the same person.
    fn calibration_started(&mut self, resumed: usize) {
        let Some(store) = self.store.as_mut() else {
            return;
        };
        let Some(subject) = self.machine.subject().map(str::to_string) else {
            return;
        };
        if resumed > 0 {
            if let Some(id) = self.resumable_calibration.take() {
                let token = store.new_token();
                store.send(StoreCommand::AdoptCalibration { token, id });
                self.calibration = Some(token);
            }
            // else: resumed in memory (the subject stepped back on): the same token goes on.
            return;
        }
        if let Some(id) = self.resumable_calibration.take() {
            let token = store.new_token();
            store.send(StoreCommand::AdoptCalibration { token, id });
            self.calibration = Some(token);
        }
        if let Some(token) = self.calibration.take() {
            store.send(StoreCommand::EndCalibration {
                token,
                outcome: "restarted",
            });
        }
        let token = store.new_token();
        store.send(StoreCommand::StartCalibration {
            token,
            subject,
            started_at: now_rfc3339(),
        });
        self.calibration = Some(token);
    }

    fn end_session(&mut self, end: SessionEnd) {
        let mut summary = SessionSummary::new(end);
        if !self.recording_on_demand {
            if let Some((path, records)) = self.stop_recording() {
                summary.recording = Some(path.display().to_string());
                summary.recorded_records = Some(records);
            }
        }
        if let (Some(store), Some(token)) = (self.store.as_ref(), self.session_id.take()) {
            store.send(StoreCommand::EndSession {
                token,
                ended_at: now_rfc3339(),
                summary: summary.to_value(),
            });
        }
    }

    pub(crate) fn handle_command(&mut self, req: CommandRequest) {
        let result = self.command(&req.command).map(|r| r.to_value());
        // an assessment started, confirmed or cancelled: the subject waits, or no longer
        self.tell_subject_waiting();
        let _ = req.reply.send(result);
    }

    /// The one command dispatcher: every command a client can send, answered here.
    fn command(&mut self, cmd: &Command) -> Result<Reply, ProtocolError> {
        match cmd {
            Command::Status => Ok(Reply::Status(Box::new(self.status()))),
            Command::SelectSubject { subject } => {
                self.subject_selected = true;
                self.select_subject(subject.as_str(), None);
                Ok(Reply::Status(Box::new(self.status())))
            }
            Command::StartCalibration => self.machine_command(|m, e| m.start_calibration(false, e)),
            Command::RestartCalibration => {
                self.machine_command(|m, e| m.start_calibration(true, e))
            }
            Command::CancelCalibration => self.machine_command(|m, e| m.cancel_calibration(e)),
            Command::SetModel { model } => self.machine_command(|m, e| m.set_model(*model, e)),
            Command::StartRecording => {
                self.recording_on_demand = true;
                let now = self.clock.now_s();
                self.start_recording(now)
                    .map(|p| Reply::RecordingStarted {
                        recording: p.display().to_string(),
                    })
                    .map_err(|e| ProtocolError::new("internal", e.to_string()))
            }
            Command::StopRecording => {
                self.recording_on_demand = false;
                match self.stop_recording() {
                    Some((p, records)) => Ok(Reply::RecordingStopped {
                        recording: p.display().to_string(),
                        records,
                    }),
                    None => Err(ProtocolError::new("wrong_state", "not recording")),
                }
            }
            Command::AssessStart { kind, options } => self.assess_start(*kind, *options),
            Command::AssessConfirm => {
                let t = self.machine.status().t;
                let Some((a, _)) = self.assessment.as_mut() else {
                    return Err(ProtocolError::new(
                        "wrong_state",
                        "no assessment is running: assess_start one first",
                    ));
                };
                let mut events = std::mem::take(&mut self.assessment_events);
                let r = a.confirm(t, &mut events);
                self.assessment_events = events;
                self.apply_assessment_events();
                r.map_err(|e| ProtocolError::new("wrong_state", e))?;
                Ok(self.assessment_reply())
            }
            Command::AssessCancel => {
                if self.assessment.is_none() {
                    return Err(ProtocolError::new(
                        "wrong_state",
                        "no assessment is running",
                    ));
                }
                self.cancel_assessment("cancelled by assess_cancel");
                Ok(self.assessment_reply())
            }
            Command::AssessStatus => Ok(self.assessment_reply()),
            Command::Tare => match (&self.tare, self.machine.state()) {
                (None, _) => Err(ProtocolError::new(
                    "wrong_state",
                    "no Balance Board is configured",
                )),
                (Some(_), s) if s != DaemonState::Idle => Err(ProtocolError::new(
                    "wrong_state",
                    "someone is on the board: the tare needs it empty for 2 s",
                )),
                (Some(t), _) => {
                    t.request();
                    Ok(Reply::TareRequested {
                        tare: "requested: keep the board empty for 2 s (see status.sources)".into(),
                    })
                }
            },
            Command::CreateSubject {
                subject,
                height_m,
                mass_kg,
                sex,
            } => {
                let mut record = SubjectRecord::new(subject.as_str());
                record.height_m = *height_m;
                record.mass_kg = *mass_kg;
                record.sex = match sex.as_deref() {
                    Some("f") => Some(crate::recording::Sex::Female),
                    Some("m") => Some(crate::recording::Sex::Male),
                    _ => None,
                };
                let store = self.store_for(cmd)?;
                match store.ask(|reply| StoreCommand::CreateSubject {
                    record: record.clone(),
                    reply,
                }) {
                    Some(Ok(())) => {}
                    Some(Err(e)) => return Err(store_error(e)),
                    None => return Err(store_stopped()),
                }
                let created = store
                    .load_subject(subject.as_str())
                    .record
                    .unwrap_or(record);
                Ok(Reply::Store(json!({ "subject": created.to_json() })))
            }
            Command::DeleteSubject { subject } => {
                if self.machine.subject() == Some(subject.as_str()) {
                    return Err(ProtocolError::new(
                        "wrong_state",
                        format!(
                            "delete_subject: {subject} is the subject selected now; select \
                             another first"
                        ),
                    ));
                }
                let recording_dir = self.config.recording_dir();
                let store = self.store_for(cmd)?;
                let gone = match store.ask(|reply| StoreCommand::DeleteSubject {
                    id: subject.to_string(),
                    recording_dir,
                    reply,
                }) {
                    Some(Ok(gone)) => gone,
                    Some(Err(e)) => return Err(store_error(e)),
                    None => return Err(store_stopped()),
                };
                Ok(Reply::Store(json!({
                    "deleted": subject.as_str(),
                    "identifications": gone.rows.identifications,
                    "sessions": gone.rows.sessions,
                    "calibrations": gone.rows.calibrations,
                    "assessments": gone.rows.assessments,
                    "recordings_deleted": gone.files_deleted,
                    "recordings_left": gone.files_left,
                })))
            }
            Command::Identifications { subject } => {
                let store = self.store_for(cmd)?;
                match store.ask(|reply| StoreCommand::Identifications {
                    id: subject.to_string(),
                    reply,
                }) {
                    Some(Ok(list)) => Ok(Reply::Store(crate::store::identifications_json(
                        subject.as_str(),
                        &list,
                    ))),
                    Some(Err(e)) => Err(store_error(e)),
                    None => Err(store_stopped()),
                }
            }
        }
    }

    /// The store thread, or the error a store command gets from a daemon running without one.
    fn store_for(&self, cmd: &Command) -> Result<&StoreThread, ProtocolError> {
        self.store.as_ref().ok_or_else(|| {
            ProtocolError::new(
                "internal",
                format!(
                    "{}: the daemon runs without its store (see its log)",
                    cmd.name().name()
                ),
            )
        })
    }

    /// A command the state machine answers; its effects are applied.
    fn machine_command(
        &mut self,
        f: impl FnOnce(&mut StateMachine, &mut Vec<Effect>) -> Result<MachineStatus, ProtocolError>,
    ) -> Result<Reply, ProtocolError> {
        let mut effects = std::mem::take(&mut self.effects);
        let r = f(&mut self.machine, &mut effects);
        self.effects = effects;
        self.apply_effects();
        r.map(Reply::Machine)
    }

    pub(crate) fn status(&self) -> Status {
        let camera = match (&self.header.camera.pose_in_board, &self.camera_estimate) {
            (None, _) => None,
            (Some(p), Some(e)) if !self.camera_pose_given => Some(CameraStatus::scene(p, e)),
            (Some(p), _) => Some(CameraStatus::configuration(p)),
        };
        Status {
            machine: self.machine.status(),
            recording: self
                .recorder
                .as_ref()
                .map(|r| r.path().display().to_string()),
            counters: PipelineCounters {
                store_errors: self.store.as_ref().map_or(0, StoreThread::errors),
                ..self.counters.clone()
            },
            sources: self.sources.clone(),
            camera,
            assessment: self.assessment.as_ref().map(|(a, _)| a.progress()),
        }
    }

    fn reload(&mut self, config: DaemonConfig) {
        // Only what is safe to change while running; every other section that changed is
        // named, so an edit is never ignored silently.
        for section in config.sections_needing_restart(&self.config) {
            tracing::warn!("reload: [{section}] changed: it takes effect at the next restart");
        }
        self.config.recording = config.recording;
        self.config.presence = config.presence;
        self.config.calibration = config.calibration;
        tracing::info!("configuration reloaded ([recording], [presence], [calibration] applied)");
    }

    /// Ends what is open: the session (stored as ended) and the recording.
    pub(crate) fn shutdown(&mut self) {
        if self.machine.state() != DaemonState::Idle {
            self.end_session(SessionEnd::Interrupted {
                ended_by: "daemon shutdown".into(),
            });
        }
        self.recording_on_demand = false;
        self.stop_recording();
        // Drains the queued writes (the session's end among them) and joins the store thread.
        self.store = None;
    }

    /// The thread's loop: until `Control::Stop`. `alive` is called at least every second (the
    /// systemd watchdog ping).
    pub fn run(
        mut self,
        events: Receiver<SourceEvent>,
        commands: Receiver<CommandRequest>,
        control: Receiver<Control>,
        mut alive: impl FnMut(),
    ) {
        let timer = crossbeam_channel::tick(Duration::from_millis(20));
        let mut last_alive = Instant::now();
        loop {
            select! {
                recv(events) -> e => match e {
                    Ok(e @ SourceEvent::Ended { .. }) => {
                        self.handle_event(e);
                        self.finish_signal();
                    }
                    Ok(e) => self.handle_event(e),
                    Err(_) => {}
                },
                recv(commands) -> c => if let Ok(c) = c { self.handle_command(c) },
                recv(control) -> c => match c {
                    Ok(Control::Reload(cfg)) => self.reload(*cfg),
                    Ok(Control::Stop) | Err(_) => break,
                },
                recv(timer) -> _ => {}
            }
            self.advance();
            if last_alive.elapsed() >= Duration::from_millis(500) {
                last_alive = Instant::now();
                alive();
            }
        }
        self.shutdown();
    }
}

/// Whether `a` waits for a person (the therapist's confirmation), or is over.
fn waits(a: &Assessment) -> bool {
    matches!(
        a.phase(),
        assessment::Phase::AwaitingConfirm
            | assessment::Phase::Finished
            | assessment::Phase::Cancelled
    )
}

/// The milestones of the published stream, at info level (never per tick): state changes (with
/// calibration start, identification and profile refusal in their detail) and each posture
/// accepted.
fn log_milestone(m: &ServerMessage) {
    match m {
        ServerMessage::State {
            t,
            state,
            subject,
            model,
            detail,
        } => tracing::info!(
            "state {} at t = {t:.1} s, subject {}, model {}{}",
            serde_json::to_value(state)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            subject.as_deref().unwrap_or("-"),
            model.map_or("-", |m| m.name()),
            detail
                .as_deref()
                .map(|d| format!(": {d}"))
                .unwrap_or_default()
        ),
        ServerMessage::Posture {
            accepted,
            target,
            min_postures,
            t_start,
            t_end,
            ..
        } => tracing::info!(
            "calibration: posture accepted ({t_start:.1}–{t_end:.1} s): {}",
            crate::protocol::posture_progress(*accepted, *target, *min_postures, None, None, false)
        ),
        _ => {}
    }
}

/// A store refusal as a reply: what the client got wrong is `bad_argument`, the rest `internal`.
fn store_error(e: crate::store::StoreError) -> ProtocolError {
    use crate::store::StoreError as E;
    let code = match &e {
        E::NoSuchSubject { .. } | E::SubjectExists { .. } | E::Invalid { .. } => "bad_argument",
        _ => "internal",
    };
    ProtocolError::new(code, e.to_string())
}

fn store_stopped() -> ProtocolError {
    ProtocolError::new(
        "internal",
        "the store thread has stopped (see the daemon's log)",
    )
}
