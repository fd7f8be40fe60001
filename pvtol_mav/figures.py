"""Figures in the spirit of the chapter's Figs 2.3-2.5: x, y, phi and the inputs against time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from pvtol_mav.sim.result import SimResult

__all__ = ["plot_simulation"]


def plot_simulation(result: SimResult, path: str | Path, title: str = "PVTOL closed loop") -> Path:
    """Draw x, y and phi against their references, and u1, u2, into ``path`` (PNG, SVG or PDF by suffix)."""
    out = Path(path)
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    t = result.t
    rows = [
        (axes[0], result.x, result.x_ref, "x [norm.]"),
        (axes[1], result.y, result.y_ref, "y [norm.]"),
        (axes[2], result.phi, result.phi_ref, "phi [rad]"),
    ]
    for ax, val, ref, label in rows:
        ax.plot(t, val, lw=1.2, label="simulated")
        ax.plot(t, ref, "--", lw=1.0, color="k", label="reference")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[3].plot(t, result.u1, lw=1.0, label="u1")
    axes[3].plot(t, result.u2, lw=1.0, label="u2")
    axes[3].set_ylabel("inputs")
    axes[3].set_xlabel("t [normalised]")
    axes[3].legend(loc="upper right", fontsize=8)
    axes[3].grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
