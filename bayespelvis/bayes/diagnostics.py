"""Convergence diagnostics of MCMC draws: rank-normalised split R-hat, bulk and tail ESS (ArviZ).

Chains are the walkers of all ensembles; the nested R-hat of Margossian et al.
(ArviZ ``rhat_nested``) with one superchain per ensemble is reported as well,
as a direct measure of agreement between the independent ensembles.
"""

from __future__ import annotations

from dataclasses import dataclass

import arviz_stats
import numpy as np
from numpy.typing import NDArray

__all__ = ["Diagnostics", "diagnose"]


@dataclass(frozen=True)
class Diagnostics:
    """Per-parameter convergence diagnostics.

    Attributes
    ----------
    names : tuple of str
    rhat, rhat_nested, ess_bulk, ess_tail : (n,) ndarray
    tau : (n,) ndarray, steps
    burn, thin : int
    n_chains, n_draws : int
    """

    names: tuple[str, ...]
    rhat: NDArray[np.float64]
    rhat_nested: NDArray[np.float64]
    ess_bulk: NDArray[np.float64]
    ess_tail: NDArray[np.float64]
    tau: NDArray[np.float64]
    burn: int
    thin: int
    n_chains: int
    n_draws: int

    @property
    def max_rhat(self) -> float:
        """Largest R-hat over the parameters."""
        return float(np.max(self.rhat))

    @property
    def max_rhat_between(self) -> float:
        """Largest nested R-hat (ensembles as superchains): the convergence criterion between ensembles."""
        return float(np.max(self.rhat_nested))

    @property
    def min_ess_bulk(self) -> float:
        """Smallest bulk ESS."""
        return float(np.min(self.ess_bulk))

    @property
    def min_ess_tail(self) -> float:
        """Smallest tail ESS."""
        return float(np.min(self.ess_tail))

    def table(self) -> list[dict[str, float | str]]:
        """One row per parameter."""
        return [
            {
                "parameter": n,
                "r_hat": float(self.rhat[i]),
                "r_hat_nested": float(self.rhat_nested[i]),
                "ess_bulk": float(self.ess_bulk[i]),
                "ess_tail": float(self.ess_tail[i]),
                "tau": float(self.tau[i]),
            }
            for i, n in enumerate(self.names)
        ]


def diagnose(
    draws: NDArray[np.float64],
    ensemble: NDArray[np.int_],
    names: tuple[str, ...],
    tau: NDArray[np.float64] | None = None,
    burn: int = 0,
    thin: int = 1,
) -> Diagnostics:
    """Diagnostics of draws (n_chains, n_draws, n) with the ensemble of each chain."""
    n_chains, n_draws, n = draws.shape
    if n_draws < 4:
        nan = np.full(n, np.nan)
        return Diagnostics(
            names,
            np.full(n, np.inf),
            nan,
            np.zeros(n),
            np.zeros(n),
            np.full(n, np.inf) if tau is None else tau,
            burn,
            thin,
            n_chains,
            n_draws,
        )
    rhat = np.asarray(arviz_stats.rhat(draws, chain_axis=0, draw_axis=1))
    ess_bulk = np.asarray(arviz_stats.ess(draws, chain_axis=0, draw_axis=1, method="bulk"))
    ess_tail = np.asarray(arviz_stats.ess(draws, chain_axis=0, draw_axis=1, method="tail", prob=0.05))
    if len(np.unique(ensemble)) > 1:
        nested = np.asarray(arviz_stats.rhat_nested(draws, superchain_ids=list(ensemble), chain_axis=0, draw_axis=1))
    else:
        nested = np.full(n, np.nan)
    return Diagnostics(
        names=names,
        rhat=rhat,
        rhat_nested=nested,
        ess_bulk=ess_bulk,
        ess_tail=ess_tail,
        tau=np.full(n, np.nan) if tau is None else np.asarray(tau),
        burn=burn,
        thin=thin,
        n_chains=n_chains,
        n_draws=n_draws,
    )
