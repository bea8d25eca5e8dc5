"""Experiment: all tests of one isolator in the harmonic layout (eqs. 8-9), the data type
every residual, fit and posterior works on."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import ModelError
from .signals import check_order

__all__ = ["Experiment"]


@dataclasses.dataclass(frozen=True)
class Experiment:
    """All tests of one isolator in the harmonic layout (one N, one L for every test).

    ``x``/``F``: (M, 2N+1) period-averaged harmonic vectors of displacement and force;
    ``x_var``/``F_var``: their variance (of the mean over periods), zeros if unknown.
    :func:`bwuq.load` makes it from an isolator's records; an unknown control mode, ``x`` and
    ``F`` not both 2-D of one shape, or an order N that L cannot carry raise
    :class:`bwuq.ModelError`.

    Parameters
    ----------
    control : {"displacement", "force"}
        The control mode: the signal the tests prescribe.
    mass : float
        The moving mass (0: quasi-static).
    omega : numpy.ndarray
        (M,) angular frequency of each test, 2 pi times its frequency.
    x : numpy.ndarray
        (M, 2N+1) period-averaged harmonic vectors of the displacement (eqs. 8-9).
    F : numpy.ndarray
        (M, 2N+1) period-averaged harmonic vectors of the force.
    x_var : numpy.ndarray
        (M, 2N+1) variance of ``x`` (of the mean over periods), zeros if unknown.
    F_var : numpy.ndarray
        (M, 2N+1) variance of ``F`` (of the mean over periods), zeros if unknown.
    amplitude : numpy.ndarray
        (M,) displacement amplitude of each test (half peak-to-peak of its mean period).
    force_amplitude : numpy.ndarray
        (M,) force amplitude of each test.
    n_periods : numpy.ndarray
        (M,) int: the periods averaged in each test.
    L : int, default 256
        Samples per period of the harmonic layout.
    files : tuple, default ()
        Per test: its record file.
    selection : tuple, default ()
        Per test: the conditioning (conditioning.TestData.summary).
    records : tuple, default ()
        Per test: the raw (t, x, F) as read (the time-domain residual's data).
    noise_sd : numpy.ndarray or None, default None
        (M, 2): per-sample noise of (x, F) from period to period, NaN unknown.
    periodic : numpy.ndarray or None, default None
        (M,) bool: periodic enough for the harmonic residuals (None: all).
    drift_velocity : numpy.ndarray or None, default None
        (M,) slope of the displacement trend removed (None: zeros).
    units : bwuq.data.units.Units or None, default None
        The units of the manifest (None: not given).
    zeros : numpy.ndarray or None, default None
        (M, 2) sensor zero measured at rest and its se, subtracted (NaN: none).
    centres : numpy.ndarray or None, default None
        (M, 2) loop centre beside that zero and its se (conditioning.TestData).
    off_centre : numpy.ndarray or None, default None
        (M,) bool: loops centred off the force at rest (TestData.off_centre).

    See Also
    --------
    bwuq.load : The Experiment of an isolator's records.
    bwuq.identify : The LM estimate of a model from an Experiment.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> folder = Path(tempfile.mkdtemp()) / "iso"
    >>> exp = bwuq.load(bwuq.simulate(folder, amplitudes=(1.0, 2.0), n_periods=3), harmonics=3)
    >>> exp.control, exp.M, exp.N, exp.x.shape, exp.L
    ('displacement', 2, 3, (2, 7), 256)
    """

    control: str
    mass: float
    omega: np.ndarray
    x: np.ndarray
    F: np.ndarray
    x_var: np.ndarray
    F_var: np.ndarray
    amplitude: np.ndarray
    force_amplitude: np.ndarray
    n_periods: np.ndarray
    L: int = 256
    files: tuple = ()
    selection: tuple = ()  # per test: the conditioning (conditioning.TestData.summary)
    records: tuple = ()  # per test: the raw (t, x, F) as read (the time-domain residual's data)
    noise_sd: np.ndarray | None = None  # (M, 2): per-sample noise of (x, F) from period to period, NaN unknown
    periodic: np.ndarray | None = None  # (M,) bool: periodic enough for the harmonic residuals (None: all)
    drift_velocity: np.ndarray | None = None  # (M,) slope of the displacement trend removed (None: zeros)
    units: object = None  # bwuq.data.units.Units of the manifest (None: not given)
    zeros: np.ndarray | None = None  # (M, 2) sensor zero measured at rest and its se, subtracted (NaN: none)
    centres: np.ndarray | None = None  # (M, 2) loop centre beside that zero and its se (conditioning.TestData)
    off_centre: np.ndarray | None = None  # (M,) bool: loops centred off the force at rest (TestData.off_centre)

    def __post_init__(self):
        if self.control not in ("displacement", "force"):
            raise ModelError(f"unknown control mode {self.control!r}")
        if self.x.ndim != 2 or self.x.shape != self.F.shape:
            raise ModelError("x and F harmonic arrays must both be (M, 2N+1)")
        try:
            check_order(self.N, self.L)
        except ValueError as e:
            raise ModelError(str(e)) from None

    @property
    def M(self) -> int:
        return self.x.shape[0]

    @property
    def N(self) -> int:
        return (self.x.shape[1] - 1) // 2

    @property
    def noise_known(self) -> bool:
        return bool(np.all(self.n_periods >= 2))

    @classmethod
    def from_tests(cls, tests, control, mass, L=256, units=None) -> "Experiment":
        """Stack :class:`bwuq.data.conditioning.TestData` records."""
        get = lambda name: np.array([getattr(t, name) for t in tests], dtype=float)
        return cls(
            control=control, mass=float(mass), omega=2 * np.pi * get("frequency"),
            x=get("x"), F=get("F"), x_var=get("x_var"), F_var=get("F_var"),
            amplitude=get("amplitude"), force_amplitude=get("force_amplitude"),
            n_periods=get("n_periods").astype(int), L=L, files=tuple(t.file for t in tests),
            selection=tuple(t.summary() for t in tests), records=tuple(t.record for t in tests),
            noise_sd=np.array([t.noise_sd for t in tests], dtype=float).reshape(len(tests), 2),
            periodic=np.array([t.periodic for t in tests], dtype=bool),
            drift_velocity=np.array([t.drift_velocity for t in tests], dtype=float), units=units,
            zeros=np.array([(t.force_zero, t.force_zero_se) for t in tests], dtype=float).reshape(len(tests), 2),
            centres=np.array([t.loop_centre for t in tests], dtype=float).reshape(len(tests), 2),
            off_centre=np.array([t.off_centre for t in tests], dtype=bool),
        )

    def subset(self, tests) -> "Experiment":
        """The experiment restricted to the tests with these indices (in this order).

        Every per-test array and tuple is picked alike; the other fields stay as they are.

        Parameters
        ----------
        tests : iterable of int
            The indices of the tests to keep, in the order wanted.

        Returns
        -------
        Experiment
            The experiment of those tests.

        See Also
        --------
        Experiment.truncated : The same tests at a lower harmonic order.

        Examples
        --------
        >>> import tempfile
        >>> from pathlib import Path
        >>> import bwuq
        >>> folder = Path(tempfile.mkdtemp()) / "iso"
        >>> exp = bwuq.load(bwuq.simulate(folder, amplitudes=(1.0, 2.0), n_periods=3), harmonics=3)
        >>> sub = exp.subset([1, 0])
        >>> [Path(f).name for f in sub.files], bool(sub.amplitude[0] > sub.amplitude[1])
        (['t02.csv', 't01.csv'], True)
        """
        idx = np.asarray(list(tests), dtype=int)
        pick = lambda seq: tuple(seq[i] for i in idx) if seq else seq
        arr = lambda a: None if a is None else a[idx]
        return dataclasses.replace(
            self, omega=self.omega[idx], x=self.x[idx], F=self.F[idx], x_var=self.x_var[idx], F_var=self.F_var[idx],
            amplitude=self.amplitude[idx], force_amplitude=self.force_amplitude[idx], n_periods=self.n_periods[idx],
            files=pick(self.files), selection=pick(self.selection), records=pick(self.records),
            noise_sd=arr(self.noise_sd), periodic=arr(self.periodic), drift_velocity=arr(self.drift_velocity),
            zeros=arr(self.zeros), centres=arr(self.centres), off_centre=arr(self.off_centre))

    def zero_measured(self) -> np.ndarray:
        """(M,) bool: the tests whose sensor zero was measured at rest (and subtracted)."""
        return np.zeros(self.M, dtype=bool) if self.zeros is None else np.isfinite(self.zeros[:, 0])

    def periodic_tests(self) -> np.ndarray:
        """Indices of the tests the harmonic residuals can use."""
        return np.arange(self.M) if self.periodic is None else np.flatnonzero(self.periodic)

    def output_noise_sd(self) -> np.ndarray:
        """(M,) per-sample noise of the output signal (force, or displacement), NaN unknown."""
        if self.noise_sd is None:
            return np.full(self.M, np.nan)
        return self.noise_sd[:, 1 if self.control == "displacement" else 0]

    def output(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured output harmonics and their variances (force, or displacement).

        The output is the force under displacement control and the displacement under force
        control.

        Returns
        -------
        values : numpy.ndarray
            (M, 2N+1) harmonic vectors of the output (``F`` or ``x``).
        variances : numpy.ndarray
            (M, 2N+1) their variances (``F_var`` or ``x_var``).

        See Also
        --------
        Experiment.output_noise_sd : Per-sample noise of the output signal.

        Examples
        --------
        >>> import tempfile
        >>> from pathlib import Path
        >>> import bwuq
        >>> folder = Path(tempfile.mkdtemp()) / "iso"
        >>> exp = bwuq.load(bwuq.simulate(folder, amplitudes=(1.0, 2.0), n_periods=3), harmonics=3)
        >>> y, var = exp.output()
        >>> y is exp.F, var.shape
        (True, (2, 7))
        """
        if self.control == "displacement":
            return self.F, self.F_var
        return self.x, self.x_var

    def truncated(self, N: int) -> "Experiment":
        """The same experiment with the harmonic vectors cut to order N <= self.N.

        ``x``, ``F`` and their variances keep the constant term and harmonics 1..N of each
        part; N > self.N raises :class:`bwuq.ModelError`.

        Parameters
        ----------
        N : int
            The harmonic order wanted, at most ``self.N``.

        Returns
        -------
        Experiment
            The experiment at order N.

        See Also
        --------
        Experiment.subset : Some of the tests.

        Examples
        --------
        >>> import tempfile
        >>> from pathlib import Path
        >>> import bwuq
        >>> folder = Path(tempfile.mkdtemp()) / "iso"
        >>> exp = bwuq.load(bwuq.simulate(folder, amplitudes=(1.0, 2.0), n_periods=3), harmonics=3)
        >>> exp.truncated(2).N, exp.truncated(2).F_var.shape
        (2, (2, 5))
        """
        if N > self.N:
            raise ModelError(f"records carry {self.N} harmonics, {N} asked for")
        idx = np.r_[0 : N + 1, self.N + 1 : self.N + 1 + N]
        return dataclasses.replace(
            self, x=self.x[:, idx], F=self.F[:, idx], x_var=self.x_var[:, idx], F_var=self.F_var[:, idx]
        )
