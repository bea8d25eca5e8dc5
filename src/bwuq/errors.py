"""Exceptions raised by bwuq. The CLI turns each into one line and exit code 2."""


class BwuqError(Exception):
    """Base class of every error bwuq raises on purpose.

    The command line turns each into one line and exit code 2; catching it catches every
    error bwuq raises on purpose (:class:`RecordError`, :class:`ModelError`, ...), and no other.

    See Also
    --------
    RecordError : A manifest or record file is unusable.
    ModelError : Parameters or settings that define no valid model or identification.

    Examples
    --------
    >>> import bwuq
    >>> issubclass(bwuq.RecordError, bwuq.BwuqError), issubclass(bwuq.ModelError, bwuq.BwuqError)
    (True, True)
    >>> try:
    ...     bwuq.BoucWen(0.1, 1.0, 0.5, 0.5, n=-1.0)
    ... except bwuq.BwuqError as e:
    ...     print(type(e).__name__, e)
    ModelError exponent n = -1.0 must be positive
    """


class RecordError(BwuqError, ValueError):
    """A manifest or record file is unusable; ``str()`` names the file and the problem.

    It is also a ValueError. The file and the problem are kept apart as the attributes
    ``path`` (a string) and ``problem``.

    Parameters
    ----------
    path : str or os.PathLike
        The unusable file (or folder); kept as the string ``self.path``.
    problem : str
        What is wrong with it, in words; kept as ``self.problem``.

    See Also
    --------
    BwuqError : The base class of every error bwuq raises on purpose.
    RecordWarning : A record usable only in part, or not at all.
    bwuq.load : Load an isolator's records (raises this on unusable ones).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import bwuq
    >>> missing = Path(tempfile.mkdtemp()) / "isolator.toml"
    >>> try:
    ...     bwuq.load(missing)
    ... except bwuq.RecordError as e:
    ...     print(e.problem, e.path == str(missing), str(e) == f"{missing}: manifest missing")
    manifest missing True True
    >>> isinstance(bwuq.RecordError("a.csv", "empty"), ValueError)
    True
    """

    def __init__(self, path, problem):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ModelError(BwuqError, ValueError):
    """Parameters or settings that do not define a valid Bouc-Wen model or identification.

    It is also a ValueError; ``str()`` says which value is wrong and why.

    See Also
    --------
    BwuqError : The base class of every error bwuq raises on purpose.
    bwuq.BoucWen : The Bouc-Wen parameters (raises this on invalid ones).

    Examples
    --------
    >>> import bwuq
    >>> try:
    ...     bwuq.BoucWen(0.1, -1.0, 0.5, 0.5, 1.5).to_formula2()
    ... except bwuq.ModelError as e:
    ...     print(e, isinstance(e, ValueError))
    formula 2 needs alpha > 0 True
    """


class RecordWarning(UserWarning):
    """A record that is usable only in part, or not at all (left out): the CLI prints it.

    bwuq issues it while reading records (:func:`bwuq.load`), for example for a record not
    periodic enough for the harmonic residuals; it is a UserWarning, which the ``warnings``
    filters can silence or turn into an error.

    See Also
    --------
    RecordError : A manifest or record file is unusable (an error, not a warning).
    bwuq.load : Load an isolator's records (warns with this).

    Examples
    --------
    >>> import warnings
    >>> from bwuq.errors import RecordWarning
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always", RecordWarning)
    ...     warnings.warn(RecordWarning("t1.csv: not periodic enough: left out"))
    >>> [type(w.message).__name__ for w in caught], issubclass(RecordWarning, UserWarning)
    (['RecordWarning'], True)
    """
