"""experiments/figures.py: drawing, for every report's figures: matplotlib without a display
(pyplot), figures saved as PNG and PDF without a creation date (save_figure), a map and a path in
3D (draw_map, draw_path, path_ztop), the seed band of training curves (band), and the `map`
command's picture of one map with its energy-optimal path (draw_map_file).
"""

import math

import numpy as np

from runs import check_map_seed, check_output_file

from .records import atomic_write

FIGURE_TYPES = ("png", "pdf", "svg")  # what `python -m experiments map` writes


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out, name):
    """PNG and PDF, without a creation date, so that the same runs give the same files."""
    for ext, meta in (
        ("png", {"Software": None}),
        ("pdf", {"CreationDate": None, "Producer": None}),
    ):
        atomic_write(
            out / f"{name}.{ext}",
            lambda p, meta=meta: fig.savefig(p, dpi=110, bbox_inches="tight", metadata=meta),
        )
    pyplot().close(fig)


def draw_map(ax, m, ztop=10.0, legend=False):
    """A map on a matplotlib 3D axis: obstacles, cross-map walls (red), start and goal; z
    from 0 to ztop m; with legend, a legend naming them."""
    b, ang = m.boxes, np.linspace(0, 2 * np.pi, 24)
    is_wall = np.isin(np.arange(len(b)), m.walls)
    for sel, colour in ((~is_wall, "#9aa5b1"), (is_wall, "#c0504d")):
        if sel.any():
            ax.bar3d(
                *b[sel, :3].T,
                *(b[sel, 3:] - b[sel, :3]).T,
                color=colour,
                alpha=0.5,
                edgecolor="none",
            )
    for cx, cy, r, z0, z1 in m.cylinders:
        ax.plot_surface(
            cx + r * np.cos(ang)[None].repeat(2, 0),
            cy + r * np.sin(ang)[None].repeat(2, 0),
            np.array([[z0], [z1]]).repeat(24, 1),
            color="#7f8c9a",
            alpha=0.6,
            linewidth=0,
        )
    ax.scatter(*m.start, color="red", s=40)
    ax.scatter(*m.goal, color="red", marker="*", s=160)
    ax.set(
        xlim=(0, m.size[0]),
        ylim=(0, m.size[1]),
        zlim=(0, ztop),
        xlabel="x (m)",
        ylabel="y (m)",
        zticks=np.arange(0, ztop + 1e-9, 5 if ztop <= 25 else 10),
    )
    if legend:
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        ax.legend(
            handles=[
                Patch(color="#c0504d", alpha=0.5, label="cross-map walls"),
                Patch(color="#9aa5b1", alpha=0.6, label="other obstacles"),
                Line2D([], [], color="red", marker="o", ls="", label="start"),
                Line2D([], [], color="red", marker="*", ms=12, ls="", label="goal"),
            ],
            fontsize=7,
            loc="upper left",
        )
    ax.set_zlabel("z (m)", labelpad=-2)
    ax.set_box_aspect((1, 1, 0.3), zoom=0.82)  # room for the z label inside the panel


def path_ztop(paths, least=10.0):
    """The top of a z range in m, a multiple of 5, that holds every point of paths [(k, 3)]
    and at least least m."""
    top = max([least] + [float(np.max(np.asarray(p, float)[:, 2])) for p in paths if len(p)])
    return float(5 * math.ceil(top / 5 - 1e-9))


def draw_path(ax, path, flight_z=0.2):
    """A path (k, 3): its ground segments green, its flight segments blue."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    p = np.asarray(path, float)
    fly = (p[:-1, 2] > flight_z) | (p[1:, 2] > flight_z)
    for sel, colour, label in ((~fly, "#2e8b57", "ground"), (fly, "#1f5fbf", "flight")):
        if sel.any():
            ax.add_collection3d(
                Line3DCollection(
                    [p[i : i + 2] for i in np.flatnonzero(sel)],
                    colors=colour,
                    linewidths=2,
                    label=label,
                )
            )
    ax.legend(fontsize=7, loc="upper left")


def draw_map_file(env_id, path, map_seed=None):
    """One map in 3D with its energy-optimal path (a paper map, or an unseen one)."""
    from env import make_map
    from planner import plan_energy_optimal

    check_map_seed(map_seed, "map")
    check_output_file(path, "map", FIGURE_TYPES)
    m = make_map(env_id, map_seed)
    plan = plan_energy_optimal(m, 0.5)
    ax = (fig := pyplot().figure(figsize=(7, 6))).add_subplot(projection="3d")
    draw_map(ax, m, path_ztop([plan["path"]]))
    draw_path(ax, plan["path"])
    ax.set_title(
        f"{m.name}: optimal {plan['energy_J'] / 1000:.2f} kJ, {plan['length']:.1f} m "
        f"({plan['flight_length']:.1f} m flown)"
    )
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")


def band(ax, curves, label, n=80):
    """Seed mean of curves [(env steps, y)] on a shared grid, and a band from the worst
    to the best seed."""
    curves = [(x, y) for x, y in curves if len(x) > 1]
    if curves:
        grid = np.linspace(max(x[0] for x, _ in curves), min(x[-1] for x, _ in curves), n)
        ys = np.array([np.interp(grid, x, y) for x, y in curves])
        (line,) = ax.plot(
            grid / 1e6,
            ys.mean(0),
            label=f"{label} ({len(curves)} seed{'s' * (len(curves) > 1)}"
            + ("; band: worst to best seed)" if len(curves) > 1 else ")"),
        )
        ax.fill_between(grid / 1e6, ys.min(0), ys.max(0), color=line.get_color(), alpha=0.15)
