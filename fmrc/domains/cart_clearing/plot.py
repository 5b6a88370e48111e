"""PNG of a cart-clearing instance (matplotlib, Agg backend): the workspace from above (arm base,
the cart station, the bins) and each cart's grid with its objects' footprints, labelled with
their priority level and bin, coloured by priority.

`fmrc plot FILE -o OUT.png [-t N]`: FILE is an instance, an instances file (instance N) or a
results file (the instance of trial N).
"""

from __future__ import annotations

import json
from pathlib import Path

from ...config import ConfigError
from .geometry import cart_to_world, footprint_polygon
from .instance import InstancesFile, ProblemInstance

MAX_CARTS = 8  # carts drawn; the title says how many more there are


def load_instance(path: str | Path, index: int = 0) -> ProblemInstance:
    data = json.loads(Path(path).read_text())
    if isinstance(data, dict) and "trials" in data:
        trials = data["trials"]
        if not 0 <= index < len(trials):
            raise ConfigError(f"{path}: trial {index} is not among its {len(trials)} trials")
        return ProblemInstance.from_json(trials[index]["problem_instance"], f"{path}: trials[{index}]")
    if isinstance(data, dict) and "instances" in data:
        insts = InstancesFile.load(path).instances
        if not 0 <= index < len(insts):
            raise ConfigError(f"{path}: instance {index} is not among its {len(insts)} instances")
        return insts[index]
    return ProblemInstance.from_json(data, str(path))


def plot_instance(inst: ProblemInstance, out: str | Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    carts = inst.carts[:MAX_CARTS]
    n = 1 + len(carts)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    g = inst.cart
    levels = max([o.priority for c in inst.carts for o in c.objects] or [0]) + 1
    cmap = plt.get_cmap("viridis", max(levels, 2))

    ax = axes.flat[0]  # the workspace from above
    ax.plot([0], [0], "k^", ms=10, label=f"arm base ({inst.arm.model})")
    corners = [cart_to_world(g, p)[:2] for p in ((0, 0, 0), (g.rows * g.cell_size, 0, 0),
                                                 (g.rows * g.cell_size, g.cols * g.cell_size, 0),
                                                 (0, g.cols * g.cell_size, 0))]
    ax.add_patch(Polygon(corners, closed=True, fill=False, ec="tab:brown", lw=2, label="cart station"))
    for b in inst.bins:
        (cx, cy), (wx, wy) = b.position, b.size
        ax.add_patch(Rectangle((cx - wx / 2, cy - wy / 2), wx, wy, fill=False, ec="tab:blue", lw=2))
        ax.text(cx, cy, b.id, ha="center", va="center", color="tab:blue")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlim(min(-0.2, *(b.position[0] - b.size[0] for b in inst.bins)), max(0.9, *(p[0] + 0.1 for p in corners)))
    ax.set_ylim(min(-0.6, *(b.position[1] - b.size[1] for b in inst.bins)), max(0.6, *(b.position[1] + b.size[1]
                                                                                      for b in inst.bins)))
    ax.set_title(f"workspace: {inst.arrival.variant}, partner {inst.partner.strategy}, clearance {inst.clearance} m")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")

    s = g.cell_size
    for ax, cart in zip(axes.flat[1:], carts, strict=False):
        for r in range(g.rows):
            for c in range(g.cols):
                ax.add_patch(Rectangle((r * s, c * s), s, s, fill=False, ec="0.8", lw=0.5))
        for o in cart.objects:
            poly = footprint_polygon(o.cells, s)
            ax.add_patch(Polygon(poly, closed=True, fc=cmap(o.priority), ec="k", alpha=0.8))
            r, c = o.cells[0]
            ax.text((r + 0.5) * s, (c + 0.5) * s, f"p{o.priority}\n{o.bin}\n{o.height * 100:.0f}cm",
                    ha="center", va="center", fontsize=6, color="k",
                    bbox=dict(fc="w", alpha=0.6, lw=0, pad=1))
        ax.set_xlim(-0.1 * s, (g.rows + 0.1) * s)
        ax.set_ylim(-0.1 * s, (g.cols + 0.1) * s)
        ax.set_aspect("equal")
        ax.set_title(f"{cart.id}: {len(cart.objects)} objects, {g.rows}x{g.cols} cells of {s * 100:.0f} cm")
        ax.set_xlabel("cart x (rows)")
        ax.set_ylabel("cart y (columns)")
    more = len(inst.carts) - len(carts)
    fig.suptitle((title + " " if title else "") + (f"({more} more carts not drawn)" if more > 0 else ""))
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_file(path: str | Path, out: str | Path, index: int = 0) -> Path:
    return plot_instance(load_instance(path, index), out, title=Path(path).name)
