//! Kinect v1 driver for sesc: a hand-written FFI binding to Debian's libfreenect 0.5
//! ([`ffi`]), a safe threaded wrapper ([`Kinect`]), the depth model ([`depth`]), the
//! accelerometer axis convention ([`accel`]) and a test renderer that writes fakenect
//! recordings ([`render`]).
//!
//! Pure device driver: its own types, no dependency on the `sesc` crate. Facts and sources:
//! docs/spec/kinect-v1.md; frames and units: docs/spec/recording-format.md.

pub mod accel;
pub mod depth;
mod device;
pub mod fakenect_dir;
pub mod ffi;
pub mod render;

pub use accel::AxisMap;
pub use depth::Intrinsics;
pub use device::{
    backend, count_devices, list_usb_cameras, AccelSample, Backend, Config, DepthFrame,
    DisconnectReason, Error, Event, Kinect, Led, RecvError, Stats, TiltStatus, UsbCamera,
};
pub use render::{render_fakenect_dir, Joint, Pose, RenderOptions, RenderedRecording};
