"""The report's figures: return/success curves, and histograms of the expert's steering labels
in the final datasets (the paper's Figure of label balance), with the numbers behind them.

``histogram_panels`` is a pure function of run records and their labels; ``read_labels`` is the
only part that opens ``dataset.h5`` files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dadagger.data import SOURCES, DatasetStore
from dadagger.errors import UserError
from dadagger.experiments.paper import CAR_RACING

HIST_BINS = 20  # the paper's 20 steering classes
NEAR_STRAIGHT = 0.1  # |steering| below this counts as driving straight
HIST_MEMBERS = 10  # the paper's histograms show DADAgger with M=10


def _new_figure(figsize: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)  # no pyplot: Agg canvas, no global backend state
    FigureCanvasAgg(fig)
    return fig


def plot_curves(curve_list: list[dict], path: Path, metric: str,
                expert_return: float | None) -> None:
    """Two panels: ``metric`` (return or success) vs iteration and vs cumulative expert queries;
    mean line and std band per configuration, DAgger dashed, expert level dotted."""
    import matplotlib
    from matplotlib.ticker import MaxNLocator

    fig = _new_figure((12, 4.5))
    axes = fig.subplots(1, 2, sharey=True)
    colours = matplotlib.colormaps["tab10" if len(curve_list) <= 10 else "tab20"]
    for k, c in enumerate(curve_list):
        mean, std = np.array(c[f"{metric}_mean"]), np.array(c[f"{metric}_std"])
        dagger = c["method"] == "dagger"
        style = {"color": "black" if dagger else colours(k % colours.N),
                 "ls": "--" if dagger else "-"}
        shown = np.isfinite(mean)  # iterations without an evaluation (eval_every > 1) are skipped
        mean, std = mean[shown], std[shown]
        for ax, x in zip(axes, (c["iteration"], c["queries"])):
            x = np.asarray(x)[shown]
            ax.plot(x, mean, label=f"{c['configuration']} (n={c['seeds']})", lw=1.6, **style)
            ax.fill_between(x, mean - std, mean + std, color=style["color"], alpha=0.15, lw=0)
    if metric == "return" and expert_return is not None:
        for ax in axes:
            ax.axhline(expert_return, color="grey", ls=":", lw=1.5, label="expert")
    queries = [q for c in curve_list for q in c["queries"]]
    if queries and min(queries) > 0 and max(queries) >= 10 * min(queries):
        axes[1].set_xscale("log")  # DAgger buys several times the labels of alpha=0.1
    axes[0].xaxis.set_major_locator(MaxNLocator(integer=True))
    ylabel = "eval return" if metric == "return" else "eval success rate (%)"
    if metric == "success":
        axes[0].set_ylim(-5, 105)
    axes[0].set(xlabel="iteration", ylabel=ylabel)
    axes[1].set(xlabel="cumulative expert queries")
    axes[1].legend(fontsize=7, loc="best")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{'Return' if metric == 'return' else 'Success rate'}: mean ± std over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_test_success(summary: list[dict], path: Path) -> bool:
    """Test-track success (mean ± standard error over seeds) against mean total expert queries,
    one marker per configuration; False (and no file) where no configuration has test runs."""
    rows = [r for r in summary if r.get("test_success_pct") is not None]
    if not rows:
        return False
    import matplotlib

    fig = _new_figure((8, 4.5))
    ax = fig.subplots()
    markers = {"dadagger": "o", "random": "s", "dagger": "*", "threshold": "^"}
    colours = matplotlib.colormaps["tab10" if len(rows) <= 10 else "tab20"]
    for k, r in enumerate(rows):
        dagger = r["method"] == "dagger"
        ax.errorbar(r["queries_mean"], r["test_success_pct"], yerr=r["test_success_se_pct"] or 0,
                    fmt=markers.get(r["method"], "o"), color="black" if dagger else colours(k % colours.N),
                    ms=10 if dagger else 6, capsize=3, label=f"{r['configuration']} (n={r['test_seeds']})")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set(xlabel="total expert queries (mean per run)", ylabel="test-track success (%)",
           ylim=(-5, 105), title="Final policy on unseen test tracks: mean ± s.e. over seeds")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


# --- label histograms -------------------------------------------------------------------

def _panel_name(config: dict) -> str | None:
    """The paper's name of a configuration's histogram, or None where the paper shows none."""
    method, alpha = config["method"], config["alpha"]
    name = {"dagger": "DAgger", "dadagger": f"DADAgger M={config['members']} α={alpha:g}",
            "random": f"random α={alpha:g}", "threshold": "threshold"}.get(method, method)
    if config["initial_episodes"] == 0:
        return f"empty start: {name}"
    if method == "dagger" or (method == "dadagger" and config["members"] == HIST_MEMBERS):
        return name
    return None


def _group_by_config(runs: list[dict]) -> dict[str, list[dict]]:
    from dadagger.experiments.report import configuration_label  # report imports this module

    groups: dict[str, list[dict]] = {}
    for run in runs:
        if run["status"] == "finished":
            groups.setdefault(configuration_label(run["name"]), []).append(run)
    return groups


def histogram_runs(runs: list[dict]) -> list[str]:
    """Names of the finished runs whose datasets the histograms need: those of the shown
    configurations, and one run with an initial set where none of those has one."""
    finished = [r for r in runs if r["status"] == "finished"]
    shown = [r for r in finished if _panel_name(r["config"]) is not None]
    if not any(r["config"]["initial_episodes"] > 0 for r in shown):
        shown += [r for r in finished if r["config"]["initial_episodes"] > 0][:1]
    return [r["name"] for r in shown]


def read_labels(runs: list[dict], names: list[str]) -> tuple[dict, list[str]] | None:
    """``({run name: {"action": (N,), "source": (N,)}}, [missing or unreadable notes])`` for the
    named runs; None when the action is not 1-D (no steering histogram to draw)."""
    by_name = {r["name"]: r for r in runs}
    labels, missing = {}, []
    for name in names:
        path = Path(by_name[name].get("path") or "") / "dataset.h5"
        if not path.is_file():
            missing.append(f"{name}: no dataset.h5")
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
    return {"title": title, "configuration": configuration, "seeds": seeds,
            "size_per_seed": len(pooled) / seeds if seeds else None, "near_straight": near,
            "counts": counts.tolist(), "edges": edges.tolist()}


def histogram_panels(runs: list[dict], labels: dict) -> list[dict]:
    """Panels in the paper's order: the initial set of one finished run (where it has one),
    DAgger, DADAgger M=10 by decreasing alpha, then empty starts. Each configuration panel
    pools the final datasets of its finished runs that have labels; ``size_per_seed`` is the
    mean dataset size over those runs, ``near_straight`` the share of |label| < 0.1."""
    groups = _group_by_config(runs)
    panels = []
    initial = next((n for g in groups.values() for r in g for n in [r["name"]]
                    if n in labels and r["config"]["initial_episodes"] > 0
                    and (labels[n]["source"] == SOURCES["initial"]).any()), None)
    if initial is not None:
        rows = labels[initial]["source"] == SOURCES["initial"]
        panels.append(_panel(f"initial set ({initial})", [labels[initial]["action"][rows]], 1,
                             "initial set"))
    chosen = []
    for label, group in groups.items():
        name = _panel_name(group[0]["config"])
        have = [labels[r["name"]]["action"] for r in group if r["name"] in labels]
        if name is not None and have:
            cfg = group[0]["config"]
            rank = (name.startswith("empty"), cfg["method"] != "dagger", -cfg["alpha"], label)
            chosen.append((rank, name, have, label))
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
    for ax, p in zip(axes, panels):
        edges = np.array(p["edges"])
        ax.axvspan(-NEAR_STRAIGHT, NEAR_STRAIGHT, color="orange", alpha=0.2, lw=0)
        ax.bar(edges[:-1], p["counts"], width=np.diff(edges), align="edge", color="tab:blue",
               edgecolor="white", lw=0.5)
        size = "" if p["size_per_seed"] is None else f"{p['size_per_seed']:,.0f}"
        per = " samples" if p["configuration"] == "initial set" else \
            f" samples/seed (n={p['seeds']})"
        near = "" if p["near_straight"] is None else \
            f"; near-straight {100 * p['near_straight']:.0f}%"
        ax.set_title(f"{p['title']}\n{size}{per}{near}", fontsize=9)
        ax.set(xlim=(-1, 1), xticks=np.linspace(-1, 1, 5), xlabel="expert steering label",
               ylabel="count")
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"Expert steering labels ({HIST_BINS} bins; shaded: |steering| < "
                 f"{NEAR_STRAIGHT:g})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def histogram_markdown(panels: list[dict], missing: list[str], figure: str) -> list[str]:
    lines = ["## Steering labels in the final datasets", "",
             f"Expert steering labels, {HIST_BINS} equal bins over [-1, 1] (the number of steering "
             "classes); each configuration pools the final `dataset.h5` of its finished seeds, "
             "each panel has its own y scale. *near-straight*: share of labels with "
             f"|steering| < {NEAR_STRAIGHT:g}." + (" The initial set is the iteration-0 expert "
             "data of one run." if panels[0]["configuration"] == "initial set" else ""), "",
             f"![{figure}]({figure})", "",
             "| configuration | seeds | mean dataset size | near-straight % |", "|---|---|---|---|"]
    for p in panels:
        size = "" if p["size_per_seed"] is None else f"{p['size_per_seed']:,.0f}"
        near = "" if p["near_straight"] is None else f"{100 * p['near_straight']:.1f}"
        lines.append(f"| {p['title']} | {p['seeds']} | {size} | {near} |")
    lines.append("")
    if missing:
        lines += ["Skipped (dataset missing or unreadable):", ""]
        lines += [f"- {m}" for m in missing] + [""]
    return lines


def write_histograms(runs: list[dict], path: Path) -> list[str]:
    """Draw ``path`` and return its markdown section; [] where there is nothing to draw."""
    loaded = read_labels(runs, histogram_runs(runs))
    if loaded is None:
        return []
    labels, missing = loaded
    panels = histogram_panels(runs, labels)
    if not panels:  # nothing read: the action's size is unknown, so only where it is steering
        if not missing or {r["config"]["env"] for r in runs if r["config"]} != {CAR_RACING}:
            return []
        return ["## Steering labels in the final datasets", "", "No histogram: no dataset "
                "of a shown configuration could be read:", "", *[f"- {m}" for m in missing], ""]
    plot_histograms(panels, path)
    return histogram_markdown(panels, missing, path.name)
