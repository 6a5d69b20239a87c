//! The Kinect v1 as a skeleton source: the driver's depth frames through the built-in depth
//! tracker (drivers/depth-tracker), the accelerometer passed on as `accel` records, and the
//! camera's pose worked out from the scene (gravity, floor, board) announced to the pipeline.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use depth_tracker::forest::TreeCache;
use depth_tracker::{Forest, Tracker, TrackerSettings};
use kinect_v1::{AxisMap, Event, Kinect};

use super::deferred::DeferredSource;
use super::{Delivery, Source, SourceEvent};
use crate::daemon::clock::MonotonicClock;
use crate::recording::{AccelSample, Joint, SkeletonFrame};

const NAME: &str = "kinect";

/// How the accelerometer's axes map to the camera frame (kinect_v1::accel; unverified on
/// hardware, hence a setting).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccelAxes {
    Identity,
    Negated,
}

/// `[kinect]`
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KinectSettings {
    /// libfreenect's device index.
    pub device_index: u32,
    /// The directory holding the PCL forest's three trees (docs/tracker.md: where to get
    /// them, their licence and checksums). The repository ships no copy.
    pub forest_dir: PathBuf,
    /// Where the parsed trees are kept between starts (a checked binary copy per tree: a start
    /// then reads them in a fraction of a second instead of 4–19 s of decompression and
    /// parsing). Unset: the daemon uses `<daemon.state_dir>/cache`, `sesc track` and `sesc
    /// record` the user's cache directory (`$XDG_CACHE_HOME/sesc`, `~/.cache/sesc`).
    pub forest_cache_dir: Option<PathBuf>,
    /// The accelerometer's axes (see docs/devices.md; identity until a unit says otherwise).
    pub accel_axes: AccelAxes,
    /// Read the accelerometer after every N-th frame (a blocking USB transfer each).
    pub accel_every_frames: u32,
    /// Depth frames queued between the driver and the tracker (oldest dropped).
    pub queue_frames: usize,
    /// The tracker's own settings.
    pub tracker: TrackerSettings,
}

impl Default for KinectSettings {
    fn default() -> Self {
        KinectSettings {
            device_index: 0,
            forest_dir: PathBuf::from("/usr/local/share/sesc/pcl-people-forest"),
            forest_cache_dir: None,
            accel_axes: AccelAxes::Identity,
            accel_every_frames: 3,
            queue_frames: 4,
            tracker: TrackerSettings::default(),
        }
    }
}

impl KinectSettings {
    pub fn axis_map(&self) -> AxisMap {
        match self.accel_axes {
            AccelAxes::Identity => AxisMap::IDENTITY,
            AccelAxes::Negated => AxisMap::NEGATED,
        }
    }

    pub fn check(&self) -> Result<(), KinectConfigError> {
        if self.queue_frames == 0 {
            return Err(KinectConfigError::QueueFrames);
        }
        self.tracker.check().map_err(KinectConfigError::Tracker)
    }

    /// That the forest's three files are there and are regular files (a quick check before
    /// the slow load, which would wait forever on a named pipe; what is in them, and whether
    /// they can be read, the load itself says).
    pub fn check_forest_files(&self) -> Result<(), KinectConfigError> {
        for f in Forest::files_in(&self.forest_dir) {
            let reason = match crate::regular_file::check_regular(&f) {
                Ok(()) => continue,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => "is missing".to_string(),
                Err(e) => e.to_string(),
            };
            return Err(KinectConfigError::Forest {
                dir: self.forest_dir.clone(),
                reason: format!("{} {reason}", f.display()),
            });
        }
        Ok(())
    }

    /// Loads the forest from `forest_dir` (through the cache in `forest_cache_dir` when set),
    /// with an error that says where to get it.
    pub fn load_forest(&self) -> Result<Forest, KinectConfigError> {
        let loaded = match &self.forest_cache_dir {
            Some(dir) => Forest::load_dir_cached(&self.forest_dir, &TreeCache::new(dir)),
            None => Forest::load_dir(&self.forest_dir),
        };
        loaded.map_err(|e| KinectConfigError::Forest {
            dir: self.forest_dir.clone(),
            reason: e.to_string(),
        })
    }
}

/// A `[kinect]` setting the Kinect source cannot run with.
#[derive(Debug, thiserror::Error)]
pub enum KinectConfigError {
    #[error("kinect.queue_frames: must be at least 1")]
    QueueFrames,
    /// The tracker's own check (its message starts with its key).
    #[error("kinect.tracker.{0}")]
    Tracker(String),
    #[error(
        "kinect.forest_dir = {}: {reason} (the PCL body-part forest is not shipped with sesc: \
         docs/tracker.md says where to get its three trees)",
        dir.display()
    )]
    Forest { dir: PathBuf, reason: String },
}

impl KinectConfigError {
    /// The key the error is about.
    pub fn key(&self) -> &'static str {
        match self {
            KinectConfigError::QueueFrames => "kinect.queue_frames",
            KinectConfigError::Tracker(_) => "kinect.tracker",
            KinectConfigError::Forest { .. } => "kinect.forest_dir",
        }
    }
}

/// The tracker's skeleton as a recording frame (the 15 canonical joints, camera frame).
pub fn skeleton_frame(t: f64, e: &depth_tracker::fit::SkeletonEstimate) -> SkeletonFrame {
    let mut s = SkeletonFrame::empty(t);
    for j in Joint::CANONICAL {
        if let Some(p) = e.joints[j.index()] {
            s.set_joint(j, p);
            s.confidence[j.index()] = Some(e.confidence[j.index()].clamp(0.0, 1.0));
        }
    }
    s
}

/// A Kinect through libfreenect and the built-in tracker.
pub(crate) struct KinectSkeletonSource {
    settings: KinectSettings,
    forest: Arc<Forest>,
    // the tracker is large (its buffers): boxed
    tracker: Box<Tracker>,
    clock: MonotonicClock,
    kinect: Option<Kinect>,
    ended: bool,
}

impl KinectSkeletonSource {
    /// With its forest already loaded.
    pub fn new(
        settings: KinectSettings,
        forest: Arc<Forest>,
        clock: MonotonicClock,
    ) -> KinectSkeletonSource {
        let tracker = Box::new(Tracker::new(forest.clone(), settings.tracker.clone()));
        KinectSkeletonSource {
            settings,
            forest,
            tracker,
            clock,
            kinect: None,
            ended: false,
        }
    }

    /// Loads the forest, then is the source (`sesc record`: before its device timeout starts).
    pub fn load(
        settings: KinectSettings,
        clock: MonotonicClock,
    ) -> Result<KinectSkeletonSource, KinectConfigError> {
        let started = std::time::Instant::now();
        let forest = Arc::new(settings.load_forest()?);
        tracing::info!(
            "kinect: forest loaded from {} in {:.1} s",
            settings.forest_dir.display(),
            started.elapsed().as_secs_f64()
        );
        Ok(KinectSkeletonSource::new(settings, forest, clock))
    }

    /// Loading its forest on its own thread (seconds from bzip2 on a fresh machine), so the
    /// daemon listens meanwhile; `status` shows the source `loading` until then, and a forest
    /// that does not load ends the source with the reason.
    pub fn loading(settings: KinectSettings, clock: MonotonicClock) -> DeferredSource {
        let detail = format!(
            "loading the body-part forest from {}",
            settings.forest_dir.display()
        );
        DeferredSource::new(
            NAME,
            detail,
            Delivery::DropOldest,
            Box::new(move || {
                KinectSkeletonSource::load(settings, clock)
                    .map(|s| Box::new(s) as Box<dyn Source>)
                    .map_err(|e| e.to_string())
            }),
        )
    }

    fn handle(&mut self, event: Event, out: &mut Vec<SourceEvent>) {
        let (forest, tracker) = (&self.forest, &mut self.tracker);
        match event {
            Event::Connected { backend, attempt } => {
                // a new connection may be a camera moved: start the scene over
                **tracker = Tracker::new(forest.clone(), self.settings.tracker.clone());
                out.push(SourceEvent::connected(
                    NAME,
                    format!(
                        "Kinect {} ({}, connection {attempt})",
                        self.settings.device_index,
                        backend.name()
                    ),
                ))
            }
            Event::Disconnected { reason } => {
                out.push(SourceEvent::disconnected(NAME, reason.to_string()))
            }
            Event::EndOfStream => {
                out.push(SourceEvent::ended(NAME));
                self.ended = true;
            }
            Event::Accel(a) => {
                if let Some(mps2) = a.mps2 {
                    tracker.push_accel(mps2);
                    out.push(SourceEvent::Accel(AccelSample {
                        t: self.clock.seconds_at(a.host_time),
                        mps2,
                        device_t: None,
                    }));
                }
            }
            Event::DepthFrame(f) => {
                let t = self.clock.seconds_at(f.host_time);
                let tracked = tracker.track(&f.raw, t);
                if let Some(c) = &tracked.camera {
                    out.push(SourceEvent::CameraPose(*c));
                }
                if let Some(s) = &tracked.skeleton {
                    let mut frame = skeleton_frame(t, s);
                    // the device's frame counter ticks at 60 kHz... unverified; keep it raw
                    frame.device_t = Some(f.device_timestamp as f64);
                    out.push(SourceEvent::Skeleton(Box::new(frame)));
                }
            }
        }
    }
}

impl Source for KinectSkeletonSource {
    fn name(&self) -> String {
        NAME.into()
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
        if self.ended {
            return false;
        }
        if self.kinect.is_none() {
            let config = kinect_v1::Config {
                index: self.settings.device_index,
                queue_capacity: self.settings.queue_frames,
                accel_every_frames: self.settings.accel_every_frames,
                accel_axes: self.settings.axis_map(),
                ..kinect_v1::Config::default()
            };
            match Kinect::open_with(config) {
                Ok(k) => self.kinect = Some(k),
                Err(e) => {
                    out.push(SourceEvent::disconnected(
                        NAME,
                        format!("cannot start the Kinect driver: {e}"),
                    ));
                    std::thread::sleep(timeout);
                    return true;
                }
            }
        }
        let Some(k) = self.kinect.as_ref() else {
            return true;
        };
        let first = match k.recv_timeout(timeout) {
            Ok(e) => e,
            Err(kinect_v1::RecvError::Timeout) => return true,
            Err(kinect_v1::RecvError::Closed) => {
                out.push(SourceEvent::ended(NAME));
                self.ended = true;
                return false;
            }
        };
        // whatever else is queued, without waiting (a backlog of frames is tracked in order)
        let mut events = vec![first];
        events.extend(k.drain());
        for e in events {
            self.handle(e, out);
        }
        !self.ended
    }

    fn close(&mut self) {
        if let Some(k) = self.kinect.take() {
            if let Err(e) = k.shutdown() {
                tracing::warn!("kinect: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tracker and the recording share one `Joint` (sesc-types), so a frame is the
    /// tracker's estimate joint for joint, its confidence clamped.
    #[test]
    fn the_trackers_joints_are_the_recordings_first_fifteen() {
        let mut e = depth_tracker::fit::SkeletonEstimate::EMPTY;
        e.joints[5] = Some([0.1, 0.2, 2.0]);
        e.confidence[5] = 1.5;
        let f = skeleton_frame(3.0, &e);
        assert_eq!(
            f.joint(crate::recording::Joint::LeftHand),
            Some([0.1, 0.2, 2.0])
        );
        assert_eq!(f.confidence[5], Some(1.0), "confidence clamped to 0..1");
        assert_eq!(f.joints.iter().flatten().count(), 1);
    }

    /// The first poll says the forest is loading (before the slow part), the next loads it;
    /// a forest that does not load ends the source with the reason, never a panic.
    #[test]
    fn the_source_says_loading_first_and_why_it_stopped() {
        let dir = tempfile::tempdir().unwrap();
        let settings = KinectSettings {
            forest_dir: dir.path().to_path_buf(),
            ..KinectSettings::default()
        };
        let mut source = KinectSkeletonSource::loading(settings, MonotonicClock::new());
        let mut out = Vec::new();
        assert!(source.poll(Duration::from_millis(1), &mut out));
        assert!(
            matches!(&out[..], [SourceEvent::Loading { source, .. }] if source == "kinect"),
            "{out:?}"
        );
        out.clear();
        assert!(!source.poll(Duration::from_millis(1), &mut out));
        let [SourceEvent::Disconnected { reason, .. }] = &out[..] else {
            panic!("{out:?}");
        };
        assert!(
            reason.contains("kinect.forest_dir") && reason.contains("has stopped"),
            "{reason}"
        );
        assert!(!source.poll(Duration::from_millis(1), &mut out), "ended");
    }
}
