//! The signal path: centre of pressure, 15 Hz resampling, zero-phase Butterworth filtering.
