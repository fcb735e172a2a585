"""`drake-avic reproduce all`: every experiment in `registry.EXPERIMENTS`, then one report.

Each experiment module (`drake_avic.experiments.<name>`) has the interface of
h1/h2/h3: `run(out_dir, quick=False, workers=2) -> numbers`, `targets(numbers)
-> [(name, met, detail)]` and `markdown(numbers) -> str` (figures linked by file
name inside its folder). `run_all` runs them one after the other, each into
DIR/<name>, and writes DIR/report.md, DIR/report.html (figures inline as base64
PNG) and DIR/report.json. Every section is computed from that run's own
outputs: the module's markdown and targets of the numbers it returned. An
experiment that raises is recorded (its error in the report) and the others
still run; the report is rewritten after each experiment, so an interrupted
run leaves the finished ones reported. Progress (which experiment, elapsed
time) is logged at INFO (`drake_avic.experiments.report`; the command line shows it on stderr).
"""
from __future__ import annotations

import base64
import html
import importlib
import logging
import platform
import re
import threading
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from types import ModuleType
from typing import Callable, Sequence

from drake_avic.io import results

#: The paper's hypotheses (changing_contact_framework.tex, the list before sec:exp-...).
HYPOTHESES = {
    "h1": "Incrementally updating adaptive models are required to capture smoothly changing and/or "
          "unmodelled interaction dynamics in a contact mode. This helps our adaptive variable impedance "
          "controller perform better than traditional adaptive control strategies in such environments.",
    "h2": "Our hybrid hierarchical model learning strategy for piecewise-continuous dynamics detects and "
          "models contact modes in a reliable and efficient fashion.",
    "h3": "Corrective system feedback in the task-space and online adaptation of hybrid models (as in our "
          "hierarchical model learning) is required for effectively capturing piecewise-continuous "
          "interaction dynamics in changing-contact manipulation.",
    "h4": "The contact-change-handling module of our framework reliably predicts contact changes and "
          "provides smooth motion during mode transitions.",
}
#: The issue's time budget for the whole of `reproduce all` on the 2-core machine (s).
TIME_LIMIT_S = {False: 60 * 60.0, True: 8 * 60.0}
HEARTBEAT_S = 30.0
_logger = logging.getLogger(__name__)


def import_experiment(name: str) -> ModuleType:
    """The module `drake_avic.experiments.<name>`, checked for run / targets / markdown."""
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name):
        raise ValueError(f"not an experiment name: {name!r}")
    module = importlib.import_module(f"drake_avic.experiments.{name}")
    missing = [f for f in ("run", "targets", "markdown") if not callable(getattr(module, f, None))]
    if missing:
        raise TypeError(f"drake_avic.experiments.{name} has no {', '.join(missing)}")
    return module


def _default_experiments() -> tuple[str, ...]:
    from drake_avic.experiments.registry import EXPERIMENTS

    return tuple(EXPERIMENTS)


def _fmt_s(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}m{s:02d}s" if m else f"{s}s"


class _Heartbeat:
    """Logs `[reproduce all] NAME (i/n): elapsed ...` every `interval` s."""

    def __init__(self, start: float, interval: float = HEARTBEAT_S) -> None:
        self.start, self.interval = start, interval
        self.label, self.t0 = "", start
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self) -> "_Heartbeat":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def begin(self, label: str) -> None:
        self.label, self.t0 = label, time.perf_counter()
        self.say("started")

    def say(self, what: str) -> None:
        now = time.perf_counter()
        _logger.info(f"[reproduce all] {self.label}: {what}, {_fmt_s(now - self.t0)} "
                     f"(total {_fmt_s(now - self.start)})")

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            if self.label:
                self.say("running")


def run_all(out_dir: Path, quick: bool = False, workers: int = 2, experiments: Sequence[str] | None = None,
            importer: Callable[[str], ModuleType] | None = None,
            heartbeat_s: float = HEARTBEAT_S) -> dict:
    """Run every experiment into out_dir/<name>; write report.md, report.html, report.json.

    Returns the summary (report.json): per experiment its status ("ok" or "failed"),
    wall time, targets (name, met, detail) or the error, and the total wall time.
    `importer` maps a name to its module (default `import_experiment`).
    """
    out_dir = Path(out_dir)
    importer = importer or import_experiment
    names = tuple(experiments) if experiments is not None else _default_experiments()
    if not names:
        raise ValueError("no experiments to run")
    if len(set(names)) != len(names):
        raise ValueError(f"an experiment is listed twice: {names}")
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    started = datetime.now(timezone.utc)
    entries: list[dict] = []
    with _Heartbeat(start, heartbeat_s) as beat:
        for i, name in enumerate(names, 1):
            beat.begin(f"{name} ({i}/{len(names)})")
            t0 = time.perf_counter()
            entry: dict = {"name": name, "dir": name}
            try:
                module = importer(name)
                numbers = module.run(out_dir / name, quick=quick, workers=workers)
                entry["targets"] = [{"name": str(n), "met": bool(ok), "detail": str(d)}
                                    for n, ok, d in module.targets(numbers)]
                entry["markdown"] = module.markdown(numbers)
                entry["status"] = "ok"
            except Exception as exc:            # recorded; the other experiments still run
                entry.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                             traceback=traceback.format_exc(limit=8))
            entry["wall_time_s"] = time.perf_counter() - t0
            entries.append(entry)
            beat.say("done" if entry["status"] == "ok" else f"FAILED ({entry['error'][:200]})")
            _write(out_dir, entries, names, quick, start, started, final=False)
    summary = _write(out_dir, entries, names, quick, start, started, final=True)
    _logger.info(f"[reproduce all] report: {out_dir / 'report.md'} and report.html; "
                 f"{summary['total_wall_time_s'] / 60:.1f} min in all")
    return summary


def _write(out_dir: Path, entries: list[dict], names: Sequence[str], quick: bool, start: float,
           started: datetime, final: bool) -> dict:
    total = time.perf_counter() - start
    summary = {
        "quick": quick, "final": final, "started_utc": started.isoformat(timespec="seconds"),
        "total_wall_time_s": total, "time_limit_s": TIME_LIMIT_S[quick],
        "within_time_limit": total < TIME_LIMIT_S[quick], **results.versions(),
        "machine": {"cpus": _cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "pending": [n for n in names if n not in {e["name"] for e in entries}],
        "experiments": [{k: v for k, v in e.items() if k != "markdown"} for e in entries],
    }
    text = report_markdown(summary, entries)
    results.write_text(out_dir / "report.md", text)
    results.write_text(out_dir / "report.html", markdown_to_html(text, out_dir, title="drake-avic reproduction report"))
    results.write_json(out_dir / "report.json", summary)
    return summary


def _cpu_count() -> int:
    import os

    return os.cpu_count() or 0


# -------------------------------------------------------------- the report
def _demote(md: str, prefix: str) -> str:
    """Headings one level down, figure links into the experiment's folder, trailing targets list dropped."""
    lines = md.rstrip("\n").splitlines()
    # The modules end with "Targets:" and a list of them; the report renders targets itself.
    for i in range(len(lines) - 1, -1, -1):
        if lines[i].strip() == "Targets:":
            if all(not ln.strip() or ln.lstrip().startswith("- ") for ln in lines[i + 1:]):
                lines = lines[:i]
            break
    out = []
    for ln in lines:
        if ln.startswith("#"):
            ln = "#" + ln
        ln = re.sub(r"!\[([^\]]*)\]\((?!https?:|/)([^)]+)\)", lambda m: f"![{m.group(1)}]({prefix}/{m.group(2)})", ln)
        out.append(ln)
    return "\n".join(out).rstrip() + "\n"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def report_markdown(summary: dict, entries: list[dict]) -> str:
    """report.md from the summary and each experiment's markdown (see module doc)."""
    mode = "quick (`--quick`)" if summary["quick"] else "full"
    limit = summary["time_limit_s"] / 60
    lines = ["# drake-avic: reproduction of the paper's experiments", "",
             f"Run {summary['started_utc']}, {mode}; drake-avic {summary['package_version']}, "
             f"Drake {summary['drake_version']}, {summary['machine']['cpus']} CPUs, "
             f"Python {summary['machine']['python']}.", ""]
    if not summary["final"]:
        lines += [f"**In progress**: still to run: {', '.join(summary['pending']) or '—'}.", ""]
    rows = []
    for e in entries:
        if e["status"] == "ok":
            met = sum(t["met"] for t in e["targets"])
            status = f"{met}/{len(e['targets'])} targets met"
        else:
            status = "**failed**"
        rows.append(f"| {e['name'].upper()} | {status} | {e['wall_time_s'] / 60:.1f} min |")
    total_min = summary["total_wall_time_s"] / 60
    lines += ["| hypothesis | result | wall time |", "|---|---|---|", *rows, "",
              f"{'✅' if summary['within_time_limit'] else '❌'} the whole {mode} run under {limit:.0f} min: "
              f"{total_min:.1f} min" + ("" if summary["final"] else " so far") + ".", ""]
    for e in entries:
        name = e["name"]
        lines += [f"## {name.upper()}", ""]
        if name in HYPOTHESES:
            lines += [f"**The paper's claim.** {HYPOTHESES[name]}", ""]
        if e["status"] != "ok":
            lines += [f"❌ **The experiment failed** after {e['wall_time_s']:.0f} s: `{_cell(e['error'])}`", "",
                      "```", e["traceback"].rstrip(), "```", ""]
            continue
        lines += [_demote(e["markdown"], e["dir"]), f"**Targets** ({e['wall_time_s'] / 60:.1f} min):", ""]
        if e["targets"]:
            lines += ["| target | met | our numbers |", "|---|---|---|"]
            lines += [f"| {_cell(t['name'])} | {'✅ met' if t['met'] else '❌ missed'} | {_cell(t['detail'])} |"
                      for t in e["targets"]]
        else:
            lines.append("(this experiment states no targets)")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------- markdown -> HTML
_STYLE = """body{font-family:system-ui,sans-serif;max-width:62em;margin:2em auto;padding:0 1em;line-height:1.45;color:#222}
table{border-collapse:collapse;margin:0.6em 0;font-size:0.9em}th,td{border:1px solid #bbb;padding:0.25em 0.6em}
th{background:#f0f0f0}td.n{text-align:right;font-variant-numeric:tabular-nums}img{max-width:100%}
code{background:#f4f4f4;padding:0 0.2em}pre{background:#f4f4f4;padding:0.6em;overflow-x:auto}h2{border-bottom:1px solid #ccc}"""
_NUMBER = re.compile(r"^[-+−]?\d[\d.,]*(e[-+]?\d+)?( ?[%a-zA-Zµ/·]+)?$")


def _inline(text: str, base: Path | None) -> str:
    """Inline markdown: images (inlined as base64 PNG when found), links, `code`, **bold**."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if part.startswith("`") and part.endswith("`") and len(part) >= 2:
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        s = html.escape(part, quote=False)

        def image(m: re.Match) -> str:
            alt, src = html.unescape(m.group(1)), html.unescape(m.group(2))
            path = (base / src) if base is not None else None
            if path is not None and path.is_file() and path.suffix.lower() == ".png":
                data = base64.b64encode(path.read_bytes()).decode()
                return f'<img alt="{html.escape(alt or src)}" src="data:image/png;base64,{data}">'
            return f'<img alt="{html.escape(alt or src)}" src="{html.escape(src)}">'

        s = re.sub(r"!\[([^\]]*)\]\(([^)]+)\)", image, s)
        s = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", lambda m: f'<a href="{m.group(2)}">{m.group(1)}</a>', s)
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
        out.append(s)
    return "".join(out)


def _split_row(line: str) -> list[str]:
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    cells = re.split(r"(?<!\\)\|", body)
    return [c.strip().replace("\\|", "|") for c in cells]


def markdown_to_html(md: str, base: Path | None = None, title: str = "report") -> str:
    """A small markdown subset to a standalone HTML page.

    Headings (#), paragraphs, "- " lists, pipe tables (header, separator, rows),
    fenced code blocks, images (PNG files under `base` inlined as base64), links,
    `code` and **bold**. Everything else is text, HTML-escaped.
    """
    lines = md.splitlines()
    body: list[str] = []
    para: list[str] = []
    i = 0

    def flush() -> None:
        if para:
            body.append(f"<p>{_inline(' '.join(para), base)}</p>")
            para.clear()

    bullet = re.compile(r"^\s*[-*]\s+")
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped.startswith("```"):
            flush()
            j = i + 1
            while j < len(lines) and not lines[j].strip().startswith("```"):
                j += 1
            body.append("<pre>" + html.escape("\n".join(lines[i + 1:j])) + "</pre>")
            i = j + 1
            continue
        m = re.match(r"^(#{1,6})\s+(.*)$", stripped)
        if m:
            flush()
            level = len(m.group(1))
            body.append(f"<h{level}>{_inline(m.group(2), base)}</h{level}>")
            i += 1
            continue
        if (stripped.startswith("|") and i + 1 < len(lines)
                and re.fullmatch(r"\|?\s*:?-{1,}:?\s*(\|\s*:?-{1,}:?\s*)*\|?", lines[i + 1].strip())):
            flush()
            header = _split_row(stripped)
            rows = []
            i += 2
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append(_split_row(lines[i]))
                i += 1
            cells = ["<table>", "<tr>" + "".join(f"<th>{_inline(h, base)}</th>" for h in header) + "</tr>"]
            for row in rows:
                cells.append("<tr>" + "".join(
                    f'<td class="n">{_inline(c, base)}</td>' if _NUMBER.match(c) else f"<td>{_inline(c, base)}</td>"
                    for c in row) + "</tr>")
            cells.append("</table>")
            body.append("\n".join(cells))
            continue
        if bullet.match(line):
            flush()
            items = []
            while i < len(lines) and bullet.match(lines[i]):
                items.append(f"<li>{_inline(bullet.sub('', lines[i]), base)}</li>")
                i += 1
            body.append("<ul>\n" + "\n".join(items) + "\n</ul>")
            continue
        if not stripped:
            flush()
        else:
            para.append(stripped)
        i += 1
    flush()
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
