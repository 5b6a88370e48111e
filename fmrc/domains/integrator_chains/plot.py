"""Pictures of a trial: the output in every 3-D (2-D, 1-D) subspace with goals and
obstacles drawn, as section 9.3 asks for inspection, and time series of state and input."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np

from .instance import ProblemInstance
from .polytope import Polytope


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only: no display is needed or wanted
    import matplotlib.pyplot as plt

    return plt


def projected_box(poly: Polytope, axes: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray] | None:
    """Bounds of the polytope on the chosen axes: exact for boxes, an LP bounding box otherwise."""
    bounds = poly.box_bounds()
    if bounds is not None:
        lo, hi = bounds
        return lo[list(axes)], hi[list(axes)]
    from scipy.optimize import linprog

    lo, hi = [], []
    for j in axes:
        c = np.zeros(poly.dim)
        c[j] = 1.0
        rmin = linprog(c, A_ub=poly.H, b_ub=poly.K, bounds=[(None, None)] * poly.dim, method="highs")
        rmax = linprog(-c, A_ub=poly.H, b_ub=poly.K, bounds=[(None, None)] * poly.dim, method="highs")
        if rmin.status != 0 or rmax.status != 0:
            return None
        lo.append(rmin.fun)
        hi.append(-rmax.fun)
    return np.array(lo), np.array(hi)


def trajectory_figures(inst: ProblemInstance, rows: np.ndarray, out: Path, axes: list[int] | None = None) -> list[Path]:
    """One PNG per 3-D (or 2-D, 1-D) subspace of the output; returns the files written."""
    plt = _pyplot()
    n = inst.n
    Y = rows[:, 2 + n: 2 + 2 * n]
    y0 = inst.Xinit[:n]
    Y = np.vstack([y0, Y])
    t = np.concatenate([[0.0], rows[:, 0] + rows[:, 1] * 1e-9 - (rows[0, 0] + rows[0, 1] * 1e-9) + inst.period])
    dims = min(3, n) if axes is None else len(axes)
    subspaces = [tuple(axes)] if axes is not None else list(combinations(range(n), dims))
    files = []
    for sub in subspaces:
        fig = plt.figure(figsize=(7, 6))
        path = out if len(subspaces) == 1 else out.with_name(f"{out.stem}-y{'-'.join(map(str, sub))}{out.suffix}")
        if len(sub) == 1:
            ax = fig.add_subplot(111)
            for regions, colour in ((inst.goals, "tab:green"), (inst.obstacles, "tab:red")):
                for r in regions:
                    b = projected_box(r.poly, sub)
                    if b is not None:
                        ax.axhspan(b[0][0], b[1][0], color=colour, alpha=0.25)
                        ax.text(t[-1], b[1][0], r.label, fontsize=7, ha="right", va="top")
            ax.plot(t, Y[:, sub[0]], "b-", lw=1)
            ax.plot(t[0], Y[0, sub[0]], "b*")
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"y{sub[0]}")
        elif len(sub) == 2:
            from matplotlib.patches import Rectangle

            ax = fig.add_subplot(111)
            for regions, colour in ((inst.goals, "tab:green"), (inst.obstacles, "tab:red")):
                for r in regions:
                    b = projected_box(r.poly, sub)
                    if b is not None:
                        ax.add_patch(Rectangle(b[0], *(b[1] - b[0]), color=colour, alpha=0.3))
                        ax.text(*b[0], r.label, fontsize=7)
            ax.plot(Y[:, sub[0]], Y[:, sub[1]], "b-", lw=1)
            ax.plot(Y[0, sub[0]], Y[0, sub[1]], "b*", ms=10)
            ax.set_xlabel(f"y{sub[0]}")
            ax.set_ylabel(f"y{sub[1]}")
            ax.set_aspect("equal", adjustable="datalim")
        else:
            ax = fig.add_subplot(111, projection="3d")
            for regions, colour in ((inst.goals, "tab:green"), (inst.obstacles, "tab:red")):
                for r in regions:
                    b = projected_box(r.poly, sub)
                    if b is not None:
                        _wire_box(ax, b[0], b[1], colour)
                        ax.text(*b[1], r.label, fontsize=7)
            ax.plot(Y[:, sub[0]], Y[:, sub[1]], Y[:, sub[2]], "b-", lw=1)
            ax.scatter(*Y[0, list(sub)], color="b", marker="*", s=80)
            ax.set_xlabel(f"y{sub[0]}")
            ax.set_ylabel(f"y{sub[1]}")
            ax.set_zlabel(f"y{sub[2]}")
        ax.set_title(f"output (n={n}, m={inst.m}); goals green, obstacles red")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files


def _wire_box(ax, lo: np.ndarray, hi: np.ndarray, colour: str) -> None:
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for i, j in combinations(range(8), 2):
        if np.sum(corners[i] != corners[j]) == 1:
            ax.plot(*zip(corners[i], corners[j]), color=colour, lw=0.8)


def timeseries_figure(inst: ProblemInstance, rows: np.ndarray, out: Path, states: list[int],
                      inputs: list[int]) -> Path:
    """Selected state components (x index) and input components (u index) against time."""
    plt = _pyplot()
    n = inst.n
    t = rows[:, 0] + rows[:, 1] * 1e-9
    t = t - t[0]
    panels = [("state", states, 2 + n), ("input", inputs, 2)]
    panels = [p for p in panels if p[1]]
    fig, axs = plt.subplots(len(panels), 1, figsize=(8, 3.2 * len(panels)), squeeze=False)
    for ax, (title, idx, offset) in zip(axs[:, 0], panels):
        for i in idx:
            ax.plot(t, rows[:, offset + i], lw=1, label=f"{title[0]}[{i}]")
        ax.set_title(title)
        ax.set_xlabel("time since the first step (s)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
