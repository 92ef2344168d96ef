"""GHHO-DWA path planning for indoor AGVs on occupancy grids, vectorised in JAX.

``ghho_jax.evaluate`` (:mod:`ghho_jax.api`) is the batched-evaluation entry point; planners are
in :mod:`ghho_jax.planning`, maps in :mod:`ghho_jax.maps`, scenarios in
:mod:`ghho_jax.scenarios`."""


def __getattr__(name):          # lazy: importing the package does not import JAX
    if name in ("evaluate", "Evaluation"):
        from ghho_jax import api

        return getattr(api, name)
    raise AttributeError(name)
