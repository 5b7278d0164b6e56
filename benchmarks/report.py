"""The suite's outputs: ``report.md``, ``report.json`` and one PNG figure per benchmark."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .common import BenchResult, Table, fmt_ratio


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, Path):
        return x.name
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if x is None or isinstance(x, (str, int, bool)):
        return x
    return str(x)


def write_json(path: Path, meta: dict, results: Sequence[BenchResult]) -> None:
    doc = dict(meta)
    doc["benchmarks"] = [{
        "name": r.name, "kind": r.kind, "title": r.title, "status": r.status, "reason": r.reason,
        "measures": r.measures, "inputs": r.inputs, "repetitions": r.repetitions, "seconds": r.seconds,
        "ratios": [x.as_dict() for x in r.ratios], "notes": r.notes, "figures": r.figures, "data": r.data,
    } for r in results]
    doc["headline"] = [{"benchmark": r.name, "what": h.what, "dyngen": h.dyngen, "baseline": h.baseline,
                        **h.ratio.as_dict()} for r in results for h in r.headlines]
    path.write_text(json.dumps(_jsonable(doc), indent=2) + "\n")


def _md_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    def cell(v: Any) -> str:
        return str(v).replace("|", "\\|").replace("\n", " ")

    out = ["| " + " | ".join(cell(c) for c in columns) + " |", "|" + "---|" * len(columns)]
    out += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return out


def write_markdown(path: Path, meta: dict, results: Sequence[BenchResult]) -> None:
    m = meta["machine"]
    lines = ["# dyngen benchmark report", "",
             f"Mode: **{meta['mode']}**; {meta['settings']}. Total run time {meta['duration_seconds']:.1f} s.", "",
             f"Machine: {m['cores']} cores, {m['cpu']}, {m['system']}, Python {m['python']}. "
             "Versions: " + ", ".join(f"{k} {v}" for k, v in meta["versions"].items()) + ".", "",
             "Every figure below was measured in this one run on this machine. Times are medians over "
             "the repeats with the min - max spread; a ratio is the median (min - max) of the per-repeat "
             "ratios of contenders measured interleaved (see benchmarks/README.md).", "",
             "## Headline", ""]
    heads = [(h.what, h.dyngen, h.baseline, fmt_ratio(h.ratio)) for r in results for h in r.headlines]
    lines += _md_table(("measurement", "dyngen", "baseline", "baseline / dyngen"), heads) if heads else ["(none)"]
    skipped = [r for r in results if r.status != "ok"]
    if skipped:
        lines += ["", "Unavailable or partial:", ""]
        lines += [f"- `{r.name}`: {r.status}" + (f": {r.reason}" if r.reason else "")
                  + "".join(f"\n  - {n}" for n in r.notes if ": unavailable: " in n) for r in skipped]
    for r in results:
        lines += ["", f"## `{r.name}`: {r.title}", "", f"**Measures.** {r.measures}", "",
                  f"**Inputs.** " + "; ".join(f"{k}: {v}" for k, v in r.inputs.items()), "",
                  f"**Repetitions.** {r.repetitions}", "", f"Status: {r.status}"
                  + (f" ({r.reason})" if r.reason else "") + f"; {r.seconds:.1f} s."]
        for t in r.tables:
            lines += ["", f"*{t.title}*", ""] + _md_table(t.columns, t.rows)
        if r.ratios:
            lines += ["", "*Ratios*", ""]
            lines += _md_table(("ratio", "median (min - max)", "meaning"),
                               [(x.name, fmt_ratio(x), x.meaning) for x in r.ratios])
        if r.notes:
            lines += [""] + [f"- {n}" for n in r.notes]
        for f in r.figures:
            lines += ["", f"![{r.name}]({f})"]
    path.write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------- figures

def _bars(path: Path, title: str, labels: Sequence[str], stats: Sequence[dict], xlabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    med = np.array([s["median"] for s in stats])
    lo = med - np.array([s["min"] for s in stats])
    hi = np.array([s["max"] for s in stats]) - med
    fig, ax = plt.subplots(figsize=(8, 0.55 * len(labels) + 1.4))
    y = np.arange(len(labels))
    ax.barh(y, med, xerr=[lo, hi], color="tab:blue", ecolor="black", capsize=3)
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="x", which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure(result: BenchResult, output: Path) -> None:
    """Write the benchmark's figure (if it has data to plot) and record its file name."""
    name = f"{result.name}.png"
    path = output / name
    d = result.data
    if result.kind == "scaling":
        if not _scaling_figure(path, d.get("models", [])):
            return
    elif "contenders" in d:
        labels = list(d["contenders"])
        key = next((k for k in ("seconds_per_call", "seconds_per_state") if k in d["contenders"][labels[0]]),
                   "seconds")
        unit = {"rhs": "time per call (s), median and min-max", "pycall": "time per call (s), median and min-max",
                "batch": "time per state (s), median and min-max", "simulate": "time per simulation (s)",
                "shoot": "time per shooting solve (s)"}.get(result.kind, "time (s)")
        _bars(path, result.title, labels, [d["contenders"][k][key] for k in labels], unit)
    elif result.kind == "synthesize" and "compiled" in d:
        labels, stats = ["compiled (dyngen)"], [d["compiled"]["seconds"]]
        est = d["reference_estimated_seconds"]
        labels.append("scipy reference (estimated)")
        stats.append({"median": float(np.median(est)), "min": min(est), "max": max(est)})
        if "reference_measured" in d:
            t = d["reference_measured"]["seconds"]
            labels.append("scipy reference (measured, one run)")
            stats.append({"median": t, "min": t, "max": t})
        _bars(path, result.title, labels, stats, "time of the whole P0 synthesis (s)")
    elif result.kind == "crosscheck" and "nlps" in d:
        labels = list(d["nlps"]) + ["whole crosscheck()"]
        stats = [{"median": float(np.median(v["solve_time"])), "min": min(v["solve_time"]),
                  "max": max(v["solve_time"])} for v in d["nlps"].values()]
        w = d["wall_seconds"]
        stats.append({"median": float(np.median(w)), "min": min(w), "max": max(w)})
        _bars(path, result.title, labels, stats, "IPOPT solve time (s)")
    else:
        return
    result.figures.append(name)


def _scaling_figure(path: Path, models: Sequence[dict]) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    ok = [m for m in models if "build_seconds" in m]
    if not ok:
        return False
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    panels = (("build", "build time from scratch (s)"),
              ("instructions", "CasADi instructions, forward dynamics"),
              ("call", "compiled call, C loop (s)"))
    planar = [m for m in ok if m["name"].startswith("planar")]
    puma = [m for m in ok if not m["name"].startswith("planar")]
    for ax, (key, label) in zip(axes, panels):
        for group, marker, tag in ((planar, "o-", "planar N-link"), (puma, "s", "PUMA 560")):
            for series, style in _series(group, key, marker, tag):
                x, y, err, name = series
                if x:
                    ax.errorbar(x, y, yerr=err, fmt=style, capsize=3, label=name)
        ax.set_xscale("log")
        ax.set_yscale("log")
        dofs = sorted({m["dof"] for m in ok})
        ax.set_xticks(dofs, [str(d) for d in dofs])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xlabel("degrees of freedom")
        ax.set_ylabel(label)
        ax.grid(which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Cost against degrees of freedom (fresh build cache, this machine)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _series(models: Sequence[dict], key: str, marker: str, tag: str):
    """(x, y, yerr, label) series of one model group for one scaling panel, with a style."""
    x = [m["dof"] for m in models]
    if key == "build":
        yield (x, [m["build_seconds"] for m in models], None, f"{tag}: total"), marker
        yield (x, [m["stages"]["derive"] for m in models], None, f"{tag}: derive"), marker.replace("-", "--")
        yield (x, [m["stages"]["compile"] for m in models], None, f"{tag}: compile"), marker.replace("-", ":")
    elif key == "instructions":
        yield (x, [m["instructions"] for m in models], None, tag), marker
    else:
        timed = [m for m in models if "seconds_per_call" in m]
        y = [m["seconds_per_call"]["median"] for m in timed]
        err = [[v - m["seconds_per_call"]["min"] for v, m in zip(y, timed)],
               [m["seconds_per_call"]["max"] - v for v, m in zip(y, timed)]]
        yield ([m["dof"] for m in timed], y, err, tag), marker


def render(output: Path, meta: dict, results: Sequence[BenchResult]) -> list[Path]:
    """Figures, then ``report.json`` and ``report.md``; returns the files written."""
    output.mkdir(parents=True, exist_ok=True)
    for r in results:
        if r.status != "unavailable":
            try:
                figure(r, output)
            except Exception as exc:  # noqa: BLE001 - a broken figure must not lose the report
                r.notes.append(f"figure failed: {type(exc).__name__}: {exc}")
    write_json(output / "report.json", meta, results)
    write_markdown(output / "report.md", meta, results)
    return [output / "report.md", output / "report.json", *(output / f for r in results for f in r.figures)]


def table_text(table: Table) -> str:
    """A table as plain Markdown text (for the console)."""
    return "\n".join(_md_table(table.columns, table.rows))
