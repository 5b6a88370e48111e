"""The controller process: ``ChainsClient`` driving a ``ReferencePolicy`` over the bus
(``python -m fmrc.controllers.integrator_chains.reference [--speed S]``, started so by ``fmrc run``)."""

from __future__ import annotations

import sys

from fmrc.bus import Bus
from fmrc.controllers.integrator_chains import reference
from fmrc.controllers.integrator_chains.reference import SPEED, ReferencePolicy
from fmrc.domains.integrator_chains.client import ChainsClient
from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.oracle import decide as oracle_decide
from fmrc.launch import controller_main


def main(argv: list[str] | None = None) -> int:
    def add_args(p) -> None:
        p.add_argument("--speed", type=float, default=SPEED, help="fraction of U used by the nominal plan (0, 1]")

    def play(bus: Bus, args) -> int:
        if not 0 < args.speed <= 1:
            raise SystemExit("--speed must be in (0, 1]")
        oracle_decide(ProblemInstance.from_json(_WARMUP))  # imports and first-call costs before trial 1
        return ChainsClient(bus, ReferencePolicy(args.speed)).run(args.trials)

    return controller_main("controller", play, description=reference.__doc__.splitlines()[0], argv=argv,
                           add_args=add_args)


_WARMUP = {"version": 0, "Xinit": [0.0, 0.0], "period": 0.05,
           "goals": [{"label": "goal_0", "H": [[-1.0], [1.0]], "K": [-1.0, 2.0]}],
           "obstacles": [{"label": "obstacle_0", "H": [[-1.0], [1.0]], "K": [-3.0, 4.0]}],
           "Y": {"H": [[-1.0], [1.0]], "K": [10.0, 10.0]}, "U": {"H": [[-1.0], [1.0]], "K": [1.0, 1.0]}}

if __name__ == "__main__":
    sys.exit(main())
