"""Figures in the spirit of the chapter's Figs 2.3-2.5: x, y, phi and the inputs against time."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from pvtol_mav.sim.result import SimResult

if TYPE_CHECKING:
    from pvtol_mav.logs import FlightTrace

__all__ = ["plot_simulation", "plot_trace"]

# what a CSV's phases and the autopilots' modes are called, in the order they come; the rest get the next colour
_PHASE_COLOURS = ["#dbe9f6", "#fde0c5", "#d9f0d3", "#f2d7ee", "#fff2b3", "#e0e0e0"]
GROUND_DRIFT_M = 0.05  # an altitude estimate further than this from 0 after the autopilot says landed is drift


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


def _phase_bands(ax: Any, trace: FlightTrace, colours: dict[str, str]) -> None:
    """The phases as bands, a colour per name (``colours`` fills up as names come)."""
    for t0, t1, name in trace.phases:
        colour = colours.setdefault(name, _PHASE_COLOURS[len(colours) % len(_PHASE_COLOURS)])
        ax.axvspan(t0, t1, color=colour, alpha=0.6, lw=0, zorder=0)
        ax.axvline(t0, color="0.6", lw=0.5, zorder=0.5)


def plot_trace(trace: FlightTrace, path: str | Path, title: str = "pvtol-mav flight") -> Path:
    """Altitude, lateral position, roll (against their references and setpoints where the log has them) and
    thrust against vehicle time, over bands of the flight's phases; where the autopilot said landed, a marker and
    what the altitude estimate then read (on the ground, anything but 0 is the estimate's drift)."""
    s = trace.series
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True, gridspec_kw={"height_ratios": [3, 3, 2, 2]})
    rows = [
        (ax[0], "up", "ref_up", "altitude", "altitude [m]"),
        (ax[1], "lat", "ref_lat", "lateral", "lateral [m]"),
        (ax[2], "roll_deg", "sp_roll_deg", "roll", "roll [deg]"),
    ]
    for a, key, ref, name, unit in rows:
        a.plot(s[key].t, s[key].v, lw=1.2, label=name + (" (estimate)" if key == "up" else ""))
        if ref in s:
            style = {"ls": "--", "color": "k", "lw": 1.0} if ref.startswith("ref") else {"lw": 0.8, "alpha": 0.7}
            a.plot(s[ref].t, s[ref].v, label="reference" if ref.startswith("ref") else "roll setpoint", **style)
        a.set_ylabel(unit)
    if "thrust" in s:
        ax[3].plot(s["thrust"].t, s["thrust"].v, lw=1.0, label="thrust setpoint (sent)")
    if "autopilot_thrust" in s:
        ax[3].plot(s["autopilot_thrust"].t, s["autopilot_thrust"].v, lw=0.8, alpha=0.7,
                   label="thrust target (autopilot)")  # fmt: skip
    ax[3].set_ylabel("thrust [0-1]")
    ax[3].set_xlabel("vehicle time [s]")
    note = ""
    if trace.landed_s is not None:
        up = s["up"].at(trace.landed_s)
        drift = up is not None and abs(up) > GROUND_DRIFT_M
        said = f"landed (autopilot) at {trace.landed_s:.1f} s" + (f": estimate {up:+.2f} m on the ground" if drift
                                                                   else "")  # fmt: skip
        for a in ax:
            a.axvline(trace.landed_s, color="C3", lw=1.0, ls=":", label=said if a is ax[0] else None)
        if drift:
            note = (f"\nthe autopilot says landed; the altitude estimate then reads {up:+.2f} m: the estimate's "
                    "drift on the ground, not height")  # fmt: skip
    colours: dict[str, str] = {}
    for a in ax:
        _phase_bands(a, trace, colours)
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=8)
    if colours:
        from matplotlib.patches import Patch

        fig.legend(handles=[Patch(color=c, alpha=0.6, label=n) for n, c in colours.items()], loc="lower center",
                   ncol=min(len(colours), 5), fontsize=8, title="phases", title_fontsize=8, frameon=False)  # fmt: skip
    fig.suptitle(title + note, fontsize=10)
    fig.tight_layout(rect=(0.0, 0.07 if colours else 0.0, 1.0, 1.0))
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
