"""bwuq in a notebook or a script: load -> identify -> print -> sample -> summary -> predict -> report.

    python examples/quickstart.py [FOLDER]    # FOLDER: an isolator folder (default: a synthetic one)
"""
import sys
import tempfile

import bwuq
from bwuq.data.records import read_record

folder = sys.argv[1] if len(sys.argv) > 1 else bwuq.simulate(tempfile.mkdtemp() + "/iso", eps=0.02, seed=1)
exp = bwuq.load(folder, harmonics=5)                      # records conditioned, in the harmonic layout
fit = bwuq.identify(exp)                                  # LM from the paper's starts and the loops' geometry
print(fit)                                                # the fit report
post = bwuq.sample(exp, fit, steps=600, seed=0, progress=False)   # emcee, in memory
print(post.summary())                                     # ArviZ summary, 90 % HDI
t, x, F = read_record(exp.files[0])
pred = bwuq.predict(post, t, x, measured=F)               # from rest along the first record
print(f"NRMSE {pred.nrmse():.4f}")
print(bwuq.report(exp, fit, post, tempfile.mkdtemp())[0])  # report.html
