//! A source whose construction is slow (the emulated board's simulated session: seconds of
//! simulation), built on its own thread: the daemon greets clients first, and `status` shows
//! the source `loading` until it is built.

use std::time::Duration;

use super::{Delivery, Source, SourceEvent};

/// Builds the real source, or says why it cannot.
pub(crate) type BuildSource = Box<dyn FnOnce() -> Result<Box<dyn Source>, String> + Send>;

enum Stage {
    /// The first poll says it is loading (before the slow part), the next builds it.
    Unannounced(BuildSource),
    Announced(BuildSource),
    Built(Box<dyn Source>),
    Failed,
}

/// `name` while loading; then whatever the built source is.
pub(crate) struct DeferredSource {
    name: String,
    detail: String,
    delivery: Delivery,
    stage: Stage,
}

impl DeferredSource {
    /// `detail` is what `status` shows while `build` runs; `delivery` is the built source's.
    pub fn new(
        name: &str,
        detail: impl Into<String>,
        delivery: Delivery,
        build: BuildSource,
    ) -> DeferredSource {
        DeferredSource {
            name: name.to_string(),
            detail: detail.into(),
            delivery,
            stage: Stage::Unannounced(build),
        }
    }
}

impl Source for DeferredSource {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn poll(&mut self, timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
        // the stage is taken out to move the builder; every arm puts one back
        match std::mem::replace(&mut self.stage, Stage::Failed) {
            Stage::Unannounced(build) => {
                out.push(SourceEvent::Loading {
                    source: self.name.clone(),
                    detail: self.detail.clone(),
                });
                self.stage = Stage::Announced(build);
                true
            }
            Stage::Announced(build) => {
                let started = std::time::Instant::now();
                match build() {
                    Ok(source) => {
                        tracing::info!(
                            "{}: ready in {:.1} s",
                            self.name,
                            started.elapsed().as_secs_f64()
                        );
                        self.stage = Stage::Built(source);
                        true
                    }
                    Err(reason) => {
                        let reason = format!("{reason}; the {} source has stopped", self.name);
                        tracing::error!("{}: {reason}", self.name);
                        out.push(SourceEvent::disconnected(&self.name, reason));
                        false
                    }
                }
            }
            Stage::Built(mut source) => {
                let alive = source.poll(timeout, out);
                self.stage = Stage::Built(source);
                alive
            }
            Stage::Failed => false,
        }
    }

    fn close(&mut self) {
        if let Stage::Built(source) = &mut self.stage {
            source.close();
        }
    }

    fn delivery(&self) -> Delivery {
        self.delivery
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::SkeletonFrame;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    /// One frame per poll, forever; `closed` set by close.
    struct Frames(Arc<AtomicBool>);

    impl Source for Frames {
        fn name(&self) -> String {
            "frames".into()
        }
        fn poll(&mut self, _timeout: Duration, out: &mut Vec<SourceEvent>) -> bool {
            out.push(SourceEvent::Skeleton(Box::new(SkeletonFrame::empty(1.0))));
            true
        }
        fn close(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }

    /// The builder runs on the second poll, never before: the first only says it is loading.
    #[test]
    fn it_says_loading_before_it_builds_then_runs_the_built_source() {
        let built = Arc::new(AtomicBool::new(false));
        let closed = Arc::new(AtomicBool::new(false));
        let build: BuildSource = {
            let (built, closed) = (built.clone(), closed.clone());
            Box::new(move || {
                built.store(true, Ordering::Release);
                Ok(Box::new(Frames(closed)) as Box<dyn Source>)
            })
        };
        let mut source = DeferredSource::new("board", "simulating", Delivery::DropOldest, build);
        let mut out = Vec::new();
        assert!(source.poll(Duration::ZERO, &mut out));
        assert_eq!(
            out,
            [SourceEvent::Loading {
                source: "board".into(),
                detail: "simulating".into()
            }]
        );
        assert!(!built.load(Ordering::Acquire), "built on the first poll");
        out.clear();
        assert!(source.poll(Duration::ZERO, &mut out));
        assert!(built.load(Ordering::Acquire));
        assert!(out.is_empty(), "{out:?}");
        assert!(source.poll(Duration::ZERO, &mut out));
        assert!(matches!(&out[..], [SourceEvent::Skeleton(_)]), "{out:?}");
        source.close();
        assert!(
            closed.load(Ordering::Acquire),
            "close reaches the built source"
        );
    }

    #[test]
    fn a_build_that_fails_ends_the_source_with_the_reason() {
        let build: BuildSource = Box::new(|| Err("the session has no board records".into()));
        let mut source = DeferredSource::new("board", "simulating", Delivery::DropOldest, build);
        let mut out = Vec::new();
        assert!(source.poll(Duration::ZERO, &mut out));
        out.clear();
        assert!(!source.poll(Duration::ZERO, &mut out));
        assert_eq!(
            out,
            [SourceEvent::disconnected(
                "board",
                "the session has no board records; the board source has stopped"
            )]
        );
        out.clear();
        assert!(!source.poll(Duration::ZERO, &mut out), "ended for good");
        assert!(out.is_empty());
    }
}
