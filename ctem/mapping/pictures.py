"""The pictures of a map (PNG, matplotlib): classes in the collection's colours with a legend, height, N, phi,
the class uncertainty and the observation count, each with the driven route on top (start marked)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PICTURES = {
    "classes": "classes.png",
    "height": "height.png",
    "N": "N.png",
    "phi": "phi.png",
    "uncertainty": "uncertainty.png",
    "observations": "observations.png",
}
"""Picture key -> file name in OUT/<trial>/ (N and phi only with properties)."""
_DPI = 100


def _plain(text: str) -> str:
    """Text shown literally by matplotlib (a ``$`` in a trial id would start mathtext)."""
    return str(text).replace("$", r"\$")


def _route(ax, route: np.ndarray) -> None:
    if len(route):
        ax.plot(route[:, 0], route[:, 1], color="white", lw=3.0, solid_capstyle="round")
        ax.plot(route[:, 0], route[:, 1], color="black", lw=1.3, label="route")
        ax.plot(route[0, 0], route[0, 1], "o", color="black", mfc="white", ms=6, label="start")


def _axes(ax, title: str) -> None:
    ax.set_title(_plain(title), fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=_DPI, metadata={"Software": None})
    import matplotlib.pyplot as plt

    plt.close(fig)


def _panels(path: Path, title: str, panels: list[tuple[np.ndarray, str, str, str]], extent, route) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.6), squeeze=False)
    for ax, (grid, sub, cmap, unit) in zip(axes[0], panels, strict=True):
        shown = np.ma.masked_invalid(np.asarray(grid, np.float64))
        im = ax.imshow(shown, origin="lower", extent=extent, cmap=cmap, interpolation="nearest")
        fig.colorbar(im, ax=ax, fraction=0.04, label=unit)
        _route(ax, route)
        _axes(ax, sub)
    fig.suptitle(_plain(title), fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def draw_pictures(folder: Path, trial: str, attrs: dict, grids: dict[str, np.ndarray]) -> list[str]:
    """Write the pictures of one map into ``folder``; returns their file names (in :data:`PICTURES` order)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    rows, cols = attrs["shape"]
    cell = attrs["cell"]
    x0, y0 = attrs["origin"]
    extent = (x0, x0 + cols * cell, y0, y0 + rows * cell)
    route = np.asarray(grids.get("route", np.zeros((0, 3))))
    names = []

    # classes: the collection's colours, unobserved cells white
    palette = np.zeros((256, 4))
    for cid, rgb in zip(attrs["class_ids"], attrs["class_colors"], strict=True):
        palette[cid, :3] = np.asarray(rgb) / 255.0
        palette[cid, 3] = 1.0
    image = palette[grids["class"]]
    fig, ax = plt.subplots(figsize=(7.2, 5.4))
    ax.imshow(image, origin="lower", extent=extent, interpolation="nearest")
    _route(ax, route)
    _axes(ax, f"{trial}: terrain classes from {attrs['source']} (cell {cell:g} m)")
    present = set(np.unique(grids["class"]).tolist())
    handles = [Patch(color=np.asarray(rgb) / 255.0, label=_plain(name)) for name, cid, rgb in
               zip(attrs["classes"], attrs["class_ids"], attrs["class_colors"], strict=True) if cid in present]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], fontsize=7, loc="upper left",
              bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    _save(fig, folder / PICTURES["classes"])
    names.append(PICTURES["classes"])

    _panels(folder / PICTURES["height"], f"{trial}: height (map z)",
            [(grids["height_mean"], "mean", "terrain", "m"), (grids["height_std"], "spread (std)", "magma", "m")],
            extent, route)
    names.append(PICTURES["height"])
    for prop, unit in (("N", "N"), ("phi", "deg")):
        if f"{prop}_mean" in grids:
            _panels(folder / PICTURES[prop], f"{trial}: {prop} from the class mixture (eq. 7-9)",
                    [(grids[f"{prop}_mean"], "mean", "viridis", unit), (grids[f"{prop}_std"], "std", "magma", unit)],
                    extent, route)
            names.append(PICTURES[prop])
    entropy = np.where(grids["vote_weight"] > 0, grids["entropy"], np.nan)
    _panels(folder / PICTURES["uncertainty"], f"{trial}: class uncertainty",
            [(entropy, "class entropy / ln K", "magma", "0 sure, 1 uniform")], extent, route)
    names.append(PICTURES["uncertainty"])
    frames = np.where(grids["frames"] > 0, grids["frames"].astype(np.float64), np.nan)
    _panels(folder / PICTURES["observations"], f"{trial}: observations",
            [(frames, "frames that saw each cell", "cividis", "frames")], extent, route)
    names.append(PICTURES["observations"])
    return names


__all__ = ["PICTURES", "draw_pictures"]
