//! Hand-written declarations of exactly the libfreenect 0.5 symbols this crate uses
//! (Debian 12 `libfreenect.h`, 0.5.3). No bindgen.
//!
//! Rule: every symbol imported here must also be exported by Debian's fake library
//! (`/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so.0.5`), because Rust binaries are linked
//! `BIND_NOW`: one missing symbol and the binary dies at start-up under fakenect ("symbol lookup
//! error", exit 127). Symbols the fake library lacks (`freenect_set_flag`,
//! `freenect_list_device_attributes`, `freenect_enabled_subdevices`, registration, IR brightness,
//! chunk callbacks, audio, ...) are deliberately absent. [`IMPORTED_SYMBOLS`] lists the imports so
//! a test can check them against the fake library with `dlsym`.
#![allow(non_camel_case_types)]

use std::os::raw::{c_char, c_double, c_int, c_void};

/// Opaque `freenect_context`.
#[repr(C)]
pub struct freenect_context {
    _private: [u8; 0],
}

/// Opaque `freenect_device`.
#[repr(C)]
pub struct freenect_device {
    _private: [u8; 0],
}

pub const FREENECT_DEVICE_MOTOR: c_int = 0x01;
pub const FREENECT_DEVICE_CAMERA: c_int = 0x02;

pub const FREENECT_RESOLUTION_MEDIUM: c_int = 1;
pub const FREENECT_DEPTH_11BIT: c_int = 0;

pub const FREENECT_LOG_FATAL: c_int = 0;
pub const FREENECT_LOG_ERROR: c_int = 1;
pub const FREENECT_LOG_WARNING: c_int = 2;

/// Accelerometer counts per g (`FREENECT_COUNTS_PER_G`).
pub const FREENECT_COUNTS_PER_G: f64 = 819.0;
/// `FREENECT_DEPTH_RAW_NO_VALUE`.
pub const FREENECT_DEPTH_RAW_NO_VALUE: u16 = 2047;

/// `freenect_frame_mode`: 24 bytes (checked by a test). The anonymous union of
/// video/depth format (all `int32`-sized enums) is a plain `i32` here.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct freenect_frame_mode {
    pub reserved: u32,
    pub resolution: c_int,
    pub format: i32,
    pub bytes: i32,
    pub width: i16,
    pub height: i16,
    pub data_bits_per_pixel: i8,
    pub padding_bits_per_pixel: i8,
    pub framerate: i8,
    pub is_valid: i8,
}

/// `freenect_raw_tilt_state`: int16 x, y, z at 0/2/4, int8 tilt at 6, enum status at 8 (12 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct freenect_raw_tilt_state {
    pub accelerometer_x: i16,
    pub accelerometer_y: i16,
    pub accelerometer_z: i16,
    pub tilt_angle: i8,
    pub tilt_status: c_int,
}

/// `void (*freenect_depth_cb)(freenect_device*, void *depth, uint32_t timestamp)`.
pub type freenect_depth_cb =
    Option<unsafe extern "C" fn(dev: *mut freenect_device, depth: *mut c_void, timestamp: u32)>;

extern "C" {
    pub fn freenect_init(ctx: *mut *mut freenect_context, usb_ctx: *mut c_void) -> c_int;
    pub fn freenect_shutdown(ctx: *mut freenect_context) -> c_int;
    pub fn freenect_set_log_level(ctx: *mut freenect_context, level: c_int);
    pub fn freenect_process_events_timeout(
        ctx: *mut freenect_context,
        timeout: *mut libc::timeval,
    ) -> c_int;
    pub fn freenect_num_devices(ctx: *mut freenect_context) -> c_int;
    pub fn freenect_select_subdevices(ctx: *mut freenect_context, subdevs: c_int);
    pub fn freenect_open_device(
        ctx: *mut freenect_context,
        dev: *mut *mut freenect_device,
        index: c_int,
    ) -> c_int;
    pub fn freenect_close_device(dev: *mut freenect_device) -> c_int;
    pub fn freenect_set_user(dev: *mut freenect_device, user: *mut c_void);
    pub fn freenect_get_user(dev: *mut freenect_device) -> *mut c_void;
    pub fn freenect_set_depth_callback(dev: *mut freenect_device, cb: freenect_depth_cb);
    pub fn freenect_find_depth_mode(res: c_int, fmt: c_int) -> freenect_frame_mode;
    pub fn freenect_set_depth_mode(dev: *mut freenect_device, mode: freenect_frame_mode) -> c_int;
    pub fn freenect_start_depth(dev: *mut freenect_device) -> c_int;
    pub fn freenect_stop_depth(dev: *mut freenect_device) -> c_int;
    pub fn freenect_update_tilt_state(dev: *mut freenect_device) -> c_int;
    pub fn freenect_get_tilt_state(dev: *mut freenect_device) -> *mut freenect_raw_tilt_state;
    pub fn freenect_get_tilt_degs(state: *mut freenect_raw_tilt_state) -> c_double;
    pub fn freenect_set_tilt_degs(dev: *mut freenect_device, angle: c_double) -> c_int;
    pub fn freenect_get_tilt_status(state: *mut freenect_raw_tilt_state) -> c_int;
    pub fn freenect_set_led(dev: *mut freenect_device, option: c_int) -> c_int;
    pub fn freenect_get_mks_accel(
        state: *mut freenect_raw_tilt_state,
        x: *mut c_double,
        y: *mut c_double,
        z: *mut c_double,
    );
}

/// Every symbol declared above, for the "fake library exports all of them" test.
pub const IMPORTED_SYMBOLS: &[&str] = &[
    "freenect_init",
    "freenect_shutdown",
    "freenect_set_log_level",
    "freenect_process_events_timeout",
    "freenect_num_devices",
    "freenect_select_subdevices",
    "freenect_open_device",
    "freenect_close_device",
    "freenect_set_user",
    "freenect_get_user",
    "freenect_set_depth_callback",
    "freenect_find_depth_mode",
    "freenect_set_depth_mode",
    "freenect_start_depth",
    "freenect_stop_depth",
    "freenect_update_tilt_state",
    "freenect_get_tilt_state",
    "freenect_get_tilt_degs",
    "freenect_set_tilt_degs",
    "freenect_get_tilt_status",
    "freenect_set_led",
    "freenect_get_mks_accel",
];

/// A symbol that the real library exports and the fake one does not; looked up at run time
/// (never imported) to tell the two apart.
pub const REAL_ONLY_PROBE_SYMBOL: &str = "freenect_list_device_attributes";

/// Whether `name` is resolvable in the already-loaded objects of this process.
pub fn symbol_loaded(name: &str) -> bool {
    let Ok(c) = std::ffi::CString::new(name) else {
        return false;
    };
    // SAFETY: dlsym with RTLD_DEFAULT and a valid NUL-terminated name only looks the name up.
    !unsafe { libc::dlsym(libc::RTLD_DEFAULT, c.as_ptr() as *const c_char) }.is_null()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn struct_layouts_match_the_c_header() {
        assert_eq!(std::mem::size_of::<freenect_frame_mode>(), 24);
        assert_eq!(std::mem::size_of::<freenect_raw_tilt_state>(), 12);
        assert_eq!(
            std::mem::offset_of!(freenect_raw_tilt_state, accelerometer_y),
            2
        );
        assert_eq!(
            std::mem::offset_of!(freenect_raw_tilt_state, accelerometer_z),
            4
        );
        assert_eq!(std::mem::offset_of!(freenect_raw_tilt_state, tilt_angle), 6);
        assert_eq!(
            std::mem::offset_of!(freenect_raw_tilt_state, tilt_status),
            8
        );
        assert_eq!(std::mem::offset_of!(freenect_frame_mode, bytes), 12);
        assert_eq!(std::mem::offset_of!(freenect_frame_mode, width), 16);
        assert_eq!(std::mem::offset_of!(freenect_frame_mode, is_valid), 23);
    }
}
