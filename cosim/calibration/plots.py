"""PNG plots: Pareto chart of a screening design, contour and 3-D response surfaces.

matplotlib is imported inside the functions with the Agg backend, so importing this module
costs nothing and works without a display.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pareto_chart(pb, path, title: str | None = None) -> Path:
    """Pareto chart of |t| of the factor effects of a :class:`~cosim.calibration.analysis.PBResult`,
    with the t limit and the Bonferroni limit as horizontal lines; bars coloured by sign."""
    plt = _plt()
    eff = pb.effects.sort_values("t", key=np.abs, ascending=False)
    fig, ax = plt.subplots(figsize=(6, 4))
    colours = ["tab:orange" if t > 0 else "tab:blue" for t in eff.t]
    ax.bar(eff.term, np.abs(eff.t), color=colours)
    ax.axhline(pb.t_limit, color="k", ls="--", lw=1, label=f"t limit {pb.t_limit:.3f}")
    ax.axhline(pb.bonferroni_limit, color="r", ls=":", lw=1, label=f"Bonferroni limit {pb.bonferroni_limit:.3f}")
    ax.set_ylabel("|t-value of effect|")
    ax.set_title(title or f"Pareto chart, {pb.response} (orange +, blue -)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _grid(fit, x: str, y: str, hold: Mapping[str, float] | None, n: int):
    names = fit.factor_names
    for v in (x, y):
        if v not in names:
            raise ValueError(f"factor {v!r} is not in the model ({', '.join(names)})")
    if x == y:
        raise ValueError("x and y must be different factors")
    fx, fy = (fit.factors[names.index(v)] for v in (x, y))
    gx, gy = np.meshgrid(np.linspace(fx.low, fx.high, n), np.linspace(fy.low, fy.high, n))
    hold = dict(hold or {})
    values = {}
    for f in fit.factors:
        if f.name == x:
            values[f.name] = gx.ravel()
        elif f.name == y:
            values[f.name] = gy.ravel()
        else:
            values[f.name] = np.full(gx.size, float(hold.get(f.name, f.centre)))
    z = fit.predict(values).reshape(gx.shape)
    others = {k: float(v[0]) for k, v in values.items() if k not in (x, y)}
    return gx, gy, z, others


def _held_text(others):
    return ", ".join(f"{k} = {v:.4g}" for k, v in others.items())


def contour_plot(fit, x: str, y: str, path, hold: Mapping[str, float] | None = None, n: int = 60) -> Path:
    """Contour plot of the fitted response over factors x and y (natural units, over their coded
    -1..+1 box), the other factors held at ``hold`` (default: their centres); design points
    drawn as dots."""
    plt = _plt()
    gx, gy, z, others = _grid(fit, x, y, hold, n)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    cs = ax.contourf(gx, gy, z, levels=15, cmap="viridis")
    lines = ax.contour(gx, gy, z, levels=8, colors="k", linewidths=0.5)
    ax.clabel(lines, fontsize=7, fmt="%.4g")
    fig.colorbar(cs, ax=ax, label=fit.response)
    ax.plot(fit.data[x], fit.data[y], "wo", ms=3, mec="k")
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"{fit.response}; {_held_text(others)}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def surface_plot(fit, x: str, y: str, path, hold: Mapping[str, float] | None = None, n: int = 40) -> Path:
    """3-D surface of the fitted response over factors x and y (others held, as contour_plot)."""
    plt = _plt()
    gx, gy, z, others = _grid(fit, x, y, hold, n)
    fig = plt.figure(figsize=(6, 4.8))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(gx, gy, z, cmap="viridis", linewidth=0, antialiased=True, alpha=0.9)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_zlabel(fit.response)
    ax.set_title(f"{fit.response}; {_held_text(others)}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
