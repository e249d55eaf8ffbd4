"""bayespelvis: structural-dynamics system identification with honest uncertainty.

The numerical core (``model``, ``frf``, ``modal``) depends on NumPy and SciPy
only; plotting (``plots``), file I/O (``io``) and the command line (``cli``)
sit on top of it and are not imported here.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.1.0"
