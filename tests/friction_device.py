"""A friction-like device simulated here, by none of bwuq's models: the truth of the
friction test (issue 20).

The device is a slack link (a backlash of half-width ``gap``: the slider does not move until
the rod has crossed the gap) in series with an elastic, perfectly plastic slider whose
strength depends on the sliding direction (``f_pos`` sliding towards +x, ``f_neg`` towards
-x), beside a spring ``kd`` and a dashpot ``c`` on the slider's side. Its force along a
displacement record is integrated exactly on a grid ``fine`` times finer than the samples
(the slider's law is a clip, the backlash a play operator), from rest.

Units: mm, kN, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Device:
    k: float = 25.0  # kN/mm, the slider's stiffness before it slides
    f_pos: float = 20.0  # kN, its strength sliding towards +x
    f_neg: float = 14.0  # kN, towards -x
    gap: float = 0.6  # mm, the slack's half-width
    kd: float = 0.15  # kN/mm, the spring beside the slider
    c: float = 0.05  # kN s/mm, the dashpot beside it

    def force(self, t, x, fine: int = 16) -> np.ndarray:
        """The device's force at the samples ``t`` along the displacement ``x(t)`` (linear
        between samples), from rest."""
        t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
        tf = np.linspace(t[0], t[-1], (t.size - 1) * fine + 1)
        xf = np.interp(tf, t, x)
        u = np.empty_like(xf)
        z = np.empty_like(xf)
        ui, zi = 0.0, 0.0
        for i, xi in enumerate(xf):
            un = min(max(ui, xi - self.gap), xi + self.gap)  # the play operator: the slack taken up
            zi = min(max(zi + self.k * (un - ui), -self.f_neg), self.f_pos)
            ui = un
            u[i], z[i] = ui, zi
        ud = np.gradient(u, tf)
        F = z + self.kd * u + self.c * ud
        return F[::fine]


def sine_record(amplitude: float, frequency: float, *, fs: float = 100.0, periods: int = 4, rest: float = 1.0,
                ramp: float = 1.0):
    """A rig's sine test: ``rest`` s at rest, a ramp of ``ramp`` periods in and out, ``periods``
    steady periods. Returns (t, x)."""
    T = 1.0 / frequency
    total = rest + (2 * ramp + periods) * T
    t = np.arange(int(total * fs) + 1) / fs
    tau = t - rest
    s = lambda v: np.clip(v, 0.0, 1.0) ** 2 * (3 - 2 * np.clip(v, 0.0, 1.0))
    env = s(tau / (ramp * T)) * s((total - rest - tau) / (ramp * T)) * (tau >= 0)
    return t, amplitude * env * np.sin(2 * np.pi * frequency * tau)


def broadband_record(seed: int = 0, *, fs: float = 100.0, seconds: float = 40.0, rest: float = 1.0,
                     rms: float = 6.0, cutoff: float = 1.2, shift: float = 12.0):
    """A filtered random displacement (4th-order Butterworth low-pass at ``cutoff`` Hz, rms
    ``rms``) with a one-sided stretch (the mean shifted by ``shift`` over its middle third,
    smoothly), from ``rest`` s at rest, tapered in and out. Returns (t, x)."""
    from scipy.signal import butter, sosfiltfilt
    rng = np.random.default_rng(seed)
    t = np.arange(int((rest + seconds) * fs) + 1) / fs
    w = sosfiltfilt(butter(4, cutoff, fs=fs, output="sos"), rng.standard_normal(t.size))
    w *= rms / np.std(w)
    tau = (t - rest) / seconds
    bump = shift * 0.5 * (np.tanh((tau - 1 / 3) * 30) - np.tanh((tau - 2 / 3) * 30))
    taper = np.clip(tau * 10, 0, 1) * np.clip((1 - tau) * 10, 0, 1) * (tau >= 0)
    x = taper * (w + bump)
    return t, x - x[0]
