"""The paper's numbers and the report's comparison with them: Table 1 beside ours and the
"Does the paper's claim hold?" checks, pure functions of ``report.summarise`` rows.

Table 1 and the claims are about the paper's own rules (top-alpha DADAgger, random, DAgger), so
this module names them; every verdict is ``stats.versus``: beyond the seed noise or within it.
"""

from __future__ import annotations

from dadagger.experiments.records import DAGGER, RANDOM
from dadagger.experiments.stats import TEST_RULE, noise, versus
from dadagger.experiments.text import md_table as _md_table
from dadagger.experiments.text import num as _f
from dadagger.experiments.text import pm as _pm

CAR_RACING = "dadagger/CarRacing-v0"
PAPER_RULE = "dadagger"  # the paper's rule: the top-alpha fraction by disagreement
# The paper's Table 1 (Car Racing): % of 5 seeds whose final policy completes a lap, each +-20.
PAPER_TABLE1 = {
    "M=10": {0.1: 0, 0.2: 100, 0.4: 100},
    "M=25": {0.1: 60, 0.2: 100, 0.4: 100},
    "Random": {0.1: 40, 0.2: 40, 0.4: 100},
}
PAPER_TABLE1_STD = 20
HALF_CHEETAH = "HalfCheetah-v5"
CLAIM_ALPHA = 0.1  # the paper claims parity with DAgger at alpha = 0.1
# The paper's dataset construction: final dataset size from an empty start; the initial expert
# set of its other experiments
PAPER_ONESHOT_SIZE, PAPER_INITIAL_SIZE = 746, 1139
_EMPTY_CELL = {
    "ours": None,
    "ours_se": None,
    "seeds": 0,
    "queries": None,
    "loop_queries": None,
    "test": None,
    "test_se": None,
    "test_binomial": None,
}


# --- Table 1 ----------------------------------------------------------------------------


def _table1_label(row: dict) -> str | None:
    return {PAPER_RULE: f"M={row['members']}", RANDOM: "Random", DAGGER: "DAgger"}.get(
        row["method"]
    )


def table1(summary: list[dict]) -> dict | None:
    """The paper's Table 1 beside ours: ``{"alphas": [...], "rows": [{label, cells: {alpha:
    {ours, ours_se, seeds, queries, loop_queries, test, test_se, test_binomial, paper}}}]}``;
    rows M=<members> for DADAgger, Random, and a DAgger row (alpha 1). None when a cell would
    hold two configurations."""
    ours = [(label, r) for r in summary if (label := _table1_label(r)) is not None]
    alphas = sorted(
        (
            {r["alpha"] for _, r in ours if r["method"] != DAGGER}
            | {a for cells in PAPER_TABLE1.values() for a in cells}
        )
        - {1.0}
    )
    rows: dict[str, dict] = {}
    for label, r in ours:
        cells = rows.setdefault(label, {"label": label, "cells": {}})["cells"]
        alpha = 1.0 if r["method"] == DAGGER else r["alpha"]
        if alpha in cells:
            return None
        cells[alpha] = {
            "ours": r["lap_success_pct"],
            "ours_se": r["lap_success_se_pct"],
            "seeds": r["seeds"],
            "queries": r["queries_mean"],
            "loop_queries": r["loop_queries_mean"],
            "test": r["test_success_pct"],
            "test_se": r["test_success_se_pct"],
            "test_binomial": r["test_success_binomial_pct"],
            "paper": PAPER_TABLE1.get(label, {}).get(alpha),
        }
    members = sorted({int(k[2:]) for k in [*rows, *PAPER_TABLE1] if k.startswith("M=")})
    order = [f"M={m}" for m in members] + ["Random"] + ["DAgger"] * ("DAgger" in rows)
    for label in order:  # the paper's rows and cells stay, even where we ran nothing
        cells = rows.setdefault(label, {"label": label, "cells": {}})["cells"]
        for alpha, paper in PAPER_TABLE1.get(label, {}).items():
            cells.setdefault(alpha, {**_EMPTY_CELL, "paper": paper})
    return {"alphas": alphas, "rows": [rows[k] for k in order]}


def table1_markdown(table: dict) -> list[str]:
    alphas = table["alphas"] + [1.0] * any(1.0 in row["cells"] for row in table["rows"])
    header = ["lap success % (± s.e. over seeds)", *[f"α={a:g}" for a in alphas]]
    body = []
    for row in table["rows"]:
        cells = []
        for alpha in alphas:
            c = row["cells"].get(alpha)
            if c is None:
                cells.append("")
                continue
            paper = "" if c["paper"] is None else f"; paper {c['paper']} ± {PAPER_TABLE1_STD}"
            queries = (
                ""
                if c["queries"] is None
                else f"; {c['queries']:,.0f} queries ({c['loop_queries']:,.0f} in the loop)"
            )
            cells.append(
                _lap(c) + paper + queries + ("" if c["test"] is None else f"; test {_test(c)}")
            )
        body.append([row["label"], *cells])
    return _md_table(header, body)


# --- the claims -------------------------------------------------------------------------

CLAIM_RULE = (
    "A configuration *reaches DAgger's return* when its final return mean is not below "
    f"DAgger's beyond the noise: {TEST_RULE}."
)


def _gap(row: dict, ref: dict) -> tuple[str, str]:
    """``(verdict, "gap G, noise N")`` of ``row``'s final return against ``ref``'s."""
    verdict = versus(
        row["final_return_mean"],
        row["final_return_se"],
        ref["final_return_mean"],
        ref["final_return_se"],
    )
    margin = noise(row["final_return_se"], ref["final_return_se"])
    gap = row["final_return_mean"] - ref["final_return_mean"]
    return verdict, f"difference {gap:+,.0f}, noise {_f(margin, 0) or 'unknown (one seed)'}"


def _versus_dagger(row: dict, ref: dict) -> tuple[str, bool | None]:
    """A clause comparing ``row`` with its DAgger row, and whether it reaches DAgger's return
    (None: not comparable, one seed)."""
    verdict, gap = _gap(row, ref)
    ok = None if verdict.startswith("not") else verdict != "below"
    return (
        f"final return {_pm(row['final_return_mean'], row['final_return_se'], 0)} "
        f"(± s.e. over n={row['seeds']} seeds) = {_f(row['pct_of_dagger_return'])}% of DAgger's "
        f"{_pm(ref['final_return_mean'], ref['final_return_se'], 0)} (n={ref['seeds']}), "
        f"with {_f(row['pct_of_dagger_queries'])}% of its queries "
        f"({_f(row['queries_mean'], 0)} vs {_f(ref['queries_mean'], 0)}); {gap}: "
        f"{verdict} DAgger's",
        ok,
    )


_HOLDS = {True: "holds", False: "does not hold", None: "cannot be checked (one seed)"}


def half_cheetah_claim(summary: list[dict], expert_return: float | None = None) -> list[str]:
    """Does DADAgger at alpha 0.1 reach DAgger's return (``CLAIM_RULE``), does random querying at
    the same alpha, and is DADAgger above random there; bullets from ``summarise`` rows."""
    rows = [r for r in summary if r["env"] == HALF_CHEETAH]
    by_key = {r["_key"]: r for r in rows}
    a = f"α={CLAIM_ALPHA:g}"
    lines = [
        f"Paper: DADAgger at {a} (10% of DAgger's queries) reaches DAgger's return. " + CLAIM_RULE,
        "",
    ]
    ours = [r for r in rows if r["method"] == PAPER_RULE and r["alpha"] == CLAIM_ALPHA]
    if not ours:
        lines.append(f"- No finished DADAgger configuration at {a}: the claim cannot be checked.")
    for r in ours:
        if (ref := by_key.get(r["_dagger"])) is None:
            lines.append(f"- {r['configuration']}: no finished DAgger configuration to compare.")
            continue
        text, ok = _versus_dagger(r, ref)
        lines.append(f"- **{r['configuration']}**: {text}: the claim **{_HOLDS[ok]}**.")
        if (rnd := by_key.get(r["_random"])) is None:
            lines.append(
                f"- Random querying at {a} did not finish: whether disagreement matters "
                "cannot be told from this sweep."
            )
            continue
        text, rnd_ok = _versus_dagger(rnd, ref)
        verdict, gap = _gap(r, rnd)
        reaches = (
            _HOLDS[rnd_ok].replace("holds", "reaches").replace("does not hold", "does not reach")
        )
        lines.append(
            f"- Random querying at {a} (**{rnd['configuration']}**): {text}: it "
            f"**{reaches}**"
            f" DAgger's return by the same test. {r['configuration']} against it: {gap}: "
            f"**{verdict}** random's"
            + (
                ", so these runs do not show that choosing by disagreement matters."
                if verdict.startswith("within")
                else "."
            )
        )
    best = max(rows, key=lambda r: r["final_return_mean"], default=None)
    if best is not None and expert_return is not None:
        reached = "it reaches" if best["final_return_mean"] >= expert_return else "none reaches"
        lines.append(
            f"- Paper: no variant reaches the expert. Here the best, "
            f"{best['configuration']}, has {_f(best['pct_of_expert_return'])}% of the "
            f"expert's return {expert_return:,.0f}: {reached} it."
        )
    return [*lines, ""]


def _lap(cell: dict | None) -> str:
    if cell is None or cell["ours"] is None:
        return "n/a" if cell and cell["seeds"] else "not run"
    return f"{_pm(cell['ours'], cell['ours_se'], 0)} (n={cell['seeds']})"


def car_racing_claim(table: dict | None) -> list[str]:
    """Per alpha: DADAgger M=10 / M=25 lap success against random's, ours and the paper's
    (Table 1), each by the seed-noise test, and whether our verdict agrees with the paper's."""
    if table is None:
        return [
            "- The sweep varies keys other than the query rule, M and alpha: no comparison.",
            "",
        ]
    rows = {r["label"]: r["cells"] for r in table["rows"]}
    ms = [k for k in rows if k.startswith("M=")]
    lines = [
        "Lap success, % of seeds (± its standard error over seeds, sqrt(q(1-q)/seeds)), "
        f"beside the paper's Table 1 (each ± {PAPER_TABLE1_STD}: one seed of five is 20 "
        f"points); {TEST_RULE}, for the paper's numbers as for ours.",
        "",
    ]
    for alpha in table["alphas"]:
        rnd = rows.get("Random", {}).get(alpha) or {**_EMPTY_CELL, "paper": None}
        paper = ", ".join(
            f"{m} {_f(rows[m].get(alpha, {}).get('paper'), 0) or '–'}" for m in [*ms, "Random"]
        )
        line = (
            f"- α={alpha:g}: ours "
            + ", ".join(f"{m} {_lap(rows[m].get(alpha))}" for m in ms)
            + f", random {_lap(rnd)}; paper {paper}."
        )
        if rnd["ours"] is None:
            lines.append(line + " Random querying at this α did not finish: no comparison.")
            continue
        parts = []
        for m in ms:
            cell = rows[m].get(alpha) or {}
            if cell.get("ours") is None:
                parts.append(f"{m} not run")
                continue
            mine = versus(cell["ours"], cell["ours_se"], rnd["ours"], rnd["ours_se"])
            theirs = (
                None
                if cell.get("paper") is None or rnd["paper"] is None
                else versus(cell["paper"], PAPER_TABLE1_STD, rnd["paper"], PAPER_TABLE1_STD)
            )
            parts.append(
                f"{m} is {mine} random"
                + (
                    ""
                    if theirs is None
                    else f" (paper: {theirs}; {'agrees' if theirs == mine else 'differs'})"
                )
            )
        lines.append(line + " Ours: " + "; ".join(parts) + ".")
    return [*lines, "", *_test_track_claim(rows, ms, table["alphas"])]


def _test(cell: dict | None) -> str:
    if not cell or cell.get("test") is None:
        return "–"
    return _pm(cell["test"], cell["test_se"], 0) + "%"


def _test_track_claim(rows: dict, ms: list[str], alphas: list[float]) -> list[str]:
    """Per alpha, the final policies' success on the unseen test tracks, where the runs had them:
    each rule against random and against DAgger, by the seed-noise test."""
    dagger = rows.get("DAgger", {}).get(1.0)
    cells = [c for r in rows.values() for c in r.values()]
    if not any(c.get("test") is not None for c in cells):
        return []
    lines = [
        "Success on the unseen test tracks (`test_episodes`; ± the standard error of the "
        "per-seed rates, as seeds, not tracks, are the independent samples; "
        f"{TEST_RULE})"
        + (
            f"; DAgger: {_test(dagger)} with {dagger['queries']:,.0f} queries."
            if dagger and dagger.get("test") is not None
            else "."
        ),
        "",
    ]
    for alpha in alphas:
        rnd = rows.get("Random", {}).get(alpha)
        parts = []
        for m in ms:
            cell = rows[m].get(alpha)
            if not cell or cell.get("test") is None:
                continue
            vs = [
                f"{versus(cell['test'], cell['test_se'], other['test'], other['test_se'])} {name}"
                for name, other in (("random", rnd), ("DAgger", dagger))
                if other and other.get("test") is not None
            ]
            parts.append(f"{m} {_test(cell)} ({cell['queries']:,.0f} queries; {', '.join(vs)})")
        if rnd and rnd.get("test") is not None:
            parts.append(f"random {_test(rnd)} ({rnd['queries']:,.0f} queries)")
        if parts:
            lines.append(f"- α={alpha:g}: " + "; ".join(parts) + ".")
    return [*lines, ""]


def empty_start_claim(summary: list[dict]) -> list[str]:
    """The dataset-construction claim: from an empty start, a small dataset on which a fresh
    policy, trained once, completes the lap."""
    lines = []
    for r in (r for r in summary if not r["start_set"]):
        line = (
            f"- Empty start (**{r['configuration']}**): paper: the final dataset had "
            f"{PAPER_ONESHOT_SIZE} samples (the other experiments' initial set: "
            f"{PAPER_INITIAL_SIZE:,}) and a fresh policy trained once on it completes the "
            "lap. Ours: "
        )
        if not r["oneshot_seeds"]:
            line += "no oneshot.json yet (the run config needs `oneshot: true`)."
        elif r["oneshot_success_pct"] is None:
            line += "the environment defines no success."
        else:
            k = round(r["oneshot_success_pct"] * r["oneshot_seeds"] / 100)
            line += (
                f"{_f(r['oneshot_dataset_size'], 0)} samples on average; the fresh policy "
                f"completed all its evaluation laps in {k} of {r['oneshot_seeds']} seeds "
                f"({_pm(r['oneshot_success_pct'], r['oneshot_success_se_pct'], 0)}%)."
            )
        lines.append(line)
    return lines + [""] * bool(lines)


def claim_markdown(
    summary: list[dict], envs: set[str], table: dict | None, experts: dict[str, float]
) -> list[str]:
    body = half_cheetah_claim(summary, experts.get(HALF_CHEETAH)) if HALF_CHEETAH in envs else []
    if envs == {CAR_RACING} and any(r["start_set"] for r in summary):
        body += car_racing_claim(table)
    if CAR_RACING in envs:
        body += empty_start_claim([r for r in summary if r["env"] == CAR_RACING])
    return ["## Does the paper's claim hold?", "", *body] if body else []
