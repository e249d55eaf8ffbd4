"""Missing physics: locate where a recording and its model disagree, name what the model leaves out, model it.

The path of a diagnosis (composed by :mod:`bayespelvis.workflows.diagnose`):

* :mod:`~bayespelvis.diagnose.consistency` -- a model-free test: the left null space
  of the output map holds combinations of the recording that are pure noise for
  any ``M, C, K``; it separates measurement-chain errors from structural physics
  and gives the noise level when the file has none;
* :mod:`~bayespelvis.diagnose.baseline` -- the baseline fit as a linear problem in
  whitened coordinates (residuals, Jacobian, projection);
* :mod:`~bayespelvis.diagnose.detect` -- the omnibus misfit test, calibrated by a
  parametric bootstrap of Eq. 8 noise;
* :mod:`~bayespelvis.diagnose.localize` -- the residual map over channel x band with
  false-discovery control;
* :mod:`~bayespelvis.diagnose.candidates` -- the library of candidate physics, each a
  model-file fragment with a physical prior;
* :mod:`~bayespelvis.diagnose.screen` -- score (Lagrange-multiplier) tests of every
  candidate at the baseline fit, family-wise calibrated, and their collinearity;
* :mod:`~bayespelvis.diagnose.select` -- refit of the leading candidates, Laplace
  evidence, the verdict (a candidate, ``"none"`` or ``"unexplained"``).

The core imports NumPy, SciPy and the package's model, FRF, update and Bayes layers only.
"""
