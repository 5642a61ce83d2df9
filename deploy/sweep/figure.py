"""The sweep's figure: for each column a panel, each variant's runs as points (a strip, spread evenly across the
slot so that equal values stay visible) over a box (quartiles, whiskers to 1.5 IQR)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from deploy.sweep.stats import VariantStats


def strip_figure(variants: list[VariantStats], columns: Sequence[tuple[str, str, str, float]], path: Path) -> Path:
    """Draw ``variants`` into the PNG ``path`` (written beside itself and renamed into place); returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(columns)
    fig, axes = plt.subplots(1, n, figsize=(max(3.2 * n, 6), 3.2 + 0.25 * len(variants)), squeeze=False)
    labels = [v.label for v in variants]
    for ax, (key, label, unit, _) in zip(axes[0], columns):
        data = [v.values[key] for v in variants]
        pos = [i for i, d in enumerate(data) if d]
        if pos:
            ax.boxplot([data[i] for i in pos], positions=pos, widths=0.5, showfliers=False,
                       medianprops={"color": "tab:red"})
        for i, d in enumerate(data):
            if d:
                x = i + (np.linspace(-0.18, 0.18, len(d)) if len(d) > 1 else np.zeros(1))
                ax.plot(x, d, "o", ms=3, alpha=0.6, color="tab:blue")
        ax.set_title(f"{label} [{unit}]" if unit else label, fontsize=9)
        ax.set_xticks(range(len(variants)), labels, rotation=30 if len(variants) > 2 else 0, ha="right"
                      if len(variants) > 2 else "center", fontsize=8)
        ax.set_xlim(-0.6, len(variants) - 0.4)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"per variant, one point a run ({max(v.runs for v in variants)} seeds)", fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(f".tmp-{path.name}")
    fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)
    return path
