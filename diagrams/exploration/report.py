"""``report.md``: the paper's numbers beside this run's, then each experiment's account, figures and time."""

from __future__ import annotations

from . import summary as S


def duration(seconds: float) -> str:
    """``42 s`` below 90 s, else whole minutes (``3 min``)."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min"


def report_markdown(summary: dict, results: dict | None = None, tracebacks: dict | None = None) -> str:
    """``report.md``: the comparison table, then each experiment's account, figures and time."""
    results, tracebacks = results or {}, tracebacks or {}
    meta = summary["meta"]
    notes = {}
    for r in results.values():
        notes.update(r.notes)
    v = meta["versions"]
    lines = [
        "# palpate reproduce: report",
        "",
        (f"{'Quick' if meta['quick'] else 'Full'} run, seed {meta['seed']}, started {meta['started_utc']}, "
         f"{duration(meta['wall_time_s'])} wall time on {meta.get('cpus')} cores ({meta.get('backend')}); "
         f"palpate {v.get('palpate')}, Python {v.get('python')}, numpy {v.get('numpy')}, numba {v.get('numba')}."),
        "All results are from simulation (plants/), not from the paper's robot and tissue.",
    ]
    if meta["quick"]:
        lines.append("`--quick` runs every experiment at reduced size: the numbers show the pipeline works, "
                     "the full run (`palpate reproduce`) is the one to compare with the paper.")
    lines += ["", "## The paper's numbers beside this run's", "", S.comparison_table(summary, notes), "",
              "## Experiments", "", "| experiment | status | time | planned | figures |", "|---|---|---:|---:|---|"]
    for key, info in meta["experiments"].items():
        t = "—" if info["wall_time_s"] is None else duration(info["wall_time_s"])
        status = info["status"].replace("_", " ")
        if info["status"] == "ok" and info["wall_time_s"] and info["wall_time_s"] > 1.5 * info["budget_s"]:
            status += " (over its planned time)"
        figs = ", ".join(f"[{f}]({f})" for f in info["figures"]) or "—"
        lines.append(f"| {info['title']} | {status} | {t} | {duration(info['budget_s'])} | {figs} |")
    for key, info in meta["experiments"].items():
        lines += ["", f"### {info['title']}"]
        if info["status"] != "ok":
            lines += ["", f"**{info['status'].replace('_', ' ')}**" + (f": {info['reason']}" if info["reason"] else ".")]
        r = results.get(key)
        if r is not None and r.text:
            lines += ["", r.text.strip()]
        for f in info["figures"]:
            lines += ["", f"![{f}]({f})"]
        if key in tracebacks:
            lines += ["", "<details><summary>traceback</summary>", "", "```", tracebacks[key].rstrip(), "```",
                      "", "</details>"]
    lines += ["", "## Files", "",
              f"`summary.json` follows schema version {S.SCHEMA_VERSION} (`diagrams/exploration/summary.py`); its headline keys:",
              "", S.schema_markdown()]
    return "\n".join(lines).rstrip() + "\n"
