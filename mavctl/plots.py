"""Figures in the style of the paper's Figs. 3-4: error time histories and phase planes.

matplotlib with the Agg backend (files only, no screen needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mavctl.scenarios import ScenarioResult  # noqa: E402

_LABELS = {
    "attitude-step": (r"$\tilde p_{%s}$", r"$\dot{\tilde p}_{%s}$ [1/s]", "MRP error"),
    "position-step": (r"$\tilde r_{%s}$ [m]", r"$\tilde v_{%s}$ [m/s]", "position error"),
    "flight": (r"$\tilde r_{%s}$ [m]", r"$\tilde v_{%s}$ [m/s]", "position error"),
}
_STYLES = {"fntsmc": dict(color="C0", ls="-"), "ntsmc": dict(color="C3", ls="--")}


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
