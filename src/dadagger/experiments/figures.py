"""The report's figures: return/success curves, label efficiency (return against expert labels),
test success, and histograms of the expert's steering labels in the final datasets (the paper's
Figure of label balance), with the numbers behind them.

Every figure draws ``records.configurations``, the report's one grouping of runs, and asks a
configuration's rule (not its method's name) how to draw it. ``histogram_panels`` is a pure
function of run records and their labels; ``read_labels`` is the only part that opens datasets.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from dadagger.errors import UserError
from dadagger.experiments.efficiency import LEVELS, iteration_points, mean_curve, usable_expert
from dadagger.experiments.paper import CAR_RACING
from dadagger.experiments.records import (
    Configuration,
    configurations,
    display_names,
    has_start_set,
    is_reference,
    rule_of,
)
from dadagger.storage.atomic import atomic_write_bytes
from dadagger.storage.data import SOURCES, DatasetStore

HIST_BINS = 20  # the paper's 20 steering classes
NEAR_STRAIGHT = 0.1  # |steering| below this counts as driving straight
HIST_MEMBERS = 10  # the paper's histograms show DADAgger with M=10
REFERENCE_STYLE = {"color": "black", "ls": "--"}  # DAgger, in every figure


def _new_figure(figsize: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)  # no pyplot: Agg canvas, no global backend state
    FigureCanvasAgg(fig)
    return fig


def _colours(n: int):
    import matplotlib

    return matplotlib.colormaps["tab10" if n <= 10 else "tab20"]


def _marker(config: dict) -> str:
    """DAgger a star; rules that score disagreement circles (triangles where they cut by a
    threshold, not a fraction); rules that do not score, squares."""
    rule = rule_of(config)
    if is_reference(config):
        return "*"
    if rule.needs_scores:
        return "o" if "alpha" in rule.parameters() else "^"
    return "s"


def _marker_of(curve: dict) -> str:
    return "*" if curve["reference"] else "o"


FEW_POINTS = 6  # fewer evaluations than this within the axis: drawn as points, not a line


def _as_points(labels: np.ndarray, right: float) -> bool:
    """Whether a curve with evaluations at ``labels`` is drawn as its points on an axis that
    ends at ``right``: where fewer than ``FEW_POINTS`` lie within it, a line would stand for
    label counts between them that the runs never had."""
    return int(np.sum(np.asarray(labels) <= right)) < FEW_POINTS


def _rule_styles(confs: list[Configuration]) -> dict[str, dict]:
    """A colour per rule and a line style per configuration of that rule (its alphas, ...);
    DAgger black and dashed."""
    import matplotlib

    rules_seen = list(dict.fromkeys(c.rule.name for c in confs if not c.reference))
    colours = matplotlib.colormaps["tab10" if len(rules_seen) <= 10 else "tab20"]
    lines = ["-", "-.", ":", (0, (5, 1)), (0, (1, 3))]
    count: dict[str, int] = {}
    out: dict[str, dict] = {}
    for c in confs:
        if c.reference:
            out[c.key] = dict(REFERENCE_STYLE)
            continue
        k = count[c.rule.name] = count.get(c.rule.name, -1) + 1
        out[c.key] = {
            "color": colours(rules_seen.index(c.rule.name) % colours.N),
            "ls": lines[k % len(lines)],
        }
    return out


def plot_curves(
    curve_list: list[dict], path: Path, metric: str, experts: dict[str, float] | None = None
) -> None:
    """Per env a row of two panels: ``metric`` (return or success) vs iteration and vs mean
    cumulative expert queries; mean and a band of ± its standard error over seeds per
    configuration, DAgger dashed, the expert's return dotted. Against queries every evaluation
    is a marker, and DAgger (whose iterations buy hundreds of labels each) or a configuration
    with few evaluations (``_as_points``) is its markers and error bars only, no line through
    label counts it never had."""
    from matplotlib.ticker import MaxNLocator

    envs = list(
        dict.fromkeys(
            c["env"]
            for c in curve_list  # those where the metric is defined
            if np.isfinite(np.array(c[f"{metric}_mean"], dtype=float)).any()
        )
    )
    fig = _new_figure((12, 4.5 * max(len(envs), 1)))
    grid = np.atleast_2d(fig.subplots(len(envs), 2, sharey="row", squeeze=False))
    for axes, env in zip(grid, envs, strict=True):
        mine = [c for c in curve_list if c["env"] == env]
        colours = _colours(len(mine))
        top = max(q for c in mine for q in c["queries"])
        for k, c in enumerate(mine):
            mean, err = np.array(c[f"{metric}_mean"]), np.array(c[f"{metric}_se"])
            style = (
                REFERENCE_STYLE if c["reference"] else {"color": colours(k % colours.N), "ls": "-"}
            )
            # iterations without an evaluation (eval_every > 1) are skipped
            shown = np.isfinite(mean)
            mean, err = mean[shown], err[shown]
            label = f"{c['configuration']} (n={c['seeds']})"
            x = np.asarray(c["iteration"])[shown]
            axes[0].plot(x, mean, label=label, lw=1.6, **style)
            axes[0].fill_between(x, mean - err, mean + err, color=style["color"], alpha=0.15, lw=0)
            q = np.asarray(c["queries"], dtype=float)[shown]
            if c["reference"] or _as_points(q, top):  # DAgger: hundreds of labels apart
                axes[1].errorbar(
                    q,
                    mean,
                    yerr=err,
                    fmt=_marker_of(c),
                    color=style["color"],
                    ms=6,
                    capsize=3,
                    label=label,
                )
                continue
            axes[1].plot(q, mean, label=label, lw=1.6, marker=".", ms=4, **style)
            axes[1].fill_between(q, mean - err, mean + err, color=style["color"], alpha=0.15, lw=0)
        expert = (experts or {}).get(env)
        if metric == "return" and expert is not None:
            for ax in axes:
                ax.axhline(expert, color="grey", ls=":", lw=1.5, label="expert")
        queries = [q for c in mine for q in c["queries"]]
        if queries and min(queries) > 0 and max(queries) >= 10 * min(queries):
            axes[1].set_xscale("log")  # DAgger buys several times the labels of alpha=0.1
        axes[0].xaxis.set_major_locator(MaxNLocator(integer=True))
        if metric == "success":
            axes[0].set_ylim(-5, 105)
        axes[0].set(
            xlabel="iteration",
            ylabel=("eval return" if metric == "return" else "eval success rate (%)")
            + (f"\n{env}" if len(envs) > 1 else ""),
        )
        axes[1].set(xlabel="cumulative expert queries (mean over seeds)")
        axes[1].legend(fontsize=7, loc="best")
        for ax in axes:
            ax.grid(alpha=0.3)
    fig.suptitle(f"{'Return' if metric == 'return' else 'Success rate'}: mean ± s.e. over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_label_efficiency(
    confs: list[Configuration], path: Path, experts: dict[str, float], horizon: dict[str, float]
) -> bool:
    """Per env with a positive expert return, one panel: evaluation return against cumulative
    expert labels, the mean over seeds with a band of ± its standard error, over the labels every
    seed covers; a configuration with few evaluations in view (``_as_points``, e.g. DAgger) is
    drawn as its points instead: per iteration, the mean return ± s.e. at the mean label count
    (± s.e. of that count); the expert's return and its 80/90/95% dotted, the AUC horizon dashed.
    False (no file) where no env has an expert return."""
    envs = [e for e in dict.fromkeys(c.env for c in confs) if usable_expert(experts.get(e))]
    if not envs:
        return False
    fig = _new_figure((11, 4.8 * len(envs)))
    axes = np.atleast_1d(fig.subplots(len(envs), 1, squeeze=False)).ravel()
    for ax, env in zip(axes, envs, strict=True):
        mine = [c for c in confs if c.env == env]
        names, styles = display_names(mine), _rule_styles(mine)
        ends = [
            max(r["metrics"][-1]["cumulative_queries"] for r in c.runs)
            for c in mine
            if not c.reference
        ]
        right = 1.25 * max(ends) if ends else None
        for c in mine:
            points = iteration_points(c)
            if right is not None and points is not None and _as_points(points[0], right):
                x, x_err, mean, err = points
                beyond = int(np.sum(x > right))
                ax.errorbar(
                    x,
                    mean,
                    xerr=x_err,
                    yerr=err,
                    fmt=_marker(c.config),
                    ms=7,
                    capsize=3,
                    color=styles[c.key]["color"],
                    label=f"{names[c.key]} (n={len(c.runs)}; per iteration"
                    + (f", {beyond} more beyond the axis)" if beyond else ")"),
                )
                continue
            curve = mean_curve(c)
            if curve is None:
                continue
            x, mean, err = curve
            ax.plot(x, mean, lw=1.6, label=f"{names[c.key]} (n={len(c.runs)})", **styles[c.key])
            ax.fill_between(
                x, mean - err, mean + err, color=styles[c.key]["color"], alpha=0.12, lw=0
            )
        if right is not None:  # DAgger buys many times the labels: the others' range
            ax.set_xlim(0, right)
        for level in (100, *LEVELS):
            ax.axhline(
                experts[env] * level / 100, color="grey", ls=":", lw=1.5 if level == 100 else 0.8
            )
        ax.axvline(
            horizon[env], color="grey", ls="--", lw=0.8, label=f"AUC horizon {horizon[env]:,.0f}"
        )
        ax.set(
            xlabel="cumulative expert labels",
            ylabel="eval return",
            title=f"{env}: mean ± s.e. over seeds (grey dotted: the expert, its 95/90/80%)",
        )
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def _nan_mean_se(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the mean and standard error over the rows that are not NaN (NaN / 0 where
    none / one is).

    Examples:
        >>> mean, err = _nan_mean_se(np.array([[1.0, np.nan, np.nan], [3.0, 2.0, np.nan]]))
        >>> mean.tolist()[:2], err.tolist()
        ([2.0, 2.0], [1.0, 0.0, 0.0])
    """
    known = ~np.isnan(values)
    counts = known.sum(axis=0)
    filled = np.where(known, values, 0.0)
    mean = np.where(counts > 0, filled.sum(axis=0) / np.maximum(counts, 1), np.nan)
    squares = np.where(known, (values - mean) ** 2, 0.0).sum(axis=0)
    err = np.sqrt(squares / np.maximum(counts - 1, 1) / np.maximum(counts, 1))
    return mean, np.where(counts > 1, err, 0.0)


def plot_missed(confs: list[Configuration], path: Path) -> bool:
    """The authors' failure mode (runs with ``diagnose_missed``): per configuration, the share of
    the states the learner got wrong that the rule did not select, against the iteration (mean ±
    s.e. over seeds). False (no file) where no run measured it."""
    measured = [
        c
        for c in confs
        if any(row.get("missed_wrong_share") is not None for r in c.runs for row in r["metrics"])
    ]
    if not measured:
        return False
    fig = _new_figure((9, 4.8))
    ax = fig.subplots()
    names, styles = display_names(measured), _rule_styles(measured)
    for c in measured:
        n = min(len(r["metrics"]) for r in c.runs)
        share = np.array(
            [
                [
                    np.nan
                    if row.get("missed_wrong_share") is None
                    else 100 * row["missed_wrong_share"]
                    for row in r["metrics"][:n]
                ]
                for r in c.runs
            ]
        )
        mean, err = _nan_mean_se(share)
        x = np.arange(n)
        ax.plot(x, mean, lw=1.6, label=f"{names[c.key]} (n={len(c.runs)})", **styles[c.key])
        ax.fill_between(x, mean - err, mean + err, color=styles[c.key]["color"], alpha=0.12, lw=0)
    ax.set(
        xlabel="iteration",
        ylabel="% of wrongly acted states not selected",
        ylim=(0, 100),
        title="Confidently wrong: states the learner got wrong that the rule did not query",
    )
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def plot_test_success(summary: list[dict], path: Path) -> bool:
    """Test-track success (mean ± standard error over seeds) against mean total expert queries,
    one marker per configuration; False (and no file) where no configuration has test runs."""
    rows = [r for r in summary if r.get("test_success_pct") is not None]
    if not rows:
        return False
    fig = _new_figure((8, 4.5))
    ax = fig.subplots()
    colours = _colours(len(rows))
    for k, r in enumerate(rows):
        dagger = is_reference(r)
        ax.errorbar(
            r["queries_mean"],
            r["test_success_pct"],
            yerr=r["test_success_se_pct"] or 0,
            fmt=_marker(r),
            color="black" if dagger else colours(k % colours.N),
            ms=10 if dagger else 6,
            capsize=3,
            label=f"{r['configuration']} (n={r['test_seeds']})",
        )
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set(
        xlabel="total expert queries (mean per run)",
        ylabel="test-track success (%)",
        ylim=(-5, 105),
        title="Final policy on unseen test tracks: mean ± s.e. over seeds",
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


# --- label histograms -------------------------------------------------------------------


def _panel_name(c: Configuration) -> str | None:
    """The title of a configuration's histogram (its rule's name), or None where the paper shows
    none: it shows DAgger and the M=10 disagreement rule, and every empty start."""
    if not has_start_set(c.config):
        return f"empty start: {c.name}"
    if c.reference or (c.rule.needs_scores and c.config["members"] == HIST_MEMBERS):
        return c.name
    return None


def _steering_configurations(runs: list[dict]) -> list[Configuration]:
    return [c for c in configurations(runs) if c.env == CAR_RACING]


def histogram_runs(runs: list[dict]) -> list[str]:
    """Names of the finished Car Racing runs whose datasets the histograms need: those of the
    shown configurations, and one run with a start set where none of those has one."""
    confs = _steering_configurations(runs)
    shown = [r for c in confs if _panel_name(c) is not None for r in c.runs]
    if not any(has_start_set(r["config"]) for r in shown):
        shown += [r for c in confs for r in c.runs if has_start_set(r["config"])][:1]
    return [r["name"] for r in shown]


def read_labels(runs: list[dict], names: list[str]) -> tuple[dict, list[str]] | None:
    """``({run name: {"action": (N,), "source": (N,)}}, [missing or unreadable notes])`` for the
    named runs; None when the action is not 1-D (no steering histogram to draw)."""
    by_name = {r["name"]: r for r in runs}
    labels, missing = {}, []
    for name in names:
        path = Path(by_name[name].get("path") or "") / "dataset"
        if not DatasetStore.exists(path):
            missing.append(f"{name}: no dataset")
            continue
        try:
            store = DatasetStore(path)
        except UserError as exc:
            missing.append(f"{name}: {exc}")
            continue
        if not len(store):
            labels[name] = {"action": np.empty(0), "source": np.empty(0, np.uint8)}
            continue
        action = np.asarray(store["action"], dtype=np.float64).reshape(len(store), -1)
        if action.shape[1] != 1:
            return None
        labels[name] = {"action": action[:, 0], "source": np.asarray(store["source"])}
    return labels, missing


def _panel(title: str, actions: list[np.ndarray], seeds: int, configuration: str) -> dict:
    pooled = np.concatenate(actions) if actions else np.empty(0)
    counts, edges = np.histogram(np.clip(pooled, -1, 1), bins=HIST_BINS, range=(-1, 1))
    near = float(np.mean(np.abs(pooled) < NEAR_STRAIGHT)) if len(pooled) else None
    return {
        "title": title,
        "configuration": configuration,
        "seeds": seeds,
        "size_per_seed": len(pooled) / seeds if seeds else None,
        "near_straight": near,
        "counts": counts.tolist(),
        "edges": edges.tolist(),
    }


def histogram_panels(runs: list[dict], labels: dict) -> list[dict]:
    """Panels in the paper's order: the initial set of one finished run (where it has one),
    DAgger, DADAgger M=10 by decreasing alpha, then empty starts. Each configuration panel
    pools the final datasets of its finished runs that have labels; ``size_per_seed`` is the
    mean dataset size over those runs, ``near_straight`` the share of |label| < 0.1."""
    confs = _steering_configurations(runs)
    panels = []
    # the start set every rule of a seed shares, from DAgger's run where there is one
    initial = next(
        (
            r["name"]
            for c in sorted(confs, key=lambda c: not c.reference)
            for r in c.runs
            if r["name"] in labels
            and has_start_set(r["config"])
            and (labels[r["name"]]["source"] == SOURCES["initial"]).any()
        ),
        None,
    )
    if initial is not None:
        rows = labels[initial]["source"] == SOURCES["initial"]
        panels.append(
            _panel(f"initial set ({initial})", [labels[initial]["action"][rows]], 1, "initial set")
        )
    chosen = []
    for c in confs:
        name = _panel_name(c)
        have = [labels[r["name"]]["action"] for r in c.runs if r["name"] in labels]
        if name is not None and have:
            rank = (not has_start_set(c.config), not c.reference, -c.config["alpha"], c.label)
            chosen.append((rank, name, have, c.label))
    names = [c[1] for c in chosen]
    for _, name, have, label in sorted(chosen):
        title = name if names.count(name) == 1 else f"{name} ({label})"
        panels.append(_panel(title, have, len(have), label))
    return panels


def plot_histograms(panels: list[dict], path: Path) -> None:
    """One count histogram per panel, each with its own y scale; the near-straight band shaded."""
    ncols = min(len(panels), 3)
    nrows = -(-len(panels) // ncols)
    fig = _new_figure((max(4.4 * ncols, 6.0), 3.4 * nrows))  # room for the title of one panel
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax, p in zip(axes, panels, strict=False):  # the grid's spare axes are hidden below
        edges = np.array(p["edges"])
        ax.axvspan(-NEAR_STRAIGHT, NEAR_STRAIGHT, color="orange", alpha=0.2, lw=0)
        ax.bar(
            edges[:-1],
            p["counts"],
            width=np.diff(edges),
            align="edge",
            color="tab:blue",
            edgecolor="white",
            lw=0.5,
        )
        size = "" if p["size_per_seed"] is None else f"{p['size_per_seed']:,.0f}"
        per = (
            " samples" if p["configuration"] == "initial set" else f" samples/seed (n={p['seeds']})"
        )
        near = (
            "" if p["near_straight"] is None else f"; near-straight {100 * p['near_straight']:.0f}%"
        )
        ax.set_title(f"{p['title']}\n{size}{per}{near}", fontsize=9)
        ax.set(
            xlim=(-1, 1),
            xticks=np.linspace(-1, 1, 5),
            xlabel="expert steering label",
            ylabel="count",
        )
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    fig.suptitle(
        f"Expert steering labels ({HIST_BINS} bins; shaded: |steering| < {NEAR_STRAIGHT:g})",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def histogram_markdown(panels: list[dict], missing: list[str], figure: str) -> list[str]:
    lines = [
        "## Steering labels in the final datasets",
        "",
        f"Expert steering labels, {HIST_BINS} equal bins over [-1, 1] (the number of steering "
        "classes); each configuration pools the final dataset of its finished seeds, "
        "each panel has its own y scale. *near-straight*: share of labels with "
        f"|steering| < {NEAR_STRAIGHT:g}."
        + (
            " The initial set is the iteration-0 expert data of one run."
            if panels[0]["configuration"] == "initial set"
            else ""
        ),
        "",
        f"![{figure}]({figure})",
        "",
        "| configuration | seeds | mean dataset size | near-straight % |",
        "|---|---|---|---|",
    ]
    for p in panels:
        size = "" if p["size_per_seed"] is None else f"{p['size_per_seed']:,.0f}"
        near = "" if p["near_straight"] is None else f"{100 * p['near_straight']:.1f}"
        lines.append(f"| {p['title']} | {p['seeds']} | {size} | {near} |")
    lines.append("")
    if missing:
        lines += ["Skipped (dataset missing or unreadable):", ""]
        lines += [f"- {m}" for m in missing] + [""]
    return lines


def histogram_csv(panels: list[dict]) -> str:
    """The histograms' numbers, one row per panel: title, configuration, seeds, mean dataset
    size, near-straight share, then the count of each of the ``HIST_BINS`` bins (named by their
    left edge), from which label_histograms.png is redrawn without the datasets."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    head = ["panel", "configuration", "seeds", "size_per_seed", "near_straight"]
    writer.writerow(head + [f"bin_{e:+.1f}" for e in panels[0]["edges"][:-1]])
    for p in panels:
        size, near = (
            "" if p[k] is None else f"{p[k]:.6g}" for k in ("size_per_seed", "near_straight")
        )
        writer.writerow([p["title"], p["configuration"], p["seeds"], size, near, *p["counts"]])
    return buf.getvalue()


def write_histograms(runs: list[dict], path: Path) -> list[str]:
    """Draw ``path``, write its numbers beside it (``histogram_csv``: the same name, .csv) and
    return its markdown section; [] where there is nothing to draw."""
    loaded = read_labels(runs, histogram_runs(runs))
    if loaded is None:
        return []
    labels, missing = loaded
    panels = histogram_panels(runs, labels)
    if not panels:  # nothing read (histogram_runs picks Car Racing runs only: steering)
        if not missing:
            return []
        return [
            "## Steering labels in the final datasets",
            "",
            "No histogram: no dataset of a shown configuration could be read:",
            "",
            *[f"- {m}" for m in missing],
            "",
        ]
    plot_histograms(panels, path)
    atomic_write_bytes(path.with_suffix(".csv"), histogram_csv(panels).encode())
    return histogram_markdown(panels, missing, path.name)
