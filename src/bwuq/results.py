"""Result objects that read well: :class:`Posterior` (the Fit is bwuq.inference.fitting.Fit)."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .errors import RecordError

__all__ = ["Posterior", "summary_text", "netcdf_bytes"]

COMPRESSED = ("log_likelihood", "posterior_predictive")  # the big groups: a value per draw, test and harmonic


def netcdf_bytes(dt) -> bytes:
    """The DataTree as netCDF-4 bytes, its per-entry groups zlib-compressed."""
    enc = {f"/{g}": {v: {"zlib": True, "complevel": 4} for v in dt[g].data_vars} for g in COMPRESSED if g in dt.children}
    return bytes(dt.to_netcdf(engine="h5netcdf", encoding=enc))


def summary_text(summary: dict) -> str:
    """The posterior's table: mean, sd, median, 90 % HDI, R-hat and ESS per parameter, then
    the chain's length, acceptance and convergence."""
    def f(v, spec):  # null: a diagnostic the chain is too short to estimate
        return "-" if v is None else format(v, spec)

    rows = [f"{'parameter':<10}{'mean':>12}{'sd':>11}{'median':>12}{'90% HDI':>26}{'R-hat':>8}{'ESS':>8}"]
    for k, v in summary["parameters"].items():
        lo, hi = v["hdi_90"]
        rows.append(f"{k:<10}{v['mean']:>12.5g}{v['sd']:>11.3g}{v['median']:>12.5g}"
                    f"{f'[{lo:.4g}, {hi:.4g}]':>26}{f(v['r_hat'], '.3f'):>8}{f(v['ess_bulk'], '.0f'):>8}")
    d = summary["diagnostics"]
    rows.append(f"{d['steps']} steps x {d['walkers']} walkers ({f(d['steps_per_tau'], '.0f')} autocorrelation "
                f"times), acceptance {d['acceptance_fraction']['mean']:.2f}, "
                f"max nested R-hat {f(d['r_hat_max'], '.3f')}")
    return "\n".join(rows)


class Posterior:
    """A sampled posterior, its summary and the LM fit it started from.

    A sampled posterior: the ArviZ DataTree (``posterior``, ``sample_stats``,
    ``log_likelihood``, ``posterior_predictive``, ``observed_data``, ``constant_data``; at
    most sampling.MAX_STORED_DRAWS draws), the summary (the dict of summary.json) and the LM
    fit it started from. ``str()`` is the summary's table, ``repr()`` each parameter's median +/- sd.

    Parameters
    ----------
    datatree : xarray.DataTree
        The ArviZ DataTree of the draws; kept as ``self.datatree``.
    summary : dict
        The summary (the dict of summary.json: parameters, diagnostics, settings, engineering, ...);
        kept as ``self.summary_dict``.
    fit : Fit or None, default None
        The LM fit the sampling started from (None: one loaded from a folder); kept as ``self.fit``.

    See Also
    --------
    bwuq.sample : Sample the posterior (returns a Posterior).
    bwuq.predict : The response from rest along another record, from the draws.
    bwuq.Fit : The LM fit it started from.

    Examples
    --------
    >>> import tempfile
    >>> import bwuq
    >>> tmp = tempfile.TemporaryDirectory()
    >>> iso = bwuq.simulate(tmp.name, amplitudes=(2.0, 4.0), n_periods=2, samples_per_period=64, eps=0.01)
    >>> exp = bwuq.load(iso, harmonics=3, samples=64)
    >>> post = bwuq.sample(exp, bwuq.identify(exp), method="laplace", draws=40, progress=False)
    >>> post.names[:5], post.fit is not None  # by default in the normalised form (set 1 softens)
    (['b', 'alpha', 'z_m', 'sigma', 'n'], True)
    >>> sorted(post.datatree.children)[:3], repr(post).startswith("<Posterior")
    (['constant_data', 'log_likelihood', 'observed_data'], True)
    >>> tmp.cleanup()
    """

    def __init__(self, datatree, summary: dict, fit=None):
        self.datatree = datatree
        self.summary_dict = summary
        self.fit = fit

    @property
    def names(self) -> list[str]:
        return list(self.summary_dict["parameters"])

    @property
    def engineering(self) -> dict | None:
        """Engineering quantities of every test: K_eff, EDC, xi_eq, Qd and Kd.

        K_eff, EDC, xi_eq, Qd and Kd of every test: the posterior median, 90 % HDI and
        predictive band beside the value measured from the record (bwuq.response.engineering).
        None where the posterior was sampled without them (``bwuq.sample(..., engineering=False)``).

        See Also
        --------
        Posterior.engineering_table : The same quantities as a pandas DataFrame.
        bwuq.sample : Its ``engineering`` chooses whether they are computed.

        Examples
        --------
        >>> import tempfile
        >>> import bwuq
        >>> tmp = tempfile.TemporaryDirectory()
        >>> iso = bwuq.simulate(tmp.name, amplitudes=(2.0, 4.0), n_periods=2, samples_per_period=64, eps=0.01)
        >>> exp = bwuq.load(iso, harmonics=3, samples=64)
        >>> post = bwuq.sample(exp, bwuq.identify(exp), method="laplace", draws=40, progress=False,
        ...                    pointwise=False)
        >>> test = post.engineering["tests"][0]
        >>> [q for q, v in test.items() if isinstance(v, dict)]
        ['K_eff', 'EDC', 'xi_eq', 'Qd', 'Kd']
        >>> {"median", "hdi_90", "predictive_90", "measured"} <= set(test["K_eff"])
        True
        >>> tmp.cleanup()
        """
        return self.summary_dict.get("engineering")

    def engineering_table(self):
        """The engineering quantities as a pandas DataFrame, a row per test and quantity.

        The rows of :attr:`engineering`: each test's file, amplitude and frequency, the quantity, the
        posterior median, 90 % HDI and predictive band and the value measured from the record. Empty
        where the posterior has no engineering quantities.

        Returns
        -------
        pandas.DataFrame
            Columns file, amplitude, frequency, quantity, median, hdi_low, hdi_high, predictive_low,
            predictive_high and measured.

        See Also
        --------
        Posterior.engineering : The same quantities as a dict.
        Posterior.summary : ArviZ's summary of the parameters.

        Examples
        --------
        >>> import tempfile
        >>> import bwuq
        >>> tmp = tempfile.TemporaryDirectory()
        >>> iso = bwuq.simulate(tmp.name, amplitudes=(2.0, 4.0), n_periods=2, samples_per_period=64, eps=0.01)
        >>> exp = bwuq.load(iso, harmonics=3, samples=64)
        >>> post = bwuq.sample(exp, bwuq.identify(exp), method="laplace", draws=40, progress=False,
        ...                    pointwise=False)
        >>> table = post.engineering_table()
        >>> len(table) == 5 * len(exp.files), list(table.columns[:4])
        (True, ['file', 'amplitude', 'frequency', 'quantity'])
        >>> tmp.cleanup()
        """
        import pandas as pd
        rows = [{"file": t["file"], "amplitude": t["amplitude"], "frequency": t["frequency"], "quantity": q,
                 "median": v["median"], "hdi_low": v["hdi_90"][0], "hdi_high": v["hdi_90"][1],
                 "predictive_low": v["predictive_90"][0], "predictive_high": v["predictive_90"][1],
                 "measured": v["measured"]}
                for t in (self.engineering or {}).get("tests", []) for q, v in t.items() if isinstance(v, dict)]
        return pd.DataFrame(rows)

    def summary(self):
        """Return ArviZ's summary of the posterior.

        ArviZ's summary (a pandas DataFrame) with 90 % HDI.

        Returns
        -------
        pandas.DataFrame
            A row per parameter (:attr:`names`): mean, sd, the 90 % HDI's bounds, R-hat, ESS and so on.

        See Also
        --------
        Posterior.draws : Draws of every parameter.
        Posterior.engineering_table : The engineering quantities as a DataFrame.

        Examples
        --------
        >>> import xarray as xr
        >>> rng = np.random.default_rng(0)
        >>> draws = {"b": rng.normal(0.1, 0.01, (2, 50)), "n": rng.normal(1.5, 0.1, (2, 50))}  # 2 chains x 50
        >>> ds = xr.Dataset({k: (("chain", "draw"), v) for k, v in draws.items()})
        >>> post = Posterior(xr.DataTree.from_dict({"posterior": ds}), {"parameters": {"b": {}, "n": {}}})
        >>> df = post.summary()
        >>> list(df.index), {"mean", "sd", "hdi90_lb", "hdi90_ub", "r_hat"} <= set(df.columns)
        (['b', 'n'], True)
        """
        import arviz as az
        return az.summary(self.datatree, var_names=self.names, ci_prob=0.9, ci_kind="hdi")

    def draws(self, n: int, seed: int = 0) -> dict[str, np.ndarray]:
        """``n`` draws of every parameter (without replacement, chosen with ``seed``).

        The same draws of each parameter (so their joint distribution is kept), in the order stored;
        all of them where there are fewer than ``n``.

        Parameters
        ----------
        n : int
            How many draws to take.
        seed : int, default 0
            The seed of the choice.

        Returns
        -------
        dict of str to numpy.ndarray
            {name: the ``n`` draws of that parameter}.

        See Also
        --------
        Posterior.summary : ArviZ's summary of the draws.
        bwuq.predict : The response predicted from the draws.

        Examples
        --------
        >>> import xarray as xr
        >>> rng = np.random.default_rng(0)
        >>> draws = {"b": rng.normal(0.1, 0.01, (2, 50)), "n": rng.normal(1.5, 0.1, (2, 50))}  # 2 chains x 50
        >>> ds = xr.Dataset({k: (("chain", "draw"), v) for k, v in draws.items()})
        >>> post = Posterior(xr.DataTree.from_dict({"posterior": ds}), {"parameters": {"b": {}, "n": {}}})
        >>> d = post.draws(7, seed=2)
        >>> sorted(d), d["n"].shape
        (['b', 'n'], (7,))
        >>> post.draws(500)["b"].shape  # fewer stored than asked: all of them
        (100,)
        """
        post = self.datatree["posterior"].to_dataset()
        flat = {k: np.asarray(post[k]).reshape(-1) for k in self.names if k in post}
        total = next(iter(flat.values())).size
        idx = np.sort(np.random.default_rng(seed).choice(total, size=min(n, total), replace=False))
        return {k: v[idx] for k, v in flat.items()}

    def __str__(self) -> str:
        return summary_text(self.summary_dict)

    def __repr__(self) -> str:
        p = self.summary_dict["parameters"]
        body = ", ".join(f"{k}={v['median']:.4g}±{v['sd']:.2g}" for k, v in p.items())
        return f"<Posterior {self.summary_dict['diagnostics']['steps']} steps: {body}>"

    def _repr_html_(self) -> str:
        e = html.escape
        rows = "".join(f"<tr><td>{e(k)}</td><td>{v['median']:.5g}</td><td>{v['sd']:.3g}</td>"
                       f"<td>[{v['hdi_90'][0]:.4g}, {v['hdi_90'][1]:.4g}]</td>"
                       f"<td>{'-' if v['r_hat'] is None else format(v['r_hat'], '.3f')}</td></tr>"
                       for k, v in self.summary_dict["parameters"].items())
        d = self.summary_dict["diagnostics"]
        warn = "".join(f"<li>{e(w)}</li>" for w in d.get("warnings", []))
        return (f"<table><tr><th>parameter</th><th>median</th><th>sd</th><th>90 % HDI</th><th>R-hat</th></tr>"
                f"{rows}</table><p>{d['steps']} steps x {d['walkers']} walkers</p>"
                + (f"<ul>{warn}</ul>" if warn else ""))

    def save(self, folder) -> Path:
        """Save the posterior into a folder.

        posterior.nc, summary.json (and identify.json of the fit) into ``folder``, atomically.
        The folder is made where it does not exist.

        Parameters
        ----------
        folder : str or os.PathLike
            The folder to write into.

        Returns
        -------
        pathlib.Path
            The folder.

        See Also
        --------
        Posterior.load : Read a saved posterior back.
        bwuq.report : Write the report of a fit and its posterior.

        Examples
        --------
        >>> import tempfile
        >>> import xarray as xr
        >>> ds = xr.Dataset({"b": (("chain", "draw"), np.random.default_rng(0).normal(0.1, 0.01, (2, 50)))})
        >>> post = Posterior(xr.DataTree.from_dict({"posterior": ds}), {"parameters": {"b": {}}})
        >>> tmp = tempfile.TemporaryDirectory()
        >>> folder = post.save(Path(tmp.name) / "posterior")  # made here; without a fit, no identify.json
        >>> sorted(f.name for f in folder.iterdir())
        ['posterior.nc', 'summary.json']
        >>> tmp.cleanup()
        """
        from .outputs import write_bytes_atomic, write_json
        folder = Path(folder)
        write_bytes_atomic(folder / "posterior.nc", netcdf_bytes(self.datatree))
        write_json(folder / "summary.json", self.summary_dict)
        if self.fit:
            write_json(folder / "identify.json", self.fit_json())
        return folder

    def fit_json(self) -> dict:
        """The LM fit's JSON (identify.json), with the run's manifest, isolator and files.

        :meth:`bwuq.Fit.to_json` of :attr:`fit`, its settings joined by the manifest, isolator and files
        that the posterior's settings record; what :meth:`save` writes as identify.json.

        Returns
        -------
        dict
            The identify JSON, as :meth:`bwuq.Fit.from_json` reads it.

        See Also
        --------
        bwuq.Fit.from_json : Read a Fit back from this JSON.
        Posterior.save : Write it (as identify.json) beside the posterior.

        Examples
        --------
        >>> import tempfile
        >>> import bwuq
        >>> tmp = tempfile.TemporaryDirectory()
        >>> iso = bwuq.simulate(tmp.name, amplitudes=(2.0, 4.0), n_periods=2, samples_per_period=64, eps=0.01)
        >>> exp = bwuq.load(iso, harmonics=3, samples=64)
        >>> post = bwuq.sample(exp, bwuq.identify(exp), method="laplace", draws=40, progress=False,
        ...                    engineering=False, pointwise=False)
        >>> data = post.fit_json()
        >>> data["model"], bwuq.Fit.from_json(data).params == post.fit.params
        ('boucwen', True)
        >>> tmp.cleanup()
        """
        data = self.fit.to_json()
        st = self.summary_dict.get("settings", {})
        data["settings"] = {**data["settings"], **{k: st[k] for k in ("manifest", "isolator", "files") if k in st}}
        return data

    @classmethod
    def load(cls, folder) -> "Posterior":
        """A posterior saved by :meth:`save` or written by ``bwuq sample``.

        Reads posterior.nc, summary.json and identify.json of ``folder``, checked; the Posterior has
        no :attr:`fit` (None).

        Parameters
        ----------
        folder : str or os.PathLike
            The folder :meth:`save` or ``bwuq sample`` wrote.

        Returns
        -------
        Posterior
            The posterior, its ``fit`` None.

        Raises
        ------
        RecordError
            Where a file is missing or malformed, or summary.json is not a bwuq posterior's.

        See Also
        --------
        Posterior.save : Save a posterior into a folder.
        bwuq.sample : Sample a posterior (with ``out``: into a folder).

        Examples
        --------
        >>> import tempfile
        >>> import bwuq
        >>> tmp = tempfile.TemporaryDirectory()
        >>> iso = bwuq.simulate(tmp.name, amplitudes=(2.0, 4.0), n_periods=2, samples_per_period=64, eps=0.01)
        >>> exp = bwuq.load(iso, harmonics=3, samples=64)
        >>> post = bwuq.sample(exp, bwuq.identify(exp), method="laplace", draws=40, progress=False,
        ...                    engineering=False, pointwise=False)
        >>> back = bwuq.Posterior.load(post.save(tmp.name + "/posterior"))
        >>> back.names == post.names, back.fit is None
        (True, True)
        >>> tmp.cleanup()
        """
        from .reports.reporting import read_sample_folder
        summary, ident, dt = read_sample_folder(folder)
        if not isinstance(summary.get("diagnostics"), dict):
            raise RecordError(Path(folder) / "summary.json", "has no diagnostics: not a bwuq posterior summary")
        return cls(dt, summary, None)
