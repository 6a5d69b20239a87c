#!/usr/bin/env python3
"""Generate the scipy oracle for the signal path's Butterworth / filtfilt (tests/signal_filtfilt.rs).

Usage (from the repository root):

    pip install scipy numpy
    python3 scripts/make_filtfilt_fixture.py

Writes tests/fixtures/filtfilt/*.json. Every file is
    {"generator": ..., "scipy_version": ..., "numpy_version": ..., "cases": [case, ...]}
and every case is
    {"name", "cutoff_hz", "sample_rate_hz", "b", "a", "padlen", "x", "y"}
where b, a = scipy.signal.butter(2, cutoff_hz / (sample_rate_hz / 2)) and
y = scipy.signal.filtfilt(b, a, x) (padlen null: scipy's default, 3 * max(len(a), len(b)) = 9)
or y = scipy.signal.filtfilt(b, a, x, padlen=padlen). The inputs are deterministic (fixed seeds),
so regenerating with the same scipy gives the same files.
"""

import json
import os
import sys

import numpy as np
import scipy
from scipy import signal

FS = 15.0
OUT_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "filtfilt")


def case(name, x, cutoff_hz=5.0, fs=FS, padlen=None):
    x = np.asarray(x, dtype=float)
    b, a = signal.butter(2, cutoff_hz / (fs / 2.0))
    if padlen is None:
        y = signal.filtfilt(b, a, x)
    else:
        y = signal.filtfilt(b, a, x, padlen=padlen)
    return {
        "name": name,
        "cutoff_hz": cutoff_hz,
        "sample_rate_hz": fs,
        "b": [float(v) for v in b],
        "a": [float(v) for v in a],
        "padlen": padlen,
        "x": [float(v) for v in x],
        "y": [float(v) for v in y],
    }


def cop_like_trace(n, seed):
    """A centre-of-pressure-like trace in mm: sway, posture steps with smooth transitions, noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    x = 4.0 * np.sin(2 * np.pi * 0.2 * t) + 2.0 * np.sin(2 * np.pi * 0.7 * t + 1.0)
    start = 0.0
    while start < t[-1]:
        hold = rng.uniform(10.0, 25.0)
        start += hold
        step = rng.uniform(30.0, 80.0) * rng.choice([-1.0, 1.0])
        dur = rng.uniform(1.0, 2.0)
        s = np.clip((t - start) / dur, 0.0, 1.0)
        x += step * (3 * s**2 - 2 * s**3)
    return x + rng.normal(0.0, 1.0, n)


def write(fname, cases):
    doc = {
        "generator": "scripts/make_filtfilt_fixture.py",
        "scipy_version": scipy.__version__,
        "numpy_version": np.__version__,
        "cases": cases,
    }
    path = os.path.join(OUT_DIR, fname)
    with open(path, "w") as f:
        json.dump(doc, f, indent=None, separators=(",", ":"))
        f.write("\n")
    print(f"wrote {os.path.relpath(path)}: {len(cases)} cases", file=sys.stderr)


def main():
    os.makedirs(OUT_DIR, exist_ok=True)

    default = []
    for seed in (0, 1, 2):
        rng = np.random.default_rng(seed)
        default.append(case(f"noise_seed{seed}_n200", rng.normal(0.0, 1.0, 200)))
    rng = np.random.default_rng(10)
    t = np.arange(300) / FS
    default.append(case("sines_plus_noise_n300",
                        3.0 * np.sin(2 * np.pi * 0.5 * t) + np.sin(2 * np.pi * 4.0 * t + 0.3)
                        + 0.5 * rng.normal(0.0, 1.0, t.size)))
    default.append(case("nyquist_alternation_n50", [(-1.0) ** i for i in range(50)]))
    step = np.zeros(60)
    step[30:] = 50.0
    default.append(case("step_0_to_50_n60", step))
    default.append(case("ramp_with_offset_n40", 100.0 + 2.5 * np.arange(40)))
    default.append(case("constant_n20", np.full(20, -7.25)))
    # Large offset: relative tolerance must hold with a big DC component.
    rng = np.random.default_rng(11)
    default.append(case("offset_1e4_noise_n100", 1.0e4 + rng.normal(0.0, 1.0, 100)))
    default.append(case("n10_smallest_default", np.random.default_rng(12).normal(0.0, 1.0, 10)))
    write("default.json", default)

    write("long.json", [case("cop_like_n3000", cop_like_trace(3000, 20))])

    short = []
    for n in range(2, 13):
        x = np.random.default_rng(100 + n).normal(0.0, 10.0, n)
        short.append(case(f"short_n{n}_padlen{n - 1}", x, padlen=n - 1))
        if n > 9:
            short.append(case(f"short_n{n}_default", x))
    write("short.json", short)

    other = []
    rng = np.random.default_rng(30)
    x = rng.normal(0.0, 1.0, 150)
    for fc, fs in ((2.0, 15.0), (1.0, 15.0), (7.0, 15.0), (6.0, 100.0), (0.5, 30.0)):
        other.append(case(f"noise_fc{fc}_fs{fs}_n150", x, cutoff_hz=fc, fs=fs))
    other.append(case("cop_like_fc2_n600", cop_like_trace(600, 31), cutoff_hz=2.0))
    write("other_cutoffs.json", other)


if __name__ == "__main__":
    main()
