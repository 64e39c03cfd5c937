"""A plain offline scipy script for the same quantities, to score beside the chain
(``python -m benchmarks.torque_families --plain``): what an engineer with the whole recording in
memory would write first.

- Phase: both sensors band-passed around the tooth frequency (zero-phase ``sosfiltfilt``), their
  Hilbert phases unwrapped, ψ = φ_turbine − φ_gearbox; the wheels' tooth-pitch pattern removed
  by averaging ψ less its one-revolution moving mean in bins of the gearbox wheel's angle (four
  a tooth) over the whole run; twist δα = (ψ − ψ0)/n, zero-phase low-passed at f_max.
- Frequency: a Welch peak (parabola on the log spectrum) over one second around each 50 ms, of
  the turbine sensor's vibration band and of the twist's rate, whichever peak stands higher
  above the spectrum's median; stiffness (2π·f)²/k_J (eq. 22), torque c·δα (eq. 17).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from stages.torque.model import rig_inertia_factor, stiffness
from stages.torque.settings import TrackerSettings

OUT_RATE = 1000.0
WINDOW_S, HOP_S = 1.0, 0.05       # the Welch peaks: over 1 s, every 50 ms
SEGMENT_S = 0.5                   # Welch segments within a window
BINS_PER_TOOTH = 4                # the tooth-pitch pattern's angle bins


def tooth_frequency(x: np.ndarray, fs: float, f_max: float) -> float:
    """The carrier's frequency: the Welch peak above 4·f_max."""
    f, p = signal.welch(x, fs=fs, nperseg=4096)
    above = f > 4 * f_max
    return float(f[above][np.argmax(p[above])])


def phases(raw1, raw2, fs, f_tooth):
    """Unwrapped Hilbert phases of both sensors band-passed around the tooth frequency."""
    sos = signal.butter(4, (0.5 * f_tooth, 1.5 * f_tooth), "bandpass", fs=fs, output="sos")
    return [np.unwrap(np.angle(signal.hilbert(signal.sosfiltfilt(sos, x)))) for x in (raw1, raw2)]


def twist(phi1, phi2, teeth, psi0, fs, f_tooth, f_max):
    """δα on the input grid: ψ less its angle-synchronous pattern, low-passed at f_max."""
    psi = phi2 - phi1
    rev = int(round(fs * teeth / f_tooth))
    slow = np.convolve(psi, np.ones(rev) / rev, mode="same")
    bins = np.floor((phi1 - phi1[0]) / (2 * math.pi) * BINS_PER_TOOTH).astype(np.int64) % (teeth * BINS_PER_TOOTH)
    inner = slice(rev, len(psi) - rev)
    rest = psi[inner] - slow[inner]
    pattern = np.bincount(bins[inner], rest, teeth * BINS_PER_TOOTH) / np.maximum(np.bincount(bins[inner], None, teeth * BINS_PER_TOOTH), 1)
    psi = psi - (pattern - pattern.mean())[bins]
    k = np.round((np.median(slow[inner][:int(fs)]) - psi0) / (2 * math.pi))
    tw = (psi - 2 * math.pi * k - psi0) / teeth
    return signal.sosfiltfilt(signal.butter(4, f_max, fs=fs, output="sos"), tw)


def welch_track(x, fs, f_min, f_max, centres):
    """(peak frequency, prominence) of the Welch spectrum of ``x`` over WINDOW_S around each centre."""
    half, seg = int(WINDOW_S * fs / 2), int(SEGMENT_S * fs)
    out = np.full((len(centres), 2), np.nan)
    for k, c in enumerate(centres):
        lo = int(min(max(c * fs - half, 0), len(x) - 2 * half))
        f, p = signal.welch(x[lo:lo + 2 * half], fs=fs, nperseg=seg, nfft=8 * seg)
        band = (f >= f_min) & (f <= f_max)
        fb, pb = f[band], p[band]
        i = int(np.argmax(pb))
        frac = 0.0
        if 0 < i < len(pb) - 1:
            a, b, cc = np.log(pb[i - 1:i + 2])
            frac = 0.5 * (a - cc) / (a - 2 * b + cc) if a - 2 * b + cc < 0 else 0.0
        out[k] = fb[i] + frac * (fb[1] - fb[0]), pb[i] / np.median(pb)
    return out


def run_offline(path) -> tuple[dict, dict]:
    """The script's /torque/* outputs (at 1 kHz) and the recording's truth."""
    src = McapSource(path)
    rig = parse_rig(src.rig_text).torque
    d = collect(src)
    truth = {k: v for k, v in d.items() if k.startswith("/truth/")}
    tr = rig.setting(TrackerSettings)
    raw1, raw2 = (d[t].astype(np.float64) for t in (rig.tach_gearbox, rig.tach_turbine))
    fs = src.channels[rig.tach_gearbox].rate_hz
    f_tooth = tooth_frequency(raw1, fs, tr.f_max_hz)
    phi1, phi2 = phases(raw1, raw2, fs, f_tooth)
    tw = twist(phi1, phi2, rig.teeth, rig.phase_offset_rad, fs, f_tooth, tr.f_max_hz)
    decim = int(round(fs / (8 * tr.f_max_hz)))   # the frequency's routes at about 8·f_max
    band = signal.butter(4, (0.5 * tr.f_min_hz, 2 * tr.f_max_hz), "bandpass", fs=fs, output="sos")
    emf = signal.sosfiltfilt(band, raw2)[::decim]
    rate = signal.sosfiltfilt(band, np.gradient(tw) * fs)[::decim]
    n = int(len(raw1) * OUT_RATE / fs)
    centres = np.arange(0.0, n / OUT_RATE, HOP_S)
    routes = [welch_track(x, fs / decim, tr.f_min_hz, tr.f_max_hz, centres) for x in (emf, rate)]
    best = np.where(routes[0][:, 1] >= routes[1][:, 1], routes[0][:, 0], routes[1][:, 0])
    t = np.arange(n) / OUT_RATE
    f = np.interp(t, centres, best)
    twist_out = tw[::int(round(fs / OUT_RATE))][:n]
    c = stiffness(f, rig_inertia_factor(rig))
    torque = c * twist_out
    valid = np.where(np.isfinite(torque), 0, 1).astype(np.int32)
    return ({"/torque/frequency": f, "/torque/stiffness": c, "/torque/torque": torque,
             "/torque/twist": twist_out, "/torque/valid": valid}, truth)
