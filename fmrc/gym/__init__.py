"""Gymnasium environments of the fmrc domains, on the same pure cores as a session over the bus
(optional extra ``gym``): ``fmrc/IntegratorChains-v0`` (``chains.IntegratorChainsEnv``) and
``fmrc/DubinsTraffic-v0`` (``dubins.DubinsTrafficEnv``).  Importing this package registers them
(gymnasium 1.x loads no plugin entry points), and gymnasium's ``module:id`` form imports it:
``gymnasium.make("fmrc.gym:fmrc/DubinsTraffic-v0")``.  Observations and rewards: docs/gym.md.
"""

from __future__ import annotations

ENVS = {
    "fmrc/IntegratorChains-v0": "fmrc.gym.chains:IntegratorChainsEnv",
    "fmrc/DubinsTraffic-v0": "fmrc.gym.dubins:DubinsTrafficEnv",
}


def register() -> None:
    """Register every environment with gymnasium (again is harmless)."""
    import gymnasium

    for env_id, entry_point in ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry_point, disable_env_checker=False)


register()
