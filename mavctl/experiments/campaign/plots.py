"""Distribution figures of a campaign report: one PNG per metric, one panel per scenario,
one box per (airframe, law) group in it.

Plain data in (labels and arrays of finite values), files out; the report module chooses
the groups and drops NaN before it calls here. matplotlib with the Agg backend (files only).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

# law -> box face colour (the paper's laws as in mavctl.experiments.plots: C0, C3)
LAW_COLOURS = {"fntsmc": "C0", "ntsmc": "C3", "px4": "C2", "se3": "C1"}


def plot_distribution(
    panels: Mapping[str, Sequence[tuple[str, str, np.ndarray]]],
    ylabels: Mapping[str, str],
    title: str,
    path: str | Path,
    limits: Mapping[str, tuple[float, str]] | None = None,
) -> Path:
    """Box plots of one metric; panels = {scenario: [(label, law, finite values), ...]};
    limits = {scenario: (value, label)} draws a claim's bound across that panel.

    A group without values keeps its place on the axis, labelled, with "no data" above it,
    so a missing metric reads as missing rather than as a group left out.
    """
    n_panels = max(len(panels), 1)
    widest = max((len(groups) for groups in panels.values()), default=1)
    fig, axes = plt.subplots(
        1, n_panels, figsize=(max(4.0, 1.1 * widest + 1.5) * n_panels, 4.8), squeeze=False
    )
    for ax, (scenario, groups) in zip(axes[0], panels.items(), strict=False):
        positions = np.arange(1, len(groups) + 1)
        boxes = ax.boxplot(
            [values for _, _, values in groups],
            positions=positions,
            widths=0.6,
            patch_artist=True,
            showfliers=True,
            medianprops=dict(color="k"),
        )
        for patch, (_, law, _) in zip(boxes["boxes"], groups, strict=True):
            patch.set_facecolor(LAW_COLOURS.get(law, "0.7"))
            patch.set_alpha(0.55)
        for pos, (_, _, values) in zip(positions, groups, strict=True):
            if values.size == 0:
                ax.text(pos, 0.5, "no data", transform=ax.get_xaxis_transform(), ha="center")
        ax.set_xticks(positions)
        ax.set_xticklabels([label for label, _, _ in groups], fontsize=7)
        if limits and scenario in limits:
            value, text = limits[scenario]
            ax.axhline(value, color="k", ls="--", lw=0.8, label=text)
            ax.legend(fontsize=7, loc="best")
        ax.set_title(scenario)
        ax.set_ylabel(ylabels[scenario])
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
