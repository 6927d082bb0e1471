"""Figures in the style of the paper's Figs. 3-4 (error time histories and phase planes) and
Figs. 6-8 (the HIL experiment's position, attitude and control inputs).

matplotlib with the Agg backend (files only, no screen needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mavctl.experiments.hil import HilRecord  # noqa: E402
from mavctl.experiments.scenarios import ScenarioResult  # noqa: E402

_LABELS = {
    "attitude-step": (r"$\tilde p_{%s}$", r"$\dot{\tilde p}_{%s}$ [1/s]", "MRP error"),
    "position-step": (r"$\tilde r_{%s}$ [m]", r"$\tilde v_{%s}$ [m/s]", "position error"),
    "flight": (r"$\tilde r_{%s}$ [m]", r"$\tilde v_{%s}$ [m/s]", "position error"),
}
_STYLES = {  # one colour per law (the baselines dotted / dash-dotted)
    "fntsmc": dict(color="C0", ls="-"),
    "ntsmc": dict(color="C3", ls="--"),
    "px4": dict(color="C2", ls=":"),
    "se3": dict(color="C1", ls="-."),
}


def plot_results(results: Sequence[ScenarioResult], path: str | Path) -> Path:
    """Errors vs time (top row) and phase planes (bottom row), one column per axis.

    Several results of the same scenario (e.g. FNTSMC and NTSMC on one seed) overlay.
    """
    scenario = results[0].scenario
    err_label, rate_label, title = _LABELS[scenario]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for res in results:
        style = _STYLES.get(res.law, {})
        settle = res.settling_time_s()
        label = (
            f"{res.law.upper()} (settles {settle:.2f} s)"
            if settle is not None
            else (f"{res.law.upper()} (not settled)")
        )
        for i in range(3):
            axes[0, i].plot(res.t, res.error[:, i], lw=1.2, label=label, **style)
            axes[1, i].plot(res.error[:, i], res.error_rate[:, i], lw=1.0, **style)
            axes[1, i].plot(res.error[0, i], res.error_rate[0, i], "ko", ms=4)
    for i, axis in enumerate("xyz"):
        axes[0, i].set_xlabel("t [s]")
        axes[0, i].set_ylabel(err_label % axis)
        axes[0, i].grid(True, alpha=0.3)
        axes[1, i].set_xlabel(err_label % axis)
        axes[1, i].set_ylabel(rate_label % axis)
        axes[1, i].axhline(0, color="k", lw=0.5)
        axes[1, i].axvline(0, color="k", lw=0.5)
        axes[1, i].grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    seed = results[0].seed
    fig.suptitle(f"{scenario}: {title} in time (top) and phase plane (bottom), seed {seed}")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


HIL_FIGURES = ("fig6_hil_position", "fig7_hil_attitude", "fig8_hil_inputs")


def _hil_axes_style(axes, records: Sequence[HilRecord]) -> None:
    for ax in axes:
        for ti in records[0].waypoint_times_s:
            ax.axvline(ti, color="0.6", lw=0.6, ls=":")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_hil_figures(
    records: Sequence[HilRecord], outdir: str | Path, prefix: str = ""
) -> list[Path]:
    """The paper's Figs. 6-8 of the HIL experiment, all records overlaid (FNTSMC, NTSMC).

    Writes outdir/{prefix}fig6_hil_position.png (x, y, z [m] in G, North-West-Up, with the
    command rbar_G of the first record), {prefix}fig7_hil_attitude.png (true rig roll and
    pitch [deg]) and {prefix}fig8_hil_inputs.png (torque commands Tbar_x, Tbar_y [N m] in B
    and the force magnitude command |Fbar| [N]); dotted lines mark the waypoint times.
    Returns the three paths.
    """
    outdir = Path(outdir)
    names = [outdir / f"{prefix}{name}.png" for name in HIL_FIGURES]
    source = records[0].source

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ref = records[0]
    for i, axis in enumerate("xyz"):
        axes[i].plot(ref.t_s, ref.rbar_G[:, i], color="k", ls=":", lw=1.2, label="command")
        for rec in records:
            axes[i].plot(
                rec.t_s, rec.r_G[:, i], lw=1.2, label=rec.law.upper(), **_STYLES.get(rec.law, {})
            )
        axes[i].set_ylabel(f"${axis}$ [m]")
    _hil_axes_style(axes, records)
    fig.suptitle(f"Fig. 6: HIL position vs command (G = North-West-Up), {source}")
    paths = [_save(fig, names[0])]

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for rec in records:
        style = _STYLES.get(rec.law, {})
        for i, label in enumerate((r"roll $\phi$ [deg]", r"pitch $\theta$ [deg]")):
            axes[i].plot(
                rec.t_s, np.degrees(rec.euler_rad[:, i]), lw=0.9, label=rec.law.upper(), **style
            )
            axes[i].set_ylabel(label)
    _hil_axes_style(axes, records)
    fig.suptitle(f"Fig. 7: HIL rig attitude (ZYX), {source}")
    paths.append(_save(fig, names[1]))

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for rec in records:
        style = _STYLES.get(rec.law, {})
        series = (rec.Tbar_B[:, 0], rec.Tbar_B[:, 1], rec.Fbar_N)
        for ax, y in zip(axes, series, strict=True):
            ax.plot(rec.t_s, y, lw=0.7, label=rec.law.upper(), **style)
    for ax, label in zip(
        axes, (r"$\bar T_x$ [N m]", r"$\bar T_y$ [N m]", r"$|\bar F|$ [N]"), strict=True
    ):
        ax.set_ylabel(label)
    _hil_axes_style(axes, records)
    fig.suptitle(f"Fig. 8: HIL control inputs (torque in B, force magnitude), {source}")
    paths.append(_save(fig, names[2]))
    return paths
