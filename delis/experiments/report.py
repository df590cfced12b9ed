"""Reports: the markdown tables of a run, the result files under ``docs/results/`` and the README's
headline table.

A script that measures writes its table with :func:`write_results` to ``docs/results/<name>.md``,
headed by the command that made it, the data it read and the date (and the commit), and its
headline figures to ``docs/results/<name>.json``; :func:`headline_table` builds the README's
headline from those files and :func:`update_headline` writes it between the README's markers
``<!-- headline:start -->`` and ``<!-- headline:end -->`` (it fails, naming the file, when the
markers are missing). So a table is never edited by hand, and a stale one shows its date.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shlex
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from . import _lib as L
from .data import REPO
from .metrics import MAX_RANGE, NAMED

RESULTS = REPO / "docs" / "results"
HEADLINE_START = "<!-- headline:start -->"
HEADLINE_END = "<!-- headline:end -->"


class ReportError(L.DelisError):
    """A result file or README that cannot be written as asked."""


def pct(a: int, n: int) -> str:
    return f"{100 * a / n:.0f}% ({a}/{n})" if n else "-"


def tables(rep: dict, prior: str | None = None) -> str:
    """The markdown tables of one report (:func:`delis.experiments.metrics.evaluate`); ``prior``
    says which Misc prior it used where that is not ``rep['misc_bias']`` (one chosen per fold)."""
    objs = rep["objects"]
    lines = [f"Misc prior {prior or rep['misc_bias']}; objects with >= the minimum points within {MAX_RANGE:.0f} m", "",
             "| class | band | objects | found | found and named |", "|---|---|---:|---:|---:|"]
    for cls in NAMED + ("All",):
        for band in ("0-20m", "20-40m", "all"):
            sel = [o for o in objs if (cls == "All" or o["class"] == cls) and (band == "all" or o["band"] == band)]
            if not sel:
                continue
            lines.append(f"| {cls} | {band} | {len(sel)} | {pct(sum(o['found'] for o in sel), len(sel))} | "
                         f"{pct(sum(o['named'] for o in sel), len(sel))} |")
    lines += ["", "| subset | objects | found | found and named |", "|---|---:|---:|---:|"]
    subsets = [("unoccluded (occlusion 0)", lambda o: o["occlusion"] == 0),
               ("partly or largely occluded (1-2)", lambda o: o["occlusion"] in (1, 2)),
               ("occlusion unknown (3 or no label)", lambda o: o["occlusion"] not in (0, 1, 2)),
               ("cars at 20-40 m", lambda o: o["class"] == "Car" and o["band"] == "20-40m")]
    order = ("object", "object_fov", "raw", "tracking", "semantic")
    for src in sorted({o["source"] for o in objs}, key=lambda s: (order.index(s) if s in order else len(order), s)):
        subsets.append((f"source {src}", lambda o, s=src: o["source"] == s))
    for name, f in subsets:
        sel = [o for o in objs if f(o)]
        if sel:
            lines.append(f"| {name} | {len(sel)} | {pct(sum(o['found'] for o in sel), len(sel))} | "
                         f"{pct(sum(o['named'] for o in sel), len(sel))} |")
    tracks = defaultdict(list)
    for o in objs:
        if o["track"] >= 0:
            tracks[(o.get("drive", o["fold"]), o["class"], o["track"])].append(o["named"])
    if tracks:
        good = sum(np.mean(v) >= 0.5 for v in tracks.values())
        lines.append(f"| tracks (raw drive, tracking sequences) named in at least half their views | {len(tracks)} tracks | | "
                     f"{pct(int(good), len(tracks))} |")
    lines += ["", "| view | scans | false alarms per scan | Car | Pedestrian | Cyclist |",
              "|---|---:|---:|---:|---:|---:|"]
    for g, name in (("camera", "camera's view (boxes)"), ("360", "360 degrees (SemanticKITTI)")):
        n = rep["scans"].get(g, 0)
        if not n:
            continue
        per = [rep["false_alarms"].get(f"{g}/{c}", 0) for c in NAMED]
        lines.append(f"| {name} | {n} | {sum(per) / n:.2f} | " + " | ".join(str(v) for v in per) + " |")
    ap, kap = rep.get("car_bev_ap"), rep.get("kitti_ap")
    if ap and kap:
        f = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
        lines += ["", f"KITTI AP, moderate (IoU Car 0.7, Pedestrian and Cyclist 0.5; {ap['frames']} object frames), of "
                      "the boxes `delis run` gives the named clusters, with box priors fitted on the other folds:", "",
                  "| class | moderate objects | BEV R40 | BEV R11 | 3D R40 | 3D R11 |", "|---|---:|---:|---:|---:|---:|"]
        lines += [f"| {c} | {a['n_gt_moderate'] or 0} | {f(a['bev']['R40'])} | {f(a['bev']['R11'])} | {f(a['3d']['R40'])} "
                  f"| {f(a['3d']['R11'])} |" for c, a in kap.items()]
    return "\n".join(lines)


#: The head of :func:`summary_line`'s table (its first column names the variant).
SUMMARY_HEAD = ("| {what} | found and named | Car | Pedestrian | Cyclist | false alarms per scan (camera) | (360) "
                "| Car BEV AP R40 |\n|---|---:|---:|---:|---:|---:|---:|---:|")


def summary_line(name: str, s: dict) -> str:
    """One row of a variant's headline figures (:func:`delis.experiments.metrics.headline_summary`)."""
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    ap = s["car_bev_ap_r40"]
    return (f"| {name} | {pct(s['named'], s['objects'])} | " + " | ".join(pct(*s["by_class"][c]) for c in NAMED)
            + f" | {f(s['fa_camera_per_scan'])} | {f(s['fa_360_per_scan'])} | {'-' if ap is None else f'{ap:.1f}'} |")


#: The Misc priors of a trade table (:func:`trade_rows`): what a variant names at each fixed prior.
TRADE_PRIORS = (0.0, 0.25, 0.5, 0.75, 1.0)


def trade_rows(real, probs: dict) -> list[dict]:
    """:func:`delis.experiments.metrics.summary_row` of ``probs`` at each of :data:`TRADE_PRIORS`."""
    from .metrics import evaluate, summary_row

    return [summary_row(evaluate(real, probs, b, ap=False)) for b in TRADE_PRIORS]


def trade_head(what: str) -> list[str]:
    """The two head lines of a trade table whose first column names ``what``."""
    return ["| " + what + " | " + " | ".join(f"prior {b:g}" for b in TRADE_PRIORS) + " |",
            "|---|" + "---:|" * len(TRADE_PRIORS)]


def trade_row(title: str, rows: list[dict], all_round: bool = False) -> str:
    """One row of a trade table: found and named and the false alarms per scan in the camera's view
    (and, with ``all_round``, all round) at each prior of :func:`trade_rows`."""
    cell = lambda r: f"{r['named']}, {r['fa_camera_per_scan']:.2f}" + (  # noqa: E731
        f" / {r['fa_360_per_scan']:.2f}" if all_round else "")
    return f"| {title} | " + " | ".join(cell(r) for r in rows) + " |"


def command_line(script: str, argv: list[str] | None) -> str:
    """``python <script> <args>`` as it was run (``argv``: sys.argv[1:] when None), shell-quoted."""
    args = sys.argv[1:] if argv is None else list(argv)
    return " ".join(["python", script] + [shlex.quote(a) for a in args])


def commit() -> str:
    """The checkout's commit (short), with ``+dirty`` when tracked files differ; "" outside git."""
    try:
        h = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=REPO,
                           timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=REPO, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return h + ("+dirty" if h and dirty else "")


def header(title: str, command: str, data: str, date: str | None = None) -> str:
    """The head of a result file: what made it, from what, when."""
    date = date or _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    c = commit()
    try:
        load = f"; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} (timings depend on it)"
    except OSError:
        load = ""
    return "\n".join([f"# {title}", "", "<!-- written by the command below; rerun it rather than edit -->",
                      f"- command: `{command}`", f"- data: {data}",
                      f"- date: {date}" + (f", delis at {c}" if c else "") + load, ""])


def write_results(name: str, title: str, body: str, command: str, data: str, summary: dict | None = None,
                  folder: str | Path | None = None) -> Path:
    """Write ``<folder>/<name>.md`` (default folder: the repository's docs/results/): the header
    (:func:`header`) and ``body``; and ``<name>.json`` with ``summary`` (the figures the headline
    reads) and the same command, data and date. Returns the markdown file's path."""
    folder = Path(folder) if folder is not None else RESULTS
    folder.mkdir(parents=True, exist_ok=True)
    date = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = header(title, command, data, date) + "\n" + body.strip("\n") + "\n"
    md = folder / f"{name}.md"
    L.atomic_write(md, lambda f: f.write(text), overwrite=True, mode="w")
    if summary is not None:
        js = json.dumps({"command": command, "data": data, "date": date, "commit": commit(), "summary": summary},
                        indent=1, default=str) + "\n"
        L.atomic_write(folder / f"{name}.json", lambda f: f.write(js), overwrite=True, mode="w")
    return md


def read_summary(name: str, folder: str | Path | None = None) -> dict:
    """The ``<name>.json`` that :func:`write_results` wrote (command, data, date, summary)."""
    path = (Path(folder) if folder is not None else RESULTS) / f"{name}.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ReportError(f"no result summary ({e.__class__.__name__}); run the command that measures it", path) \
            from None


def headline_table(folder: str | Path | None = None) -> str:
    """The README's headline table, from docs/results/eval_real.json (held-out quality, the
    default: weights and Misc prior chosen per fold on the other folds), ensemble.json where it
    holds the same default (what the training seed alone moves: :func:`seed_spread`) and
    bench_run.json (speed), with the command and date of each."""
    ev = read_summary("eval_real", folder)
    s = ev["summary"]
    f2 = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    f1 = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    share = lambda a, n: f"{100 * a / n:.0f}%" if n else "-"  # noqa: E731
    scans = s.get("scans", {})
    data = (f"{s['objects']} objects >= the minimum points within 40 m, {sum(scans.values()) or '?'} scans, "
            f"{s.get('folds', '?')} folds")
    link = "[eval_real](docs/results/eval_real.md)"
    named = f"**{pct(s['named'], s['objects'])}**"
    if s.get("by_band"):
        named += "; " + ", ".join(f"{share(*v)} at {b}" for b, v in s["by_band"].items())
    rows = ["| measure | figure | data | source |", "|---|---|---|---|",
            f"| objects found (one cluster, point IoU >= 0.5) | {pct(s['found'], s['objects'])} | {data} | {link} |",
            f"| objects found and named | {named} | the same | {link} |"]
    if s.get("by_class"):
        rows.append("| ... " + " / ".join(s["by_class"]) + " | " +
                    " / ".join(share(*v) for v in s["by_class"].values()) + f" | the same | {link} |")
    rows.append(f"| false alarms per scan, camera's view / all round | **{f2(s.get('fa_camera_per_scan'))}** "
                f"({scans.get('camera', 0)} scans) / {f2(s.get('fa_360_per_scan'))} ({scans.get('360', 0)} scans) "
                f"| the same | {link} |")
    spread = seed_spread(s, folder)
    if spread:
        rows.append(spread[0])
    kap = s.get("kitti_ap")
    if kap:
        car, ped = kap["Car"], kap["Pedestrian"]
        rows.append(f"| KITTI AP, moderate, R11: Car BEV / 3D, Pedestrian BEV (`delis run`'s boxes) | "
                    f"{f1(car['bev']['R11'])} / {f1(car['3d']['R11'])}, {f1(ped['bev']['R11'])} | the object frames: "
                    f"{car['n_gt_moderate']} moderate cars, {ped['n_gt_moderate']} pedestrians | {link} |")
    lk = s.get("locked")
    if lk:
        def once(r):
            return f"{pct(r['named'], r['objects'])}, {f2(r.get('fa_camera_per_scan'))} false alarms a scan"
        rows.append(f"| the locked drive: found and named, false alarms | bundled models "
                    f"{once(lk['bundled'])}; the recipe's models trained on the other folds {once(lk['fold'])} | "
                    f"{', '.join(lk['folds'])}, {lk['scans']} scan(s), left out of every choice | {link} |")
    notes = [f"Held out, leave one place out: `{ev['command']}` ({ev['date']})."]
    try:
        b = read_summary("bench_run", folder)
        rows.append(f"| `delis run` per scan, median, one core | {b['summary']['median_ms']:.0f} ms "
                    f"({b['summary']['hz']:.1f} Hz) | {b['summary'].get('scans', '?')} real scans | "
                    "[bench_run](docs/results/bench_run.md) |")
        notes.append(f"Speed: `{b['command']}` ({b['date']}).")
    except ReportError:
        notes.append("Speed: not measured yet (`python scripts/bench/bench_run.py`).")
    if spread:
        notes.append(spread[1])
    notes.append("Written by `python scripts/eval/headline.py` from docs/results/; do not edit by hand.")
    return "\n".join(rows + [""] + notes)


def seed_spread(headline: dict, folder: str | Path | None = None) -> tuple[str, str] | None:
    """(the headline's row, its note) of what the PointNet's training seed alone moves, from
    docs/results/ensemble.json (scripts/eval/ensemble.py); None without that file, or where its
    default seed's figures are not the headline's (measured on another recipe or other data)."""
    try:
        ens = read_summary("ensemble", folder)
    except ReportError:
        return None
    seeds = ens["summary"].get("seeds", {})
    own = seeds.get(str(ens["summary"].get("default_seed")))
    def same(a, b):
        return a is not None and b is not None and abs(a - b) < 1e-6

    if len(seeds) < 2 or not own or not all(same(own.get(k), headline.get(k))
                                            for k in ("objects", "named", "fa_camera_per_scan")):
        return None

    def span(k, fmt):
        lo, hi = min(v[k] for v in seeds.values()), max(v[k] for v in seeds.values())
        return fmt(lo) if fmt(lo) == fmt(hi) else f"{fmt(lo)}-{fmt(hi)}"

    row = (f"| ... what the training seed alone moves: found and named / false alarms per scan, camera's view | "
           f"{span('named', str)} of {own['objects']} / {span('fa_camera_per_scan', lambda v: f'{v:.2f}')} | "
           f"the same, PointNet seeds {', '.join(seeds)} | [ensemble](docs/results/ensemble.md) |")
    return row, f"Seeds: `{ens['command']}` ({ens['date']})."


def update_headline(readme: str | Path, table: str) -> bool:
    """Replace what lies between the headline markers of ``readme`` with ``table``; True when the
    file changed. A :class:`ReportError` when a marker is missing, doubled or out of order."""
    readme = Path(readme)
    try:
        text = readme.read_text()
    except OSError as e:
        raise ReportError(f"cannot read ({e.strerror})", readme) from None
    if text.count(HEADLINE_START) != 1 or text.count(HEADLINE_END) != 1:
        raise ReportError(f"needs one {HEADLINE_START} and one {HEADLINE_END} line around the headline table",
                          readme)
    a = text.index(HEADLINE_START) + len(HEADLINE_START)
    b = text.index(HEADLINE_END)
    if b < a:
        raise ReportError(f"{HEADLINE_END} comes before {HEADLINE_START}", readme)
    new = text[:a] + "\n" + table.strip("\n") + "\n" + text[b:]
    if new == text:
        return False
    L.atomic_write(readme, lambda f: f.write(new), overwrite=True, mode="w")
    return True


class _Tee:
    def __init__(self, stream):
        self.stream, self.parts = stream, []

    def write(self, s):
        self.parts.append(s)
        return self.stream.write(s)

    def flush(self):
        self.stream.flush()

    def __getattr__(self, name):
        return getattr(self.stream, name)


class recording:
    """``with recording(name, title, script, data, argv) as rec:`` everything the block prints to
    stdout still goes there, and, when the block ends without an error, also to
    docs/results/<name>.md under :func:`header` (``fence``: as a fixed-width block, for tables
    that are not markdown). ``rec.summary`` (a dict set in the block) goes to <name>.json.
    ``folder=False`` writes nothing (a quick look)."""

    def __init__(self, name: str, title: str, script: str, data: str, argv: list[str] | None = None,
                 folder: str | Path | None | bool = None, fence: bool = False):
        self.name, self.title, self.data, self.folder, self.fence = name, title, data, folder, fence
        self.command = command_line(script, argv)
        self.summary: dict | None = None
        self.path: Path | None = None

    def __enter__(self):
        self._old = sys.stdout
        self._tee = _Tee(sys.stdout)
        sys.stdout = self._tee
        return self

    def __exit__(self, exc_type, exc, tb):
        sys.stdout = self._old
        if exc_type is None and self.folder is not False:
            body = "".join(self._tee.parts)
            if self.fence:
                body = "```\n" + body.strip("\n") + "\n```"
            self.path = write_results(self.name, self.title, body, self.command, self.data, self.summary,
                                      None if self.folder is None else self.folder)
            print(f"[{self.name}] tables in {self.path}", file=sys.stderr)
        return False
