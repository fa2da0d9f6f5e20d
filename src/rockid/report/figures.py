"""Figures of a model's behaviour, after the paper's Figs. 4–7, as PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis import Hysteresis
from ..model import RollModel
from ..records import RollRecord


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def transient_figure(model: RollModel, x0: float, path: Path, t_end: float = 30.0,
                     record: RollRecord | None = None, title: str = "") -> Path:
    """Response to a small initial disturbance (Fig. 4), with a measured record if given."""
    plt = _plt()
    rec = model.simulate(t_end=t_end, dt=0.005, x0=x0)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    if record is not None:
        ax.plot(record.t, record.chi, ".", ms=2, color="0.6", label="record")
    ax.plot(rec.t, rec.chi, lw=1.2, label=f"model, x0 = {x0:g} rad")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("chi (rad)")
    ax.set_title(title or "Response to an initial disturbance")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def hysteresis_figure(h: Hysteresis, path: Path, title: str = "") -> Path:
    """Roll moment against roll angle over one limit cycle (Fig. 5)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(h.chi, h.F, color="k", lw=1.0, label="F (total)")
    gain = h.F_nc * h.chidot > 0
    ax.scatter(h.chi[gain], h.F_nc[gain], s=2, color="tab:red", label="F_nc, energy gained")
    ax.scatter(h.chi[~gain], h.F_nc[~gain], s=2, color="tab:blue",
               label="F_nc, energy dissipated")
    ax.axhline(0, color="0.8", lw=0.6)
    ax.set_xlabel("chi (rad)")
    ax.set_ylabel("roll moment / inertia (1/s^2)")
    ax.set_title(title or f"Hysteresis: gained {h.energy_gained:.3g}, lost "
                 f"{-h.energy_dissipated:.3g} per cycle")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def stiffness_figure(model: RollModel, d1_values: list[float], path: Path, x0: float,
                     t_end: float = 15.0, title: str = "") -> Path:
    """Time histories with different D1 (Figs. 6 and 7)."""
    plt = _plt()
    fig, axes = plt.subplots(len(d1_values), 1, figsize=(7, 1.6 * len(d1_values)), sharex=True)
    for ax, d1 in zip(np.atleast_1d(axes), d1_values):
        m = model.with_coefficients({"chi": d1})
        try:
            rec = m.simulate(t_end=t_end, dt=0.002, x0=x0)
            ax.plot(rec.t, rec.chi, lw=0.8)
        except Exception as exc:  # diverging model: say so in the panel
            ax.text(0.5, 0.5, f"diverges ({exc})", transform=ax.transAxes, ha="center")
        ax.set_ylabel("chi")
        ax.text(0.99, 0.85, f"D1 = {d1:g} 1/s^2", transform=ax.transAxes, ha="right", fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel("t (s)")
    fig.suptitle(title or "Effect of stiffness D1")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def study_figure(rows: list[dict], xlabel: str, path: Path, title: str = "") -> Path:
    """Limit-cycle amplitude and frequency against a coefficient (HB and simulation)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.2))
    x = [r["value"] for r in rows]
    for key, style, label in (("hb", "-", "harmonic balance"), ("sim", "o", "simulation")):
        amp = [np.nan if r.get(f"{key}_amplitude") is None else r[f"{key}_amplitude"]
               for r in rows]
        om = [np.nan if r.get(f"{key}_omega") is None else r[f"{key}_omega"] for r in rows]
        a1.plot(x, amp, style, ms=3, label=label)
        a2.plot(x, om, style, ms=3, label=label)
    a1.set_xlabel(xlabel)
    a1.set_ylabel("LCO amplitude (rad)")
    a2.set_xlabel(xlabel)
    a2.set_ylabel("LCO frequency (rad/s)")
    a1.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
