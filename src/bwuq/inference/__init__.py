"""The residuals (equation, output, time domain) behind one Evaluator interface, the
Levenberg-Marquardt identification, the lack of fit, the posterior and its sampler."""
