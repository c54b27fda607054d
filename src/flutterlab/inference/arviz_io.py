"""ESS and R-hat of sampler chains from ArviZ (rank-normalised bulk ESS and R-hat, Vehtari et al. 2021).

arviz is imported here only (the engine's other modules do not need it); the ``posterior.nc`` file
of an identification is written by :mod:`flutterlab.identify.netcdf`, which uses these.
"""

from __future__ import annotations

import numpy as np

__all__ = ["chains_array", "ess", "rhat"]


def chains_array(samples, d):
    x = np.asarray(samples, dtype=float)
    if x.ndim == 1:
        x = x[None, :, None]
    elif x.ndim == 2:
        x = x[None, :, :]
    return x


def ess(chains) -> np.ndarray:
    """Bulk ESS per parameter by ArviZ; ``chains`` is ``(n,)``, ``(n, d)`` or ``(n_chains, n, d)``."""
    import arviz as az

    x = chains_array(chains, None)
    return np.array([float(az.ess(x[:, :, j], method="bulk")) for j in range(x.shape[2])])


def rhat(chains) -> np.ndarray:
    """Rank-normalised split R-hat per parameter by ArviZ (needs ``(n_chains, n, d)``)."""
    import arviz as az

    x = chains_array(chains, None)
    return np.array([float(az.rhat(x[:, :, j], method="rank")) for j in range(x.shape[2])])
