"""Periodic excitation designed for identification: multisines and maximum-length PRBS.

A periodic excitation puts all its power on the lines k / T of its period T [s], so
that averaging P periods divides the noise variance by P at every line, the spread
between periods measures the noise, and the lines it leaves empty measure the
plant's nonlinear distortion.

Multisine (``multisine``).  Each of the m inputs gets ``lines`` sines on the
frequency grid of the period, log- or linearly spaced over a band; the inputs'
lines interleave, so that every excited line excites exactly one input (a
"zippered" multisine) and each column of the frequency response is measured on
its own lines.  Only odd lines (odd multiples of 1 / T) are excited: even-order
distortions then fall on the even lines and never on the excited ones, and the
odd lines left out between log-spaced lines show the odd-order distortion.
Phases are Schroeder's or random; with ``crest_iterations`` > 0 the crest factor
(peak / RMS) is lowered by alternating clipping in time and restoring the line
amplitudes in frequency (van der Ouderaa, Schoukens and Renneboog, 1988).  Every
line of an input has the same amplitude; the signal is scaled to the RMS asked for.

Periodic PRBS (``maximum_length_sequence``).  A maximum-length sequence of a
``bits``-long linear feedback shift register: 2^bits - 1 values of +-1, each held
``hold`` steps, periodic.  Its spectrum is flat over the lines below the hold
rate.  Input ``channel`` of ``channels`` is the same sequence shifted by
``channel / channels`` of a period, which makes the inputs' cross-correlation
-1 / (2^bits - 1) of their power.
"""
from dataclasses import dataclass

import numpy as np

SPACINGS = ("log", "linear")
PHASES = ("random", "schroeder")
#: Clipping iterations of the crest-factor minimisation by default, the clipping level
#: as a fraction of the current peak in each of them, and the oversampling of the
#: highest line on the grid it works on (the signal is band-limited: its peaks between
#: the grid's points are within a fraction of a per cent of the grid's).
CREST_ITERATIONS = 300
CLIP_FRACTION = 0.9
CREST_OVERSAMPLING = 16
#: Feedback taps (1-based, the register's own bit included) of maximal-length Fibonacci
#: LFSRs, by register length (Xilinx XAPP 052, table 3).
MLS_TAPS = {3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
            9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1),
            14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4), 17: (17, 14),
            18: (18, 11), 19: (19, 6, 2, 1), 20: (20, 17)}


@dataclass
class Multisine:
    """A designed multisine: one period of every input, and the lines it excites.

    Attributes
    ----------
    ts : float
        Sample time [s] of the period's samples.
    period_steps : int
        Samples per period N; the period is N ts [s].
    lines : list of ndarray (int)
        Per input, the excited lines: DFT bins k of the period (frequency k / (N ts) [Hz]).
    samples : ndarray (N, m)
        One period, u(j ts) for j = 0 .. N-1, in the inputs' unit.
    rms : float
        RMS of each input over a period, in the inputs' unit.
    """

    ts: float
    period_steps: int
    lines: list
    samples: np.ndarray
    rms: float

    @property
    def period_s(self):
        return self.period_steps * self.ts

    def frequencies(self, channel):
        """The excited frequencies [Hz] of input ``channel``."""
        return self.lines[channel] / self.period_s

    def crest_factors(self):
        """Peak / RMS of each input."""
        return (np.abs(self.samples).max(axis=0) / np.sqrt((self.samples ** 2).mean(axis=0)))


def period_steps(period_s, ts, where="multisine"):
    """The whole number of steps ts [s] in a period of ``period_s`` [s]; refuses others."""
    steps = period_s / ts
    if not (np.isfinite(steps) and steps >= 2) or abs(steps - round(steps)) > 1e-6 * steps:
        raise ValueError(f"{where}: period = {period_s:g} s is not a whole number (>= 2) of "
                         f"steps of {ts:g} s.")
    return int(round(steps))


def line_bins(band, lines, channels, steps, ts, spacing="log", where="multisine"):
    """Per input, the odd DFT bins its ``lines`` lines fall on, interleaved between inputs.

    ``lines * channels`` targets are spaced (``spacing``) over ``band`` = (f_low, f_high)
    [Hz] and each is moved to the nearest odd bin not yet taken, the k-th target going to
    input k mod ``channels``.  Refuses a band with fewer odd bins than lines.
    """
    f_low, f_high = (float(f) for f in band)
    resolution = 1.0 / (steps * ts)
    nyquist_bin = steps // 2
    if not (0 < f_low < f_high) or f_high * steps * ts >= nyquist_bin:
        raise ValueError(f"{where}: band = [{f_low:g}, {f_high:g}] Hz; give 0 < low < high "
                         f"below the Nyquist frequency {0.5 / ts:g} Hz.")
    if spacing not in SPACINGS:
        raise ValueError(f"{where}: spacing = {spacing!r}; choose one of {', '.join(SPACINGS)}.")
    first = max(1, int(np.ceil(f_low / resolution)) | 1)
    last = int(np.floor(f_high / resolution))
    odd = np.arange(first, last + 1, 2)
    total = lines * channels
    if odd.size < total:
        raise ValueError(f"{where}: {lines} lines x {channels} inputs need {total} odd lines of "
                         f"{resolution:g} Hz in [{f_low:g}, {f_high:g}] Hz, which has "
                         f"{odd.size}; widen the band, lengthen the period or take fewer lines.")
    targets = (np.geomspace(odd[0], odd[-1], total) if spacing == "log"
               else np.linspace(odd[0], odd[-1], total))
    free = np.ones(odd.size, bool)
    chosen = np.empty(total, int)
    for i, target in enumerate(targets):
        candidates = np.flatnonzero(free)
        j = candidates[np.argmin(np.abs(odd[candidates] - target))]
        free[j], chosen[i] = False, odd[j]
    chosen.sort()
    return [chosen[c::channels] for c in range(channels)]


def multisine(band, lines, period_s, ts, rms, channels=1, spacing="log", phases="random",
              seed=0, crest_iterations=CREST_ITERATIONS, where="multisine"):
    """Design a periodic multisine for ``channels`` inputs (see the module docstring).

    Parameters
    ----------
    band : (float, float)
        [Hz] the lowest and highest line.
    lines : int
        Lines per input.
    period_s, ts : float
        The period and the sample time [s]; the period must be a whole number of steps.
    rms : float
        RMS of each input, in its unit (N.m for a torque).
    channels : int
        Number of inputs.
    spacing : {"log", "linear"}
    phases : {"random", "schroeder"}
    seed : int
        Seeds the random phases (each input's from its own stream).
    crest_iterations : int
        Clipping iterations of the crest-factor minimisation (0: none).

    Returns
    -------
    Multisine
    """
    if not (isinstance(lines, int) and lines >= 1):
        raise ValueError(f"{where}: lines = {lines!r}; give a whole number >= 1.")
    if not (np.isfinite(rms) and rms > 0):
        raise ValueError(f"{where}: rms = {rms!r}; give a positive number.")
    if phases not in PHASES:
        raise ValueError(f"{where}: phases = {phases!r}; choose one of {', '.join(PHASES)}.")
    steps = period_steps(period_s, ts, where)
    bins = line_bins(band, lines, channels, steps, ts, spacing, where)
    streams = np.random.SeedSequence(seed).spawn(channels)
    columns = []
    for c, k in enumerate(bins):
        if phases == "schroeder":
            j = np.arange(1, k.size + 1)
            phi = -np.pi * j * (j - 1) / k.size
        else:
            phi = np.random.default_rng(streams[c]).uniform(-np.pi, np.pi, k.size)
        columns.append(_from_lines(k, _minimise_crest(np.exp(1j * phi), k, steps,
                                                      crest_iterations), steps))
    samples = np.column_stack(columns)
    samples *= rms / np.sqrt((samples ** 2).mean(axis=0))
    return Multisine(float(ts), steps, bins, samples, float(rms))


def _from_lines(bins, spectrum, steps):
    """The real signal of one period with ``spectrum`` (unit-amplitude phasors) on ``bins``."""
    full = np.zeros(steps // 2 + 1, complex)
    full[bins] = spectrum
    return np.fft.irfft(full, n=steps)


def _minimise_crest(phasors, bins, steps, iterations):
    """Unit phasors on ``bins`` whose signal has a lower peak / RMS: clip, then restore the
    amplitudes, on a grid of CREST_OVERSAMPLING points per period of the highest line."""
    grid = min(steps, max(256, 1 << int(np.ceil(np.log2(CREST_OVERSAMPLING * bins.max())))))
    x = _from_lines(bins, phasors, grid)
    best, best_crest = phasors, _crest(x)
    for _ in range(iterations):
        peak = np.abs(x).max()
        clipped = np.clip(x, -CLIP_FRACTION * peak, CLIP_FRACTION * peak)
        phasors_now = np.exp(1j * np.angle(np.fft.rfft(clipped)[bins]))
        x = _from_lines(bins, phasors_now, grid)
        crest = _crest(x)
        if crest < best_crest:
            best, best_crest = phasors_now, crest
    return best


def _crest(x):
    return np.abs(x).max() / np.sqrt((x ** 2).mean())


def maximum_length_sequence(bits, where="prbs"):
    """One period of a maximum-length sequence of a ``bits``-long LFSR: 2^bits - 1 values +-1."""
    if bits not in MLS_TAPS:
        raise ValueError(f"{where}: bits = {bits!r}; give a register length from "
                         f"{min(MLS_TAPS)} to {max(MLS_TAPS)}.")
    taps = MLS_TAPS[bits]
    state = np.ones(bits, dtype=np.uint8)
    out = np.empty(2 ** bits - 1)
    for i in range(out.size):
        out[i] = state[-1]
        feedback = np.bitwise_xor.reduce(state[[t - 1 for t in taps]])
        state = np.roll(state, 1)
        state[0] = feedback
    return 2.0 * out - 1.0


def periodic_prbs(bits, hold, amplitude, channel=0, channels=1, where="prbs"):
    """One period (steps,) of input ``channel`` of ``channels``: the sequence, shifted by
    channel / channels of a period, each value held ``hold`` steps, times ``amplitude``."""
    sequence = maximum_length_sequence(bits, where)
    shift = (channel * sequence.size) // channels
    return amplitude * np.repeat(np.roll(sequence, shift), hold)
