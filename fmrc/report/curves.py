"""Curves over problem size, as SVG: integrator chains' decision time against n·m, Dubins traffic's
scores against the number of e-agents and the road network's size (the scorer's own curves)."""

from __future__ import annotations

from pathlib import Path
from statistics import median


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams["svg.hashsalt"] = "fmrc-report"  # the same data gives the same file
    return plt


def _save(fig, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, format="svg", metadata={"Date": None})


def decision_time_curve(series: dict[str, list[list[float]]], out: Path) -> Path:
    """Every decided trial (n·m, decision time) per controller, and the median per n·m as a line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (name, points) in enumerate(sorted(series.items())):
        colour = f"C{k % 10}"
        ax.scatter([p[0] for p in points], [max(p[1], 1e-4) for p in points], s=14, alpha=0.6, color=colour)
        sizes = sorted({p[0] for p in points})
        meds = [median(max(p[1], 1e-4) for p in points if p[0] == s) for s in sizes]
        ax.plot(sizes, meds, "-o", ms=3, color=colour, label=f"{name} (median)")
    ax.set_yscale("log")
    ax.set_xlabel("problem size n·m (output dimensions × integrators)")
    ax.set_ylabel("decision time (s)")
    ax.set_title("integrator chains: decision time against problem size")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    _save(fig, out)
    plt.close(fig)
    return out


def traffic_curves(series: dict[str, dict], by_agents: Path, by_size: Path) -> tuple[Path, Path]:
    """Mean 2016 and weighted scores per controller against #e-agents and against road size
    (``series``: controller -> the scorer's ``curves``)."""
    plt = _pyplot()

    def size(key: str) -> int:
        rows, _, cols = key.partition("x")
        return int(rows) * int(cols)

    for out, curve, xlabel, order in ((by_agents, "e_agents", "number of e-agents", int),
                                      (by_size, "road_size", "road network (rows × cols intersections)", size)):
        fig, axs = plt.subplots(1, 2, figsize=(9, 3.6))
        keys = sorted({k for s in series.values() for k in s[curve]}, key=order)
        for k, (name, s) in enumerate(sorted(series.items())):
            xs = [x for x in keys if x in s[curve]]
            for ax, score in zip(axs, ("score_2016", "score_weighted")):
                ax.plot([keys.index(x) for x in xs], [s[curve][x][score] for x in xs], "-o", ms=4,
                        color=f"C{k % 10}", label=name)
        for ax, what in zip(axs, ("2016 rule", "weighted criteria")):
            ax.set_xticks(range(len(keys)), keys)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"mean score per trial ({what})")
            ax.grid(True, alpha=0.3)
        axs[0].legend(fontsize=7)
        fig.suptitle(f"Dubins traffic: scores against the {xlabel.split(' (')[0]}", fontsize=10)
        _save(fig, out)
        plt.close(fig)
    return by_agents, by_size
