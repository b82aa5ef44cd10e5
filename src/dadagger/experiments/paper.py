"""The paper's numbers and the report's comparison with them: Table 1 beside ours and the
"Does the paper's claim hold?" checks, pure functions of ``report.summarise`` rows."""

from __future__ import annotations

import math

CAR_RACING = "dadagger/CarRacing-v0"
# The paper's Table 1 (Car Racing): % of 5 seeds whose final policy completes a lap, each +-20.
PAPER_TABLE1 = {"M=10": {0.1: 0, 0.2: 100, 0.4: 100}, "M=25": {0.1: 60, 0.2: 100, 0.4: 100},
                "Random": {0.1: 40, 0.2: 40, 0.4: 100}}
PAPER_TABLE1_STD = 20
HALF_CHEETAH = "HalfCheetah-v5"
CLAIM_ALPHA = 0.1  # the paper claims parity with DAgger at alpha = 0.1
# The paper's dataset construction: final dataset size from an empty start; the initial expert
# set of its other experiments
PAPER_ONESHOT_SIZE, PAPER_INITIAL_SIZE = 746, 1139


# --- formatting (shared with report) ----------------------------------------------------

def _f(x: float | None, digits: int = 1) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:,.{digits}f}"


def _pm(x: float | None, std: float | None, digits: int) -> str:
    return "" if x is None else f"{_f(x, digits)} ± {_f(std, digits)}"


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + \
        ["| " + " | ".join(r) + " |" for r in rows]


# --- Table 1 ----------------------------------------------------------------------------

def table1(summary: list[dict]) -> dict | None:
    """The paper's Table 1 beside ours: ``{"alphas": [...], "rows": [{label, cells: {alpha:
    {ours, ours_std, seeds, queries, paper}}}]}``; rows M=<members> for DADAgger, Random, and a
    DAgger row (alpha 1). None when a cell would hold two configurations."""
    alphas = sorted(({r["alpha"] for r in summary if r["method"] in ("dadagger", "random")}
                     | {a for cells in PAPER_TABLE1.values() for a in cells}) - {1.0})
    rows: dict[str, dict] = {}
    for r in summary:
        if r["method"] not in ("dadagger", "random", "dagger"):
            continue
        label = {"dadagger": f"M={r['members']}", "random": "Random",
                 "dagger": "DAgger"}[r["method"]]
        cells = rows.setdefault(label, {"label": label, "cells": {}})["cells"]
        alpha = 1.0 if r["method"] == "dagger" else r["alpha"]
        if alpha in cells:
            return None
        cells[alpha] = {"ours": r["lap_success_pct"], "ours_std": r["lap_success_std_pct"],
                        "seeds": r["seeds"], "queries": r["queries_mean"],
                        "loop_queries": r["loop_queries_mean"],
                        "test": r["test_success_pct"], "test_std": r["test_success_std_pct"],
                        "test_se": r["test_success_se_pct"],
                        "paper": PAPER_TABLE1.get(label, {}).get(alpha)}
    members = sorted({int(k[2:]) for k in [*rows, *PAPER_TABLE1] if k.startswith("M=")})
    order = [f"M={m}" for m in members] + ["Random"] + ["DAgger"] * ("DAgger" in rows)
    for label in order:  # the paper's rows and cells stay, even where we ran nothing
        cells = rows.setdefault(label, {"label": label, "cells": {}})["cells"]
        for alpha, paper in PAPER_TABLE1.get(label, {}).items():
            cells.setdefault(alpha, {"ours": None, "ours_std": None, "seeds": 0, "queries": None,
                                     "test": None, "test_std": None, "test_se": None, "paper": paper})
    return {"alphas": alphas, "rows": [rows[k] for k in order]}


def table1_markdown(table: dict) -> list[str]:
    alphas = table["alphas"] + [1.0] * any(1.0 in row["cells"] for row in table["rows"])
    header = ["", *[f"α={a:g}" for a in alphas]]
    body = []
    for row in table["rows"]:
        cells = []
        for alpha in alphas:
            c = row["cells"].get(alpha)
            if c is None:
                cells.append("")
                continue
            ours = ("n/a" if c["seeds"] else "not run") if c["ours"] is None else \
                f"{c['ours']:.0f} ± {c['ours_std']:.0f} (n={c['seeds']})"
            paper = "" if c["paper"] is None else f"; paper {c['paper']} ± {PAPER_TABLE1_STD}"
            queries = "" if c["queries"] is None else \
                f"; {c['queries']:,.0f} queries ({c['loop_queries']:,.0f} in the loop)"
            test = "" if c["test"] is None else f"; test {c['test']:.0f} ± {c['test_std']:.0f}%"
            cells.append(ours + paper + queries + test)
        body.append([row["label"], *cells])
    return _md_table(header, body)


# --- the claims -------------------------------------------------------------------------

CLAIM_RULE = ("A configuration *reaches DAgger's return* when its final return mean is at least "
              "DAgger's final return mean minus one std of DAgger's over seeds.")


def _versus_dagger(row: dict, ref: dict) -> tuple[str, bool]:
    """A clause comparing ``row`` with its DAgger row, and whether it reaches DAgger's return."""
    bar = ref["final_return_mean"] - (ref["final_return_std"] or 0.0)
    ok = row["final_return_mean"] >= bar
    return (f"final return {_pm(row['final_return_mean'], row['final_return_std'], 0)} "
            f"(n={row['seeds']}) = {_f(row['pct_of_dagger_return'])}% of DAgger's "
            f"{_pm(ref['final_return_mean'], ref['final_return_std'], 0)} (n={ref['seeds']}), "
            f"with {_f(row['pct_of_dagger_queries'])}% of its queries "
            f"({_f(row['queries_mean'], 0)} vs {_f(ref['queries_mean'], 0)}); "
            f"{_f(row['final_return_mean'], 0)} {'≥' if ok else '<'} {_f(bar, 0)}", ok)


def half_cheetah_claim(summary: list[dict], expert_return: float | None = None) -> list[str]:
    """Does DADAgger at alpha 0.1 reach DAgger's return (``CLAIM_RULE``), and does random
    querying at the same alpha; bullets computed from ``summarise`` rows."""
    rows = [r for r in summary if r["env"] == HALF_CHEETAH]
    daggers = {r["_dagger_key"]: r for r in rows if r["method"] == "dagger"}
    at = {(r["method"], r["_dagger_key"]): r for r in rows if r["alpha"] == CLAIM_ALPHA}
    a, verdicts = f"α={CLAIM_ALPHA:g}", {}
    lines = [f"Paper: DADAgger at {a} (10% of DAgger's queries) reaches DAgger's return. "
             + CLAIM_RULE, ""]
    ours = [r for r in rows if r["method"] == "dadagger" and r["alpha"] == CLAIM_ALPHA]
    if not ours:
        lines.append(f"- No finished DADAgger configuration at {a}: the claim cannot be checked.")
    for r in ours:
        if (ref := daggers.get(r["_dagger_key"])) is None:
            lines.append(f"- {r['configuration']}: no finished DAgger configuration to compare.")
            continue
        text, ok = _versus_dagger(r, ref)
        verdicts.setdefault(r["_dagger_key"], []).append(ok)
        lines.append(f"- **{r['configuration']}**: {text}: the claim "
                     f"**{'holds' if ok else 'does not hold'}**.")
    for key, oks in verdicts.items():
        if (rnd := at.get(("random", key))) is None:
            lines.append(f"- Random querying at {a} did not finish: whether disagreement "
                         "matters cannot be told from this sweep.")
            continue
        text, ok = _versus_dagger(rnd, daggers[key])
        then = ("these runs do not show that choosing by disagreement matters" if ok and any(oks)
                else "choosing by disagreement is what reaches DAgger here" if any(oks)
                else "where DADAgger does not" if ok else "neither reaches DAgger's return")
        lines.append(f"- Random querying at {a} (**{rnd['configuration']}**): {text}: it "
                     f"**{'does' if ok else 'does not'}** reach DAgger's return by the same "
                     f"rule; {then}.")
    best = max(rows, key=lambda r: r["final_return_mean"], default=None)
    if best is not None and expert_return is not None:
        reached = "it reaches" if best["final_return_mean"] >= expert_return else "none reaches"
        lines.append(f"- Paper: no variant reaches the expert. Here the best, "
                     f"{best['configuration']}, has {_f(best['pct_of_expert_return'])}% of the "
                     f"expert's return {expert_return:,.0f}: {reached} it.")
    return lines + [""]


def _lap(cell: dict | None) -> str:
    if cell is None or cell["ours"] is None:
        return "n/a" if cell and cell["seeds"] else "not run"
    return f"{cell['ours']:.0f} ± {cell['ours_std']:.0f} (n={cell['seeds']})"


def _than(x: float | None, y: float | None) -> str | None:
    if x is None or y is None:
        return None
    return "above" if x > y else "below" if x < y else "equal to"


def car_racing_claim(table: dict | None) -> list[str]:
    """Per alpha: DADAgger M=10 / M=25 lap success against random's, ours and the paper's
    (Table 1), and whether our ordering agrees with the paper's."""
    if table is None:
        return ["- The sweep varies keys other than the query rule, M and alpha: no comparison.",
                ""]
    rows = {r["label"]: r["cells"] for r in table["rows"]}
    ms = [k for k in rows if k.startswith("M=")]
    lines = ["Lap success, % of seeds (± binomial std over seeds), beside the paper's Table 1 "
             f"(each ± {PAPER_TABLE1_STD}: one seed of five is 20 points).", ""]
    for alpha in table["alphas"]:
        rnd = rows.get("Random", {}).get(alpha) or {"ours": None, "seeds": 0, "paper": None}
        paper = ", ".join(f"{m} {_f(rows[m].get(alpha, {}).get('paper'), 0) or '–'}"
                          for m in [*ms, "Random"])
        line = (f"- α={alpha:g}: ours " + ", ".join(f"{m} {_lap(rows[m].get(alpha))}" for m in ms)
                + f", random {_lap(rnd)}; paper {paper}.")
        if rnd["ours"] is None:
            lines.append(line + " Random querying at this α did not finish: no comparison.")
            continue
        parts = []
        for m in ms:
            cell = rows[m].get(alpha) or {}
            if (mine := _than(cell.get("ours"), rnd["ours"])) is None:
                parts.append(f"{m} not run")
                continue
            theirs = _than(cell.get("paper"), rnd["paper"])
            parts.append(f"{m} is {mine} random" + ("" if theirs is None else f" (paper: {theirs}; "
                         f"{'agrees' if theirs == mine else 'differs'})"))
        lines.append(line + " Ours: " + "; ".join(parts) + ".")
    return lines + [""] + _test_track_claim(rows, ms, table["alphas"])


def _test(cell: dict | None) -> str:
    return "–" if not cell or cell.get("test") is None else f"{cell['test']:.0f} ± {cell['test_std']:.0f}%"


def _apart(a: dict, b: dict) -> str:
    """Whether two test success rates differ by more than twice their combined standard error
    over seeds (unknown with one seed: then nothing counts as a difference)."""
    if a["test_se"] is None or b["test_se"] is None:
        return "not comparable (one seed) with"
    gap, noise = a["test"] - b["test"], 2 * math.hypot(a["test_se"], b["test_se"])
    return "indistinguishable from" if abs(gap) <= noise else "above" if gap > 0 else "below"


def _test_track_claim(rows: dict, ms: list[str], alphas: list[float]) -> list[str]:
    """Per alpha, the final policies' success on the unseen test tracks, where the runs had them:
    each rule against random and against DAgger (differences beyond 2 combined binomial stds)."""
    dagger = rows.get("DAgger", {}).get(1.0)
    cells = [c for r in rows.values() for c in r.values()]
    if not any(c.get("test") is not None for c in cells):
        return []
    lines = ["Success on the unseen test tracks (`test_episodes`; ± binomial std over all test "
             "episodes; a difference counts where it exceeds twice the combined standard error "
             "of the per-seed rates, as seeds, not tracks, are the independent samples)"
             + (f"; DAgger: {_test(dagger)} with {dagger['queries']:,.0f} queries." if dagger and
                dagger.get("test") is not None else "."), ""]
    for alpha in alphas:
        rnd = rows.get("Random", {}).get(alpha)
        parts = []
        for m in ms:
            cell = rows[m].get(alpha)
            if not cell or cell.get("test") is None:
                continue
            versus = [f"{_apart(cell, other)} {name}" for name, other in (("random", rnd), ("DAgger", dagger))
                      if other and other.get("test") is not None]
            parts.append(f"{m} {_test(cell)} ({cell['queries']:,.0f} queries; {', '.join(versus)})")
        if rnd and rnd.get("test") is not None:
            parts.append(f"random {_test(rnd)} ({rnd['queries']:,.0f} queries)")
        if parts:
            lines.append(f"- α={alpha:g}: " + "; ".join(parts) + ".")
    return lines + [""]


def empty_start_claim(summary: list[dict]) -> list[str]:
    """The dataset-construction claim: from an empty start, a small dataset on which a fresh
    policy, trained once, completes the lap."""
    lines = []
    for r in (r for r in summary if r["initial_episodes"] == 0):
        line = (f"- Empty start (**{r['configuration']}**): paper: the final dataset had "
                f"{PAPER_ONESHOT_SIZE} samples (the other experiments' initial set: "
                f"{PAPER_INITIAL_SIZE:,}) and a fresh policy trained once on it completes the "
                "lap. Ours: ")
        if not r["oneshot_seeds"]:
            line += "no oneshot.json yet (the run config needs `oneshot: true`)."
        elif r["oneshot_success_pct"] is None:
            line += "the environment defines no success."
        else:
            k = round(r["oneshot_success_pct"] * r["oneshot_seeds"] / 100)
            line += (f"{_f(r['oneshot_dataset_size'], 0)} samples on average; the fresh policy "
                     f"completed all its evaluation laps in {k} of {r['oneshot_seeds']} seeds "
                     f"({_pm(r['oneshot_success_pct'], r['oneshot_success_std_pct'], 0)}%).")
        lines.append(line)
    return lines + [""] * bool(lines)


def claim_markdown(summary: list[dict], envs: set[str], table: dict | None,
                   expert_return: float | None) -> list[str]:
    body = half_cheetah_claim(summary, expert_return) if HALF_CHEETAH in envs else []
    if CAR_RACING in envs and any(r["initial_episodes"] > 0 for r in summary):
        body += car_racing_claim(table)
    if CAR_RACING in envs:
        body += empty_start_claim(summary)
    return ["## Does the paper's claim hold?", "", *body] if body else []
