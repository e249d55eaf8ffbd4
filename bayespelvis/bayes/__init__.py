"""Bayesian inference for the pelvis model.

``likelihood``, ``priors`` and ``posterior`` form the numerical core (NumPy and
SciPy only); ``sampler`` drives emcee (checkpoints through emcee's HDFBackend);
``diagnostics`` and ``results`` use ArviZ for R-hat, ESS and the netCDF DataTree.
"""
