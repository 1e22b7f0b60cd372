"""What a sweep reports: ``cases.csv`` (one row per case, from its marker),
``effects.csv`` (paired differences with 95 % intervals), the figures in ``plots/`` and
the Markdown tables of :func:`report`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .layout import CASES_DIR, read_marker
from .spec import UNSAFE, Study, cell_value, fmt_value

#: Context columns of cases.csv after the headline metrics.
INFO_COLUMNS = ("bg_vehicles", "cleared", "collisions_own", "warmup_sha")


# --------------------------------------------------------------------------- tables
def case_table(study: Study, out: Path):
    """cases.csv: one row per case from its marker (``pending`` when it has none)."""
    import numpy as np
    import pandas as pd

    headline = study.metrics.headline()
    rows = []
    for case in study.cases():
        rec = read_marker(out / CASES_DIR / case.id) or {}
        status = rec.get("status", "pending")
        if status == "finished" and rec.get("fingerprint") != study.fingerprint(case):
            status = "stale"
        m = rec.get("metrics") or {}
        row = {"case_id": case.id, "variant": case.variant.name, "kind": case.variant.kind}
        row.update({k: cell_value(v) for k, v in case.keys})
        row["seed"] = case.seed
        row["status"] = status
        for name in headline:
            val = m.get(name) if status == "finished" else None
            row[name] = np.nan if val is None else val
        for name in INFO_COLUMNS:
            val = m.get(name) if status == "finished" else None
            row[name] = (val[:16] if name == "warmup_sha" and val else
                         (np.nan if val is None else val))
        row["error"] = rec.get("error") or "" if status == "failed" else ""
        row["run_dir"] = f"{CASES_DIR}/{case.id}"
        rows.append(row)
    return pd.DataFrame(rows)


def effect_table(study: Study, cases):
    """effects.csv: per grid cell, variant, baseline and headline metric, the paired
    differences (variant minus baseline, same seed, same warm-up) over the seeds: their
    mean, standard deviation and 95 % confidence interval (Student's t, n - 1 degrees of
    freedom; NaN for n < 2), with both means and n."""
    import numpy as np
    import pandas as pd
    from scipy import stats

    keys = study.grid_keys
    headline = study.metrics.headline()
    ok = cases[cases.status == "finished"]
    rows = []
    cells = [tuple(cell_value(v) for v in vals)
             for vals in itertools.product(*[vals for _, vals in study.grid])]
    for cell in cells:
        sel = ok
        for k, v in zip(keys, cell):
            sel = sel[sel[k] == v]
        for name, base in study.comparisons:
            b = sel[sel.variant == base].set_index("seed")
            x = sel[sel.variant == name].set_index("seed")
            seeds = [s for s in study.seeds if s in b.index and s in x.index]
            paired = [s for s in seeds if b.at[s, "warmup_sha"] == x.at[s, "warmup_sha"]]
            for metric in headline:
                bv = b.loc[paired, metric].astype(float) if paired else pd.Series(dtype=float)
                xv = x.loc[paired, metric].astype(float) if paired else pd.Series(dtype=float)
                good = np.isfinite(bv.to_numpy()) & np.isfinite(xv.to_numpy())
                if not good.any():
                    continue
                d = xv.to_numpy()[good] - bv.to_numpy()[good]
                n = int(d.size)
                mean = float(d.mean())
                sd = float(d.std(ddof=1)) if n > 1 else math.nan
                half = (float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
                        if n > 1 else math.nan)
                row = dict(zip(keys, cell))
                row.update({"variant": name, "baseline": base, "metric": metric, "n": n,
                            "baseline_mean": float(bv.to_numpy()[good].mean()),
                            "variant_mean": float(xv.to_numpy()[good].mean()),
                            "diff_mean": mean, "diff_sd": sd,
                            "ci95_low": mean - half, "ci95_high": mean + half,
                            "unpaired": len(seeds) - len(paired)})
                rows.append(row)
    cols = keys + ["variant", "baseline", "metric", "n", "baseline_mean", "variant_mean",
                   "diff_mean", "diff_sd", "ci95_low", "ci95_high", "unpaired"]
    return pd.DataFrame(rows, columns=cols)


@dataclass
class Tables:
    """The tables written from the markers in ``out``, and how many cases are where."""

    out: Path
    cases: Any  # pandas DataFrame, as cases.csv
    effects: Any  # pandas DataFrame, as effects.csv
    finished: int
    failed: int
    pending: int
    plots: list[Path]


def write_tables(study: Study, out: str | Path, plots: bool = True) -> Tables:
    """Write cases.csv, effects.csv and the plots from the markers in ``out``."""
    from ..fileio import write_csv

    out = Path(out)
    cases = case_table(study, out)
    effects = effect_table(study, cases)
    write_csv(out / "cases.csv", cases)
    write_csv(out / "effects.csv", effects)
    paths = plot_study(study, cases, effects, out / "plots") if plots else []
    counts = cases.status.value_counts()
    return Tables(out, cases, effects, int(counts.get("finished", 0)),
                  int(counts.get("failed", 0)),
                  int(len(cases) - counts.get("finished", 0) - counts.get("failed", 0)),
                  paths)


# --------------------------------------------------------------------------- plots
def _mean_ci(values) -> tuple[float, float]:
    import numpy as np
    from scipy import stats

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), math.nan
    half = float(stats.t.ppf(0.975, v.size - 1)) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return float(v.mean()), half


def _axis_values(study: Study) -> tuple[list, bool]:
    vals = list(dict(study.grid)[study.plot_x]) if study.plot_x else [None]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
    return [cell_value(v) for v in vals], numeric


def _series(study: Study, frame, by: str):
    """(label, sub-frame) per value of ``by`` and combination of the other grid keys."""
    from ..plots.labels import value_label

    others = [k for k in study.grid_keys if k != study.plot_x]
    combos = list(itertools.product(*[dict(study.grid)[k] for k in others])) or [()]
    names = ([v.name for v in study.variants] if by == "variant" else list(frame[by].unique()))
    for name in names:
        sub = frame[frame[by] == name]
        for combo in combos:
            s = sub
            for k, v in zip(others, combo):
                s = s[s[k] == cell_value(v)]
            if not len(s):
                continue
            extra = ", ".join(value_label(k, fmt_value(v)) for k, v in zip(others, combo))
            yield (f"{name} ({extra})" if extra else name), s


def plot_study(study: Study, cases, effects, folder: Path) -> list[Path]:
    """One PNG per headline metric against ``plot_x``, a line per variant (mean over the
    seeds, 95 % t interval as error bars), and per baseline one PNG of the paired effects
    (difference against the baseline, mean and 95 % interval) of every metric."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..fileio import atomic_save
    from ..plots.labels import difference_label, words
    from ..plots.labels import label as axis_label

    folder.mkdir(parents=True, exist_ok=True)
    xs, numeric = _axis_values(study)
    pos = {x: (float(x) if numeric else i) for i, x in enumerate(xs)}
    xlabel = axis_label(study.plot_x) if study.plot_x else ""
    ok = cases[cases.status == "finished"]
    paths = []

    def save(fig, name: str) -> None:
        path = folder / name
        atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
        paths.append(path)

    def style_x(ax) -> None:
        ax.set_xlabel(xlabel)
        if not numeric:
            ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        else:
            ax.set_xticks([float(x) for x in xs])
        ax.grid(True, alpha=0.3)

    n_series = max(len(list(_series(study, ok, "variant"))), 1)
    span = (max(pos.values()) - min(pos.values())) if len(pos) > 1 else 1.0
    step = (0.012 if numeric else 0.04) * (span or 1.0)

    def dodge(i: int) -> float:  # side by side, so that the error bars stay readable
        return (i - (n_series - 1) / 2) * step

    for metric in study.metrics.headline():
        fig = Figure(figsize=(6.4, 4.2), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        drawn = 0
        for i, (label, s) in enumerate(_series(study, ok, "variant")):
            pts = []
            for x in xs:
                vals = s[s[study.plot_x] == x][metric] if study.plot_x else s[metric]
                mean, half = _mean_ci(vals)
                if np.isfinite(mean):
                    pts.append((pos[x] + dodge(i), mean, half))
            if not pts:
                continue
            px, py, pe = zip(*pts)
            ax.errorbar(px, py, yerr=[0 if not np.isfinite(e) else e for e in pe],
                        marker="o", capsize=4, label=label)
            drawn += 1
        ax.set_ylabel(axis_label(metric))
        ax.set_title(f"{study.name}: {words(metric)} (mean, 95 % CI over the seeds)",
                     fontsize=10)
        style_x(ax)
        if drawn:
            ax.legend(fontsize=8)
        save(fig, f"{UNSAFE.sub('_', metric)}.png")

    for base in dict.fromkeys(b for _, b in study.comparisons):
        eff = effects[effects.baseline == base]
        metrics = [m for m in study.metrics.headline() if m in set(eff.metric)]
        if not metrics:
            continue
        ncol = 3
        nrow = math.ceil(len(metrics) / ncol)
        fig = Figure(figsize=(4.2 * ncol, 3.2 * nrow), layout="constrained")
        FigureCanvasAgg(fig)
        for i, metric in enumerate(metrics):
            ax = fig.add_subplot(nrow, ncol, i + 1)
            em = eff[eff.metric == metric]
            for j, (label, s) in enumerate(_series(study, em, "variant")):
                pts = [(pos[x] + dodge(j), r.diff_mean, (r.ci95_high - r.diff_mean))
                       for x in xs for r in (s[s[study.plot_x] == x] if study.plot_x else s)
                       .itertuples()]
                if not pts:
                    continue
                px, py, pe = zip(*pts)
                ax.errorbar(px, py, yerr=[0 if not np.isfinite(e) else e for e in pe],
                            marker="o", capsize=3, label=label)
            ax.axhline(0.0, color="0.3", lw=0.8)
            ax.set_ylabel(difference_label(metric), fontsize=8)
            style_x(ax)
            ax.legend(fontsize=7)
        fig.suptitle(f"{study.name}: paired difference against {base} (mean, 95 % CI)",
                     fontsize=10)
        save(fig, f"effects-vs-{UNSAFE.sub('_', base)}.png")
    return paths


# --------------------------------------------------------------------------- report
REPORT_BEGIN, REPORT_END = "<!-- study:begin -->", "<!-- study:end -->"


def _num(x: float, nd: int) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _digits(metric: str) -> int:
    return 0 if metric in ("throughput_vph", "bg_time_loss_s") else \
        2 if metric in ("bg_mean_speed_mps", "tracking_rms_m", "bg_time_loss_per_veh_s") else 1


def report_markdown(study: Study, out: str | Path) -> str:
    """Markdown of a finished sweep: the levels (mean over seeds per cell and variant) and
    the effects (paired differences with 95 % intervals) of the headline metrics."""
    import pandas as pd

    out = Path(out)
    cases = pd.read_csv(out / "cases.csv", keep_default_na=True)
    effects = pd.read_csv(out / "effects.csv")
    keys = study.grid_keys
    headline = study.metrics.headline()
    ok = cases[cases.status == "finished"]
    short = {m: m for m in headline}
    lines = [f"Study `{study.name}`: {len(cases)} cases, {int((cases.status == 'finished').sum())} "
             f"finished; seeds {', '.join(map(str, study.seeds))}.", "",
             "Levels (mean over the seeds):", "",
             "| " + " | ".join(keys + ["variant"] + [short[m] for m in headline]) + " |",
             "| " + " | ".join(["---"] * (len(keys) + 1 + len(headline))) + " |"]
    for vals in itertools.product(*[v for _, v in study.grid]):
        cell = ok
        for k, v in zip(keys, vals):
            cell = cell[cell[k] == cell_value(v)]
        for var in study.variants:
            sub = cell[cell.variant == var.name]
            if not len(sub):
                continue
            means = [_num(float(sub[m].mean()), _digits(m)) if sub[m].notna().any() else "n/a"
                     for m in headline]
            lines.append("| " + " | ".join([fmt_value(v) for v in vals] + [var.name] + means)
                         + " |")
    eff_metrics = [m for m in headline if m in set(effects.metric)]
    lines += ["", "Effects (variant minus baseline, paired by seed: mean [95 % CI], n = "
              f"{len(study.seeds)} unless noted):", "",
              "| " + " | ".join(keys + ["variant - baseline"] + eff_metrics) + " |",
              "| " + " | ".join(["---"] * (len(keys) + 1 + len(eff_metrics))) + " |"]
    for name, base in study.comparisons:
        for vals in itertools.product(*[v for _, v in study.grid]):
            sel = effects[(effects.variant == name) & (effects.baseline == base)]
            for k, v in zip(keys, vals):
                sel = sel[sel[k] == cell_value(v)]
            if not len(sel):
                continue
            cells = []
            for m in eff_metrics:
                r = sel[sel.metric == m]
                if not len(r):
                    cells.append("")
                    continue
                r = r.iloc[0]
                nd = _digits(m)
                txt = (f"{r.diff_mean:+.{nd}f} [{_num(r.ci95_low, nd)}, {_num(r.ci95_high, nd)}]")
                if int(r.n) != len(study.seeds):
                    txt += f" (n={int(r.n)})"
                cells.append(txt)
            lines.append("| " + " | ".join([fmt_value(v) for v in vals] + [f"{name} - {base}"]
                                           + cells) + " |")
    return "\n".join(lines)


def replace_block(path: str | Path, text: str) -> None:
    """Replace the block between :data:`REPORT_BEGIN` and :data:`REPORT_END` of a Markdown
    file by ``text``; ValueError when the file has no such block."""
    path = Path(path)
    doc = path.read_text(encoding="utf-8")
    if REPORT_BEGIN not in doc or REPORT_END not in doc:
        raise ValueError(f"{path}: no {REPORT_BEGIN} ... {REPORT_END} block to replace")
    head, rest = doc.split(REPORT_BEGIN, 1)
    _, tail = rest.split(REPORT_END, 1)
    path.write_text(f"{head}{REPORT_BEGIN}\n{text}\n{REPORT_END}{tail}", encoding="utf-8")
