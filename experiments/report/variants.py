"""Figure 4.5 across variants: per task, the variant and cell the selection seed chooses.

Each Figure 4.5 campaign is one *variant* of g or of its data (``drn_context`` + D4, scripted
epsilon 0.2, ...) with its own grid of (T_a, T_c) cells, run on a selection seed and on the
reported seeds. Choosing the variant is a choice of hyperparameters like choosing the cell, so it
is made the same way: per task, the (variant, cell) whose selection-seed reward is highest (ties:
the variant named first, then grid order), reported on the other seeds only. Beside it, the
chosen cell's T_a and T_c neighbours in the same variant (how sensitive the number is to the
choice) and every variant's own choice (what choosing the variant changed).

The inputs are the campaigns' published reports (``grid_search.json`` documents of
:mod:`experiments.report.figure_4_5`), not their ledgers: a report names the cells it holds, the
cell its selection seed chose (``chosen_cell``: the choice within a variant is the report's own),
its selection seed and its floor and ceiling.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from experiments.campaign import CampaignError
from experiments.report.stats import plus_minus

CELL_FIELDS = ("size_threshold", "confidence_threshold", "mean_reward", "std_reward", "n", "seeds",
               "rewards", "selection_reward", "num_sa_blocks", "num_state_blocks", "cell_core_s")
"""What the document keeps of each cell it names."""


def _cell(cell: dict[str, Any]) -> dict[str, Any]:
    return {k: cell.get(k) for k in CELL_FIELDS}


def _neighbours(cells: list[dict[str, Any]], chosen: dict[str, Any]) -> dict[str, dict[str, Any] | None]:
    """The cells next to ``chosen`` in the grid's sorted T_a (same T_c) and T_c (same T_a) values:
    the larger neighbour where there is one, else the smaller."""
    out: dict[str, dict[str, Any] | None] = {}
    for axis, other in (("size_threshold", "confidence_threshold"), ("confidence_threshold", "size_threshold")):
        line = sorted((c for c in cells if c[other] == chosen[other]), key=lambda c: c[axis])
        i = next(k for k, c in enumerate(line) if c[axis] == chosen[axis])
        pick = line[i + 1] if i + 1 < len(line) else (line[i - 1] if i > 0 else None)
        out["T_a" if axis == "size_threshold" else "T_c"] = None if pick is None else _cell(pick)
    return out


def choose_variants(reports: dict[str, dict[str, Any]], min_block_area: int = 1) -> dict[str, Any]:
    """Per task of the reports, the (variant, cell) the selection seed chooses, reported on the others.

    Args:
        reports: variant name -> that campaign's Figure 4.5 report, in order of preference (ties).
        min_block_area: the projection column to choose in (1: the thesis's).

    Raises:
        CampaignError: no reports, reports with different selection seeds, or a task that no
            report has a selection-seed cell of (each named).
    """
    if not reports:
        raise CampaignError("choose_variants needs at least one report")
    seeds = {name: doc["tasks"][next(iter(doc["tasks"]))]["selection_seed"] for name, doc in reports.items()}
    if len(set(seeds.values())) != 1:
        raise CampaignError(f"the reports were chosen on different selection seeds: {seeds}")
    tasks: dict[str, Any] = {}
    area = str(int(min_block_area))
    for task in dict.fromkeys(t for doc in reports.values() for t in doc["tasks"]):
        chosen, own = None, {}
        for name, doc in reports.items():
            entry = doc["tasks"].get(task)
            pick = None if entry is None else (entry.get("chosen_cell") or {}).get(area)
            if pick is None:
                continue
            # the report's own choice (experiments.report.figure_4_5.summarise), as its full cell
            cells = [c for c in entry["cells"] if c["min_block_area"] == int(min_block_area)]
            best = next(c for c in cells if c["size_threshold"] == pick["size_threshold"]
                        and c["confidence_threshold"] == pick["confidence_threshold"])
            own[name] = _cell(best)
            if chosen is None or best["selection_reward"] > chosen[1]["selection_reward"]:  # ties: the first named
                chosen = (name, best, cells, entry)
        if chosen is None:
            raise CampaignError(f"no report has a selection-seed cell of task {task!r}")
        name, best, cells, entry = chosen
        tasks[task] = {"variant": name, "cell": _cell(best), "neighbours": _neighbours(cells, best),
                       "each_variants_choice": own, "references": entry.get("references"),
                       "scale": reports[name].get("scale")}
    return {"metric": "mean reward per episode of the quotient-MDP policy (goal = 10, max 10)",
            "selection_seed": next(iter(seeds.values())), "min_block_area": int(min_block_area),
            "variants": list(reports), "tasks": tasks}


def text_lines(doc: dict[str, Any]) -> list[str]:
    """One console line per task: the chosen variant and cell, its reported mean, its neighbours."""
    def fmt(c: dict[str, Any] | None) -> str:
        if c is None:
            return "-"
        reported = "no reported seed yet" if not c["n"] else (
            f"{plus_minus(c['mean_reward'], c['std_reward'])} over {c['n']} seeds")
        return (f"T_a={c['size_threshold']} T_c={c['confidence_threshold']:g}: {reported} "
                f"(selection {c['selection_reward']:.1f})")

    lines = []
    for task, entry in doc["tasks"].items():
        n = entry["neighbours"]
        lines.append(f"{task}: {entry['variant']}, {fmt(entry['cell'])}; neighbours T_a {fmt(n['T_a'])}, "
                     f"T_c {fmt(n['T_c'])}")
    return lines


def plot(doc: dict[str, Any], path: Path) -> Path:
    """One bar per task (the chosen cell's reported mean, std error bar, each seed a dot), its
    neighbours beside it, the random floor and scripted ceiling as ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    tasks = list(doc["tasks"])
    fig, ax = plt.subplots(figsize=(2.6 * len(tasks) + 1.5, 3.8))
    width = 0.26
    for i, task in enumerate(tasks):
        entry = doc["tasks"][task]
        bars = [("chosen", entry["cell"], "tab:blue"), ("T_a neighbour", entry["neighbours"]["T_a"], "tab:gray"),
                ("T_c neighbour", entry["neighbours"]["T_c"], "silver")]
        for j, (label, cell, colour) in enumerate(bars):
            if cell is None or not cell["n"]:
                continue
            x = i + (j - 1) * width
            ax.bar(x, cell["mean_reward"], width, yerr=cell["std_reward"], color=colour, capsize=3,
                   label=label if i == 0 else None)
            ax.plot([x] * len(cell["rewards"]), cell["rewards"], "k.", markersize=4)
            ax.text(x, -0.9, f"{cell['size_threshold']}\n{cell['confidence_threshold']:g}", ha="center", fontsize=6)
        refs = entry.get("references") or {}
        for name, style in (("random", ":"), ("scripted", "--")):
            m = (refs.get(name) or {}).get("mean_reward")
            if m is not None:
                ax.hlines(m, i - 1.6 * width, i + 1.6 * width, colors="k", linestyles=style, linewidth=1,
                          label=f"{name} policy" if i == 0 else None)
    ax.set_xticks(range(len(tasks)), [f"{t}\n({doc['tasks'][t]['variant']})" for t in tasks])
    ax.set_ylim(-1.5, 10.5)
    ax.set_xlabel("task (variant); T_a over T_c under each bar")
    ax.set_ylabel("reward per episode (max 10)")
    ax.set_title(f"Figure 4.5, variant and cell chosen on seed {doc['selection_seed']}, reported on the others",
                 fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="upper right")
    return save_figure(fig, path)
