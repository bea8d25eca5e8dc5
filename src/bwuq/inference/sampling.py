"""Run emcee on a :class:`bwuq.inference.posterior.LogPosterior`; diagnostics and outputs.

The chain is stored as it grows in an HDF5 backend (``chain.h5``, resumable); at the end
``posterior.nc`` (an ArviZ DataTree) and ``summary.json`` are written atomically.
Walkers start from the Laplace approximation about the LM optimum (:func:`laplace_ball`)
and move in the logarithms of the positive coordinates (bwuq.inference.warp); the default
length runs in chunks until the chain is 50 integrated autocorrelation times long and the
nested R-hat of the walkers in superchains (bwuq.inference.stats.nested_rhat) is <= 1.01.
The proposal is a mixture of emcee's differential-evolution moves (:data:`MOVES`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from .. import outputs
from ..errors import ModelError, RecordError
from .adequacy import SHAPE_PROBS, misfit_shape, output_amplitude
from ..models import DEFAULT, get as get_model
from .posterior import LogPosterior
from ..data.records import json_safe
from ..runner import single_threaded_children
from .stats import SUPERCHAINS, nested_rhat, shortest_interval

TAU_MULTIPLE = 50
RHAT_MAX = 1.01


# Proposal: differential evolution (80 %) and its snooker variant (20 %; bwuq.inference.moves.Snooker,
# since emcee's own is biased): on the demo isolator a fraction of the autocorrelation time
# of emcee's default stretch move (benchmarks/README.md).
MOVES = (("DEMove", 0.8), ("Snooker", 0.2))


def moves():
    import emcee

    from .moves import Snooker
    make = {"DEMove": emcee.moves.DEMove, "Snooker": Snooker}
    return [(make[name](), weight) for name, weight in MOVES]


FLUSH_EVERY = 100  # steps kept in memory between writes of chain.h5


def _buffered_backend(path, final=None, on_replace=None):
    """An emcee HDF5 backend that writes every FLUSH_EVERY steps instead of every step.

    emcee's HDFBackend opens the file for each step (its cost: benchmarks/README.md).
    This one keeps the steps in memory and appends them in one write; :meth:`flush` writes
    the rest. The file format is emcee's; a killed run loses the unflushed steps at most and
    ``--resume`` continues from the last written one. With ``final``, the chain is built in
    ``path`` (a temporary file) and renamed onto ``final`` after its first write, so that an
    older chain there survives until the new run has something to replace it with;
    ``on_replace()`` is then called (to remove the older run's outputs).
    """
    import emcee

    class Buffered(emcee.backends.HDFBackend):
        def __init__(self, filename):
            super().__init__(filename)
            self._steps, self._accepted = [], None
            self._final = final

        def save_step(self, state, accepted):
            self._check(state, accepted)
            self._steps.append((np.array(state.coords), np.array(state.log_prob), state.random_state))
            self._accepted = accepted.astype(int) + (0 if self._accepted is None else self._accepted)
            if len(self._steps) >= FLUSH_EVERY:
                self.flush()

        def flush(self):
            if not self._steps:
                return
            try:
                self._append()
                if self._final is not None:
                    os.replace(self.filename, self._final)
                    self.filename, self._final = str(self._final), None
                    if on_replace is not None:
                        on_replace()
            except OSError as e:
                raise RecordError(self._final or self.filename, f"cannot be written ({e.strerror or e})") from None
            self._steps, self._accepted = [], None

        def _append(self):
            with self.open("a") as f:
                g = f[self.name]
                it = g.attrs["iteration"]
                k = len(self._steps)
                if g["chain"].shape[0] < it + k:
                    g["chain"].resize(it + k, axis=0)
                    g["log_prob"].resize(it + k, axis=0)
                g["chain"][it:it + k] = np.stack([c for c, _, _ in self._steps])
                g["log_prob"][it:it + k] = np.stack([lp for _, lp, _ in self._steps])
                g["accepted"][:] += self._accepted
                for i, v in enumerate(self._steps[-1][2]):
                    g.attrs[f"random_state_{i}"] = v
                if getattr(self, "sampler_state", None) is not None:  # the last step where the walkers move
                    g.attrs["bwuq_sampler_coords"], g.attrs["bwuq_sampler_log_prob"] = self.sampler_state
                g.attrs["iteration"] = it + k

        @property
        def iteration(self):
            return super().iteration + len(self._steps)

        def stored_sampler_state(self):
            """(coordinates, log-probabilities) of the last written step as the walkers move
            (bwuq.inference.warp), None where the chain has none: what resumes it exactly."""
            with self.open() as f:
                a = f[self.name].attrs
                if "bwuq_sampler_coords" not in a:
                    return None
                return np.array(a["bwuq_sampler_coords"]), np.array(a["bwuq_sampler_log_prob"])

    return Buffered(str(path))


def _memory_backend():
    """emcee's in-memory backend, with the no-op flush :func:`run` calls."""
    import emcee

    class Memory(emcee.backends.Backend):
        def flush(self):
            pass

    return Memory()


def check_chain(path, nwalkers: int, ndim: int, fingerprint: dict | None = None) -> int:
    """The number of steps stored in a bwuq chain ``path``; RecordError naming the file if it
    is not one (not HDF5, not emcee's layout, a non-finite row, an iteration count past its
    data, another shape) or if it belongs to other data or settings (``fingerprint``)."""
    import h5py

    again = "start afresh without --resume, or use another --out"
    try:
        with h5py.File(path, "r", locking=False) as f:
            g = f.get("mcmc")
            if g is None or not {"chain", "log_prob", "accepted"} <= set(g.keys()) or "iteration" not in g.attrs:
                raise RecordError(path, f"is not a bwuq chain (no emcee 'mcmc' group); {again}")
            it = int(g.attrs["iteration"])
            chain, lp = g["chain"], g["log_prob"]
            if chain.ndim != 3 or lp.ndim != 2 or it < 0 or it > chain.shape[0] or it > lp.shape[0]:
                raise RecordError(path, f"is damaged: iteration {it} past its {chain.shape[0]} stored steps; {again}")
            stored = f.attrs.get("bwuq_fingerprint")
            if fingerprint is not None and it:
                if stored is None:
                    raise RecordError(path, f"has no fingerprint of its data and settings (an older bwuq); {again}")
                diff = outputs.mismatch(json.loads(stored), fingerprint)
                if diff:
                    raise RecordError(path, f"belongs to another run: {diff}; {again}")
            if chain.shape[1:] != (nwalkers, ndim):
                raise RecordError(path, f"stored chain has shape {chain.shape[1:]}, not ({nwalkers}, {ndim}); {again}")
            if it and not (np.all(np.isfinite(chain[:it])) and not np.any(np.isnan(lp[:it]))):
                raise RecordError(path, f"is damaged: a non-finite value in its first {it} steps; {again}")
    except OSError as e:
        raise RecordError(path, f"is not a readable HDF5 chain ({e}); {again}") from None
    except (ValueError, TypeError) as e:  # a fingerprint attribute that is not bwuq's JSON
        raise RecordError(path, f"is not a bwuq chain ({e}); {again}") from None
    return it


class _Vectorised:
    """All walkers in one call (emcee ``vectorize=True``), split over ``workers`` processes:
    this one and ``workers - 1`` helpers, each with its own pipe (a Pool's shared task queue
    sometimes gives both halves to one process; here each part has its process). The
    helpers receive the log-posterior once; per call only the walkers travel.
    """

    def __init__(self, logpost, workers):
        self.logpost, self.conns, self.procs = logpost, [], []
        if workers <= 1:
            return
        from ..models import REGISTRY
        from .helper import start
        with single_threaded_children():
            for _ in range(workers - 1):
                conn, proc = start(logpost, dict(REGISTRY))
                self.conns.append(conn)
                self.procs.append(proc)

    def __call__(self, thetas):
        thetas = np.asarray(thetas)
        if not len(thetas):
            return np.empty(0)
        if not self.conns:
            return self.logpost.batch(thetas)
        parts = np.array_split(thetas, min(len(self.conns) + 1, len(thetas)))  # a small batch: fewer parts, none empty
        busy = self.conns[:len(parts) - 1]
        for conn, part in zip(busy, parts[1:]):
            conn.send(part)
        out = [self.logpost.batch(parts[0])]
        for conn in busy:
            ok, value = conn.recv()
            if not ok:
                raise value
            out.append(value)
        return np.concatenate(out)

    def close(self):
        for conn in self.conns:
            try:
                conn.send(None)
            except OSError:
                pass
        for conn, proc in zip(self.conns, self.procs):
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            conn.close()
        self.conns, self.procs = [], []


@dataclasses.dataclass(frozen=True)
class Settings:
    nwalkers: int = 32
    steps: int | None = None  # None: until TAU_MULTIPLE autocorrelation times (chunked)
    max_steps: int = 20000
    min_steps: int = 1000
    chunk: int = 500
    seed: int = 0
    workers: int = 1
    progress: bool = True
    start: str = "laplace"  # a fresh chain's walkers: laplace_ball, or "lm" (initial_ball about the LM optimum)


DEFAULT_WALKERS = 32  # emcee walkers, when the sampled coordinates are at most half as many


def default_walkers(ndim: int) -> int:
    """The ensemble's default size: DEFAULT_WALKERS, or 2 ndim + 2 (even) when that is larger.

    Examples
    --------
    >>> default_walkers(8), default_walkers(20)
    (32, 42)
    """
    return max(DEFAULT_WALKERS, 2 * ndim + 2)


def lm_start(fit, coords) -> tuple[np.ndarray, np.ndarray]:
    """The LM optimum in the sampled coordinates (:class:`bwuq.inference.posterior.Coordinates`) and
    its standard errors (relative errors carried over to beta1, gamma1 for formula 2; 1e-3
    relative where the SE is not finite; z(0) from the fit's settings)."""
    z0 = fit.settings.get("z0") if coords.z0 else None
    q = coords.from_params(fit.params, z0, fit.test_offsets)
    names = coords.parameter_names
    off_se = fit.test_offset_errors
    se = np.array([fit.standard_errors.get(n, np.nan) for n in names] + [off_se.get(j, np.nan) for j in coords.offsets]
                  + [np.nan] * coords.z0, dtype=float)
    forms = get_model(coords.model).forms
    if forms is not None:  # the class's own coordinates (Bouc-Wen's formulas 2 and normalised)
        se = forms.slot_errors(se, fit.params, q, coords.formula)
    se = se[coords.free_index]
    return q, np.where(np.isfinite(se), se, 1e-3 * np.abs(q) + 1e-3 * float(np.median(np.abs(q[:2]))))


def laplace_start(logpost: LogPosterior, q, se) -> tuple[np.ndarray, np.ndarray]:
    """The Laplace approximation's start and coordinate scales from the LM's (:func:`lm_start`):
    each scale at most a hundredth of its uniform prior's width (a coordinate the records
    leave free, its SE not finite, gets that), and the start inside each prior by three of
    the approximation's finite-difference steps (an LM optimum on or past a bound, as an
    inviscid device's c < 0 under --viscous or spencer's k0 ~ 0, then has its stencil
    inside the support).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from bwuq.inference.posterior import Prior
    >>> lp = SimpleNamespace(names=["c"], priors={"c": Prior("uniform", 0.0, 1.0)})
    >>> q, scale = laplace_start(lp, np.array([-0.2]), np.array([np.inf]))
    >>> float(scale[0]), round(float(q[0]), 6)
    (0.01, 0.0015)
    """
    from .laplace import STEP
    q, scale = np.array(q, dtype=float), np.array(se, dtype=float)
    for i, name in enumerate(logpost.names):
        pr = logpost.priors[name]
        q[i] = pr.clip(float(q[i]))
        if pr.kind == "uniform":
            w = pr.b - pr.a
            scale[i] = min(scale[i], w / 100) if np.isfinite(scale[i]) and scale[i] > 0 else w / 100
            margin = 3 * STEP * scale[i]
            q[i] = min(max(q[i], pr.a + margin), pr.b - margin)
    return q, scale


def posterior_draws(exp, fit, kind: str = "output", nwalkers: int | None = None, steps: int = 1500,
                    seed: int = 0, formula: int = 1, discrepancy: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A fixed-length run without files kept, for studies: (draws (n, ndim) of the
    formula's coordinates after the discard, autocorrelation times). Default priors;
    ``nwalkers`` defaults to max(16, 2 x the sampled coordinates)."""
    import tempfile

    logpost = LogPosterior(exp, fit.params, kind=kind, formula=formula, discrepancy=discrepancy,
                           offset="F0" in fit.names, offsets=fit.test_offsets)
    nwalkers = nwalkers or max(16, 2 * logpost.ndim)
    q, se = lm_start(fit, logpost.coords)
    st = Settings(nwalkers=nwalkers, steps=steps, seed=seed, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        backend = run(logpost, q, se, tmp, st)
        _, chain, _, tau = draws(backend)
    return chain.reshape(-1, chain.shape[-1]), tau


BALL_TRIES = 8  # initial_ball: redraws of a walker whose log-posterior is not finite, each half as far out


BALL_FLOOR = 1e-4  # initial_ball: each coordinate's spread at least this part of its prior's scale (clip: 1e-6)


def initial_ball(logpost: LogPosterior, lm_coords, lm_se, nwalkers, seed):
    """Walkers around the LM optimum: coordinates + 0.5 SE N(0, 1) (SE at least BALL_FLOOR of
    the prior's width or sd: an optimum on a bound has an SE near 0), reflected into a uniform
    prior's bounds (where clipping would give walkers one value, which the moves never leave),
    log_delta + 0.5 N(0, 1), noise scales + 0.05 N(0, 1). A walker where the log-posterior is
    not finite (outside a prior, no periodic steady state) is drawn again, half as far out
    each time (BALL_TRIES), so that the ensemble starts where the posterior is."""
    rng = np.random.default_rng([seed, 1])
    k = len(lm_coords)
    pri = [logpost.priors[name] for name in logpost.names]
    prior_scale = np.array([pr.b - pr.a if pr.kind == "uniform" else (pr.b if pr.kind == "normal" else 0.0)
                            for pr in pri])
    se = np.maximum.reduce([np.abs(lm_se), 1e-4 * np.abs(lm_coords) + 1e-12, BALL_FLOOR * prior_scale])
    extra = logpost.initial_extra()
    spread = np.r_[[0.5] if logpost.discrepancy else [], np.full(logpost.unknown.size, 0.05)]

    def draw(n, scale):
        p = np.empty((n, logpost.ndim))
        p[:, :k] = lm_coords + scale * 0.5 * se * rng.standard_normal((n, k))
        for i, pr in enumerate(pri):
            if pr.kind == "uniform":  # reflected at the bounds (once), then clipped
                p[:, i] = pr.b - np.abs(pr.b - (pr.a + np.abs(p[:, i] - pr.a)))
            p[:, i] = [pr.clip(v) for v in p[:, i]]
        if extra.size:
            p[:, k:] = extra + scale * spread * rng.standard_normal((n, extra.size))
        return p

    p0 = draw(nwalkers, 1.0)
    for attempt in range(1, BALL_TRIES + 1):
        bad = np.flatnonzero(~np.isfinite(logpost.batch(p0)))
        if not bad.size:
            break
        p0[bad] = draw(bad.size, 0.5 ** attempt)
    return p0


BALL_NEWTON = 3  # laplace_ball: Newton steps from the LM optimum at most (a start, not the mode to 1e-3)


def laplace_ball(logpost: LogPosterior, lm_coords, lm_se, nwalkers, seed):
    """Walkers drawn from the Laplace approximation about the LM optimum (bwuq.inference.laplace,
    from :func:`laplace_start`) where the log-posterior is finite, the rest (or all, where
    there is no approximation) from :func:`initial_ball`: the posterior's spread and
    correlations to second order, so that burn-in is short and every coordinate starts with a
    spread. An optimum on a bound has an LM SE near 0: on series A Spencer's k0 ~ 1e-314 gave
    its 32 walkers one k0, which the ensemble's moves (differences of walkers) never left.

    Examples
    --------
    >>> from bwuq.inference.posterior import LogPosterior
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> lp = LogPosterior(sine_experiment(SET1, "displacement", [(3.0, 1.0)], N=3, L=64, eps=0.01), SET1)
    >>> p0 = laplace_ball(lp, lp.lm_theta, 0.01 * np.abs(lp.lm_theta), 12, seed=0)
    >>> p0.shape, bool(np.all(np.isfinite(lp.batch(p0)))), bool(np.all(p0.std(axis=0) > 0))
    ((12, 5), True, True)
    """
    from ..errors import ModelError
    from .laplace import draw_inside, laplace
    q, scale = laplace_start(logpost, lm_coords, lm_se)
    try:
        approx = laplace(logpost, np.r_[q, logpost.initial_extra()],
                         np.r_[scale, np.full(len(logpost.extra_names), 0.1)], iterations=BALL_NEWTON)
    except (ModelError, np.linalg.LinAlgError):
        return initial_ball(logpost, lm_coords, lm_se, nwalkers, seed)
    p0, _ = draw_inside(approx, nwalkers, np.random.default_rng([seed, 2]), logpost.batch)
    if p0.shape[0] < nwalkers:
        p0 = np.vstack([p0, initial_ball(logpost, lm_coords, lm_se, nwalkers - p0.shape[0], seed)])
    return p0


def max_workers(nwalkers: int) -> int:
    """Workers that can all be busy: emcee's moves propose half the ensemble at a time, and a
    worker is worth its pipe with at least 2 walkers."""
    return max(1, nwalkers // 4)


WORKERS_ENV = "BWUQ_WORKERS"  # the environment variable that caps default_workers (a shared machine, a test suite)


def default_workers(nwalkers: int) -> int:
    """``bwuq sample``'s workers when none are asked for: the cores this process may run on
    (at most the integer in the environment variable :data:`WORKERS_ENV` where it is set),
    up to :func:`max_workers`. Measured on shared MR series A (32 walkers, 2 cores): 2 workers
    kept 1.7 cores busy. A helper takes about a second to start (its interpreter and kernels).

    Examples
    --------
    >>> 1 <= default_workers(32) <= max_workers(32)
    True
    >>> default_workers(4)
    1
    """
    import os
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    cap = os.environ.get(WORKERS_ENV, "").strip()
    if cap:
        if not cap.isdigit() or int(cap) < 1:
            from ..errors import BwuqError
            raise BwuqError(f"{WORKERS_ENV} must be a whole number of at least 1 (got {cap!r})")
        cores = min(cores, int(cap))
    return max(1, min(cores, max_workers(nwalkers)))


class _Interrupt:
    """Ctrl-C while sampling: noted, and acted on between steps (after the chain is written)
    rather than inside emcee or a pipe to a helper."""

    def __init__(self):
        self.hit, self.old = False, None

    def __enter__(self):
        import threading
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, self._note)
        return self

    def _note(self, signum, frame):
        if self.hit:  # a second Ctrl-C: at once
            raise KeyboardInterrupt
        self.hit = True

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        return False


def run(logpost: LogPosterior, lm_coords, lm_se, out_dir=None, settings: Settings = Settings(), resume=False,
        fingerprint: dict | None = None, on_replace=None):
    """Sample into ``out_dir/chain.h5`` (in memory when ``out_dir`` is None); returns the
    emcee backend (read-only afterwards).

    ``fingerprint`` (outputs.fingerprint) is stored with the chain; ``resume`` refuses a
    stored chain with another one. A fresh chain is built beside an older one and replaces it
    after its first write, when ``on_replace()`` is called. Ctrl-C stops after the current
    step, the chain written, and raises KeyboardInterrupt.
    """
    import emcee

    if settings.nwalkers < 2 * logpost.ndim or settings.nwalkers % 2:
        raise ModelError(f"{settings.nwalkers} walkers: the ensemble needs an even number, at least twice "
                         f"the {logpost.ndim} sampled coordinates ({', '.join(logpost.all_names)})")
    def fresh():  # walkers around the LM optimum, emcee's random state from the seed
        ball = laplace_ball if settings.start == "laplace" else initial_ball
        coords = ball(logpost, lm_coords, lm_se, settings.nwalkers, settings.seed)
        return emcee.State(coords, random_state=np.random.RandomState(settings.seed).get_state())

    if out_dir is None:  # in memory (the Python API's default)
        backend = _memory_backend()
        backend.reset(settings.nwalkers, logpost.ndim)
        _sample(logpost, backend, fresh(), settings)
        return backend
    out_dir = Path(out_dir)
    path = out_dir / "chain.h5"
    stored = check_chain(path, settings.nwalkers, logpost.ndim, fingerprint) if resume and path.exists() else 0
    out_dir.mkdir(parents=True, exist_ok=True)
    exact = None
    if stored:
        backend = _buffered_backend(path)
        initial = backend.get_last_sample()  # coordinates, log-probabilities and random state
        exact = backend.stored_sampler_state()
        if exact is not None:  # the walkers' own coordinates: the resumed chain is the uninterrupted one
            initial = emcee.State(exact[0], log_prob=exact[1], random_state=initial.random_state)
    else:
        tmp = out_dir / f".chain.h5.{os.getpid()}.tmp"
        backend = _buffered_backend(tmp, final=path, on_replace=on_replace)
        try:
            backend.reset(settings.nwalkers, logpost.ndim)
            if fingerprint is not None:
                with backend.open("a") as f:
                    f.attrs["bwuq_fingerprint"] = json.dumps(fingerprint)
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise RecordError(path, f"cannot be written ({e.strerror or e})") from None
        initial = fresh()
    try:
        _sample(logpost, backend, initial, settings, warped=exact is not None)
    finally:
        if not stored:  # a run stopped before its first write leaves the older chain, and no temporary
            tmp.unlink(missing_ok=True)
    return emcee.backends.HDFBackend(str(path), read_only=True)


def expected_steps(backend, settings: Settings) -> tuple[int, float]:
    """(the progress bar's length, the largest autocorrelation time so far or NaN): a fixed
    --steps, else the steps expected to convergence (TAU_MULTIPLE autocorrelation times, as
    far as the chain so far can tell; at least min_steps, at most max_steps), rounded up to
    the end of a chunk, where convergence is checked, and past the count (once the chain has
    passed the estimate with R-hat not yet met: the next check). A bar whose total is behind
    its count shows no total and no ETA.

    Examples
    --------
    >>> import emcee
    >>> backend = emcee.backends.Backend()
    >>> sampler = emcee.EnsembleSampler(8, 1, lambda x: -0.5 * float(x[0]) ** 2, backend=backend)
    >>> _ = sampler.run_mcmc(np.random.default_rng(0).normal(size=(8, 1)), 3000, progress=False)
    >>> expected_steps(backend, Settings(min_steps=100, chunk=100))[0]  # past 50 tau: the next check
    3100
    >>> expected_steps(backend, Settings(steps=400))
    (400, nan)
    """
    if settings.steps is not None:
        return settings.steps, math.nan
    expected, tau_max = settings.min_steps, math.nan
    if backend.iteration >= settings.chunk:
        tau = autocorr_time(backend)
        if np.all(np.isfinite(tau)):
            tau_max = float(np.max(tau))
            expected = max(expected, int(math.ceil(TAU_MULTIPLE * tau_max)))
    # the chain stops only where a chunk ends (its convergence is checked there): the first such end
    # at or past the estimate, and past the count
    expected = -(-max(expected, backend.iteration + 1) // settings.chunk) * settings.chunk
    return int(min(expected, settings.max_steps)), tau_max


def bar_note(tau_max: float, rhat: float | None = None) -> str:
    """The progress bar's note: the autocorrelation time its total is TAU_MULTIPLE times, and
    ``rhat``, where the chain is that long already (:func:`long_rhat`), while it is above
    RHAT_MAX: what the sampler still waits for (the other half of convergence); "" while
    no autocorrelation time is known.

    Examples
    --------
    >>> bar_note(34.0, 1.026)
    'tau 34 steps, 50 tau reached; waiting for R-hat 1.026 <= 1.01'
    >>> bar_note(30.0), bar_note(30.0, 1.004)
    ('tau 30 steps, converged at ~50 tau', 'tau 30 steps, converged at ~50 tau')
    """
    if not math.isfinite(tau_max):
        return ""
    if rhat is not None and rhat > RHAT_MAX:
        return f"tau {tau_max:.0f} steps, {TAU_MULTIPLE:g} tau reached; waiting for R-hat {rhat:.3f} <= {RHAT_MAX:g}"
    return f"tau {tau_max:.0f} steps, converged at ~{TAU_MULTIPLE:g} tau"


def _describe(bar, tau_max: float, rhat: float | None = None) -> None:
    """The bar's note (:func:`bar_note`), where there is one."""
    note = bar_note(tau_max, rhat)
    if note:
        bar.set_postfix_str(note, refresh=False)


def _sample(logpost, backend, initial, settings: Settings, warped: bool = False) -> None:
    """Run the chain from ``initial`` (an emcee State in the sampled coordinates, or, ``warped``,
    in the walkers' own: bwuq.inference.warp) into ``backend`` until it converges or ends."""
    import emcee
    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    from .warp import warp_of, warped_backend, warped_log_prob
    fn = _Vectorised(logpost, min(settings.workers, max_workers(settings.nwalkers)))
    # one BLAS thread here too: the projections are small, and idle BLAS threads spinning
    # beside the helper processes took a core's worth of time (benchmarks/README.md)
    limits = threadpool_limits(limits=1)
    warp = warp_of(logpost)  # the walkers move in the logarithms of the positive coordinates; stored as they are
    log_prob = warped_log_prob(fn, warp)
    if not warped:
        initial = emcee.State(warp.to_sampler(initial.coords), random_state=initial.random_state)
    try:
        with _Interrupt() as stop:
            sampler = emcee.EnsembleSampler(settings.nwalkers, logpost.ndim, log_prob, vectorize=True, moves=moves(),
                                            backend=warped_backend(backend, warp))
            sampler.log_prob_fn = log_prob  # emcee's wrapper prints a 30-line dump on any exception
            total = settings.steps if settings.steps is not None else settings.max_steps
            expected, tau_max = expected_steps(backend, settings)
            bar = tqdm(total=expected, initial=backend.iteration, desc="sampling", unit="step",
                       disable=not settings.progress, file=sys.stderr,
                       mininterval=0.1 if sys.stderr.isatty() else 5.0)  # logs get a line every 5 s
            while True:
                rhat = long_rhat(backend) if settings.steps is None and backend.iteration >= settings.min_steps \
                    else None  # the chain's convergence, checked once a chunk: what the bar says too
                if rhat is not None and rhat <= RHAT_MAX:
                    bar.total = backend.iteration  # done: the bar ends full, no longer waiting
                    _describe(bar, tau_max)
                    break
                _describe(bar, tau_max, rhat)
                bar.refresh()
                if backend.iteration >= total or stop.hit:
                    break
                n = min(settings.chunk - backend.iteration % settings.chunk, total - backend.iteration)
                for initial in sampler.sample(initial, iterations=n, progress=False):
                    bar.update(1)
                    if stop.hit:
                        break
                backend.flush()
                bar.total, tau_max = expected_steps(backend, settings)
            bar.close()
        if stop.hit:
            raise KeyboardInterrupt
    finally:
        backend.flush()  # also when interrupted: the steps done so far stay resumable
        fn.close()
        limits.restore_original_limits()


def long_rhat(backend) -> float | None:
    """:func:`rhat_max` of a chain at least TAU_MULTIPLE integrated autocorrelation times long
    on every coordinate; None for a shorter one (or one whose times cannot be estimated yet).
    The chain has converged where it is at most RHAT_MAX: long enough, and the walkers agree
    (on the draws kept, see :func:`draws`), the two figures the diagnostics warn about."""
    tau = autocorr_time(backend)
    if not (np.all(np.isfinite(tau)) and backend.iteration >= TAU_MULTIPLE * tau.max()):
        return None
    return rhat_max(backend)


def rhat_max(backend) -> float:
    """The largest nested R-hat of any coordinate (bwuq.inference.stats.nested_rhat, the
    walkers in superchains), on the draws kept (:func:`draws`).

    Examples
    --------
    >>> import emcee
    >>> backend = emcee.backends.Backend()
    >>> sampler = emcee.EnsembleSampler(8, 1, lambda x: -0.5 * float(x[0]) ** 2, backend=backend)
    >>> _ = sampler.run_mcmc(np.random.default_rng(0).normal(size=(8, 1)), 2000, progress=False)
    >>> 1.0 <= rhat_max(backend) < 1.1  # 8 walkers on N(0, 1): near 1
    True
    """
    _, chain, _, _ = draws(backend)
    return max(nested_rhat(chain[:, :, i]) for i in range(chain.shape[2]))


TAU_MIN_DRAWS = 20  # autocorr_time: steps kept below which no estimate is made (emcee's then falls under one step)


def autocorr_time(backend) -> np.ndarray:
    """Integrated autocorrelation time per coordinate (emcee's estimator, no tolerance check)
    over the walkers that move in it; NaN where fewer than TAU_MIN_DRAWS steps are kept.

    A walker that never moves over the kept steps (stuck on the far side of a region the
    log-posterior is -inf in) has an autocorrelation of 0 / 0 there, which made emcee's
    estimate NaN, and with it the convergence check's (so a chain ran to its cap while the
    bar kept an old "converged at ~50 tau": spencer on series A, 3 of 32 walkers stuck). It
    is left out of the time; R-hat over all the walkers (:func:`rhat_max`) still sees it.

    Examples
    --------
    >>> import emcee
    >>> backend = emcee.backends.Backend()
    >>> sampler = emcee.EnsembleSampler(8, 1, lambda x: -0.5 * float(x[0]) ** 2, backend=backend)
    >>> sampler.random_state = np.random.RandomState(0).get_state()  # its proposals seeded too
    >>> _ = sampler.run_mcmc(np.random.default_rng(0).normal(size=(8, 1)), 4000, progress=False)
    >>> backend.chain[:, 3] = 5.0  # walker 3 stuck at 5 all along
    >>> with np.errstate(invalid="ignore"):  # emcee's estimate over every walker
    ...     bool(np.isnan(emcee.autocorr.integrated_time(backend.get_chain()[800:], tol=0, quiet=True)[0]))
    True
    >>> bool(np.isfinite(autocorr_time(backend)[0])), rhat_max(backend) > 1.1  # its nested R-hat
    (True, True)
    >>> long_rhat(backend) > 1.1  # 50 tau long: the check runs, and waits (before: None, no estimate)
    True
    """
    import emcee
    chain = backend.get_chain()
    discard = chain.shape[0] // 5  # the start is not yet in the typical set
    tau = np.full(chain.shape[2], np.nan)
    if chain.shape[0] - discard < TAU_MIN_DRAWS:
        return tau
    kept = chain[discard:]
    moving = np.ptp(kept, axis=0) > 0  # (walkers, coordinates)
    with np.errstate(invalid="ignore", divide="ignore"):  # too short a chain: NaN, handled by callers
        for d in range(chain.shape[2]):
            if moving[:, d].any():
                tau[d] = emcee.autocorr.integrated_time(kept[:, moving[:, d], d : d + 1], tol=0, quiet=True)[0]
    return tau


def draws(backend):
    """(discard, chain (walkers, draws, ndim), log-prob (walkers, draws))."""
    tau = autocorr_time(backend)
    n = backend.iteration
    discard = int(min(max(5 * np.nanmax(tau), n // 10), n // 2)) if np.all(np.isfinite(tau)) else n // 2
    chain = backend.get_chain(discard=discard)
    lp = backend.get_log_prob(discard=discard)
    return discard, np.swapaxes(chain, 0, 1), np.swapaxes(lp, 0, 1), tau


# The stored posterior (posterior.nc) is thinned; chain.h5 keeps every step. Each stored
# draw costs one residual evaluation (the pointwise log-likelihood and the predictive draw):
# 0.6-1 ms for the output residual of the demo (20 tests, N = 15), so the demo's 115,200
# draws after the discard would take 70-110 s, 4,000 stored ones 3-4 s.
MAX_STORED_DRAWS = 4000  # the draws (walkers x draws) stored in posterior.nc at most


def stored_thinning(nwalkers: int, ndraws: int) -> int:
    """The stride k of the draws stored in posterior.nc (every k-th draw after the discard):
    the smallest that leaves at most MAX_STORED_DRAWS draws in all (the ArviZ convention of a
    few thousand draws; ESS falls little while k stays near tau/2: on the demo, 3,300 of the
    full chain's 4,150)."""
    total = nwalkers * ndraws
    return 1 if total <= MAX_STORED_DRAWS or ndraws <= 1 else math.ceil(total / MAX_STORED_DRAWS)


def harmonic_labels(N: int) -> list[str]:
    """Labels of the harmonic layout [a0, a1..aN, a1*..aN*] (bwuq.data.signals): DC, a1..aN, b1..bN."""
    return ["DC"] + [f"a{k}" for k in range(1, N + 1)] + [f"b{k}" for k in range(1, N + 1)]


def manifest_labels(files, manifest=None) -> list[str]:
    """Each test's file as written in its manifest (relative to the manifest's folder, e.g.
    "t01.csv"). ``files`` are the Experiment's (the manifest's folder joined with the
    entry, relative to where the command ran or absolute). The manifest is ``manifest``
    when given (the run's settings hold it under the CLI), else the first isolator.toml up
    from the files' common folder whose [[tests]] list every one of them; without one, each
    file's path relative to the files' common folder. Labels are unique (the manifest lists
    no file twice)."""
    import os
    import tomllib

    from ..data.records import MANIFEST
    files = [str(f) for f in files]
    if not files:
        return []
    real = [os.path.realpath(f) for f in files]

    def entries(path):
        """{real path: entry as written} of a manifest, {} if it cannot be read."""
        try:
            raw = tomllib.loads(Path(path).read_bytes().decode("utf-8-sig"))
            tests = raw.get("tests", [])
            return {os.path.realpath(Path(path).parent / t["file"]): str(t["file"]) for t in tests
                    if isinstance(t, dict) and isinstance(t.get("file"), str)}
        except (OSError, ValueError, TypeError, UnicodeDecodeError):
            return {}

    if manifest is not None:
        m = Path(manifest)
        found = entries(m / MANIFEST if m.is_dir() else m)
        if all(f in found for f in real):
            return [found[f] for f in real]
    try:
        common = Path(os.path.commonpath([os.path.dirname(os.path.abspath(f)) for f in files]))
    except ValueError:  # on different drives
        return files
    for folder in (common, *common.parents):
        cand = folder / MANIFEST
        if cand.is_file():
            found = entries(cand)
            if all(f in found for f in real):
                return [found[f] for f in real]
    return [os.path.relpath(os.path.abspath(f), common) for f in files]


class Evaluations:
    """A log-posterior's :meth:`~LogPosterior.batch` and :meth:`~LogPosterior.evaluate_offsets`
    with each row evaluated once: the rows :meth:`batch` saw are remembered, so that draws
    stored in a backend (a Laplace approximation's) are not simulated again for the
    DataTree (:func:`build_datatree`'s ``evaluations``).

    Examples
    --------
    >>> class Counted:  # a log-posterior that counts its evaluations
    ...     calls = 0
    ...     def batch_evaluated(self, t):
    ...         self.calls += 1
    ...         return -np.sum(t ** 2, axis=1), (t[:, :, None], None, t[:, :0], t[:, :0])
    ...     def evaluate_offsets(self, t, predict=True):
    ...         return self.batch_evaluated(t)[1]
    >>> lp, t = Counted(), np.ones((3, 2))
    >>> ev = Evaluations(lp)
    >>> ev.batch(t).tolist(), ev.evaluate_offsets(t)[0].shape, lp.calls  # the second call simulates nothing
    ([-2.0, -2.0, -2.0], (3, 2, 1), 1)
    """

    def __init__(self, logpost: LogPosterior):
        self.logpost, self.seen = logpost, {}

    def batch(self, thetas) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        lp, ev = self.logpost.batch_evaluated(thetas)
        for i, t in enumerate(thetas):
            self.seen[t.tobytes()] = tuple(None if a is None else a[i] for a in ev)
        return lp

    def evaluate_offsets(self, thetas, predict: bool = True):
        rows = [self.seen.get(t.tobytes()) for t in np.atleast_2d(thetas)]
        if not rows or any(r is None for r in rows):
            return self.logpost.evaluate_offsets(thetas, predict)
        ll, pred, mean, sd = (None if rows[0][i] is None else np.array([r[i] for r in rows]) for i in range(4))
        return ll, pred if predict else None, mean, sd


def build_datatree(logpost: LogPosterior, backend, settings: Settings, extra: dict, pointwise: bool = True,
                   evaluations: Evaluations | None = None):
    """ArviZ DataTree: posterior, sample_stats, log_likelihood, posterior_predictive,
    observed_data, constant_data.

    Draws: those after the discard (:func:`draws`), every k-th stored (k from
    :func:`stored_thinning`; chain.h5 keeps them all); the ``draw`` coordinate is the step
    of the chain each one was taken at (discard + k i); k is constant_data ``thin`` and the
    attribute ``thin``.

    ``log_likelihood``: one variable named as the observed output (F under displacement
    control, x under force control): the full normal log-density (constants included) of
    each residual entry under that draw's variances (LogPosterior.evaluate), dims (chain,
    draw, test, harmonic) for the harmonic residuals; (chain, draw, test) for the
    time-domain residual (one entry per raw sample, of different lengths per test: summed
    over each test's samples, so that az.loo leaves out a whole test). For the equation
    residual the entries are harmonics of the determining function D(t), not of the output:
    its ELPD is not comparable with the output residual's (az.compare needs one residual).

    ``posterior_predictive`` (output residual only): the same name and dims as in
    observed_data, each draw's simulated output harmonics plus a draw of the noise
    N(0, c_k v_j) (the likelihood's), from numpy's default_rng([seed, 2]) of the sampler's
    seed (its attributes ``seed`` and ``seed_sequence``). Left out for the time-domain
    residual (its likelihood is on the raw samples, not the harmonic vectors
    observed_data holds) and the equation residual (its likelihood is not on the output).

    ``observed_data`` holds the observed output alone (what the likelihood is of, named as
    in log_likelihood and posterior_predictive: ArviZ's PPC plots take every observed
    variable); the input harmonics (x under displacement control, F under force control)
    and the variances of both (x_var, F_var) are in ``constant_data``.

    Coordinates: ``test`` the file of each test as written in the manifest
    (:func:`manifest_labels`), ``harmonic`` DC, a1..aN, b1..bN (:func:`harmonic_labels`).

    ``pointwise`` False leaves out log_likelihood and posterior_predictive (a held-out fold's
    posterior, read for its draws alone), unless per-test offsets integrated out of the
    likelihood need the evaluation for their draws. ``evaluations``: the draws' evaluations
    where the backend's were remembered (:class:`Evaluations`).
    """
    import arviz as az
    discard, chain, lp, tau = draws(backend)
    total_draws = chain.shape[1]
    thin = stored_thinning(chain.shape[0], total_draws)
    chain, lp = chain[:, ::thin], lp[:, ::thin]
    exp = logpost.exp
    post = {name: chain[:, :, i] for i, name in enumerate(logpost.all_names)}
    k = len(logpost.names)
    flat = chain[:, :, :k].reshape(-1, k)
    p = np.array([logpost.coords.to_p(q) for q in flat])
    shape = chain.shape[:2]
    spec = get_model(logpost.coords.model)
    for name in _not_sampled(logpost):  # beta and gamma under Bouc-Wen's formulas 2 and normalised
        post[name] = p[:, spec.parameter_names.index(name)].reshape(shape)
    for name, value in logpost.coords.fixed:  # held (--fix): constant, so every reader finds it
        post[name] = np.full(shape, float(value))
    for name, v in get_model(logpost.coords.model).derived_values(p[:, : logpost.n_model]).items():
        post[name] = v.reshape(shape)  # z_m for Bouc-Wen (eq. 6)
    if logpost.discrepancy:
        post["delta"] = np.exp(post["log_delta"])
    accepted = backend.accepted / max(backend.iteration, 1)
    out = logpost.output_name
    inp = "F" if out == "x" else "x"
    y_obs, _ = exp.output()
    thetas = chain.reshape(-1, chain.shape[2])
    ll = pred = None
    if pointwise or logpost.marginal:
        ll, pred, off_mean, off_sd = (evaluations or logpost).evaluate_offsets(
            thetas, predict=pointwise and logpost.kind == "output")
    if logpost.marginal:  # integrated out of the likelihood: drawn from their conditionals given each draw
        rng = np.random.default_rng([settings.seed, 3])
        for i, j in enumerate(logpost.offset_tests):
            post[f"F0[{j}]"] = (off_mean[:, i] + off_sd[:, i] * rng.standard_normal(off_sd.shape[0])).reshape(shape)
    data = {
        "posterior": post,
        "sample_stats": {"lp": lp, "acceptance_fraction": np.broadcast_to(accepted[:, None], shape).copy()},
        "observed_data": {out: y_obs},
        "constant_data": {
            inp: exp.F if out == "x" else exp.x, "x_var": exp.x_var, "F_var": exp.F_var,
            "omega": exp.omega, "amplitude": exp.amplitude, "force_amplitude": exp.force_amplitude,
            "n_periods": exp.n_periods, "seed": np.array(settings.seed), "discard": np.array(discard),
            "thin": np.array(thin), "chain_draws": np.array(total_draws),
            "steps": np.array(backend.iteration), "nwalkers": np.array(settings.nwalkers),
            "tau": tau, "known_noise": logpost.known.astype(int), "noise_s2": logpost.s2,
            "output_amplitude": output_amplitude(exp), "discrepancy_scale": logpost.d,
            "noise_sample_sd": exp.output_noise_sd(),
        },
    }
    attrs = {}
    if pointwise:
        # float64: a harmonic no draw moves (a symmetric loop's mean force) differs between draws in the last digits
        # only, and ArviZ's Pareto fit (az.loo) refuses a tail of equal values, which float32 made of them
        data["log_likelihood"] = {out: ll.reshape(*shape, *ll.shape[1:]).astype(np.float64)}
        attrs["log_likelihood"] = {"residual": logpost.kind, "observed": out,
                                   "entries": "harmonics of the output residual" if logpost.kind == "output" else
                                   ("harmonics of the determining function D(t)" if logpost.kind == "equation" else
                                    "raw samples, summed per test")}
    if pred is not None:
        rng = np.random.default_rng([settings.seed, 2])
        pp = pred + logpost.noise_draw(thetas, rng)
        data["posterior_predictive"] = {out: pp.reshape(*shape, *pp.shape[1:]).astype(np.float32)}
        attrs["posterior_predictive"] = {"seed": int(settings.seed), "seed_sequence": "numpy default_rng([seed, 2])",
                                         "noise": "N(0, c_k v_j) of the likelihood"}
    lm = get_model(logpost.coords.model).params(logpost.coords.to_p(logpost.lm_theta)[: logpost.n_model])
    shape = misfit_shape(exp, lm, logpost.lm_offsets) if lm.model == DEFAULT else None  # the time domain: Bouc-Wen's
    if shape is not None:
        data["constant_data"]["misfit_quantiles"] = shape
        data["constant_data"]["misfit_probability"] = SHAPE_PROBS
    th = ["test", "harmonic"]
    dims = {"x": th, "F": th, "x_var": th, "F_var": th, "omega": ["test"], "amplitude": ["test"],
            "force_amplitude": ["test"], "n_periods": ["test"], "known_noise": ["test"], "noise_s2": ["test"],
            "output_amplitude": ["test"], "discrepancy_scale": ["test"], "noise_sample_sd": ["test"],
            "misfit_quantiles": ["probability"], "misfit_probability": ["probability"], "tau": ["coordinate"]}
    tests = manifest_labels(exp.files, extra.get("manifest")) if exp.files else [f"test {j + 1}" for j in range(exp.M)]
    coords = {"test": tests,
              "harmonic": harmonic_labels(exp.N), "coordinate": list(logpost.all_names),
              "chain": np.arange(chain.shape[0]), "draw": discard + thin * np.arange(chain.shape[1])}
    dt = az.from_dict(data, dims=dims, coords=coords, attrs=attrs)
    dt.attrs.update({"bwuq_settings": json.dumps(extra, sort_keys=True), "seed": settings.seed, "thin": thin,
                     "discard": discard})
    return dt


def _not_sampled(logpost: LogPosterior) -> list[str]:
    """The model's identified parameters that are neither sampled nor held (Bouc-Wen's beta and
    gamma under formulas 2 and normalised): the posterior stores them, derived from the draws."""
    c = logpost.coords
    held = dict(c.fixed)
    return [k for k in get_model(c.model).identified(c.viscous, c.offset) if k not in logpost.names and k not in held]


def summarize(dt, logpost: LogPosterior, backend, settings: Settings, extra: dict):
    """The summary.json dictionary, with diagnostics and warnings. Every statistic (R-hat,
    ESS, means, intervals, correlations) is of the draws stored in ``dt`` (thinned, see
    :func:`stored_thinning`: diagnostics ``thin``, ``stored_draws``); the autocorrelation
    times, acceptance and steps are of the whole chain in ``backend``."""
    import arviz as az
    post = dt["posterior"]
    names = [n for n in logpost.names] + _not_sampled(logpost) + (["delta"] if logpost.discrepancy else [])
    walker_rhat = az.rhat(dt)  # over the walkers as chains: about 1 + 1 / (2 n), n a walker's ESS (stats.nested_rhat)
    ess_b = az.ess(dt, method="bulk")
    ess_t = az.ess(dt, method="tail")
    hdi = az.hdi(dt, prob=0.9)

    def stats(name):
        v = np.asarray(post[name]).ravel()
        v = v[np.isfinite(v)]
        lo, hi = (float(x) for x in np.asarray(hdi["posterior"][name] if "posterior" in hdi else hdi[name]))
        return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)), "median": float(np.median(v)),
                "hdi_90": [lo, hi], "r_hat": _nested(post, name), "r_hat_walkers": _f(walker_rhat, name),
                "ess_bulk": _f(ess_b, name), "ess_tail": _f(ess_t, name)}

    params = {n: stats(n) for n in names}
    flat = np.column_stack([np.asarray(post[n]).ravel() for n in logpost.names])
    corr = np.corrcoef(flat, rowvar=False)
    tau = autocorr_time(backend)
    n = backend.iteration
    acc = backend.accepted / max(n, 1)
    r_all = np.array([v["r_hat"] for v in params.values()], dtype=float)
    r_max = float(np.max(r_all)) if np.all(np.isfinite(r_all)) else math.nan
    warn = []
    tau_max = float(np.max(tau)) if np.all(np.isfinite(tau)) else math.nan
    if not math.isfinite(tau_max):
        warn.append(f"chain of {n} steps is too short to estimate its autocorrelation time (null in "
                    f"summary.json): run longer")
    elif n < TAU_MULTIPLE * tau_max:
        warn.append(f"chain of {n} steps is shorter than {TAU_MULTIPLE} autocorrelation times "
                    f"({TAU_MULTIPLE} x {tau_max:.1f} = {TAU_MULTIPLE * tau_max:.0f})")
    if not math.isfinite(r_max):
        warn.append("R-hat cannot be estimated from this chain (null in summary.json): run longer")
    elif r_max > RHAT_MAX:
        warn.append(f"R-hat {r_max:.3f} > {RHAT_MAX}: the walkers disagree, run longer")
    warn += stuck_warnings(logpost, params)
    cd = dt["constant_data"]
    thin = int(cd["thin"]) if "thin" in cd else 1
    stored = int(np.prod([post.sizes[d] for d in ("chain", "draw")]))
    diag = {"steps": int(n), "walkers": settings.nwalkers, "discard": int(cd["discard"]),
            "thin": thin, "stored_draws": stored,
            "stored_draws_note": (f"posterior.nc keeps one draw in {thin} after the discard ({stored} in all; "
                                  f"chain.h5 keeps every step); R-hat, ESS, means and intervals here are of the "
                                  f"stored draws"),
            "acceptance_fraction": {"mean": float(acc.mean()), "min": float(acc.min())},
            "autocorr_time": {name: float(t) for name, t in zip(logpost.all_names, tau)},
            "steps_per_tau": n / tau_max, "r_hat_max": float(r_max),
            "r_hat_note": (f"nested R-hat, the walkers in {SUPERCHAINS} superchains (walker i in i mod "
                           f"{SUPERCHAINS}); r_hat_walkers: ArviZ's over the walkers as chains"),
            "ess_bulk_min": float(min(v["ess_bulk"] for v in params.values())),
            "ess_tail_min": float(min(v["ess_tail"] for v in params.values())), "warnings": warn,
            "moves": {name: weight for name, weight in MOVES}}
    derived = {d.name: derived_stats(np.asarray(post[d.name]).ravel())
               for d in get_model(logpost.coords.model).derived if d.name in post}
    offsets = {f"F0[{j}]": stats(f"F0[{j}]") for j in logpost.offset_tests if f"F0[{j}]" in post}
    return json_safe({"parameters": params, "offsets": offsets,
                       "correlation": {"names": list(logpost.names), "matrix": corr.tolist()},
                       "derived": derived, "diagnostics": diag, "settings": extra})


def derived_stats(v) -> dict:
    """Mean, sd, median, 90 % shortest interval of a derived quantity's draws, and the
    fraction of them that is finite (z_m is infinite where beta + gamma <= 0)."""
    fin = v[np.isfinite(v)]
    return {"mean": float(fin.mean()), "sd": float(fin.std(ddof=1)), "median": float(np.median(fin)),
            "hdi_90": shortest_interval(fin, 0.9), "finite_fraction": float(fin.size / max(v.size, 1))}


STUCK = 1e-8  # a coordinate whose posterior sd is below this part of its prior's scale has not moved


def start_warnings(logpost: LogPosterior, lm_coords) -> list[str]:
    """A warning for each coordinate whose LM optimum lies outside its prior: the walkers
    start clipped into the prior's support, and the posterior there is the prior's edge."""
    out = []
    for name, v in zip(logpost.names, lm_coords):
        pr = logpost.priors[name]
        if not math.isfinite(pr.logpdf(float(v))):
            out.append(f"the LM optimum {name} = {float(v):.6g} lies outside its prior {pr}: the walkers start "
                       f"at its edge, and the posterior of {name} will be the prior's, not the data's")
    return out


def stuck_warnings(logpost: LogPosterior, params: dict) -> list[str]:
    """A warning for each coordinate that did not move (sd below STUCK x its prior's scale)."""
    out = []
    for name in logpost.names:
        pr, sd = logpost.priors[name], params.get(name, {}).get("sd")
        scale = (pr.b - pr.a) if pr.kind == "uniform" else (pr.b if pr.kind == "normal" else
                                                            abs(params[name]["mean"]) * pr.b)
        if sd is not None and math.isfinite(sd) and sd <= STUCK * scale:
            out.append(f"{name} did not move (posterior sd {sd:.3g} against a prior of scale {scale:.3g}): stuck at "
                       f"a prior bound or a degenerate likelihood; its ESS and R-hat mean nothing")
    return out


def _nested(post, name) -> float:
    """The nested R-hat of a posterior variable's draws (chain, draw), NaN where one is not finite."""
    v = np.asarray(post[name], dtype=float)
    return nested_rhat(v) if np.all(np.isfinite(v)) else math.nan


def _f(ds, name):
    try:
        return float(np.asarray(ds[name] if name in ds else ds["posterior"][name]))
    except (KeyError, TypeError):
        return math.nan
