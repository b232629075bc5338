"""Pictures of terrain properties (matplotlib Agg, written atomically as PNG):

* :func:`plot_histograms`: per class histograms of in-situ N and phi with the fitted Gaussians (Fig. 12);
* :func:`plot_property_maps`: image, mean and std of N and phi over the field of view (Fig. 13);
* :func:`plot_route`: predicted mean +- std along the driven route beside the in-situ estimates (Fig. 14).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ctem.io.atomic import atomic_file
from ctem.properties.table import PropertyTable


def _figure(w: float, h: float):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _save(fig, path: Path | str) -> None:
    with atomic_file(Path(path)) as tmp:
        fig.savefig(tmp, format="png", dpi=100, bbox_inches="tight", metadata={"Software": None})


def _gauss(x: np.ndarray, mu: float, sd: float) -> np.ndarray:
    return np.exp(-0.5 * ((x - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi))


def plot_histograms(by_class: dict[str, tuple[np.ndarray, np.ndarray]], table: PropertyTable, path: Path | str) -> None:
    """by_class: name -> (N (n,), phi (n,)) used samples; one column per class with samples."""
    rows = table.by_name()
    names = [n for n, (a, _) in by_class.items() if a.size > 0]
    k = max(1, len(names))
    fig = _figure(3.0 * k, 5.4)
    axes = fig.subplots(2, k, squeeze=False)
    for j, name in enumerate(names):
        Ns, phis = by_class[name]
        c = rows[name]
        for i, (x, mu, sd, label) in enumerate(
            ((Ns, c.N_mu, c.N_sigma, "sinkage exponent N"), (phis, c.phi_mu, c.phi_sigma, "friction angle phi (deg)"))
        ):
            ax = axes[i, j]
            ax.hist(x, bins=30, density=True, color="#9db4d0", edgecolor="white")
            if sd > 0:
                lo, hi = min(x.min(), mu - 3 * sd), max(x.max(), mu + 3 * sd)
                g = np.linspace(lo, hi, 200)
                ax.plot(g, _gauss(g, mu, sd), color="#c0392b", lw=1.8, label=f"mu {mu:.3g}, sigma {sd:.3g}")
                ax.legend(fontsize=7, loc="upper right")
            ax.set_xlabel(label, fontsize=8)
            if i == 0:
                ax.set_title(f"{name} ({c.source}, n={x.size})", fontsize=9)
    if not names:
        axes[0, 0].text(0.5, 0.5, "no usable in-situ samples", ha="center", va="center")
    fig.suptitle("in-situ estimates per class with the maximum-likelihood Gaussians (Fig. 12)", fontsize=10)
    _save(fig, path)


def plot_property_maps(
    image: np.ndarray, maps: dict[str, np.ndarray], path: Path | str, title: str = "",
    ranges: dict[str, tuple[float, float]] | None = None,
) -> None:
    """image (H, W, 3) uint8; maps: N_mean, phi_mean, N_std, phi_std (H, W) -> the five panels of Fig. 13."""
    ranges = ranges or {"N_mean": (0.0, 2.0), "phi_mean": (0.0, 60.0), "N_std": (0.0, None), "phi_std": (0.0, None)}
    fig = _figure(13.0, 6.2)
    gs = fig.add_gridspec(2, 3)
    ax = fig.add_subplot(gs[:, 0])
    ax.imshow(image)
    ax.set_title("(a) image", fontsize=9)
    ax.axis("off")
    panels = (
        ("N_mean", "(b) mean of N", 0, 1, "viridis"),
        ("phi_mean", "(c) mean of phi (deg)", 0, 2, "magma"),
        ("N_std", "(d) std of N", 1, 1, "viridis"),
        ("phi_std", "(e) std of phi (deg)", 1, 2, "magma"),
    )
    for key, label, r, c, cmap in panels:
        a = fig.add_subplot(gs[r, c])
        lo, hi = ranges.get(key, (None, None))
        im = a.imshow(maps[key], cmap=cmap, vmin=lo, vmax=hi if hi is not None else float(np.max(maps[key]) or 1.0))
        a.set_title(label, fontsize=9)
        a.axis("off")
        fig.colorbar(im, ax=a, fraction=0.035, pad=0.02)
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, path)


def plot_route(
    image: np.ndarray | None,
    route_uv: dict[str, np.ndarray] | None,
    series: dict[str, dict[str, dict[str, np.ndarray]]],
    path: Path | str,
    title: str = "",
) -> None:
    """Fig. 14. image (H, W, 3) with the route's pixels route_uv: wheel -> (n, 2); series: wheel -> property
    -> {"t", "mean", "std", "in_situ", optional "oracle"} arrays (n,) along the route."""
    fig = _figure(14.0, 7.0)
    gs = fig.add_gridspec(2, 3)
    ax = fig.add_subplot(gs[:, 0])
    if image is not None:
        ax.imshow(image)
        drawn = False
        for wheel, uv in (route_uv or {}).items():
            if uv.size:
                ax.plot(uv[:, 0], uv[:, 1], ".", ms=2, label=f"{wheel} wheel")
                drawn = True
        if drawn:
            ax.legend(fontsize=7, loc="lower right")
    ax.set_title("(a) the image and the route ahead", fontsize=9)
    ax.axis("off")
    letters = iter("bcde")
    for r, prop in enumerate(("N", "phi")):
        for c, wheel in enumerate(("left", "right")):
            a = fig.add_subplot(gs[r, c + 1])
            s = series.get(wheel, {}).get(prop)
            unit = "" if prop == "N" else " (deg)"
            a.set_title(f"({next(letters)}) {'bearing' if prop == 'N' else 'shearing'}: {prop}{unit}, "
                        f"{wheel} wheel", fontsize=9)
            if s is None or s["t"].size == 0:
                a.text(0.5, 0.5, "no route samples", ha="center", va="center", transform=a.transAxes)
                continue
            order = np.argsort(s["t"])
            t = s["t"][order]
            # break the curves where the route has no usable samples for a while (for drawing only)
            cut = np.flatnonzero(np.diff(t) > 0.3) + 1
            tb = np.insert(t, cut, np.nan)
            mu, sd = np.insert(s["mean"][order], cut, np.nan), np.insert(s["std"][order], cut, np.nan)
            a.fill_between(tb, mu - sd, mu + sd, color="#9db4d0", alpha=0.6, label="predicted mean +- std")
            a.plot(tb, mu, color="#1f4e79", lw=1.2)
            if "oracle" in s:
                a.plot(tb, np.insert(s["oracle"][order], cut, np.nan), color="#27ae60", lw=1.0, ls="--",
                       label="oracle (true labels) mean")
            a.plot(t, s["in_situ"][order], ".", color="#c0392b", ms=2.5, label="in-situ estimate")
            a.set_xlabel("time (s)", fontsize=8)
            a.legend(fontsize=6, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, path)
