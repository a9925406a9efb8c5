"""The report of a sweep: ``DIR/summary.md`` and ``DIR/*.png`` from ``DIR/episodes.csv``.

Statistics, per (difficulty, settings, planner, map) group, each with a 95% interval:

- rates (success; pit / hill / box collision = fraction of episodes with at least one): the Wilson
  score interval (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``);
- means (time to goal, path length over optimal, planning and perception compute time, BARN score):
  the percentile bootstrap of the mean (``scipy.stats.bootstrap``, ``method="percentile"``), 2000
  resamples from a fixed seed (so the same rows give the same summary). With one value, or all
  values equal, the interval is that value (there is nothing to resample).

Success is the env's: the goal reached with no pit, hill or box collision and no physical event
(``reached_goal`` in the CSV also counts collided runs). Denominators: the success rate counts every
episode, a failed (error) row as a failure; the collision rates, compute times and BARN score count
the episodes that ran (no error); time to goal and path length over optimal count the successful episodes.

Truth-physics agreement (every summary): over the episodes that ran, how many the truth's kind map
counts a pit or hill entry in (``collisions_pit + collisions_hill >= 1``) while PyBullet records no
physical event (``events_*`` all 0), the reverse, both, and neither; rows without the ``events_*``
columns (older CSVs, or episode functions that do not report them) are counted as not recorded.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from stereopath.bench import CSV_NAME, Job, read_rows, save_scene, scene_file, settings_slug
from stereopath.envs.difficulty import DIFFICULTY_FIELDS
from stereopath.envs.physical_events import EVENT_KINDS
from stereopath.outputs import save_figure, write_text

LEVEL = 0.95  # confidence level of every interval
N_BOOTSTRAP = 2000
BOOTSTRAP_SEED = 0
SWEEP_SPEC = "sweep.json"

#: the paper's computation times [s], Tables I-IV (scenes 1-4), per planner name of this project
PAPER_TIMES_S: dict[str, tuple[float, float, float, float]] = {
    "prm": (2.520640, 2.786833, 2.695357, 4.889430),
    "astar": (123.036743, 124.769130, 157.781910, 109.420019),
    "image_based": (1.720869, 1.613129, 1.873277, 3.379621),
}
PAPER_SCENES = ("paper_scene1", "paper_scene2", "paper_scene3", "paper_scene4")
PAPER_IMAGE_SIZES = ("759x763", "808x814", "808x814", "1500x1500")

_FLOATS = ("time_s", "path_length_m", "optimal_length_m", "barn_score", "perception_s", "planning_s",
           "smoothing_s", "tracking_rmse_m", "tracking_max_m", "localization_rmse_m", "heading_rmse_deg",
           "wall_s", "job_wall_s", *DIFFICULTY_FIELDS)
_INTS = ("seed", "collisions_pit", "collisions_hill", "collisions_box", "steps", "ladder_version")
#: the physical events' columns (None in a typed row when the CSV has no value: not recorded)
EVENT_FIELDS = tuple(f"events_{k}" for k in EVENT_KINDS)


# --- statistics -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stat:
    """An estimate with its 95% interval and the number of values behind it."""

    value: float
    lo: float
    hi: float
    n: int

    def cell(self, digits: int = 3) -> str:
        if self.n == 0 or not math.isfinite(self.value):
            return "n/a"
        return f"{self.value:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


def wilson_interval(k: int, n: int, level: float = LEVEL) -> Stat:
    """The rate k/n with its Wilson score interval, by scipy (n = 0 gives NaN)."""
    if n <= 0:
        return Stat(math.nan, math.nan, math.nan, 0)
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return Stat(k / n, float(ci.low), float(ci.high), n)


def bootstrap_mean(values: Iterable[float], n_boot: int = N_BOOTSTRAP, seed: int = BOOTSTRAP_SEED,
                   level: float = LEVEL) -> Stat:
    """The mean of the finite values with scipy's percentile-bootstrap interval (deterministic: fixed seed)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    n = len(v)
    if n == 0:
        return Stat(math.nan, math.nan, math.nan, 0)
    mean = float(v.mean())
    if n == 1 or np.all(v == v[0]):
        return Stat(mean, mean, mean, n)
    res = stats.bootstrap((v,), np.mean, n_resamples=n_boot, confidence_level=level, method="percentile",
                          rng=np.random.default_rng(seed))
    return Stat(mean, float(res.confidence_interval.low), float(res.confidence_interval.high), n)


# --- rows ---------------------------------------------------------------------------------------------
def _num(text: Any, kind: type) -> Any:
    if text is None or text == "":
        return math.nan if kind is float else 0
    try:
        return kind(float(text)) if kind is int else float(text)
    except ValueError:
        return math.nan if kind is float else 0


def typed_row(row: dict[str, str]) -> dict[str, Any]:
    """A CSV row with numbers as numbers and ``success`` as bool."""
    out: dict[str, Any] = dict(row)
    for f in _FLOATS:
        out[f] = _num(row.get(f), float)
    for f in _INTS:
        out[f] = _num(row.get(f), int)
    for f in EVENT_FIELDS:
        out[f] = _num(row[f], int) if row.get(f) not in (None, "") else None
    out["success"] = str(row.get("success", "")).strip() == "True"
    out["error"] = row.get("error") or ""
    out["settings"] = row.get("settings") or "{}"
    return out


def load_rows(csv_path: Path) -> list[dict[str, Any]]:
    """The typed rows of an episodes.csv, sorted by (difficulty, settings, planner, map, seed)."""
    rows = [typed_row(r) for r in read_rows(csv_path)]
    return sorted(rows, key=lambda r: (r["difficulty"], r["settings"], r["planner"], r["map"], r["seed"]))


GroupKey = tuple[str, str, str, str]  # difficulty, settings, planner, map

#: (key, label, kind) of the summary's columns
METRICS: tuple[tuple[str, str, str], ...] = (
    ("success", "success", "rate"),
    ("pit", "pit coll.", "rate"),
    ("hill", "hill coll.", "rate"),
    ("box", "box coll.", "rate"),
    ("time_to_goal_s", "time to goal [s]", "mean"),
    ("length_over_optimal", "length / optimal", "mean"),
    ("planning_s", "planning [s]", "mean"),
    ("perception_s", "perception [s]", "mean"),
    ("barn_score", "BARN score", "mean"),
)


def group_stats(rows: Sequence[dict[str, Any]]) -> dict[str, Stat]:
    """The summary's statistics of one group of typed rows (see the module docstring)."""
    ran = [r for r in rows if not r["error"]]
    ok = [r for r in ran if r["success"]]
    out = {"success": wilson_interval(sum(r["success"] for r in rows), len(rows))}
    for kind in ("pit", "hill", "box"):
        out[kind] = wilson_interval(sum(r[f"collisions_{kind}"] >= 1 for r in ran), len(ran))
    out["any_collision"] = wilson_interval(
        sum(r["collisions_pit"] + r["collisions_hill"] + r["collisions_box"] >= 1 for r in ran), len(ran))
    out["time_to_goal_s"] = bootstrap_mean(r["time_s"] for r in ok)
    out["length_over_optimal"] = bootstrap_mean(
        r["path_length_m"] / r["optimal_length_m"] for r in ok
        if math.isfinite(r["optimal_length_m"]) and r["optimal_length_m"] > 0)
    for f in ("planning_s", "perception_s", "barn_score"):
        out[f] = bootstrap_mean(r[f] for r in ran)
    return out


def groups(rows: Sequence[dict[str, Any]]) -> dict[GroupKey, list[dict[str, Any]]]:
    out: dict[GroupKey, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["difficulty"], r["settings"], r["planner"], r["map"]), []).append(r)
    return dict(sorted(out.items()))


def settings_label(settings: str) -> str:
    """``"altitude_m=15.0, image_noise_std=4.0"``, or ``"preset defaults"``."""
    d = json.loads(settings or "{}")
    return ", ".join(f"{k}={v}" for k, v in sorted(d.items())) or "preset defaults"


def _reason_class(reason: str) -> str:
    return (reason or "unknown").split(":", 1)[0].strip()


# --- summary.md ------------------------------------------------------------------------------------
def summary_markdown(rows: Sequence[dict[str, Any]], spec: dict[str, Any] | None = None) -> str:
    """summary.md as text (deterministic for the same rows, timing statistics aside)."""
    lines = ["# StereoPath benchmark summary", ""]
    n_err = sum(1 for r in rows if r["error"])
    if n_err:
        lines += [f"**{n_err} of {len(rows)} episodes ended in an error, not a result** (see \"Failed episodes "
                  "(errors)\" below); `stereopath bench` exits with status 1. Run the same command again to "
                  "rerun them (`--keep-errors` keeps them).", ""]
    lines.append(f"{len(rows)} episodes ({n_err} failed with an error) from `{CSV_NAME}`.")
    if spec and spec.get("command"):
        lines.append(f"Command: `{spec['command']}`")
    if spec and spec.get("machine"):
        lines.append(f"Machine: {spec['machine']}; code: {spec.get('code_version', 'unknown')}.")
    lines += [
        "",
        "Each cell: estimate [95% interval]. Rates: Wilson score interval. Means: percentile bootstrap of "
        f"the mean ({N_BOOTSTRAP} resamples, seed {BOOTSTRAP_SEED}). Success = the goal reached with no pit, hill "
        "or box collision and no physical event (stall, tip, wheel loss, body contact in PyBullet; BARN's rule; "
        "the CSV's `reached_goal` also counts collided runs, and their reason "
        "stays `goal_reached`). Success counts every episode (an error "
        "row is a failure); collision rates (fraction of episodes with >= 1 contact), compute times and BARN "
        "score count the episodes that ran; time to goal and length / optimal count the successful ones. "
        "`n` = episodes; compute times are seconds of wall-clock time in one worker process. Optimal = the "
        "env's `optimal_length_m`: the shorter of the heading-aware route (each move passes the truth at its "
        "own direction) and the any-angle route through cells that pass at every heading, to the goal disc "
        "(`envs/route.py`). Pit / hill collision: the centre entered a cell failing at the UGV's heading.",
        "",
    ]
    by_group = groups(rows)
    sections: dict[tuple[str, str], list[GroupKey]] = {}
    for key in by_group:
        sections.setdefault((key[0], key[1]), []).append(key)
    header = "| planner | map | n | " + " | ".join(label for _, label, _ in METRICS) + " |"
    rule = "|" + "---|" * (3 + len(METRICS))
    for (difficulty, settings), keys in sections.items():
        lines += [f"## difficulty `{difficulty}`, settings: {settings_label(settings)}", "", header, rule]
        for key in keys:
            st = group_stats(by_group[key])
            cells = [st[m].cell(2 if kind == "rate" else 3) for m, _, kind in METRICS]
            lines.append(f"| {key[2]} | {key[3]} | {len(by_group[key])} | " + " | ".join(cells) + " |")
        lines.append("")
        lines += ["Outcomes (episode counts by reason):", "", "| planner | map | outcomes |", "|---|---|---|"]
        for key in keys:
            counts: dict[str, int] = {}
            for r in by_group[key]:
                c = _reason_class(r.get("reason", ""))
                counts[c] = counts.get(c, 0) + 1
            text = ", ".join(f"{c} {n}" for c, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
            lines.append(f"| {key[2]} | {key[3]} | {text} |")
        lines.append("")
    lines += agreement_markdown(rows)
    if len(ladder_order(rows, spec)) >= 2:
        lines += ladder_markdown(rows, spec)
    if spec and spec.get("curves"):
        lines += robustness_markdown(rows, spec)
    errors = [r for r in rows if r["error"]]
    if errors:
        lines += ["## Failed episodes (errors)", "", "| seed | planner | map | difficulty | error |",
                  "|---|---|---|---|---|"]
        for r in errors[:20]:
            lines.append(f"| {r['seed']} | {r['planner']} | {r['map']} | {r['difficulty']} | "
                         f"{r['error'][:200].replace('|', '/')} |")
        if len(errors) > 20:
            lines.append(f"| ... | {len(errors) - 20} more | | | |")
        lines.append("")
    return "\n".join(lines)


def truth_physics_agreement(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    """Episode counts of the truth against physics over the rows that ran (typed rows): ``truth_only``
    (a pit/hill entry, no physical event), ``physics_only`` (an event, no pit/hill entry), ``both``,
    ``neither``, their total ``n``, ``not_recorded`` (ran, but without the events columns) and, per
    event kind, the episodes with at least one entry (``stall``, ...)."""
    ran = [r for r in rows if not r["error"]]
    rec = [r for r in ran if all(r.get(f) is not None for f in EVENT_FIELDS)]
    out = {"n": len(rec), "not_recorded": len(ran) - len(rec), "truth_only": 0, "physics_only": 0, "both": 0,
           "neither": 0}
    for r in rec:
        truth = r["collisions_pit"] + r["collisions_hill"] >= 1
        phys = any(r[f] >= 1 for f in EVENT_FIELDS)
        key = "both" if truth and phys else "truth_only" if truth else "physics_only" if phys else "neither"
        out[key] += 1
    for k, f in zip(EVENT_KINDS, EVENT_FIELDS, strict=True):
        out[k] = sum(r[f] >= 1 for r in rec)
    return out


def agreement_markdown(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The truth-physics agreement section of summary.md: all episodes, then per group."""
    lines = ["## Truth vs physics, episode by episode", "",
             "Episodes that ran: the truth counts a pit or hill entry (the centre entered a cell of that kind) "
             "and PyBullet records no physical event, the reverse, both, neither. Physical events (the env's "
             "`envs/physical_events.py`, every physics step): stall, tip, wheel loss, body contact; the last "
             "columns count the episodes with at least one entry of each. The truth side is pit and hill entries only "
             "(a box contact is not on it; a stall against a box is on the physics side).",
             "", "| difficulty | settings | planner | map | n | truth only | physics only | both | neither "
             "| stall | tip | wheel loss | body contact | not recorded |", "|" + "---|" * 14]

    def row(label: str, g: dict[str, int]) -> str:
        return (f"| {label} | {g['n']} | {g['truth_only']} | {g['physics_only']} | {g['both']} | {g['neither']} | "
                f"{g['stall']} | {g['tip']} | {g['wheel_loss']} | {g['body_contact']} | {g['not_recorded']} |")

    for key, rs in groups(rows).items():
        lines.append(row(f"{key[0]} | {settings_label(key[1])} | {key[2]} | {key[3]}", truth_physics_agreement(rs)))
    lines += [row("**all** | | |", truth_physics_agreement(rows)), ""]
    return lines


def robustness_markdown(rows: Sequence[dict[str, Any]], spec: dict[str, Any]) -> list[str]:
    """Success and any-collision rate against each swept setting, per planner x map."""
    by_group = groups(rows)
    lines = ["## Robustness", "",
             "Success rate and any-collision rate (Wilson 95%) against one setting at a time, the others "
             "at the base settings.", ""]
    for field, per_difficulty in spec["curves"].items():
        for difficulty, points in sorted(per_difficulty.items()):
            pm = sorted({(k[2], k[3]) for k in by_group if k[0] == difficulty})
            if not pm:
                continue
            lines += [f"### `{field}` ({difficulty})", "",
                      "| value | " + " | ".join(f"{p} / {m}: success; collision" for p, m in pm) + " |",
                      "|" + "---|" * (1 + len(pm))]
            for value, settings in points:
                cells = []
                for p, m in pm:
                    g = by_group.get((difficulty, settings, p, m))
                    if not g:
                        cells.append("n/a")
                        continue
                    st = group_stats(g)
                    cells.append(f"{st['success'].cell(2)}; {st['any_collision'].cell(2)}")
                shown = f"{value:g}" if isinstance(value, (int, float)) else str(value)
                lines.append(f"| {shown} | " + " | ".join(cells) + " |")
            lines.append("")
    return lines


# --- the ladder: success and BARN score against difficulty ------------------------------------------
def ladder_order(rows: Sequence[dict[str, Any]], spec: dict[str, Any] | None = None) -> list[str]:
    """The difficulties of the rows in ladder order: the command's order (``spec["difficulties"]``,
    as given to ``--difficulty A,B,C`` or ``--ladder``), then any others in the CSV, sorted. Empty for
    the paper's four scenes alone (``--paper``: four scenes side by side, not a ladder; paper.md has them)."""
    present = {r["difficulty"] for r in rows}
    if present <= set(PAPER_SCENES):
        return []
    given = [d for d in (spec or {}).get("difficulties", []) if d in present]
    return given + sorted(present - set(given))


def ladder_stats(rows: Sequence[dict[str, Any]], spec: dict[str, Any] | None = None
                 ) -> tuple[list[str], list[tuple[str, str]], dict[tuple[str, str, str], dict[str, Stat]]]:
    """(difficulties in order, (planner, map) pairs, {(difficulty, planner, map): group stats}) at each
    difficulty's base settings (``spec["base_settings"]``, else the preset's own, else the first)."""
    order = ladder_order(rows, spec)
    base = (spec or {}).get("base_settings", {})
    out: dict[tuple[str, str, str], dict[str, Stat]] = {}
    for d in order:
        sets = sorted({r["settings"] for r in rows if r["difficulty"] == d})
        chosen = base.get(d) if base.get(d) in sets else ("{}" if "{}" in sets else sets[0])
        for key, g in groups([r for r in rows if r["difficulty"] == d and r["settings"] == chosen]).items():
            out[(d, key[2], key[3])] = group_stats(g)
    pm = sorted({(p, m) for _, p, m in out}, key=lambda pm: (pm[1] != "stereo", pm[1], pm[0]))
    return order, pm, out


def separated(a: Stat, b: Stat) -> int:
    """+1 if a's interval lies wholly above b's, -1 if wholly below, 0 if they overlap (or one is n/a)."""
    if a.n == 0 or b.n == 0 or not (math.isfinite(a.lo) and math.isfinite(b.lo)):
        return 0
    return 1 if a.lo > b.hi else -1 if a.hi < b.lo else 0


def _separations(st: dict[tuple[str, str, str], dict[str, Stat]], d: str, pm: list[tuple[str, str]],
                 metric: str) -> list[str]:
    out = []
    for i, a in enumerate(pm):
        for b in pm[i + 1:]:
            sa, sb = st.get((d, *a)), st.get((d, *b))
            if sa is None or sb is None:
                continue
            s = separated(sa[metric], sb[metric])
            if s:
                hi, lo = (a, b) if s > 0 else (b, a)
                out.append(f"{hi[0]}/{hi[1]} > {lo[0]}/{lo[1]}")
    return out


def ladder_markdown(rows: Sequence[dict[str, Any]], spec: dict[str, Any] | None = None) -> list[str]:
    """The ladder table: success and BARN score per planner x map at each difficulty (95% intervals),
    where the planners' intervals separate, and the scenes' measured difficulty per difficulty."""
    order, pm, st = ladder_stats(rows, spec)
    lines = ["## Ladder: success and BARN score against difficulty", "",
             "Difficulties in the command's order (`ladder_success.png`, `ladder_barn.png`). Each cell: "
             "success (Wilson 95%); BARN score (bootstrap 95%). \"separated\": the pairs of planner/map whose "
             "95% intervals do not overlap at that difficulty (higher first).", "",
             "| difficulty | " + " | ".join(f"{p} / {m}" for p, m in pm) + " | separated (success) | "
             "separated (BARN) |", "|" + "---|" * (3 + len(pm))]
    where_s: list[str] = []
    where_b: list[str] = []
    for d in order:
        cells = []
        for p, m in pm:
            g = st.get((d, p, m))
            cells.append("n/a" if g is None else
                         f"{g['success'].cell(2)} (n={g['success'].n}); {g['barn_score'].cell(3)}")
        sep_s, sep_b = _separations(st, d, pm, "success"), _separations(st, d, pm, "barn_score")
        where_s += [d] if sep_s else []
        where_b += [d] if sep_b else []
        lines.append(f"| {d} | " + " | ".join(cells) + f" | {', '.join(sep_s) or '-'} | {', '.join(sep_b) or '-'} |")
    lines.append("")
    if len(pm) >= 2:
        lines.append("Planners' success intervals separate at: " + (", ".join(where_s) or "no difficulty") + "; "
                     "BARN-score intervals at: " + (", ".join(where_b) or "no difficulty") + ".")
    first, last = order[0], order[-1]
    grading = []
    for p, m in pm:
        a, b = st.get((first, p, m)), st.get((last, p, m))
        if a is None or b is None:
            continue
        s = separated(a["success"], b["success"])
        grading.append(f"{p}/{m}: " + ("separated" if s else "overlap") + f" ({a['success'].value:.2f} at {first}, "
                       f"{b['success'].value:.2f} at {last})")
    if grading:
        lines.append(f"Success at `{first}` against `{last}` (95% intervals): " + "; ".join(grading) + ".")
    lines.append("")
    lines += ["Measured scene difficulty (`stereopath.envs.difficulty`; mean over the scenes, one per seed, "
              "bootstrap 95%):", "",
              "| difficulty | scenes | " + " | ".join(f"`{f}`" for f in DIFFICULTY_FIELDS) + " |",
              "|" + "---|" * (2 + len(DIFFICULTY_FIELDS))]
    for d in order:
        scenes: dict[tuple[int, str], dict[str, Any]] = {}
        for r in rows:
            if r["difficulty"] == d and not r["error"]:
                scenes.setdefault((r["seed"], r["settings"]), r)
        cells = [bootstrap_mean(r[f] for r in scenes.values()).cell(2) for f in DIFFICULTY_FIELDS]
        lines.append(f"| {d} | {len(scenes)} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def plot_ladder(rows: Sequence[dict[str, Any]], spec: dict[str, Any] | None, out_dir: Path) -> list[Path]:
    """``ladder_success.png`` and ``ladder_barn.png``: success (Wilson 95%) and BARN score (bootstrap
    95%) against difficulty, a line per planner x map (stereo solid, image dashed)."""
    order, pm, st = ladder_stats(rows, spec)
    plt = _plt()
    planners = sorted({p for p, _ in pm})
    x = np.arange(len(order))
    written = []
    for metric, name, fname in (("success", "success rate (Wilson 95%)", "ladder_success.png"),
                                ("barn_score", "BARN score (bootstrap 95%)", "ladder_barn.png")):
        fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(order) + 3), 4.5))
        for k, (p, m) in enumerate(pm):
            vals, lo, hi = [], [], []
            for d in order:
                g = st.get((d, p, m))
                s = g[metric] if g is not None else Stat(math.nan, math.nan, math.nan, 0)
                vals.append(s.value)
                lo.append(s.value - s.lo if math.isfinite(s.value) else 0.0)
                hi.append(s.hi - s.value if math.isfinite(s.value) else 0.0)
            shift = (k - (len(pm) - 1) / 2) * min(0.08, 0.6 / max(1, len(pm)))
            colour = plt.get_cmap("tab10")(planners.index(p) % 10)
            ax.errorbar(x + shift, vals, yerr=np.array([lo, hi]), fmt="-o" if m == "stereo" else "--s",
                        color=colour, capsize=3, ms=4, label=f"{p} / {m}")
        ax.set_xticks(x)
        ax.set_xticklabels(order, rotation=20 if len(order) > 5 else 0)
        ax.set_xlabel("difficulty")
        ax.set_ylabel(name)
        ax.set_ylim(-0.02, 1.02 if metric == "success" else max(0.55, ax.get_ylim()[1]))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        n = sorted({g[metric].n for g in st.values()})
        ax.set_title(f"{name} against difficulty (n = {n[0]}" + (f"-{n[-1]}" if len(n) > 1 else "") + " per point)",
                     fontsize=10)
        fig.tight_layout()
        path = Path(out_dir) / fname
        save_figure(fig, path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


# --- the paper's tables ------------------------------------------------------------------------------
def paper_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Computation time per planner per scene beside the paper's Tables I-IV, with the ratio, and the
    success and collision figures the paper could not measure."""
    by_group = groups(rows)
    lines = ["# The paper's Tables I-IV beside this run", "",
             "Paper = computation time reported by Iz & Unel (Tables I-IV, their machine and implementation). "
             "Ours = mean planning time of the planner alone (`planning_s`, bootstrap 95%) on this machine; "
             "ratio = paper / ours (how many times faster ours is). Perception (`perception_s`: stereo, "
             "marker, goal, corners, maps) is also given alone and added to planning, since the paper's times "
             "do not say whether image processing is included. Success and "
             "collision rates (Wilson 95%) are what the paper could not measure on its four images.", ""]
    for i, scene in enumerate(PAPER_SCENES):
        keys = [k for k in by_group if k[0] == scene and k[1] == "{}"]
        if not keys:
            continue
        lines += [f"## Scene {i + 1} (`{scene}`, {PAPER_IMAGE_SIZES[i]} px)", "",
                  "| planner | map | n | paper [s] | ours planning [s] | ratio paper/ours | ours perception [s] "
                  "| ours perception + planning [s] | ratio paper/(perc.+plan.) | success | pit coll. | hill coll. "
                  "| box coll. |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        order = {name: j for j, name in enumerate(("image_based", "prm", "astar"))}
        for key in sorted(keys, key=lambda k: (order.get(k[2], 99), k[2], k[3])):
            st = group_stats(by_group[key])
            paper = PAPER_TIMES_S.get(key[2])
            paper_t = paper[i] if paper else math.nan
            ours = st["planning_s"].value
            both = bootstrap_mean(r["perception_s"] + r["planning_s"] for r in by_group[key] if not r["error"])

            def ratio(t: float, paper_t: float = paper_t) -> str:
                ok = math.isfinite(paper_t) and math.isfinite(t) and t > 0
                return f"{paper_t / t:.1f}x" if ok else "-"

            lines.append(
                f"| {key[2]} | {key[3]} | {len(by_group[key])} | "
                + (f"{paper_t:.6f}" if math.isfinite(paper_t) else "-") + f" | {st['planning_s'].cell(4)} | "
                + f"{ratio(ours)} | {st['perception_s'].cell(3)} | {both.cell(3)} | {ratio(both.value)} | "
                + f"{st['success'].cell(2)} | {st['pit'].cell(2)} | {st['hill'].cell(2)} | {st['box'].cell(2)} |")
        lines.append("")
        times = [(group_stats(by_group[k])["planning_s"].value, k[2]) for k in keys if k[3] == "stereo"]
        ranked = sorted(t for t in times if math.isfinite(t[0]))
        if ranked:
            lines.append("Fastest to slowest here (stereo map): " + " < ".join(p for _, p in ranked)
                         + "; in the paper: image_based < prm < astar.")
            lines.append("")
    return "\n".join(lines)


# --- plots -----------------------------------------------------------------------------------------------
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_bars(rows: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """One panel per summary metric: a bar per planner x map with its 95% interval."""
    plt = _plt()
    by_group = groups(rows)
    planners = sorted({k[2] for k in by_group})
    maps = sorted({k[3] for k in by_group}, key=lambda m: (m != "stereo", m))
    stats = {(k[2], k[3]): group_stats(g) for k, g in by_group.items()}
    fig, axes = plt.subplots(3, 3, figsize=(13, 10))
    width = 0.8 / max(1, len(maps))
    x = np.arange(len(planners))
    for ax, (metric, label, kind) in zip(axes.ravel(), METRICS, strict=False):
        for j, m in enumerate(maps):
            vals, los, his = [], [], []
            for p in planners:
                st = stats.get((p, m))
                v = st[metric].value if st else math.nan
                vals.append(v)
                los.append(max(0.0, v - st[metric].lo) if st and math.isfinite(v) else 0.0)
                his.append(max(0.0, st[metric].hi - v) if st and math.isfinite(v) else 0.0)
            ax.bar(x + (j - (len(maps) - 1) / 2) * width, np.nan_to_num(vals), width,
                   yerr=np.array([los, his]), capsize=3, label=f"map {m}")
        ax.set_xticks(x)
        ax.set_xticklabels(planners, rotation=20, fontsize=8)
        ax.set_title(label + (" (Wilson 95%)" if kind == "rate" else " (bootstrap 95%)"), fontsize=9)
        if kind == "rate":
            ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes.ravel()[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
    return path


def _truth_outlines(scene: Any, cam: Any) -> list[tuple[int, np.ndarray]]:
    import cv2

    kind = scene["kind"]
    cell = float(scene["cell_size_m"])
    x0, y0 = (float(v) for v in scene["origin_m"])
    out = []
    for code in (1, 2, 3, 4):  # hill, pit, box, conditional (fails at some headings only)
        contours, _ = cv2.findContours((kind == code).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        for c in contours:
            c = c.reshape(-1, 2).astype(float)  # (col, row)
            if len(c) < 3:
                continue
            xy = np.c_[x0 + c[:, 0] * cell, y0 + c[:, 1] * cell]
            px = cam.project(np.c_[xy, np.zeros(len(xy))])
            out.append((code, np.vstack([px, px[:1]])))
    return out


def plot_paths(out_dir: Path, rows: Sequence[dict[str, Any]], difficulty: str, settings: str,
               seed: int) -> Path | None:
    """All planners' plans (dashed) and driven traces (solid) over the drone's left image of one
    seed, one panel per map; the true hills (green), pits (red) and boxes (blue) outlined."""
    from stereopath.bench import DEFAULT_CONTROLLER, paths_file
    from stereopath.episode import left_camera

    sfile = scene_file(out_dir, difficulty, settings, seed)
    if not sfile.exists():
        return None
    mine = [r for r in rows if r["difficulty"] == difficulty and r["settings"] == settings and r["seed"] == seed]
    maps = sorted({r["map"] for r in mine}, key=lambda m: (m != "stereo", m))
    planners = sorted({r["planner"] for r in mine})
    tracks = {}
    for r in mine:
        f = paths_file(out_dir, Job(seed, r["planner"], r["map"], difficulty, settings,
                                    r.get("controller") or DEFAULT_CONTROLLER))
        if f.exists():
            with np.load(f) as z:
                tracks[(r["planner"], r["map"])] = {k: z[k] for k in z.files}
    if not tracks:
        return None
    with np.load(sfile) as z:
        scene = {k: z[k] for k in z.files}
    cam = left_camera({"K": scene["K"], "image_size": tuple(int(v) for v in scene["image_size"]),
                       "left_pose": scene["left_pose"]})
    outlines = _truth_outlines(scene, cam)
    # zoom on the terrain (the drone also sees the render background around it)
    rows_k, cols_k = scene["kind"].shape
    cell = float(scene["cell_size_m"])
    x0, y0 = (float(v) for v in scene["origin_m"])
    corners = np.array([[x0, y0, 0.0], [x0 + (cols_k - 1) * cell, y0 + (rows_k - 1) * cell, 0.0]])
    px = cam.project(corners)
    h, w = scene["left"].shape[:2]
    arena_px = ((max(-0.5, px[:, 0].min() - 8), max(-0.5, px[:, 1].min() - 8)),
                (min(w - 0.5, px[:, 0].max() + 8), min(h - 0.5, px[:, 1].max() + 8)))
    plt = _plt()
    colours = plt.get_cmap("tab10")
    fig, axes = plt.subplots(1, len(maps), figsize=(6.0 * len(maps), 6.5), squeeze=False)
    outcome = {(r["planner"], r["map"]): r for r in mine}
    for ax, m in zip(axes[0], maps, strict=True):
        ax.imshow(scene["left"])
        for code, poly in outlines:
            ax.plot(poly[:, 0], poly[:, 1], color={1: "lime", 2: "red", 3: "blue", 4: "orange"}[code],
                    lw=1.0, alpha=0.9 if code == 4 else 0.8, ls=":" if code == 4 else "-")
        for i, p in enumerate(planners):
            t = tracks.get((p, m))
            if t is None:
                continue
            colour = colours(i % 10)
            r = outcome[(p, m)]
            label = f"{p}: {'goal' if r['success'] else _reason_class(r.get('reason', ''))}"
            if len(t["plan_m"]) >= 2:
                q = cam.project(np.c_[t["plan_m"], np.zeros(len(t["plan_m"]))])
                ax.plot(q[:, 0], q[:, 1], "--", color=colour, lw=1.2)
            if len(t["driven_m"]) >= 2:
                q = cam.project(np.c_[t["driven_m"], np.zeros(len(t["driven_m"]))])
                ax.plot(q[:, 0], q[:, 1], "-", color=colour, lw=2.0, label=label)
            else:
                ax.plot([], [], "-", color=colour, lw=2.0, label=label)
            if np.all(np.isfinite(t["start_m"][:2])):
                s = cam.project(np.r_[t["start_m"][:2], 0.0][None])[0]
                ax.plot(s[0], s[1], "s", color="white", mec="black", ms=7)
            if np.all(np.isfinite(t["goal_m"])):
                g = cam.project(np.r_[t["goal_m"], 0.0][None])[0]
                ax.plot(g[0], g[1], "o", mfc="none", mec="magenta", ms=12, mew=2)
        (u0, v0), (u1, v1) = arena_px
        ax.set_xlim(u0, u1)
        ax.set_ylim(v1, v0)
        ax.set_title(f"seed {seed}, map {m} ({'depth-aware' if m == 'stereo' else 'depth-blind'})", fontsize=10)
        ax.legend(fontsize=8, loc="upper left", framealpha=0.75)
        ax.set_axis_off()
    fig.suptitle(f"{difficulty}: plans (dashed) and driven traces (solid)\n"
                 "true hills green, pits red, boxes blue; dotted orange: fails at some headings only", fontsize=10)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.89, wspace=0.03)
    path = Path(out_dir) / f"paths_{difficulty}_{settings_slug(settings)}_seed{seed}.png"
    save_figure(fig, path, dpi=80)
    plt.close(fig)
    return path


def plot_robustness(rows: Sequence[dict[str, Any]], spec: dict[str, Any], out_dir: Path) -> list[Path]:
    """Success and any-collision rate (Wilson 95% bands) against each swept setting."""
    plt = _plt()
    by_group = groups(rows)
    written = []
    for field, per_difficulty in spec.get("curves", {}).items():
        for difficulty, points in sorted(per_difficulty.items()):
            pm = sorted({(k[2], k[3]) for k in by_group if k[0] == difficulty})
            if not pm:
                continue
            fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
            for p, m in pm:
                xs, st_s, st_c = [], [], []
                for value, settings in points:
                    g = by_group.get((difficulty, settings, p, m))
                    if g:
                        st = group_stats(g)
                        xs.append(float(value))
                        st_s.append(st["success"])
                        st_c.append(st["any_collision"])
                if not xs:
                    continue
                style = "-" if m == "stereo" else "--"
                colour = plt.get_cmap("tab10")(sorted({q for q, _ in pm}).index(p) % 10)
                for ax, sts in ((axes[0], st_s), (axes[1], st_c)):
                    ax.plot(xs, [s.value for s in sts], style, marker="o", color=colour, label=f"{p} / {m}")
                    ax.fill_between(xs, [s.lo for s in sts], [s.hi for s in sts], color=colour, alpha=0.12)
            for ax, name in ((axes[0], "success rate"), (axes[1], "collision rate (any contact)")):
                ax.set_xlabel(field)
                ax.set_ylabel(name)
                ax.set_ylim(-0.02, 1.02)
                ax.grid(alpha=0.3)
            axes[0].legend(fontsize=8)
            fig.suptitle(f"{difficulty}: robustness to {field} (Wilson 95% bands)")
            fig.tight_layout()
            path = Path(out_dir) / f"robustness_{field}_{difficulty}.png"
            save_figure(fig, path, dpi=90)
            plt.close(fig)
            written.append(path)
    return written


def _has_paths(out_dir: Path, difficulty: str, settings: str, seed: int) -> bool:
    from stereopath.bench import paths_file

    folder = paths_file(out_dir, Job(seed, "x", "x", difficulty, settings)).parent
    return folder.is_dir() and any(folder.glob(f"seed{int(seed)}_*.npz"))


# --- everything ---------------------------------------------------------------------------------------
def read_spec(out_dir: Path) -> dict[str, Any]:
    f = Path(out_dir) / SWEEP_SPEC
    return json.loads(f.read_text()) if f.exists() else {}


def write_report(out_dir: Path | str, figure_seeds: int = 3, paper: bool = False,
                 capture_scenes: bool = True) -> list[Path]:
    """Write summary.md (and paper.md when ``paper`` or paper scenes were run) and the plots.

    Path figures are drawn for the first ``figure_seeds`` seeds of each difficulty whose episodes
    saved paths; ``capture_scenes`` resets the env on those seeds to keep their drone image (once).
    Returns the files written.
    """
    out = Path(out_dir)
    rows = load_rows(out / CSV_NAME)
    if not rows:
        raise ValueError(f"{out / CSV_NAME} holds no episodes yet; run the sweep first")
    spec = read_spec(out)
    written = []
    summary = out / "summary.md"
    write_text(summary, summary_markdown(rows, spec), root=out)
    written.append(summary)
    if paper or any(r["difficulty"] in PAPER_SCENES for r in rows):
        pfile = out / "paper.md"
        write_text(pfile, paper_markdown(rows), root=out)
        written.append(pfile)
    base = spec.get("base_settings", {})
    sections = sorted({(r["difficulty"], r["settings"]) for r in rows})
    for difficulty in sorted({d for d, _ in sections}):
        sets = [s for d, s in sections if d == difficulty]
        chosen = base.get(difficulty) if base.get(difficulty) in sets else ("{}" if "{}" in sets else sets[0])
        sel = [r for r in rows if r["difficulty"] == difficulty and r["settings"] == chosen]
        name = f"bars_{difficulty}" + ("" if chosen == "{}" else f"_{settings_slug(chosen)}") + ".png"
        written.append(plot_bars(sel, out / name, f"{difficulty}, {settings_label(chosen)}: "
                                 f"{len({r['seed'] for r in sel})} seeds"))
        for seed in sorted({r["seed"] for r in sel})[:figure_seeds]:
            if capture_scenes and _has_paths(out, difficulty, chosen, seed):
                save_scene(out, difficulty, chosen, seed)
            p = plot_paths(out, rows, difficulty, chosen, seed)
            if p is not None:
                written.append(p)
    if spec.get("curves"):
        written += plot_robustness(rows, spec, out)
    if len(ladder_order(rows, spec)) >= 2:
        written += plot_ladder(rows, spec, out)
    return written
