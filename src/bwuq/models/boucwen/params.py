"""The Bouc-Wen model: parameters, conversions and constrained variants.

Restoring force (paper eq. 3, with an optional viscous term c and force offset F0)::

    r = F0 + b x + c xdot + z
    zdot = alpha xdot - beta |xdot| z |z|^(n-1) - gamma xdot |z|^n
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...errors import ModelError
from .. import DEFAULT

NAMES = ("b", "alpha", "beta", "gamma", "n")
ALL_NAMES = NAMES + ("c", "F0")  # the order of the kernels' parameter vector p
FORMULAS = {1: "formula 1 (eq. 3)", 2: "formula 2 (eqs. 24-25)",
            3: "normalised (z_m, sigma = beta / (beta + gamma); Ikhouane and Rodellar)"}
FORMULA_NAMES = {"1": 1, "2": 2, "normalised": 3}  # as the command line spells them
N_RANGE = (0.05, 50.0)  # exponents outside are runaways (identify) and outside the default prior
SYMBOLS = {"alpha": "α", "beta": "β", "gamma": "γ", "beta1": "β₁", "gamma1": "γ₁", "sigma": "σ", "delta": "δ",
           "F0": "F₀", "z_m": "z_m", "xi_eq": "ξ_eq"}  # how tables and figures write the parameters


def symbol(name: str) -> str:
    """A parameter's symbol (Greek letters as such; other names unchanged)."""
    return SYMBOLS.get(name, name)


from ...choices import CONSTRAINTS  # noqa: E402 - one source, re-exported


def z_max(alpha, beta, gamma, n):
    """z_m of eq. (6), [alpha / (beta + gamma)]^(1/n), for scalars or arrays; inf where the
    loop does not soften (beta + gamma <= 0, alpha <= 0 or n <= 0). The one place it is computed."""
    a, s, n = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float) + np.asarray(gamma, dtype=float), \
        np.asarray(n, dtype=float)
    ok = (s > 0) & (a > 0) & (n > 0)
    with np.errstate(all="ignore"):
        out = np.where(ok, (np.where(ok, a, 1.0) / np.where(ok, s, 1.0)) ** (1.0 / np.where(ok, n, 1.0)), np.inf)
    return float(out) if out.ndim == 0 else out


def formula2_scale(alpha, n):
    """alpha^(1-n): beta = beta1 alpha^(1-n), gamma = gamma1 alpha^(1-n), eqs. (24)-(25); NaN for
    alpha <= 0. The one place the map is written."""
    a = np.asarray(alpha, dtype=float)
    with np.errstate(all="ignore"):
        out = np.where(a > 0, np.where(a > 0, a, 1.0) ** (1.0 - np.asarray(n, dtype=float)), np.nan)
    return float(out) if out.ndim == 0 else out


@dataclasses.dataclass(frozen=True)
class BoucWen:
    """Five Bouc-Wen parameters (eq. 3), an optional viscous coefficient c and force offset F0.

    The restoring force is ``r = F0 + b x + c xdot + z`` with
    ``zdot = alpha xdot - beta |xdot| z |z|^(n-1) - gamma xdot |z|^n``. The values are frozen
    and kept as floats; one that is not finite, or an exponent n <= 0, raises
    :class:`bwuq.ModelError`.

    Parameters
    ----------
    b : float
        Stiffness of the linear part b x.
    alpha : float
        Gain of the hysteretic variable z on the velocity.
    beta : float
        Weight of the term ``beta |xdot| z |z|^(n-1)``.
    gamma : float
        Weight of the term ``gamma xdot |z|^n``.
    n : float
        Exponent of the hysteresis, > 0.
    c : float, default 0.0
        Viscous coefficient of the term c xdot.
    F0 : float, default 0.0
        Force offset.

    See Also
    --------
    bwuq.identify : The LM estimate of these parameters from an experiment.
    bwuq.simulate : A synthetic isolator from these parameters.

    Examples
    --------
    >>> import bwuq
    >>> q = bwuq.BoucWen(0.1, 1.0, 0.5, 0.5, 1.5)  # set 1 of the paper
    >>> q.n, q.c, q.F0
    (1.5, 0.0, 0.0)
    >>> q.to_array().shape  # (b, alpha, beta, gamma, n, c, F0): the kernels' vector
    (7,)
    """

    b: float
    alpha: float
    beta: float
    gamma: float
    n: float
    c: float = 0.0
    F0: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ModelError(f"parameter {f.name} = {v} is not finite")
            object.__setattr__(self, f.name, float(v))
        if self.n <= 0:
            raise ModelError(f"exponent n = {self.n} must be positive")

    model = DEFAULT  # the registered class (bwuq.models) these are the parameters of

    # --- array form used by the kernels: (b, alpha, beta, gamma, n, c, F0)
    def to_array(self) -> np.ndarray:
        return np.array([getattr(self, k) for k in ALL_NAMES])

    @classmethod
    def from_array(cls, p) -> "BoucWen":
        """From (b, alpha, beta, gamma, n[, c[, F0]]); entries past F0 (nuisance) are ignored.

        The inverse of :meth:`to_array`, the kernels' parameter vector; c and F0 are 0 when
        ``p`` stops before them.

        Parameters
        ----------
        p : array_like
            The values (b, alpha, beta, gamma, n[, c[, F0[, ...]]]), at least five.

        Returns
        -------
        BoucWen
            The parameters.

        See Also
        --------
        BoucWen.as_dict : The parameters by name.

        Examples
        --------
        >>> from bwuq.models.boucwen import BoucWen
        >>> BoucWen.from_array([0.1, 1.0, 0.5, 0.5, 1.5])
        BoucWen(b=0.1, alpha=1.0, beta=0.5, gamma=0.5, n=1.5, c=0.0, F0=0.0)
        >>> BoucWen.from_array([0.1, 1.0, 0.5, 0.5, 1.5, 0.02, 0.05, 9.0]).F0  # 9.0, past F0, ignored
        0.05
        """
        p = [float(v) for v in p[: len(ALL_NAMES)]]
        return cls(*p[:5], c=p[5] if len(p) > 5 else 0.0, F0=p[6] if len(p) > 6 else 0.0)

    def replace(self, **named) -> "BoucWen":
        """A copy with some values changed (as :meth:`bwuq.models.base.Params.replace`).

        The original stays as it was (the parameters are frozen); the new values are checked as
        the constructor checks them.

        Parameters
        ----------
        **named : float
            New values by parameter name (b, alpha, beta, gamma, n, c, F0).

        Returns
        -------
        BoucWen
            The copy.

        See Also
        --------
        BoucWen.from_array : The parameters from the kernels' vector.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> q = SET1.replace(gamma=0.2, c=0.02)
        >>> (q.gamma, q.c), (SET1.gamma, SET1.c)
        ((0.2, 0.02), (0.5, 0.0))
        """
        return dataclasses.replace(self, **named)

    def as_dict(self, viscous: bool | None = None, offset: bool | None = None) -> dict:
        """The parameters by name; c and F0 when asked for (default: when non-zero).

        The five Bouc-Wen parameters always come first, in the order b, alpha, beta, gamma, n.

        Parameters
        ----------
        viscous : bool or None, default None
            Whether to include c; None: when c is non-zero.
        offset : bool or None, default None
            Whether to include F0; None: when F0 is non-zero.

        Returns
        -------
        dict
            The values (floats) by parameter name.

        See Also
        --------
        BoucWen.replace : A copy with some values changed.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> SET1.as_dict()
        {'b': 0.1, 'alpha': 1.0, 'beta': 0.5, 'gamma': 0.5, 'n': 1.5}
        >>> list(SET1.replace(F0=0.05).as_dict(viscous=True))
        ['b', 'alpha', 'beta', 'gamma', 'n', 'c', 'F0']
        """
        keys = NAMES + (("c",) if (self.c != 0.0 if viscous is None else viscous) else ())
        keys += ("F0",) if (self.F0 != 0.0 if offset is None else offset) else ()
        return {k: getattr(self, k) for k in keys}

    @property
    def z_m(self) -> float:
        """Extreme value of z for softening loops, eq. (6): [alpha / (beta + gamma)]^(1/n).

        It is inf where the loop does not soften (beta + gamma <= 0 or alpha <= 0).

        See Also
        --------
        BoucWen.to_normalised : The parameters in the normalised form, with z_m.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> SET1.z_m, SET1.replace(gamma=-0.5).z_m
        (1.0, inf)
        """
        return z_max(self.alpha, self.beta, self.gamma, self.n)

    # --- eq. (1)-(2): six-parameter form
    @classmethod
    def from_six(cls, mu, K, alpha_bar, beta_bar, gamma_bar, n, c=0.0, F0=0.0) -> "BoucWen":
        """Map (mu, K, alpha_bar, beta_bar, gamma_bar, n) of eq. (1) to eq. (3) by eq. (2).

        With s = (1 - mu) K: b = mu K, alpha = alpha_bar s, beta = beta_bar s^(1-n) and
        gamma = gamma_bar s^(1-n); s <= 0 raises :class:`bwuq.ModelError`.

        Parameters
        ----------
        mu : float
            Ratio of the post-yield to the initial stiffness.
        K : float
            Initial stiffness.
        alpha_bar : float
            The alpha of eq. (1).
        beta_bar : float
            The beta of eq. (1).
        gamma_bar : float
            The gamma of eq. (1).
        n : float
            Exponent of the hysteresis, > 0.
        c : float, default 0.0
            Viscous coefficient.
        F0 : float, default 0.0
            Force offset.

        Returns
        -------
        BoucWen
            The parameters of eq. (3).

        See Also
        --------
        BoucWen.to_formula2 : The parameters in formula 2.

        Examples
        --------
        >>> from bwuq.models.boucwen import BoucWen
        >>> BoucWen.from_six(0.5, 2.0, 1.0, 0.5, 0.5, 1.5)  # s = 1
        BoucWen(b=1.0, alpha=1.0, beta=0.5, gamma=0.5, n=1.5, c=0.0, F0=0.0)
        """
        s = (1.0 - mu) * K
        if s <= 0:
            raise ModelError(f"(1 - mu) K = {s} must be positive")
        return cls(mu * K, alpha_bar * s, beta_bar * s ** (1 - n), gamma_bar * s ** (1 - n), n, c, F0)

    # --- eqs. (24)-(25): formula 2, r = b x + alpha z1
    def to_formula2(self) -> tuple[float, float, float, float, float]:
        """(b, alpha, beta1, gamma1, n) with beta1 = beta alpha^(n-1), gamma1 = gamma alpha^(n-1).

        Formula 2 (eqs. 24-25) writes r = b x + alpha z1; it needs alpha > 0 (otherwise
        :class:`bwuq.ModelError`). ``BoucWen.from_formula2`` maps back.

        Returns
        -------
        tuple of float
            (b, alpha, beta1, gamma1, n).

        See Also
        --------
        BoucWen.to_normalised : The parameters in the normalised form.

        Examples
        --------
        >>> from bwuq.models.boucwen import BoucWen
        >>> BoucWen(0.1, 2.0, 0.5, 0.5, 2.0).to_formula2()  # alpha^(n-1) = 2
        (0.1, 2.0, 1.0, 1.0, 2.0)
        """
        if self.alpha <= 0:
            raise ModelError("formula 2 needs alpha > 0")
        s = 1.0 / formula2_scale(self.alpha, self.n)
        return (self.b, self.alpha, self.beta * s, self.gamma * s, self.n)

    @classmethod
    def from_formula2(cls, b, alpha, beta1, gamma1, n, c=0.0, F0=0.0) -> "BoucWen":
        if alpha <= 0:
            raise ModelError("formula 2 needs alpha > 0")
        s = formula2_scale(alpha, n)
        return cls(b, alpha, beta1 * s, gamma1 * s, n, c, F0)

    # --- the normalised form (Ikhouane and Rodellar): z_m of eq. (6) and sigma = beta / (beta + gamma)
    def to_normalised(self) -> tuple[float, float, float, float, float]:
        """The parameters in the normalised form (b, alpha, z_m, sigma, n).

        (b, alpha, z_m, sigma, n): beta + gamma = alpha / z_m^n fixes the scale that beta and
        gamma otherwise share (their near-redundancy), sigma the loop's shape on unloading.
        It needs a softening loop, alpha > 0, beta > 0 and beta + gamma > 0 (otherwise
        :class:`bwuq.ModelError`); ``BoucWen.from_normalised`` maps back.

        Returns
        -------
        tuple of float
            (b, alpha, z_m, sigma, n), sigma = beta / (beta + gamma).

        See Also
        --------
        BoucWen.z_m : Extreme value of z, eq. (6).
        BoucWen.to_formula2 : The parameters in formula 2.

        Examples
        --------
        >>> from bwuq.models.boucwen import SET1
        >>> SET1.to_normalised()
        (0.1, 1.0, 1.0, 0.5, 1.5)
        """
        s = self.beta + self.gamma
        if not (s > 0 and self.alpha > 0 and self.beta > 0):
            raise ModelError("the normalised form needs alpha > 0, beta > 0 and beta + gamma > 0 (a softening loop)")
        return (self.b, self.alpha, self.z_m, self.beta / s, self.n)

    @classmethod
    def from_normalised(cls, b, alpha, z_m, sigma, n, c=0.0, F0=0.0) -> "BoucWen":
        if not (alpha > 0 and z_m > 0):
            raise ModelError("the normalised form needs alpha > 0 and z_m > 0")
        s = alpha / z_m ** n
        return cls(b, alpha, sigma * s, (1.0 - sigma) * s, n, c, F0)

    def satisfies(self, constraint: str) -> bool:
        check = {
            "none": True,
            "beta>gamma": self.beta > self.gamma,
            "beta=gamma": self.beta == self.gamma,
            "beta<gamma": self.beta < self.gamma,
            "no-gamma": self.gamma == 0.0,
        }
        if constraint not in check:
            raise ModelError(f"unknown constraint {constraint!r}; choose from {', '.join(CONSTRAINTS)}")
        return check[constraint]


# Paper's parameter sets (Section 3.2) and the wire-cable isolator (Table 5, w = A^-1/2).
SET1 = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5)
SET2 = BoucWen(0.1, 1.0, 0.8, 0.2, 1.5)
WIRE_CABLE = BoucWen(6.674, 38.017, 8.780, 1.423, 0.594)
