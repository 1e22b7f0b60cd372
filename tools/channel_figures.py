"""The channel study's figures for docs/channel.md, from its cases.csv (the mean over
the seeds, every seed as a dot):

    python tools/channel_figures.py runs/channel docs/figures

channel-loss.png: error p95, minimum gap, barrier steps and collisions of formation
vehicles against the beacon's loss rate (no extra input latency), independent and
bursty loss side by side; channel-latency.png: the same against the input link's
latency (no beacon loss). A line per design (dynamic trigger, static trigger, 10 Hz
periodic update).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

METRICS = [("error_p95_m", "position error after 10 s, p95 [m]"),
           ("min_gap_m", "smallest footprint gap [m]"),
           ("barrier_steps", "steps with the barrier violated"),
           ("collisions_own", "collisions of formation vehicles")]
DESIGNS = [("dynamic", "dynamic trigger (paper)"), ("static", "static trigger"),
           ("periodic", "10 Hz periodic update")]
LOSS, MODEL, LAT = "channel.broadcast.loss_p", "channel.broadcast.loss", "channel.input.latency_s"


def _panel(ax, frame, x, metric):
    for (name, text), colour in zip(DESIGNS, ("C0", "C1", "C2")):
        d = frame[frame.variant == name]
        mean = d.groupby(x)[metric].mean()
        ax.plot(mean.index, mean.values, "-o", color=colour, label=text, ms=4)
        ax.plot(d[x], d[metric], ".", color=colour, alpha=0.35)
    ax.grid(alpha=0.3)


def main(sweep: Path, out: Path) -> None:
    cases = pd.read_csv(sweep / "cases.csv")
    cases = cases[cases.status == "finished"]
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(len(METRICS), 2, figsize=(9, 10), sharex=True)
    for col, model in enumerate(("bernoulli", "gilbert_elliott")):
        f = cases[(cases[MODEL] == model) & (cases[LAT] == 0.0)]
        for row, (metric, text) in enumerate(METRICS):
            _panel(axes[row, col], f, LOSS, metric)
            if col == 0:
                axes[row, col].set_ylabel(text)
        axes[0, col].set_title({"bernoulli": "independent loss",
                                "gilbert_elliott": "bursty loss (0.5 s bursts)"}[model])
        axes[-1, col].set_xlabel("loss rate of the 10 Hz leader beacon")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("The paper's scenario in SUMO: beacon loss (no extra input latency)")
    fig.tight_layout()
    fig.savefig(out / "channel-loss.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5), sharex=True)
    f = cases[(cases[LOSS] == 0.0) & (cases[MODEL] == "bernoulli")]
    for ax, (metric, text) in zip(axes.ravel(), METRICS):
        _panel(ax, f, LAT, metric)
        ax.set_ylabel(text)
    for ax in axes[-1]:
        ax.set_xlabel("input link latency on top of tau = 0.1 s [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("The paper's scenario in SUMO: input latency (no beacon loss)")
    fig.tight_layout()
    fig.savefig(out / "channel-latency.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
