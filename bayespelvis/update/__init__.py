"""Model updating (Section 3.3): fit the physical parameters to measured FRFs.

The path through the subpackage follows the data:

* :mod:`~bayespelvis.update.kernel` -- fast FRFs and analytic Jacobian on a fixed grid;
* :mod:`~bayespelvis.update.cost` -- Eq. 6-7 as a residual vector (versions A and B, scaling, bounds);
* :mod:`~bayespelvis.update.local` -- one trust-region fit (``scipy.optimize.least_squares``);
* :mod:`~bayespelvis.update.paper` -- the paper's procedure (random multistart, screening, acceptance);
* :mod:`~bayespelvis.update.equation_error` -- the linear force-balance start;
* :mod:`~bayespelvis.update.search` -- the global search and :func:`~bayespelvis.update.search.fit`;
* :mod:`~bayespelvis.update.landscape` -- one-parameter sweeps (Fig. 12) and the origin of the local minima;
* :mod:`~bayespelvis.update.evaluation` -- updated parameters against the truth, in modal space (Figs. 10-11).

Like the rest of the numerical core it imports NumPy and SciPy only.
"""
