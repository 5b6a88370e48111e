"""Seeded generation of cart-clearing instances from a trials configuration.

Every draw of a trial comes from one ``numpy.random.Generator`` seeded with the trial's seed,
so a (configuration, seed) pair always gives the same instance.  Carts are filled with random
polyominoes grown cell by cell from a random free cell (a 4-connected footprint by
construction) until the drawn fill fraction is covered; the rate variant's arrival times come
from a non-homogeneous Poisson process of rate lambda(t) = lambda0 (1 + A sin(2 pi t / T + phi))
sampled by thinning (Lewis and Shedler).
"""

from __future__ import annotations

import msgspec
import numpy as np

from .instance import (
    Arm,
    Arrival,
    Bin,
    Cart,
    CartGeometry,
    CartObject,
    Grasp,
    Mount,
    Partner,
    Perception,
    ProblemInstance,
    TrialsConfig,
)

# bins stand on these slots (world x, y), the first `number of bins` of them: within reach of
# both arms, clear of the cart (which is centred on CART_CENTRE)
BIN_SLOTS = ((0.25, 0.45), (0.25, -0.45), (-0.05, 0.5), (-0.05, -0.5))
BIN_SIZE, BIN_HEIGHT = (0.18, 0.18), 0.2
CART_CENTRE, CART_TOP = (0.56, 0.0), 0.25


def trial_seed(seed: int, number: int) -> int:
    """The integer seed of trial `number` of a run seeded with `seed` (recorded per trial)."""
    return int(np.random.SeedSequence([seed, number]).generate_state(1)[0])


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _integer(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    return int(rng.integers(bounds[0], bounds[1] + 1))


def polyomino(rng: np.random.Generator, free: set[tuple[int, int]], size: int) -> list[tuple[int, int]]:
    """A random 4-connected set of at most `size` cells of `free`, grown from a random one."""
    cells = [sorted(free)[int(rng.integers(len(free)))]]
    while len(cells) < size:
        frontier = sorted({(r + dr, c + dc) for r, c in cells for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))}
                          & free - set(cells))
        if not frontier:
            break
        cells.append(frontier[int(rng.integers(len(frontier)))])
    return cells


def fill_cart(rng: np.random.Generator, conf: TrialsConfig, rows: int, cols: int, cart_id: str,
              bins: list[str]) -> Cart:
    free = {(r, c) for r in range(rows) for c in range(cols)}
    target = round(_uniform(rng, conf.fill_bounds) * rows * cols)
    levels = _integer(rng, conf.priority_levels_bounds)
    objects: list[CartObject] = []
    covered = 0
    while covered < max(1, target) and free:
        cells = polyomino(rng, free, _integer(rng, conf.object_cells_bounds))
        free -= set(cells)
        covered += len(cells)
        objects.append(CartObject(
            id=f"{cart_id}.o{len(objects)}", cells=cells, height=round(_uniform(rng, conf.height_bounds), 4),
            mass=round(_uniform(rng, conf.mass_bounds), 3), priority=int(rng.integers(levels)),
            bin=bins[int(rng.integers(len(bins)))]))
    return Cart(id=cart_id, objects=objects)


def arrival_times(rng: np.random.Generator, n: int, rate_per_min: float, amplitude: float,
                  period: float) -> list[float]:
    """`n` arrival times (s) of the Poisson process of rate lambda0 (1 + A sin(2 pi t / T + phi))."""
    lam0, phase = rate_per_min / 60.0, float(rng.uniform(0, 2 * np.pi))
    lam_max = lam0 * (1 + amplitude)
    t, times = 0.0, []
    while len(times) < n:
        t += float(rng.exponential(1 / lam_max))
        if rng.uniform() * lam_max <= lam0 * (1 + amplitude * np.sin(2 * np.pi * t / period + phase)):
            times.append(round(t, 3))
    return times


def serving_bounds(carts: list[Cart], variant: str, times: list[float], travel: float, perception: float,
                   object_time: float) -> tuple[float, float]:
    """(time limit, dwell time) that a controller taking `object_time` s per object needs: carts served
    one after the other, each from when it is at the station (its travel after its appearance or the
    previous cart's done, whichever is later) until its last object is in its bin."""
    end, longest = 0.0, 0.0
    for k, cart in enumerate(carts):
        serve = perception + object_time * len(cart.objects)
        appears = times[k] if variant == "rate" else end
        end = max(appears, end) + travel + serve
        longest = max(longest, serve)
    return end, longest


def draw_instance(conf: TrialsConfig, seed: int) -> ProblemInstance:
    rng = np.random.default_rng(seed)
    rows, cols = _integer(rng, conf.rows_bounds), _integer(rng, conf.cols_bounds)
    cell = round(_uniform(rng, conf.cell_size_bounds), 4)
    geometry = CartGeometry(rows=rows, cols=cols, cell_size=cell, yaw=0.0,
                            origin=(CART_CENTRE[0] - rows * cell / 2, CART_CENTRE[1] - cols * cell / 2, CART_TOP))
    bins = [Bin(id=f"bin{k}", position=BIN_SLOTS[k], size=BIN_SIZE, height=BIN_HEIGHT)
            for k in range(_integer(rng, conf.bins_bounds))]
    carts = [fill_cart(rng, conf, rows, cols, f"cart{k}", [b.id for b in bins])
             for k in range(_integer(rng, conf.carts_bounds))]
    variant = conf.arrival_variants[int(rng.integers(len(conf.arrival_variants)))]
    times = (arrival_times(rng, len(carts), _uniform(rng, conf.rate_bounds), _uniform(rng, conf.rate_amplitude_bounds),
                           _uniform(rng, conf.rate_period_bounds)) if variant == "rate" else [])
    inst = ProblemInstance(
        period=conf.period,
        time_limit=round(_uniform(rng, conf.time_limit_bounds), 3),
        clearance=round(_uniform(rng, conf.clearance_bounds), 4),
        cart=geometry, carts=carts, bins=bins,
        arm=Arm(model=conf.arms[int(rng.integers(len(conf.arms)))]),
        mount=Mount(radius=round(_uniform(rng, conf.mount_radius_bounds), 4),
                    thickness=round(_uniform(rng, conf.mount_thickness_bounds), 4)),
        grasp=Grasp(failure_probability=round(_uniform(rng, conf.grasp_failure_bounds), 3),
                    max_attempts=_integer(rng, conf.grasp_max_attempts_bounds)),
        perception=Perception(delay=round(_uniform(rng, conf.perception_delay_bounds), 3),
                              noise=round(_uniform(rng, conf.perception_noise_bounds), 5)),
        bin_signal_delay=round(_uniform(rng, conf.bin_signal_delay_bounds), 3),
        arrival=Arrival(variant=variant, travel_time=round(_uniform(rng, conf.travel_time_bounds), 3),
                        dwell_time=None if variant == "on_done" else round(_uniform(rng, conf.dwell_time_bounds), 3),
                        queue_capacity=_integer(rng, conf.queue_capacity_bounds), times=times),
        partner=Partner(strategy=conf.partner_strategies[int(rng.integers(len(conf.partner_strategies)))],
                        max_occupation=round(_uniform(rng, conf.partner_max_occupation_bounds), 3)),
    )
    if conf.object_time == 0:
        return inst
    # no trial that no controller could finish (docs/cart_clearing.md, "Time limits")
    a = inst.arrival
    need, stay = serving_bounds(carts, variant, times, a.travel_time, inst.perception.delay, conf.object_time)
    return msgspec.structs.replace(
        inst, time_limit=min(3600.0, max(inst.time_limit, round(need, 3))),
        arrival=a if a.dwell_time is None else msgspec.structs.replace(a, dwell_time=max(a.dwell_time, round(stay, 3))))
