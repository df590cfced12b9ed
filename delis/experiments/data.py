"""Where the data is, and what each shared KITTI folder's ``SOURCES.md`` says about it.

The data root is the shared KITTI folder (``object/``, ``object_fov/``, ``raw/``, ``tracking/``,
``semantic/``):
the ``root`` argument, else ``$DELIS_DATA``, else ``../shared/kitti`` beside the repository (found
from this package's location, never from the working directory). The DELIS thesis clusters are
``$DELIS_CLUSTERS``, else ``delis_clusters/`` beside the data root. Nothing here is copied into
the repository (KITTI's licence).

Folds hold out a *place*: the frames of one raw drive see one street, and some drives see the same
place (a SOURCES.md line that ends "Keep them in one fold"); :func:`place_groups` reads those lines,
and a fold is named after the drives of its place that the data holds (``drive_a+drive_b``), so a
place seen by one drive only is named after that drive.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _lib as L

#: the repository root when delis runs from a checkout (delis/experiments/data.py -> parents[2])
REPO = Path(__file__).resolve().parents[2]

DRIVE_RE = re.compile(r"\d{4}_\d{2}_\d{2}_drive_\d{4}")
_CELL = re.compile(r"^(\d{4}_\d{2}_\d{2}_drive_\d{4})(?:_sync)?(?:\s*\(\d+\))?$")
_FRAME_ROW = re.compile(r"^\|\s*(\d{6})\s*\|")
_SHORT = re.compile(r"\b[Dd]rives?\s+(\d{4})\b")
_FRAME = re.compile(r"\b(\d{6})\b")
_TRACKING = re.compile(r"[Tt]racking (?:sequence )?(\d{4}) is (?:KITTI )?raw drive \**(\d{4}_\d{2}_\d{2}_drive_\d{4})")

RAW_DRIVE = "2011_09_26_drive_0001"

#: The locked drive (issue 23): set aside on 2026-12-23, with the drives of its place, so that no
#: choice sees it from then on. Every experiment leaves it out (:func:`real_scans`, the
#: segmentation study's :func:`delis.experiments.segmentation.sources`, the box study); only
#: ``scripts/eval/eval_real.py --report-locked`` reads it, to report on it once, beside the
#: leave-one-place-out figures. Object frame 000010: 8 cars and a pedestrian on a street of drive
#: 0036, new in the third round of data and never trained on by the bundled models (their 38 real
#: scans came before it). The defaults of the segmenter, the boxes and the scores were chosen in
#: leave-one-drive-out runs in which it was one fold among 23 (issue 23's round), so it is locked
#: from that date, not from the start.
LOCKED_DRIVES = ("2011_09_26_drive_0036",)


class DataError(L.DelisError):
    """Shared data that is missing or does not say what the folds need."""


def data_root(root: str | os.PathLike | None = None) -> Path:
    """The shared KITTI folder: ``root``, else ``$DELIS_DATA``, else ``../shared/kitti`` beside the repo."""
    if root is not None:
        return Path(root).expanduser().resolve()
    env = os.environ.get("DELIS_DATA")
    if env:
        return Path(env).expanduser().resolve()
    return REPO.parent / "shared" / "kitti"


def clusters_dir(root: str | os.PathLike | None = None) -> Path:
    """The DELIS thesis cluster files (train.npz, val.npz): ``$DELIS_CLUSTERS``, else beside the data root."""
    env = os.environ.get("DELIS_CLUSTERS")
    return Path(env).expanduser().resolve() if env else data_root(root).parent / "delis_clusters"


def cache_dir(name: str) -> Path:
    """The one cache convention: ``$XDG_CACHE_HOME/delis/<name>``, else ``~/.cache/delis/<name>``
    (outside the repository: what is cached derives from KITTI data)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "delis" / name


@dataclass(frozen=True)
class Layout:
    """The folders of a data root that the experiments read (each may be missing)."""

    root: Path

    @property
    def objects(self) -> dict[str, Path]:
        return {"object": self.root / "object" / "training", "object_fov": self.root / "object_fov" / "training"}

    @property
    def raw(self) -> Path:
        return self.root / "raw" / "2011_09_26" / f"{RAW_DRIVE}_sync"

    @property
    def semantic(self) -> Path:
        return self.root / "semantic" / "sequences" / "00"

    @property
    def semantic_sequences(self) -> list[Path]:
        """Every SemanticKITTI sequence folder (``00``, ``unknown_a``, ...), sorted."""
        seqs = self.root / "semantic" / "sequences"
        return sorted(p for p in seqs.iterdir() if (p / "velodyne").is_dir()) if seqs.is_dir() else []

    @property
    def tracking(self) -> Path:
        return self.root / "tracking" / "training"

    def sources_files(self) -> list[Path]:
        """Every SOURCES.md of the root (one folder deep and in object roots), sorted."""
        return sorted(set(self.root.glob("*/SOURCES.md")) | set(self.root.glob("*/training/SOURCES.md")))


def drive_map(sources_md: Path, missing_ok: bool = False) -> dict[str, str]:
    """{frame: raw drive (``YYYY_MM_DD_drive_NNNN``)} from every table of a SOURCES.md whose rows
    start with a frame number and hold a raw drive cell (``..._drive_NNNN_sync`` or
    ``..._drive_NNNN (frame)``). A missing file is {} with ``missing_ok``; otherwise a missing
    file or table is a :class:`DataError` naming it."""
    if not sources_md.exists():
        if missing_ok:
            return {}
        raise DataError("missing; the folds need the raw drive of every frame", sources_md)
    out = {}
    for line in sources_md.read_text().splitlines():
        line = line.strip()
        m = _FRAME_ROW.match(line)
        if not m:
            continue
        for cell in line.strip("|").split("|")[1:]:
            c = _CELL.match(cell.strip())
            if c:
                out.setdefault(m.group(1), c.group(1))
                break
    if not out and not missing_ok:
        raise DataError("no table of frames and their raw drives", sources_md)
    return out


def tracking_drives(sources_md: Path) -> dict[str, str]:
    """{sequence: raw drive} from the lines of a tracking SOURCES.md that say "Tracking sequence 0000 is
    KITTI raw drive **2011_09_26_drive_0005_sync**"; a missing file is a :class:`DataError`."""
    if not sources_md.exists():
        raise DataError("missing; the folds need the raw drive of every tracking sequence", sources_md)
    return {m.group(1): m.group(2) for m in _TRACKING.finditer(sources_md.read_text())}


def place_groups(files: list[Path], drives: dict[str, str] | None = None) -> list[set[str]]:
    """The sets of raw drives that see one place: every line of these SOURCES.md files that says
    "one fold" names its drives in full (``2011_09_28_drive_0185``), by number (``drive 0017``,
    resolved among the known drives) or by a frame of ``drives`` ({frame: drive}). Groups that
    share a drive are joined; drives in no such line are not listed."""
    drives = drives or {}
    known = set(drives.values())
    lines = []
    for f in files:
        if f.exists():
            lines += [ln for ln in f.read_text().splitlines() if "one fold" in ln.lower()]
    for ln in lines:
        known |= set(DRIVE_RE.findall(ln))
    groups: list[set[str]] = []
    for ln in lines:
        g = set(DRIVE_RE.findall(ln))
        for num in _SHORT.findall(ln):
            hit = sorted(d for d in known if d.endswith("_drive_" + num))
            if len(hit) == 1:
                g.add(hit[0])
        g |= {drives[f] for f in _FRAME.findall(ln) if f in drives}
        if len(g) < 2:
            continue
        for other in [o for o in groups if o & g]:
            g |= other
            groups.remove(other)
        groups.append(g)
    return groups


def fold_names(drives: set[str], groups: list[set[str]]) -> dict[str, str]:
    """{drive: fold}: the drives of one place group that are present, joined by ``+`` in order."""
    out = {}
    for d in drives:
        same = set().union(*(g for g in groups if d in g)) if any(d in g for g in groups) else {d}
        out[d] = "+".join(sorted(same & drives))
    return out


@dataclass(frozen=True)
class ScanRef:
    """One labelled real scan: ``dataset[index]`` reads it. ``drive`` its raw drive, ``fold`` the
    place it is held out with, ``extras`` [(track id, occlusion)] of the raw drive's boxes."""

    source: str
    dataset: Any = field(repr=False, compare=False)
    index: int
    drive: str
    fold: str
    extras: list | None = field(default=None, repr=False, compare=False)

    @property
    def frame(self) -> str:
        return self.dataset.frames[self.index]


def tracklet_extras(path: Path) -> dict[int, list[tuple[int, int]]]:
    """{frame: [(track id, occlusion), ...]} in the order delis.io.raw.read_tracklets lists the boxes."""
    return {f: [(p.track, p.occlusion) for p in poses] for f, poses in L.read_tracklet_poses(str(path)).items()}


def real_scans(root: str | os.PathLike | None = None, raw_step: int = 5, by: str = "place", log=None,
               locked: str = "out") -> list[ScanRef]:
    """Every labelled real scan of the data root: the object frames (object/, object_fov/), every
    ``raw_step``-th scan of the raw drive (its tracklets) and of each tracking sequence (source
    ``tracking``; its drive from tracking/SOURCES.md), and every SemanticKITTI sequence (source
    ``semantic``; a sequence is its own drive, ``semantic_<name>``, as its SOURCES.md asks).
    ``by``: "place" (drives that share a place make one fold) or "drive". ``locked``: "out" leaves
    out the folds that hold a drive of :data:`LOCKED_DRIVES`, "in" keeps them (the locked report
    alone)."""
    if locked not in ("out", "in"):
        raise ValueError(f"locked must be 'out' or 'in', not {locked!r}")
    lay = Layout(data_root(root))
    log = log or (lambda m: None)
    items: list[tuple] = []
    frame_drives: dict[str, str] = {}
    for src, folder in lay.objects.items():
        if not folder.exists():
            log(f"{folder} missing: {src} left out")
            continue
        dm = drive_map(folder / "SOURCES.md")
        frame_drives.update(dm)
        ds = L.open_input(str(folder))
        for i, f in enumerate(ds.frames):
            if f not in dm:
                raise DataError(f"lists no raw drive for frame {f}", folder / "SOURCES.md")
            items.append((src, ds, i, dm[f], None))
    if lay.raw.exists():
        ds = L.open_input(str(lay.raw))
        extras = tracklet_extras(lay.raw / "tracklet_labels.xml")
        for i in range(0, len(ds), raw_step):
            idx = int(Path(ds.paths[i]).stem)
            items.append(("raw", ds, i, RAW_DRIVE, extras.get(idx, [])))
    else:
        log(f"{lay.raw} missing: the raw drive is left out")
    if lay.tracking.exists():
        seq_drive = tracking_drives(lay.tracking.parent / "SOURCES.md")
        ds = L.open_input(str(lay.tracking))
        position: dict[str, int] = {}
        for i in range(len(ds)):
            seq = ds.sequence_of(i)
            if seq not in seq_drive:
                raise DataError(f"names no raw drive for tracking sequence {seq}", lay.tracking.parent / "SOURCES.md")
            position[seq] = position.get(seq, -1) + 1
            if position[seq] % raw_step == 0:
                items.append(("tracking", ds, i, seq_drive[seq], None))
    else:
        log(f"{lay.tracking} missing: the tracking sequences are left out")
    if lay.semantic_sequences:
        for seq in lay.semantic_sequences:
            ds = L.open_input(str(seq))
            items += [("semantic", ds, i, f"semantic_{seq.name}", None) for i in range(len(ds))]
    else:
        log(f"{lay.semantic} missing: SemanticKITTI is left out")
    seen: dict[tuple[str, str], str] = {}
    for src, ds, i, drive, _ in items:   # the cache and the records know a scan by source and frame
        other = seen.setdefault((src, ds.frames[i]), drive)
        if other != drive:
            raise DataError(f"two {src} scans are both frame {ds.frames[i]} ({other}, {drive})", lay.root)
    drives = {it[3] for it in items}
    if by == "place":
        folds = fold_names(drives, place_groups(lay.sources_files(), frame_drives))
    elif by == "drive":
        folds = {d: d for d in drives}
    else:
        raise ValueError(f"by must be 'place' or 'drive', not {by!r}")
    shut = locked_folds(folds) if locked == "out" else set()
    return [ScanRef(src, ds, i, drive, folds[drive], ex) for src, ds, i, drive, ex in items
            if folds[drive] not in shut]


def locked_folds(folds: dict[str, str]) -> set[str]:
    """The folds (of {drive: fold}) that hold a drive of :data:`LOCKED_DRIVES`: its whole place."""
    return {folds[d] for d in LOCKED_DRIVES if d in folds}


def locked_drives(root: str | os.PathLike | None = None) -> set[str]:
    """:data:`LOCKED_DRIVES` and every drive that shares a place with one (the place lines of the
    data root's SOURCES.md files), for the studies that read the folders themselves."""
    lay = Layout(data_root(root))
    frame_drives: dict[str, str] = {}
    for folder in lay.objects.values():
        frame_drives.update(drive_map(folder / "SOURCES.md", missing_ok=True))
    out = set(LOCKED_DRIVES)
    for g in place_groups(lay.sources_files(), frame_drives):
        if g & out:
            out |= g
    return out
