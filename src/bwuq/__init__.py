"""bwuq: Bouc-Wen identification of hysteretic isolators from vibration tests, with uncertainty.

    import bwuq
    exp = bwuq.load("isolator.toml")        # the records, conditioned, in the harmonic layout
    fit = bwuq.identify(exp)                # LM estimate; print(fit) is its report
    post = bwuq.sample(exp, fit)            # emcee posterior, in memory (out=DIR: on disk)
    post.summary()                          # ArviZ summary, 90 % HDI
    pred = bwuq.predict(post, t, x)         # response from rest along another record
    bwuq.report(exp, fit, post, "out")      # report.html, report.md

Names are imported on first use (PEP 562), so that ``bwuq --help`` stays fast.
"""

__version__ = "0.1.0"

__all__ = ["load", "identify", "sample", "predict", "report", "simulate", "compare",
           "BoucWen", "Experiment", "Fit", "Posterior", "Prior", "Prediction",
           "BwuqError", "RecordError", "ModelError", "IdentificationError", "__version__"]

_WHERE = {"compare": "pipeline", "load": "pipeline", "identify": "pipeline", "sample": "pipeline", "predict": "pipeline",
          "report": "pipeline", "simulate": "pipeline", "BoucWen": "models.boucwen", "Experiment": "data.experiment",
          "Fit": "inference.fitting", "Posterior": "results", "Prior": "inference.posterior",
          "Prediction": "response.prediction", "BwuqError": "errors", "RecordError": "errors", "ModelError": "errors",
          "IdentificationError": "inference.fitting"}


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f"module 'bwuq' has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
