"""Levenberg-Marquardt identification from several starts, eqs. (14) and (18).

``scipy.optimize.least_squares(method="lm")`` minimises ``r.r`` over the free vector
theta of the model's coordinates (Bouc-Wen's: formula 1, 2 or normalised, eqs. 24-25, and
a constraint, bwuq.models.boucwen.coordinates; another class's: bwuq.models.base.Coordinates),
with the analytic Jacobian chained through ``dp/dtheta``. The starts, the rule for a start
that ran away and the substeps a stiff start needs are the model's.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from scipy.optimize import least_squares

from .adequacy import fit_adequacy
from ..choices import RESIDUALS
from ..errors import ModelError
from ..data.records import json_safe
from ..data.experiment import Experiment
from ..data.loops import data_offset, test_offsets
from ..models import DEFAULT, get as get_model
from ..models.base import Coordinates, Params
from .evaluators import make_residual
from .residuals import Residual
from ..numerics.schedule import steps, stiffness_schedule

PENALTY = 1e30  # residual entries where the model has no steady state
UNIDENTIFIED = 1e-10  # a singular value of the column-scaled J below this share of the largest: a direction unfixed
# A start is stopped ("behind") once, after BEHIND_WINDOW evaluations or more, its cost could not reach
# the best start's so far (times 1 + BEHIND_TOL) even at its latest rate of descent kept up for the rest
# of its budget (LM's descent slows as it goes: the projection is the start's best case)
BEHIND_WINDOW = 100
BEHIND_TOL = 1e-3


@dataclasses.dataclass(frozen=True)
class StartResult:
    start: dict
    params: Params | None
    cost: float
    status: str  # converged | runaway | not-converged | behind (stopped: see BEHIND_WINDOW) | failed
    message: str
    nfev: int | None  # the residual evaluations LM made (None: read from a JSON that has none)
    theta: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class Fit:
    """Outcome of an identification: the best start, its uncertainty, every start.

    What :func:`bwuq.identify` returns: the best start's parameters with their standard errors (the weighted
    least-squares fit's and those under the measured noise) and correlations, every start's outcome, the settings
    and the lack of fit. ``print(fit)`` is its report (:meth:`fit_report`); :meth:`to_json` and :meth:`from_json`
    write it as an identify JSON and read it back.

    Parameters
    ----------
    params : Params
        The best start's parameters (Bouc-Wen's: a BoucWen).
    standard_errors : dict
        {name: standard error} of the weighted least-squares fit (see :attr:`stderr`).
    correlation_matrix : numpy.ndarray
        The correlation matrix in the order of ``names``; :attr:`correlation` is the labelled one.
    names : tuple of str
        The names of the identified parameters, in the order of the parameter vector.
    cost : float
        The best start's cost, half the residual's sum of squares.
    converged : bool
        Whether the best start converged.
    starts : tuple of StartResult
        Every start's outcome: its start, parameters, cost, status, message and evaluations.
    settings : dict
        How the fit was made: model, residual, weights, formula, substeps, force offsets and so on.
    adequacy : dict, optional
        The lack of fit and NRMSE (bwuq.inference.adequacy.fit_adequacy); empty by default.
    noise_errors : dict, optional
        {name: standard error} under the measured noise, the posterior's noise model (see
        :attr:`noise_stderr`); empty by default.
    error_model : str, default ""
        How ``noise_errors`` were made: the residual, the noise model, delta and any fallbacks.

    See Also
    --------
    bwuq.identify : Identify a model's parameters by Levenberg-Marquardt (returns a Fit).
    bwuq.sample : Sample the posterior, started around a Fit.
    Fit.fit_report : The fit's report as text.

    Examples
    --------
    >>> import bwuq
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
    >>> fit = bwuq.identify(exp)
    >>> fit.names, fit.converged, type(fit.params).__name__, round(float(fit.params.n), 1)
    (('b', 'alpha', 'beta', 'gamma', 'n'), True, 'BoucWen', 1.5)
    >>> repr(fit).startswith("<Fit b=")
    True
    """

    params: Params  # Bouc-Wen's: a BoucWen
    standard_errors: dict
    correlation_matrix: np.ndarray  # in the order of names; .correlation is the labelled one
    names: tuple[str, ...]
    cost: float
    converged: bool
    starts: tuple[StartResult, ...]
    settings: dict
    adequacy: dict = dataclasses.field(default_factory=dict)  # adequacy.fit_adequacy: lack of fit, NRMSE
    # standard errors under the measured noise (noise_uncertainty): the posterior's noise model
    noise_errors: dict = dataclasses.field(default_factory=dict)
    error_model: str = ""  # how noise_errors were made: residual, noise model, delta, fallbacks

    def __str__(self) -> str:
        from ..reports.fitreport import fit_report
        return fit_report(self)

    def __repr__(self) -> str:
        from ..reports.fitreport import fit_repr
        return fit_repr(self)

    def _repr_html_(self) -> str:
        from ..reports.fitreport import fit_html
        return fit_html(self)

    def fit_report(self, name: str = "", truth: dict | None = None) -> str:
        """Every start, each parameter as value +/- standard error (relative), correlations, lack of fit.

        The text ``print(fit)`` shows (bwuq.reports.fitreport.fit_report): every start's outcome, then each
        parameter's estimate, standard error and relative error (and under the measured noise, where kept), the
        correlations above 0.1, the force offsets, the standard errors' models and the lack of fit.

        Parameters
        ----------
        name : str, default ""
            A title put on the report's first line; none when empty.
        truth : dict or None, default None
            {name: true value} shown beside each estimate (a synthetic record's truth); none when None.

        Returns
        -------
        str
            The report, as lines of text.

        See Also
        --------
        bwuq.identify : Identify a model's parameters (the Fit reported).
        bwuq.report : Write the report of a fit and its posterior to files.

        Examples
        --------
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> lines = fit.fit_report("set 1", truth={k: getattr(SET1, k) for k in fit.names}).splitlines()
        >>> lines[0], lines[1].split()[:3]
        ('set 1', ['start', 'stage', 'b'])
        >>> any(line.startswith("correlations above 0.1") for line in lines), str(fit) == fit.fit_report()
        (True, True)
        """
        from ..reports.fitreport import fit_report
        return fit_report(self, name, truth)

    @property
    def stderr(self) -> dict:
        """{name: standard error} of the identified parameters (the weighted LS fit's).

        From the covariance s^2 (J^T J)^-1 of the weighted least-squares fit (s^2 = r.r / (m - k), the misfit
        pooled over every entry), as floats in the order of :attr:`names`; :attr:`noise_stderr` holds those
        under the measured noise.

        See Also
        --------
        Fit.noise_stderr : Standard errors under the measured noise.
        Fit.correlations : The correlation matrix, labelled.

        Examples
        --------
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> se = fit.stderr
        >>> list(se) == list(fit.names), all(0 < se[k] < 0.1 * abs(getattr(fit.params, k)) for k in se)
        (True, True)
        """
        return {k: float(self.standard_errors[k]) for k in self.names}

    @property
    def test_offsets(self) -> dict:
        """{test index: F0_j} of the tests with a force offset of their own (bwuq.data.offsets); {} for none.

        A nuisance fitted beside the parameters (predictions do not carry it), read from
        ``settings["offsets"]``; :attr:`test_offset_errors` holds their standard errors.

        See Also
        --------
        Fit.test_offset_errors : The standard errors of these offsets.
        bwuq.identify : Its ``offset`` chooses which tests have an offset of their own.

        Examples
        --------
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> sorted(fit.test_offsets)  # no rest segment in either test: an offset of its own each
        [0, 1]
        >>> all(abs(v) < 0.01 for v in fit.test_offsets.values())
        True
        """
        return fitted_offsets(self.settings)

    @property
    def test_offset_errors(self) -> dict:
        """{test index: standard error of F0_j} (the weighted fit's, as :attr:`stderr`).

        The standard errors of the offsets in :attr:`test_offsets`, keyed alike; NaN where none could be
        estimated, {} for a fit without per-test offsets.

        See Also
        --------
        Fit.test_offsets : The per-test force offsets themselves.
        Fit.stderr : The parameters' standard errors.

        Examples
        --------
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> sorted(fit.test_offset_errors) == sorted(fit.test_offsets)
        True
        >>> all(0 < v < 0.01 for v in fit.test_offset_errors.values())
        True
        """
        fitted = (self.settings.get("offsets") or {}).get("fitted") or {}
        return {int(v["test"]): float("nan") if v.get("se") is None else float(v["se"]) for v in fitted.values()}

    @property
    def noise_stderr(self) -> dict:
        """Standard errors under the measured noise.

        {name: standard error under the measured noise} (empty for a Fit read from an
        identify JSON written before they were kept). How they were made is :attr:`error_model`.

        See Also
        --------
        Fit.stderr : The weighted least-squares fit's standard errors.
        bwuq.sample : The posterior, whose noise model these standard errors share.

        Examples
        --------
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> list(fit.noise_stderr) == list(fit.names), fit.error_model.split()[:2]
        (True, ['output', 'residual'])
        """
        return {k: float(self.noise_errors[k]) for k in self.names if k in self.noise_errors}

    @property
    def correlation(self):
        """The correlation matrix, labelled (a pandas DataFrame: ``fit.correlation.loc["beta", "gamma"]``).

        :attr:`correlation_matrix` as floats, its rows and columns named by :attr:`names`;
        :meth:`correlations` is the same as a dict of dicts.

        See Also
        --------
        Fit.correlations : The same matrix as {name: {name: value}}.
        Fit.stderr : The parameters' standard errors.

        Examples
        --------
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> c = fit.correlation
        >>> c.shape, list(c.columns) == list(fit.names), bool(c.loc["beta", "gamma"] < -0.5)
        ((5, 5), True, True)
        """
        import pandas as pd
        return pd.DataFrame(np.asarray(self.correlation_matrix, dtype=float), index=list(self.names),
                            columns=list(self.names))

    def correlations(self) -> dict:
        """The correlation matrix, labelled: {name: {name: value}}.

        :attr:`correlation_matrix` as a dict of dicts of floats keyed by :attr:`names`, ready
        for JSON; :attr:`correlation` is the same as a pandas DataFrame.

        Returns
        -------
        dict
            {name: {name: correlation}}, 1 on the diagonal.

        See Also
        --------
        Fit.correlation : The same matrix as a pandas DataFrame.
        Fit.stderr : The parameters' standard errors.

        Examples
        --------
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> c = fit.correlations()
        >>> list(c) == list(fit.names), round(c["n"]["n"], 6), bool(np.isclose(c["beta"]["gamma"], c["gamma"]["beta"]))
        (True, 1.0, True)
        """
        c = np.asarray(self.correlation_matrix, dtype=float)
        return {a: {b: float(c[i, j]) for j, b in enumerate(self.names)} for i, a in enumerate(self.names)}

    @classmethod
    def from_json(cls, data: dict) -> "Fit":
        """Read a Fit back from its JSON.

        The Fit of :meth:`to_json` (a ``bwuq identify --json`` file, read); a JSON without
        ``"model"`` is Bouc-Wen's, one naming an unknown model a RecordError.

        Parameters
        ----------
        data : dict
            The identify JSON, read (as :meth:`to_json` returns it); a null value is read as NaN.

        Returns
        -------
        Fit
            The fit, its starts' messages empty.

        See Also
        --------
        bwuq.identify : Identify a model's parameters (the Fit written).
        bwuq.Posterior.fit_json : The identify JSON of a posterior's fit.

        Examples
        --------
        >>> import json
        >>> import bwuq
        >>> from bwuq.models.boucwen import SET1
        >>> from bwuq.response.simulation import sine_experiment
        >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], N=3, L=128, eps=0.01)
        >>> fit = bwuq.identify(exp)
        >>> again = Fit.from_json(json.loads(json.dumps(fit.to_json())))
        >>> again.params == fit.params, again.names == fit.names, again.model
        (True, True, 'boucwen')
        """
        from ..models import get, named_in
        model = named_in(data, "the identify JSON")
        keys = tuple(data["parameters"])
        spec = get(model)
        params = spec.params(**{k: float(v) for k, v in data["parameters"].items()})
        nan = float("nan")
        corr = np.array([[nan if v is None else v for v in row] for row in data["correlation"]], dtype=float)
        starts = tuple(StartResult({**s.get("start", {}), "stage": s.get("stage"), "index": s.get("index")},
                                   None if s.get("parameters") is None else spec.params(**s["parameters"]),
                                   nan if s.get("cost") is None else float(s["cost"]), s["status"], "",
                                   s.get("evaluations"))  # None: a JSON written before they were counted
                       for s in data.get("starts", []))
        se = {k: nan if data["standard_errors"].get(k) is None else float(data["standard_errors"][k]) for k in keys}
        noise = data.get("standard_errors_noise") or {}
        nse = {k: nan if noise.get(k) is None else float(noise[k]) for k in keys} if noise else {}
        return cls(params, se, corr, keys, nan if data.get("cost") is None else float(data["cost"]),
                   bool(data["converged"]), starts, {**data["settings"], "model": model},
                   dict(data.get("lack_of_fit") or {}),
                   nse, str(data.get("error_model") or ""))

    @property
    def model(self) -> str:
        """The model class's name (bwuq.models) the fit was made with.

        Read from ``settings["model"]``; a fit whose settings name none is Bouc-Wen's (``"boucwen"``).

        See Also
        --------
        bwuq.identify : Its ``model`` chooses the class.
        bwuq.compare : Rank model classes by held-out prediction.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> Fit(SET1, {}, np.eye(0), (), 0.0, True, (), {}).model
        'boucwen'
        >>> Fit(SET1, {}, np.eye(0), (), 0.0, True, (), {"model": "spencer"}).model
        'spencer'
        """
        from ..models import DEFAULT
        return str(self.settings.get("model", DEFAULT))

    def to_json(self) -> dict:
        from ..models import get
        keys = self.names
        p = {k: getattr(self.params, k) for k in keys}
        corr = [[None if not np.isfinite(v) else float(v) for v in row] for row in self.correlation_matrix]
        return {
            "model": self.model,
            "model_parameters": list(get(self.model).parameter_names),
            "parameters": p,
            "standard_errors": {k: _num(self.standard_errors[k]) for k in keys},
            "standard_errors_noise": {k: _num(self.noise_errors[k]) for k in keys if k in self.noise_errors},
            "error_model": self.error_model,
            "correlation": corr,
            "cost": _num(self.cost),
            "converged": bool(self.converged),
            "starts": [{"start": {k: v for k, v in s.start.items() if k not in ("stage", "index")},
                        "stage": s.start.get("stage"), "index": s.start.get("index"),
                        "parameters": None if s.params is None else {k: getattr(s.params, k) for k in keys},
                        "cost": _num(s.cost), "status": s.status,
                        "evaluations": None if s.nfev is None else int(s.nfev)} for s in self.starts],
            "lack_of_fit": json_safe(self.adequacy),
            "settings": self.settings,
        }


def _num(v):
    return float(v) if np.isfinite(v) else None


def fitted_offsets(settings: dict) -> dict:
    """{test index: F0_j} of a fit's settings (an identify JSON's included): the tests with a
    force offset of their own, in the order of the parameter vector; {} for none."""
    fitted = (settings.get("offsets") or {}).get("fitted") or {}
    return {int(v["test"]): float(v["value"]) for v in fitted.values()}


class Behind(Exception):
    """Raised by :class:`Descent` inside LM: the start cannot reach the best cost so far."""

    def __init__(self, u, cost: float, nfev: int):
        super().__init__(f"stopped after {nfev} evaluations: behind the best start")
        self.u, self.cost, self.nfev = u, cost, nfev


class Descent:
    """A start's lowest cost as LM evaluates, stopped (:class:`Behind`) where the rule of
    :data:`BEHIND_WINDOW` says it cannot reach ``bound``, the best start's cost so far.

    Examples
    --------
    >>> d = Descent(bound=1.0, max_nfev=1000)
    >>> for k in range(150):  # cost 5 - 1e-3 k: at this rate 4.0 after the whole budget
    ...     try:
    ...         d.see(np.array([float(k)]), np.array([np.sqrt(2 * (5.0 - 1e-3 * k))]))
    ...     except Behind as e:
    ...         print(e.nfev, round(e.cost, 3))
    ...         break
    100 4.901
    """

    def __init__(self, bound: float, max_nfev: int):
        self.bound, self.max_nfev = bound, max_nfev
        self.best, self.u, self.history = np.inf, None, []

    def see(self, u, r) -> None:
        cost = 0.5 * float(r @ r)
        if cost < self.best:
            self.best, self.u = cost, np.array(u, dtype=float)
        self.history.append(self.best)
        n = len(self.history)
        if n >= BEHIND_WINDOW:
            rate = (self.history[n - BEHIND_WINDOW] - self.best) / BEHIND_WINDOW
            if self.best - rate * (self.max_nfev - n) > self.bound * (1 + BEHIND_TOL):
                raise Behind(self.u, self.best, n)


def _lm(res: Residual, par: Coordinates, theta0, max_nfev, free=None, bound=None):
    """LM (eq. 14) over the entries ``free`` of theta (all by default), the rest held;
    stopped (:class:`Behind`, at its best point) where it cannot reach ``bound``, the best
    start's cost so far (:class:`Descent`)."""
    theta0 = np.asarray(theta0, dtype=float)
    free = np.arange(theta0.size) if free is None else np.asarray(free)
    descent = Descent(bound, max_nfev) if bound is not None and np.isfinite(bound) else None

    def full(u):
        th = theta0.copy()
        th[free] = u
        return th

    def fun(u):
        p, _ = par.to_p(full(u))
        if not np.all(np.isfinite(p)):
            return np.full(res.size, PENALTY)
        r = np.where(np.isfinite(r := res(p)), r, PENALTY)
        if descent is not None:
            descent.see(u, r)
        return r

    def jac(u):
        p, T = par.to_p(full(u))
        if not np.all(np.isfinite(p)):
            return np.zeros((res.size, free.size))
        J = res.jacobian(p) @ T[:, free]
        return np.where(np.isfinite(J), J, 0.0)

    u0 = theta0[free]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # a class on the generated kernels: the directions the data do not fix at the start are held there
        B = fixed_directions(jac(u0)) if isinstance(par, Coordinates) and free.size else None
        if B is None:
            sol = least_squares(fun, u0, jac=jac, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                                max_nfev=max_nfev, x_scale="jac")
        else:
            sol = least_squares(lambda xi: fun(u0 + B @ xi), np.zeros(B.shape[1]), jac=lambda xi: jac(u0 + B @ xi) @ B,
                                method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=max_nfev, x_scale="jac")
            sol.x = u0 + B @ sol.x
    return full(sol.x), sol


def scaled_svd(J):
    """The column-scaled Jacobian's singular directions: (scale, Vt, fixed, sv). ``J``'s non-finite
    entries count as 0 (as LM's Jacobian has them); its columns are scaled to unit norm first
    (theta's entries differ by many orders: beta ~ z_m^-n). ``Vt`` (k, k) holds the right
    singular vectors, ``fixed`` (k,) marks those whose singular value is above UNIDENTIFIED of
    the largest (the directions the data fix; with fewer rows than columns, the others are
    not), ``sv`` (k,) the singular values (0 past the rows).

    Examples
    --------
    >>> scale, Vt, fixed, sv = scaled_svd(np.array([[1.0, 1.0], [2.0, 2.0]]))
    >>> scale.round(6).tolist(), fixed.tolist()
    ([2.236068, 2.236068], [True, False])
    """
    J = np.where(np.isfinite(J), J, 0.0)
    scale = np.linalg.norm(J, axis=0)
    scale[~(scale > 0)] = 1.0
    _, sv, Vt = np.linalg.svd(J / scale, full_matrices=True)
    sv = np.r_[sv, np.zeros(Vt.shape[0] - sv.size)]  # more parameters than residuals: the rest is null too
    return scale, Vt, sv > UNIDENTIFIED * sv[:1].max(initial=0.0), sv


def fixed_directions(J) -> np.ndarray | None:
    """An orthonormal basis (in the coordinates of J's columns) of the directions the data fix
    at a start: the complement of the null vectors of the column-scaled Jacobian ``J``
    (:func:`scaled_svd`); None when there are none to hold. LM steps in this basis, so that
    a class richer than the tests (the generalised Bouc-Wen's psi on the sign combinations
    they never visit) keeps its start there (Bouc-Wen's fit) instead of wandering along
    them at no cost; their standard errors are infinite (:func:`_covariance`).

    Examples
    --------
    >>> B = fixed_directions(np.array([[1.0, 1.0], [2.0, 2.0]]))  # only u0 + u1 is fixed
    >>> np.abs(B.ravel() * np.sqrt(2)).round(12).tolist()
    [1.0, 1.0]
    >>> fixed_directions(np.eye(2)) is None
    True
    """
    scale, Vt, fixed, _ = scaled_svd(J)
    if fixed.all() or not fixed.any():
        return None
    Q, _ = np.linalg.qr((Vt[fixed] * scale).T)  # the row space, back in J's own coordinates
    return Q


def run_start(res: Residual, par: Coordinates, start: Params, label: dict, max_nfev=2000,
              staged=True, theta0=None, bound=None) -> StartResult:
    """LM from one start. ``staged``: first with n held at its start value, then all free.
    ``bound``: the best start's cost so far on this residual; a start that cannot reach it
    is stopped, "behind" (:class:`Descent`).

    Holding n first keeps LM out of the spurious minima (small n, gamma < 0) that some
    starts otherwise reach; the second stage is plain LM on every parameter.
    """
    try:
        theta0 = par.hold(par.from_params(start) if theta0 is None else np.asarray(theta0, dtype=float))
    except ModelError as e:  # a start the parameterisation cannot hold (normalised: not softening)
        return StartResult(label, None, np.inf, "failed", str(e), 0)
    nfev = 0
    free = par.free
    held = [par.names.index(k) for k in par.staged if k not in dict(par.fixed)]
    try:
        if staged and held:
            theta0, sol = _lm(res, par, theta0, max_nfev, [i for i in free if i not in held])
            nfev = sol.nfev
        theta, sol = _lm(res, par, theta0, max_nfev, free, bound)
        nfev += sol.nfev
    except Behind as e:
        return _behind(par, label, theta0, free, e, nfev)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as e:
        return StartResult(label, None, np.inf, "failed", str(e), nfev)
    try:
        params = par.params(theta)
    except ModelError as e:
        return StartResult(label, None, np.inf, "failed", str(e), nfev)
    cost = float(sol.cost)
    status = par.classify(params, cost, res.exp, sol.status > 0)
    return StartResult(label, params, cost, status, sol.message, nfev, theta)


def _behind(par, label, theta0, free, e: Behind, nfev: int) -> StartResult:
    """The StartResult of a start stopped behind the best, at its lowest cost."""
    theta = np.array(theta0, dtype=float)
    theta[np.asarray(free)] = e.u
    try:
        params = par.params(theta)
    except ModelError:
        params = None
    return StartResult(label, params, e.cost, "behind", str(e), nfev + e.nfev, theta)


def unidentified(null, T) -> np.ndarray:
    """(P,) True for the entries of p that move along a direction of theta the data do not fix:
    ``null`` (k, free) the null vectors of the column-scaled Jacobian (its singular values
    below UNIDENTIFIED of the largest), mapped by dp/dtheta ``T``. An over-parameterised class
    shows them: the generalised Bouc-Wen's psi on the sign combinations the tests never visit.

    Examples
    --------
    >>> unidentified(np.array([[0.6, 0.8, 0.0]]), np.eye(3)).tolist()
    [True, True, False]
    >>> unidentified(np.empty((0, 3)), np.eye(3)).tolist()
    [False, False, False]
    """
    loose = np.any(np.abs(null) > 1e-6, axis=0)  # theta's entries along such a direction
    return np.any(np.abs(T[:, loose]) > 0, axis=1) if loose.any() else np.zeros(T.shape[0], dtype=bool)


def _covariance(J, T, par: Coordinates, s2: float = 1.0) -> tuple[dict, np.ndarray]:
    """Standard errors and correlation of the reported parameters from ``s2 (J^T J)^-1`` in
    theta (J over the free entries), mapped by dp/dtheta ``T`` (delta method)."""
    # non-finite entries count as 0 (scaled_svd): the time-domain residual from rest meets them
    # where z = 0 with n < 1 (d|z|^n/dn = |z|^n ln|z|)
    scale, Vt, fixed, sv = scaled_svd(J)
    cov_t = s2 * (Vt[fixed].T / sv[fixed] ** 2) @ Vt[fixed] / np.outer(scale, scale)  # (J^T J)^-1 on them
    keys, P = par.reported, len(par.p_names)
    idx = [par.p_names.index(n) for n in keys]
    full = T @ cov_t @ T.T
    loose = unidentified(Vt[~fixed], T)  # on the others the variance is infinite, not the 0 a pseudo-inverse gives
    full[loose, :] = np.nan
    full[:, loose] = np.nan
    full[loose, loose] = np.inf
    cov = full[np.ix_(idx, idx)]
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(all="ignore"):
        corr = cov / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = np.nan
    se = dict(zip(keys, sd))
    for i, j in enumerate(par.offsets):  # the per-test offsets' errors too (no correlations reported)
        se[f"F0[{j}]"] = float(np.sqrt(max(full[P + i, P + i], 0.0)))
    return se, corr


def uncertainty(res: Residual, par: Coordinates, theta) -> tuple[dict, np.ndarray]:
    """Standard errors and correlation of (b, alpha, beta, gamma, n[, c]) from J at the optimum.

    Covariance ``s^2 (J^T J)^-1`` in theta, with ``s^2 = r.r / (m - k)`` on the LM's own
    (weighted) residual: the least-squares error of the weighted fit, the misfit's level
    standing for the noise. Mapped to the reported parameters by dp/dtheta (delta method).
    """
    p, T = par.to_p(theta)
    T = T[:, par.free]  # a fixed parameter has no error
    r, Jp = res.both(p)
    J = Jp @ T
    m, k = J.shape
    return _covariance(J, T, par, float(r @ r) / max(m - k, 1))


def noise_weights(r, noise, n_params: int, delta: float | None = None) -> tuple[np.ndarray, float]:
    """(v (M,), delta): the variance per residual entry of each test, ``c_k v_j`` being entry
    (j, k)'s, under the posterior's noise model (posterior.LogPosterior) at the residual r
    (unweighted, the posterior's kind): ``v_j = s_j^2 + delta^2 d_j``, s_j^2 the measured
    noise, delta the misfit beyond it (adequacy.misfit_discrepancy, unless given). A test
    whose noise is not measured (fewer than 2 periods; the equation residual) takes its own
    residual level instead, ``sum_k r_jk^2 / c_k`` over its entries less its share of the
    ``n_params`` fitted parameters (the LM's r.r / (m - k), test by test): what the
    posterior's sampled scale s_j (and delta) settle to."""
    from .adequacy import misfit_discrepancy
    r2 = noise.r2(r)[0]
    if delta is None:
        delta = misfit_discrepancy(r2, noise)
    v = noise.s2 + delta ** 2 * noise.d
    unknown = ~noise.known
    if unknown.any():
        dof = np.maximum(noise.rows - n_params * noise.rows / noise.rows.sum(), 1.0)
        v = np.where(unknown, r2 / dof, v)
    return v, float(delta)


def noise_uncertainty(res, par: Coordinates, theta) -> tuple[dict, np.ndarray, str]:
    """Standard errors and correlation under the measured noise, and a line saying how.

    At the optimum theta, on the LM's residual kind unweighted (the residual the posterior
    samples: the output residual for the pipeline), each entry (test j, component or sample
    k) divided by ``sqrt(c_k v_j)`` of :func:`noise_weights` (the posterior's likelihood);
    then ``(J_w^T J_w)^-1`` mapped to the reported parameters as :func:`uncertainty` does.
    Under the measured noise these are what the posterior's sd is near a well-identified
    optimum; the weighted fit's ``s^2 (J^T J)^-1`` prices every entry at one pooled level.
    """
    from .adequacy import noise_model, output_amplitude
    p, T = par.to_p(theta)
    T = T[:, par.free]
    r, Jp = res.both(p)
    noise = noise_model(res.exp, res.kind, res)
    rows = noise.rows.astype(int)
    unweight = 1.0 / np.repeat(res.sqrtw, rows)  # the residual of weights "unit"
    r, J = r * unweight, (Jp @ T) * unweight[:, None]
    v, delta = noise_weights(r, noise, J.shape[1])
    floor = (1e-12 * max(float(np.max(output_amplitude(res.exp))), float(np.max(np.abs(r), initial=0.0)),
                         1e-300)) ** 2  # a perfect fit to noise-free records: no division by zero
    Jw = J / np.sqrt(noise.c * np.repeat(np.maximum(v, floor), rows))[:, None]
    se, corr = _covariance(Jw, T, par)
    M, known = res.exp.M, int(noise.known.sum())
    why = "the equation residual's noise is not the records'" if res.kind == "equation" else "fewer than 2 periods"
    text = f"{res.kind} residual unweighted, each entry / sqrt(c_k v_j) (the posterior's noise model): "
    if known == 0:
        return se, corr, text + f"v_j = test j's own residual level r.r/dof, no test's noise measured ({why})"
    text += (f"v_j = s_j^2 + delta^2 d_j, s_j^2 measured in {known} of {M} tests, delta = {delta:.3g} (the misfit "
             f"beyond the noise)")
    if known < M:
        text += f"; the other {M - known} ({why}) at their own residual level r.r/dof instead"
    return se, corr, text


REFINE_SUBSTEPS_MAX = 64  # the discretisation check doubles the RK4 substeps up to this
DISCRETISATION_TOL = 0.01  # ... while doubling them moves the residual by more than this part of it,
DISCRETISATION_FLOOR = 1e-4  # or of this part of the measured output, whichever is larger


def _output_norm(res) -> float:
    """Norm of the measured output in the residual's weighting (what r is compared with)."""
    if res.kind == "time":
        return float(np.sqrt(sum(res.w[j] * np.sum(res.measured[res.test_rows(j)] ** 2) for j in range(res.exp.M))))
    y, _ = res.exp.output()
    return float(np.sqrt(np.sum(res.w[:, None] * y ** 2)))


def _label(i, start, origin, stage):
    return {"stage": stage, "index": i, "origin": origin, **start.as_dict()}


def _prepare_starts(exp, starts, offset, spec):
    """(origin, params) of each start: the model's defaults (Bouc-Wen's: the paper's four,
    then the loop geometry) or ``starts``, F0 from the data where a start has none and the
    model has an offset."""
    pairs = spec.starts(exp) if starts is None else [("given", s) for s in starts]
    if not offset:
        return [(o, s.replace(F0=0.0)) for o, s in pairs]
    F0 = data_offset(exp)
    return [(o, s if s.F0 != 0.0 else s.replace(F0=F0)) for o, s in pairs]


def best_cost(results) -> float | None:
    """The lowest cost of the usable starts among ``results`` (the bound a later start is
    stopped behind: :class:`Descent`), None where there is none.

    Examples
    --------
    >>> best_cost([StartResult({}, None, 3.0, "converged", "", 1), StartResult({}, None, 1.0, "runaway", "", 1)])
    3.0
    >>> best_cost([]) is None
    True
    """
    good = [s.cost for s in results if s.status in ("converged", "not-converged")]
    return min(good) if good else None


def _usable(results):
    return [s for s in results if s.status == "converged"] or [s for s in results if s.status == "not-converged"]


def _needs_check(exp, kind) -> bool:
    """Fixed-step RK4 residuals: the periodic output residual, and the time-domain one with
    mass (under displacement control the time-domain residual controls its own error)."""
    return kind == "output" or (kind == "time" and exp.control == "force")


def check_discretisation(res, par, result, max_nfev, rebuild):
    """Refine the RK4 grid until doubling its steps moves the residual at the optimum by at
    most DISCRETISATION_TOL of its norm, or of DISCRETISATION_FLOOR x the output's for a
    near-perfect fit (stiff, friction-like loops need many more than the default 2),
    re-running LM from the optimum at each refinement. ``rebuild(s, schedule=None)`` makes
    the residual with s substeps (or a stiffness schedule). Where a uniform grid fails and
    the residual can size a stiffness schedule at the optimum (:func:`_scheduled`: Bouc-Wen's
    shooting) with fewer steps than doubling, the schedule is refined instead, up to
    SCHEDULE_MAX steps in an interval; else the substeps double up to REFINE_SUBSTEPS_MAX.
    Where a refinement, from a change below STALL, fails to halve it (the optimum moves along
    a ridge the records do not fix, into a regime stiffer than the grid follows), the grid
    before is kept. Returns (result, residual, [(substeps, change, steps a period)]); where
    the refinement stops unresolved (at a cap, or stalled), the last entry is the kept
    grid's: the change that doubling it would still make (:func:`unresolved`: the error the
    likelihood carries)."""
    history = []
    y = _output_norm(res)

    def change_at(res, p):  # (the change doubling res's steps makes at p, the finer residual)
        r = res(p)
        finer = _finer(res, rebuild)
        return float(np.linalg.norm(finer(p) - r) / max(np.linalg.norm(r), DISCRETISATION_FLOOR * y, 1e-300)), finer

    before = None  # (result, residual, history entry) of the grid before
    while result.params is not None:
        p = par.to_p(result.theta)[0]
        change, finer = change_at(res, p)
        history.append((res.substeps, change, grid_steps(res)))
        if np.isfinite(change) and change <= DISCRETISATION_TOL:
            return result, res, history
        if before is not None and before[2][1] < STALL and not change < before[2][1] / 2:
            return before[0], before[1], history + [before[2]]  # refining stalls: the grid before, said
        nxt = _scheduled(res, p, rebuild)
        if nxt is None and (getattr(res, "schedule", None) is not None or _at_cap(res)):
            return result, res, history  # at a cap: the last entry is what doubling would still move
        before = (result, res, history[-1])
        res = nxt or finer
        again = run_start(res, par, result.params, {**result.start, "substeps": res.substeps}, max_nfev,
                          staged=False, theta0=result.theta)
        if again.status not in ("converged", "not-converged"):
            return before[0], before[1], history + [before[2]]  # LM fails on the finer grid: the grid before
        result = again
    return result, res, history


SCHEDULE_MAX = 512  # a stiffness schedule's most RK4 steps in one sample interval
STALL = 0.1  # a refinement from a change below this that does not halve it stalls


def uniform_substeps(settings: dict) -> int:
    """The uniform RK4 substeps that stand for a fit's grid where a uniform one is taken (the
    engineering quantities' loops, a fold's LM from the full fit): its substeps, or on a
    stiffness schedule the schedule's largest count, at most REFINE_SUBSTEPS_MAX.

    Examples
    --------
    >>> uniform_substeps({"substeps": 2}), uniform_substeps({"substeps": 2, "schedule": [[2, 32], [4, 2]]})
    (2, 32)
    """
    schedule = settings.get("schedule")
    s = int(settings["substeps"])
    return s if schedule is None else max(s, min(REFINE_SUBSTEPS_MAX, int(np.max(schedule))))


def grid_steps(res) -> int:
    """RK4 steps a period of the residual's longest test (substeps x samples on a uniform grid)."""
    schedule = getattr(res, "schedule", None)
    return steps(schedule) if schedule is not None else res.substeps * getattr(res, "L", 0)


def _at_cap(res) -> bool:
    """A uniform grid at REFINE_SUBSTEPS_MAX substeps or more."""
    return res.substeps >= REFINE_SUBSTEPS_MAX


def _finer(res, rebuild):
    """The residual on the grid twice as fine: twice the substeps, or twice each interval's schedule."""
    schedule = getattr(res, "schedule", None)
    return rebuild(2 * res.substeps) if schedule is None else rebuild(res.substeps, 2 * schedule)


def _scheduled(res, p, rebuild):
    """The next grid where ``res`` can size a stiffness schedule (bwuq.numerics.schedule) at
    ``p`` (its loop there found): from a uniform grid, the schedule sized at p with at least
    its substeps everywhere, where that takes fewer steps than doubling them would (else
    None: double them); from a schedule, twice its counts, at most SCHEDULE_MAX, and at least
    the schedule sized at p (the optimum moves as the grid is refined, and its stiff
    intervals with it), or None where that is no finer (every interval at the cap). None
    too where the residual's kernel follows the stiffness itself (a generated class's: its
    stiff steps retaken in parts): a schedule's steps, sized for stability as those parts
    are, do not make it more accurate (a friction-like asymmetric fit stalled at 2 substeps,
    3.0 % off, where doubling them gives 1.2 %, then 0.15 %)."""
    if not hasattr(res, "stiffness") or getattr(res, "follows_stiffness", False):
        return None
    lam = res.stiffness(p)
    if not np.all(np.isfinite(lam)):
        return None
    floor, old = res.substeps, getattr(res, "schedule", None)
    schedule = stiffness_schedule(lam, floor, SCHEDULE_MAX)
    if old is None:
        return rebuild(floor, schedule) if steps(schedule) < 2 * grid_steps(res) else None
    schedule = np.maximum(np.minimum(2 * old, SCHEDULE_MAX), schedule)
    return None if np.array_equal(schedule, old) else rebuild(floor, schedule)


def unresolved(settings: dict) -> dict | None:
    """{"substeps", "change", "schedule"} of a fit whose discretisation check ended (stalled,
    or at a cap) with doubling its grid still moving the residual by more than
    DISCRETISATION_TOL of it (a stiff loop; the likelihood carries an error of that size),
    else None; "schedule": the steps a period of its stiffness schedule (None: uniform).

    Examples
    --------
    >>> unresolved({"discretisation_check": [{"substeps": 32, "change": 0.04}, {"substeps": 64, "change": 0.03}]})
    {'substeps': 64, 'change': 0.03, 'schedule': None}
    >>> unresolved({"discretisation_check": [{"substeps": 2, "change": 0.0002}]}) is None
    True
    """
    check = settings.get("discretisation_check") or []
    last = check[-1] if check else None
    if last is None or not (last["change"] > DISCRETISATION_TOL or not np.isfinite(last["change"])):
        return None
    scheduled = settings.get("schedule") is not None and last.get("steps") is not None
    return {"substeps": int(last["substeps"]), "change": float(last["change"]),
            "schedule": int(last["steps"]) if scheduled else None}


def _first_stage(exp, kind, weights, par, pairs, substeps, max_nfev, N_equation, F0s):
    """LM from every start on the first residual: the equation residual (pipeline, and the
    time-domain residual when some tests are periodic: on those) or the asked one. ``F0s``:
    the starts of the per-test offsets (M,). Returns (residual, results, the tests it saw)."""
    tests = np.arange(exp.M)
    if kind in ("pipeline", "time"):
        tests = exp.periodic_tests()
        if kind == "time" and tests.size == 0:
            return make_residual(exp, "time", weights, substeps, offsets=par.offsets), [], tests
        exp1 = exp if tests.size == exp.M else exp.subset(tests)
        stage = "equation"
    else:
        exp1, stage = exp, kind
    if N_equation is not None and stage == "equation":
        exp1 = exp1.truncated(N_equation)
    base = _on_tests(par, tests)
    res1 = make_residual(exp1, stage, weights, substeps, offsets=base.offsets)
    start = F0s[tests[list(base.offsets)]]
    results = []
    for i, (o, s) in enumerate(pairs):
        results.append(run_start(res1, base, s, _label(i, s, o, stage), max_nfev, theta0=base.from_params(s, start),
                                 bound=best_cost(results)))
    return res1, results, tests


def _on_tests(par, tests):
    """The parameterisation of the first stage on the experiment's tests ``tests``: its own
    per-test offsets renumbered, no time-domain z(0)."""
    where = {int(j): i for i, j in enumerate(tests)}
    return dataclasses.replace(par, extra=0, offsets=tuple(where[j] for j in par.offsets if j in where))


def _refine(exp, kind, weights, par, pairs, good, substeps, max_nfev, fit_z0, F0s):
    """Second stage: LM on ``kind`` from the best first-stage optimum and from the loop
    geometry's start (or from every start when there is no first stage to refine), each at
    the substeps its start needs; the per-test offsets from ``F0s`` (M,). Returns (refined
    results, the lowest-cost usable one and its residual, or None): converged or not, for LM
    may crawl along a ridge to the end of its budget."""
    if good:
        seeds = [("refine", min(good, key=lambda s: s.cost).params)]
        seeds += [("refine-loop", s) for o, s in pairs if o == "loop geometry"]
    else:  # nothing to refine (no periodic test, or every start ran away): every start directly
        seeds = [(i, s) for i, (_, s) in enumerate(pairs)]
    runs = []
    tail = np.r_[F0s[list(par.offsets)], np.zeros(par.extra)]
    for name, s in seeds:
        stiff = get_model(s.model).stiff
        sub = max(substeps, stiff(exp, s)) if _needs_check(exp, kind) and stiff is not None else substeps
        res = make_residual(exp, kind, weights, sub, fit_z0, offsets=par.offsets)
        runs.append((run_start(res, par, s, _label(name, s, "refine", kind), max_nfev,
                               theta0=par.from_params(s, tail), bound=best_cost([r for r, _ in runs])), res))
    usable = [r for r in runs if r[0].status in ("converged", "not-converged")]
    return [r for r, _ in runs], (min(usable, key=lambda r: r[0].cost) if usable else None)


def _stage_offsets(F0s, results, par1, tests):
    """The per-test offsets' starts (M,) with the first stage's best values where it fitted them."""
    good = _usable(results)
    out = np.array(F0s, dtype=float)
    if good and par1.offsets:
        best = min(good, key=lambda s: s.cost)
        out[tests[list(par1.offsets)]] = best.theta[-par1.tail:]
    return out


def _settings(exp, residual, weights, formula, constraint, viscous, offset, fit_z0, substeps, history, N_equation):
    return {"model": DEFAULT, "residual": residual, "weights": weights, "formula": formula, "constraint": constraint,
            "viscous": viscous, "offset": offset, "fit_z0": fit_z0, "harmonics": exp.N,
            "samples_per_period": exp.L, "substeps": substeps,
            "discretisation_check": [{"substeps": k, "change": c, "steps": q} for k, c, q in history],
            "harmonics_equation": N_equation or exp.N, "control": exp.control, "mass": exp.mass, "tests": exp.M}


def identify(exp: Experiment, residual: str = "pipeline", weights: str = "unit", formula: int = 1,
             constraint: str = "none", viscous: bool = False, starts=None, substeps: int = 2,
             max_nfev: int = 2000, N_equation: int | None = None, offset: bool = False,
             fit_z0: bool = False, fixed: dict | None = None, offsets=()) -> Fit:
    """Identify the Bouc-Wen parameters of one experiment.

    ``residual``: ``"equation"`` or ``"output"`` from every start; ``"pipeline"`` (the
    default): the equation residual from every start, then output-residual refinement
    from the best of them and from the loop-geometry start, the better kept; ``"time"``:
    the same with the time-domain residual over the whole records as the refinement (the
    equation stage on the periodic tests; with none, every start on the time-domain
    residual). A fixed-step RK4 residual's substeps are then refined until the answer no
    longer depends on them (:func:`check_discretisation`). ``fit_z0``: z(0) of each test as
    a nuisance parameter of the time-domain residual. ``fixed``: {name: value} held at
    those values (their standard error 0). ``offset``: one force offset F0 for all tests;
    ``offsets``: the tests with a force offset F0_j of their own (a nuisance parameter,
    bwuq.data.offsets), started from their loops' centres (:func:`test_offsets`) and reported in
    ``settings["offsets"]``. Starts that run away are reported but never returned.
    """
    if residual not in RESIDUALS:
        raise ModelError(f"unknown residual {residual!r}; choose from {', '.join(RESIDUALS)}")
    if fit_z0 and residual != "time":
        raise ModelError("z(0) is a parameter of the time-domain residual only (residual time)")
    fixed = {k: float(v) if isinstance(v, (int, float)) else v for k, v in (fixed or {}).items()}
    spec = get_model(DEFAULT)
    par = spec.coordinates(formula=formula, constraint=constraint, viscous=viscous, offset=offset,
                           extra=exp.M if fit_z0 else 0, fixed=tuple(sorted(fixed.items())),
                           offsets=tuple(int(j) for j in offsets))
    pairs = _prepare_starts(exp, starts, offset, spec)
    F0s = test_offsets(exp) if par.offsets else np.zeros(exp.M)
    res, results, tests = _first_stage(exp, residual, weights, par, pairs, substeps, max_nfev, N_equation, F0s)
    kind, good = res.kind, _usable(results)
    if residual in ("pipeline", "time"):
        kind = "output" if residual == "pipeline" else "time"
        F0s = _stage_offsets(F0s, results, _on_tests(par, tests), tests)
        refined, best = _refine(exp, kind, weights, par, pairs, good, substeps, max_nfev, fit_z0, F0s)
        results += refined
        good, res = ([best[0]], best[1]) if best is not None else ([], res)
    history = []
    if good and _needs_check(exp, kind):
        best0 = min(good, key=lambda s: s.cost)
        best1, res, history = check_discretisation(
            res, par, best0, max_nfev,
            lambda s, schedule=None: make_residual(exp, kind, weights, s, fit_z0, offsets=par.offsets,
                                                   schedule=schedule))
        results += [best1] if best1 is not best0 else []
        good = [best1]
    settings = _settings(exp, residual, weights, formula, constraint, viscous, offset, fit_z0, res.substeps,
                         history, N_equation)
    return _finish(exp, kind, res, par, good, results, {**settings, "fixed": fixed})


def _finish(exp, kind, res, par, good, results, settings) -> Fit:
    """The Fit of the lowest-cost usable start ``good`` on its residual ``res``: standard
    errors both ways, the per-test offsets (and fitted z(0)) into ``settings``, the lack of fit."""
    if not good:
        tried = "; ".join(f"{s.start.get('index')} ({s.start.get('stage')}): {s.status}" for s in results)
        model = settings.get("model", DEFAULT)
        advice = (f"every start left the range of model {model}'s parameters (its runaway rule, bwuq.models): "
                  "the records do not support this class" if model != DEFAULT and results
                  and all(s.status == "runaway" for s in results) else
                  "check the records' columns, units and control mode with bwuq inspect")
        raise IdentificationError(f"no start converged ({len(results)} tried, residual {settings['residual']}: "
                                  f"{tried}); {advice}", results)
    best = min(good, key=lambda s: s.cost)
    se, corr = uncertainty(res, par, best.theta)
    noise_se, _, error_model = noise_uncertainty(res, par, best.theta)
    tail = par.to_p(best.theta)[0][len(par.p_names):]
    F0j = dict(zip(par.offsets, (float(v) for v in tail[: len(par.offsets)])))
    z0 = tail[len(par.offsets):] if par.extra else None
    if par.extra:
        settings["z0"] = [float(v) for v in z0]
    settings["offsets"] = {"per_test": list(par.offsets), "fitted": {
        f"F0[{j}]": {"test": j, "value": v, "se": float(se.pop(f"F0[{j}]"))} for j, v in F0j.items()}}
    for j in F0j:
        noise_se.pop(f"F0[{j}]", None)
    # the time-domain fit's NRMSE on the periodic steady states: at substeps that resolve a stiff loop
    held = tuple(k for k, _ in get_model(best.params.model).held if k in dict(par.fixed))  # the class's, not --fix
    schedule = getattr(res, "schedule", None)
    if schedule is not None:  # the stiffness schedule the likelihood is made on (its substeps are its floor)
        settings["schedule"] = schedule.tolist()
    adequacy = fit_adequacy(exp, kind, best.params, len(par.names) - len(par.fixed),
                            res.substeps if kind != "time" else 16, z0, F0j, held, schedule)
    return Fit(best.params, se, corr, par.reported, best.cost, best.status == "converged", tuple(results), settings,
               adequacy, noise_se, error_model)


def held_fixed(spec, free=(), fixed: dict | None = None) -> dict:
    """The parameters held in a fit of class ``spec``: its ``held`` ones at their values, but
    for those named in ``free``, and ``fixed`` (which wins). A name in ``free`` that the class
    does not hold is a ModelError.

    Examples
    --------
    >>> from bwuq import models
    >>> held_fixed(models.get("asymmetric"), free=("beta4",), fixed={"n": 2.0})
    {'beta2': 0.0, 'beta3': 0.0, 'beta6': 0.0, 'n': 2.0}
    >>> held_fixed(models.get("boucwen"), free=("beta",))
    Traceback (most recent call last):
    ...
    bwuq.errors.ModelError: model boucwen holds no parameter beta to free (it holds none)
    """
    held = dict(spec.held)
    unknown = [k for k in free if k not in held]
    if unknown:
        raise ModelError(f"model {spec.name} holds no parameter {', '.join(unknown)} to free "
                         f"(it holds {', '.join(held) or 'none'})")
    return {**{k: v for k, v in held.items() if k not in free}, **(fixed or {})}


def identify_class(exp: Experiment, model: str, residual: str = "pipeline", weights: str = "unit",
                   viscous: bool = False, starts=None, substeps: int = 2, max_nfev: int = 2000, offset: bool = False,
                   fixed: dict | None = None, offsets=(), free=(), formula: int = 1) -> Fit:
    """Identify the parameters of a registered model class other than Bouc-Wen (bwuq.models)
    on its output residual (the ``pipeline``) or the time-domain one (``time``, the response
    from rest along the whole records), from its starts (the loops' geometry) or
    ``starts`` (its Params), each at the RK4 substeps its stiffness needs (the class's ``stiff``,
    at least ``substeps``); the substeps then refined as :func:`identify` does, standard
    errors both ways, the lack of fit. ``viscous``, ``offset``, ``fixed``, ``offsets`` as
    :func:`identify`; the class's ``held`` parameters are fixed at their values too, but for
    those named in ``free``. ``formula``: the coordinates LM steps in, 1 (the parameters) or
    3 (normalised) for a class with its own (its ``coordinates``: the generalised Bouc-Wen's
    strengths, bwuq.models.strengths).

    Examples
    --------
    >>> identify_class(None, "boucwen", residual="equation")
    Traceback (most recent call last):
    ...
    bwuq.errors.ModelError: identify_class fits on the output or the time-domain residual, not equation
    """
    spec = get_model(model)
    kind = {"pipeline": "output"}.get(residual, residual)
    spec.require(kind)
    if kind not in ("output", "time"):  # no equation stage here (identify's pipeline has it)
        raise ModelError(f"identify_class fits on the output or the time-domain residual, not {residual}")
    if spec.rate is None or spec.force is None:
        raise ModelError(f"model {model} declares no rate and force functions: it cannot be simulated")
    if starts is None and spec.starts is None:
        raise ModelError(f"model {model} declares no starts: give them (starts=)")
    spec.require(control=exp.control, mass=exp.mass)
    fixed = {k: float(v) if isinstance(v, (int, float)) else v for k, v in held_fixed(spec, free, fixed).items()}
    par = _class_coordinates(spec, formula, viscous, offset, tuple(sorted(fixed.items())),
                             tuple(int(j) for j in offsets))
    switch = {k: 0.0 for k, on in (("c", viscous), ("F0", offset)) if not on and k in spec.parameter_names}
    pairs = [(o, s.replace(**switch)) for o, s in (spec.starts(exp) if starts is None else
                                                   [("given", s) for s in starts])]
    tail = (test_offsets(exp) if par.offsets else np.zeros(exp.M))[list(par.offsets)]

    def rebuild(s, schedule=None):
        return make_residual(exp, kind, weights, s, offsets=par.offsets, model=model, schedule=schedule)

    built, results, on = {}, [], []
    for i, (o, s) in enumerate(pairs):  # each start at the substeps its stiffness needs (the class's stiff)
        sub = max(substeps, int(spec.stiff(exp, s))) if spec.stiff is not None else substeps
        grid = _stable_grid(built, rebuild, par, s, tail, sub)
        label = _label(i, s, o, kind) | ({"substeps": grid.substeps} if spec.stiff is not None else {})
        results.append(run_start(grid, par, s, label, max_nfev, staged=False, theta0=par.from_params(s, tail),
                                 bound=best_cost(results)))
        on.append(grid)
    res = on[0] if on else rebuild(substeps)
    good, history = _usable(results), []
    if good:
        best0 = min(good, key=lambda s: s.cost)
        res = on[next(i for i, r in enumerate(results) if r is best0)]
        best1, res, history = check_discretisation(res, par, best0, max_nfev, rebuild)
        results += [best1] if best1 is not best0 else []
        good = [best1]
    settings = {"model": model, "residual": residual, "weights": weights, "formula": formula, "viscous": viscous,
                "offset": offset, "fit_z0": False, "harmonics": exp.N, "samples_per_period": exp.L,
                "substeps": res.substeps,
                "discretisation_check": [{"substeps": k, "change": c, "steps": q} for k, c, q in history],
                "control": exp.control, "mass": exp.mass, "tests": exp.M, "fixed": fixed}
    return _finish(exp, kind, res, par, good, results, settings)


def in_form(fit: Fit, formula: int) -> Fit:
    """``fit`` with its posterior's coordinates ``formula`` of its class's forms (its
    ``settings["formula"]``; the LM's kept as ``settings["lm_formula"]``): the same optimum,
    read in other coordinates (the generalised Bouc-Wen's strengths z_m+-, sigma where its LM
    stepped in the parameters). Raises ModelError where the class has no such form or the
    optimum lies outside it (the normalised forms hold softening loops only).

    Examples
    --------
    >>> from bwuq import models
    >>> q = models.get("asymmetric").params(b=0.1, alpha=1.0, beta1=0.5, gamma=0.5, n=1.0, beta5=0.25)
    >>> in_form(Fit(q, {}, np.eye(0), (), 0.0, True, (), {"formula": 1}), 3).settings
    {'formula': 3, 'lm_formula': 1}
    >>> q = q.replace(gamma=-0.9)
    >>> in_form(Fit(q, {}, np.eye(0), (), 0.0, True, (), {"formula": 1}), 3)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    bwuq.errors.ModelError: ...
    """
    forms = get_model(fit.params.model).forms
    lm = int(fit.settings.get("formula", 1))
    if formula != lm:
        if forms is None:
            raise ModelError(f"model {fit.params.model} has no formula {formula}: its coordinates are its parameters")
        forms.slot_values(fit.params, formula)  # raises where the optimum is outside the form
    return dataclasses.replace(fit, settings={**fit.settings, "formula": formula, "lm_formula": lm})


def sampled_form(fit: Fit) -> Fit:
    """``fit`` with its posterior in its class's normalised coordinates (formula 3: Bouc-Wen's
    z_m, sigma of eq. 6; the generalised Bouc-Wen's z_m+-, sigma) where the class has them and
    they hold its optimum (a softening loop), else in the LM's own (:func:`in_form`): the
    default of ``bwuq sample`` and ``bwuq compare``. There the posterior keeps off the
    admissible region's edge (psi > 0 along a friction-like ridge, where beta and gamma move
    by many times their sum) and is near-Gaussian. Measured on shared MR series A (Bouc-Wen,
    --viscous, 2 workers, 2026-12-24): formula 1 mixed at acceptance 0.02, autocorrelation
    times above 150 steps and R-hat 2.5 after 1,500 steps (3 min 16 s); the normalised form
    converged (50 autocorrelation times of 34 steps, R-hat 1.004) in 3,500 steps, 4 min 13 s.

    Examples
    --------
    >>> from bwuq import models
    >>> q = models.get("slack").params(b=0.1, alpha=1.0, beta1=0.5, gamma=0.5, n=1.0, beta5=0.25, gap=0.2)
    >>> sampled_form(Fit(q, {}, np.eye(0), (), 0.0, True, (), {"formula": 1})).settings
    {'formula': 3, 'lm_formula': 1}
    >>> sampled_form(Fit(q.replace(gamma=-0.9), {}, np.eye(0), (), 0.0, True, (), {"formula": 1})).settings
    {'formula': 1, 'lm_formula': 1}
    """
    from ..models.boucwen import FORMULA_NAMES
    try:
        return in_form(fit, FORMULA_NAMES["normalised"])
    except ModelError:  # no normalised form, or not a softening loop: sampled in the LM's coordinates
        return in_form(fit, int(fit.settings.get("formula", 1)))


STABLE_SUBSTEPS = 256  # the most RK4 substeps a start is given to find a finite residual


def _stable_grid(built: dict, rebuild, par, start, tail, sub: int):
    """The residual on the first grid from ``sub`` substeps on at which it is finite at
    ``start``: a class's stiffness rule is a guess, and RK4 past its stability limit blows up
    (a friction-like Bouc-Wen fit of shared MR series A, n = 5.7, needs 64 where the rule
    gives 4). Where ``sub`` is not, a stiffness schedule sized at the start on
    STABLE_SUBSTEPS (its stiff intervals refined alone, at least ``sub`` steps elsewhere:
    bwuq.numerics.schedule) where the residual can size one and it is finite, else the
    substeps doubled, up to STABLE_SUBSTEPS. ``built`` {substeps: residual} gains the uniform
    ones made."""
    try:
        p = par.to_p(par.hold(par.from_params(start, tail)))[0]
    except ModelError:  # a start the coordinates cannot hold: run_start reports it
        p = None
    while True:
        if sub not in built:
            built[sub] = rebuild(sub)
        if p is None or sub >= STABLE_SUBSTEPS or np.all(np.isfinite(built[sub](p))):
            return built[sub]
        if hasattr(built[sub], "stiffness"):
            if STABLE_SUBSTEPS not in built:
                built[STABLE_SUBSTEPS] = rebuild(STABLE_SUBSTEPS)
            fine = built[STABLE_SUBSTEPS]
            lam = fine.stiffness(p)
            if np.all(np.isfinite(lam)):
                grid = rebuild(sub, stiffness_schedule(lam, sub, SCHEDULE_MAX))
                if steps(grid.schedule) < grid_steps(fine) and np.all(np.isfinite(grid(p))):
                    return grid
        sub *= 2


def _class_coordinates(spec, formula, viscous, offset, fixed, offsets):
    """The map LM steps in for class ``spec`` (not Bouc-Wen's hand-tuned path): its own
    (``coordinates``) with ``formula``, else the generic one, which has formula 1 alone."""
    if spec.coordinates is not None and spec.name != DEFAULT:
        return spec.coordinates(spec.name, viscous, offset, 0, fixed, offsets, formula)
    if formula != 1:
        raise ModelError(f"model {spec.name} has no formula {formula}: its coordinates are its parameters (formula 1)")
    return Coordinates(spec.name, viscous, offset, 0, fixed, offsets)


class IdentificationError(ModelError):
    """Every start failed or ran away; ``starts`` holds their outcomes.

    Raised by :func:`bwuq.identify` where no start gave a usable fit; its message lists each start's
    status and what to check. It is a ModelError, so a BwuqError too.

    Parameters
    ----------
    message : str
        What went wrong, in words (``str()`` of the error).
    starts : sequence of StartResult
        Every start's outcome; kept as ``self.starts``.

    See Also
    --------
    bwuq.identify : Identify a model's parameters (raises this).
    bwuq.ModelError : The base class: settings that define no valid model or identification.

    Examples
    --------
    >>> import bwuq
    >>> failed = StartResult({"index": 0, "stage": "output"}, None, np.inf, "failed", "no steady state", 0)
    >>> try:
    ...     raise IdentificationError("no start converged (1 tried)", (failed,))
    ... except bwuq.ModelError as e:
    ...     print(e, [s.status for s in e.starts])
    no start converged (1 tried) ['failed']
    """

    def __init__(self, message, starts):
        super().__init__(message)
        self.starts = starts
