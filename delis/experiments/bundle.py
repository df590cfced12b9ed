"""The recipe and inputs of a bundled file, recorded in the file's own metadata.

:func:`provenance` describes how a file was made: the recipe (a frozen dataclass, every field),
its inputs (each file's or folder's path relative to the data root's parent and a digest of its
bytes, so that a changed input shows), the command, the commit and the date. The build scripts
(scripts/build/) put it under the key ``provenance`` of the metadata they write; :func:`stamp_npz`
and :func:`stamp_checkpoint` add it to a file that exists (its arrays and weights unchanged), and
:func:`read_provenance` reads it back from any of the bundled kinds.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from . import _lib as L
from .report import commit


def digest(path: str | os.PathLike) -> str:
    """sha256 of a file's bytes, or of a folder's files (their relative names and bytes, sorted)."""
    p = Path(path)
    h = hashlib.sha256()
    files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())
    for f in files:
        if p.is_dir():
            h.update(str(f.relative_to(p)).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def provenance(recipe, inputs: dict[str, str | os.PathLike], command: str, base: str | os.PathLike | None = None,
               extra: dict | None = None) -> dict:
    """{"recipe": every field of ``recipe``, "recipe_type", "inputs": {name: {"path", "sha256"}}
    (a missing input is recorded as missing), "command", "commit", "date"} and ``extra``.
    Input paths are written relative to ``base`` when under it."""
    ins = {}
    for name, path in inputs.items():
        p = Path(path)
        shown = str(p)
        if base is not None:
            try:
                shown = str(p.resolve().relative_to(Path(base).resolve()))
            except ValueError:
                pass
        ins[name] = {"path": shown, "sha256": digest(p) if p.exists() else None}
    return {"recipe_type": type(recipe).__name__, "recipe": dataclasses.asdict(recipe), "inputs": ins,
            "command": command, "commit": commit(),
            "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")} | dict(extra or {})


def stamp_npz(path: str | os.PathLike, prov: dict) -> None:
    """Add ``prov`` under ``provenance`` to the JSON ``meta`` of a bundled .npz (the shape model,
    the numpy export of the PointNet); the arrays are written back unchanged."""
    update_npz_meta(path, {"provenance": prov})


def update_npz_meta(path: str | os.PathLike, fields: dict) -> dict:
    """Set ``fields`` in the JSON ``meta`` of a bundled .npz, the arrays written back unchanged;
    returns the meta as it was before."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if "meta" not in arrays:
        raise L.DelisError("no meta to stamp (not a bundled delis file)", path)
    meta = json.loads(str(arrays["meta"]))
    before = dict(meta)
    meta.update(fields)
    arrays["meta"] = np.array(json.dumps(meta, default=str))
    L.atomic_write(Path(path), lambda f: np.savez_compressed(f, **arrays), overwrite=True)
    return before


def stamp_checkpoint(path: str | os.PathLike, prov: dict) -> None:
    """Add ``prov`` under ``provenance`` to a PointNet checkpoint's meta (imports torch). Its numpy
    export records the checkpoint's sha256: export it again afterwards (scripts/build/export_numpy_model.py)."""
    import torch

    ckpt = L.read_checkpoint(path)
    ckpt.setdefault("meta", {})["provenance"] = prov
    L.atomic_write(Path(path), lambda f: torch.save(ckpt, f), overwrite=True)


def read_provenance(path: str | os.PathLike) -> dict | None:
    """The ``provenance`` of a bundled .npz or .pt, or None where none is recorded."""
    p = Path(path)
    if p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
        return meta.get("provenance") or (meta.get("meta") or {}).get("provenance")
    return L.read_checkpoint(p).get("meta", {}).get("provenance")


def recipe_mismatches(recipe, meta: dict) -> list[str]:
    """Where a bundled file's own meta contradicts ``recipe`` (a :class:`~.recipe.BundledRecipe` for
    the PointNet checkpoint's meta, a :class:`~.recipe.ShapeRecipe` for the shape model's); [] when
    every setting the meta records agrees. Stamping a recipe on a file it did not make would be false."""
    from .recipe import BundledRecipe, ShapeRecipe

    want: dict = {}
    got: dict = {}
    if isinstance(recipe, BundledRecipe):
        t = recipe.train
        want = {"max_background": t.max_background, "sim_background": t.sim_background,
                "thesis_repeat": recipe.thesis_repeat, "hard_repeat": t.hard_repeat,
                "misc_logit_bias": recipe.misc_bias, "epochs": t.epochs, "patience": t.patience, "seed": t.seed,
                "context_features": L.N_CONTEXT if t.context else 0}
        cfg = meta.get("train_config", {})
        got = {k: meta.get(k) for k in ("max_background", "sim_background", "thesis_repeat", "hard_repeat",
                                        "misc_logit_bias")}
        got |= {k: cfg.get(k) for k in ("epochs", "patience", "seed")}
        got["context_features"] = len(meta.get("context_features", []))
    elif isinstance(recipe, ShapeRecipe):
        pw = meta.get("pointnet_weight", {})
        want = {"near": recipe.pointnet_weight[0], "far": recipe.pointnet_weight[1], "near_range": recipe.near_range,
                "seed": recipe.seed, "misc_logit_bias": recipe.misc_bias}
        got = {"near": pw.get("near"), "far": pw.get("far"), "near_range": pw.get("near_range"),
               "seed": meta.get("seed"), "misc_logit_bias": meta.get("misc_logit_bias")}
    else:
        raise TypeError(f"no bundled file is made by a {type(recipe).__name__}")
    return [f"{k}: the file says {got[k]!r}, the recipe {want[k]!r}" for k in want if got.get(k) != want[k]]


def stamp_bundled(weights: str | os.PathLike, command: str, check: bool = False) -> list[str]:
    """Stamp the bundled delis_pointnet.pt (:class:`~.recipe.BundledRecipe`; its numpy export made
    again) and shape_gb.npz (:class:`~.recipe.ShapeRecipe`) in folder ``weights`` with their
    recipes, after checking that each file's meta agrees (:func:`recipe_mismatches`). Returns the
    mismatches; with any, or with ``check``, nothing is written. Their inputs were not recorded
    when they were made, and are recorded as unknown."""
    from .recipe import BundledRecipe, ShapeRecipe

    w = Path(weights)
    pt, shape = w / "delis_pointnet.pt", w / "shape_gb.npz"
    bad = [f"{pt}: {m}" for m in recipe_mismatches(BundledRecipe(), L.read_checkpoint(pt)["meta"])]
    bad += [f"{shape}: {m}" for m in recipe_mismatches(ShapeRecipe(), L.ShapeModel.load(shape).meta)]
    if bad or check:
        return bad
    extra = {"inputs_note": "not recorded when the file was made; stamped afterwards"}
    stamp_checkpoint(pt, provenance(BundledRecipe(), {}, command, extra=extra))
    L.save_export(pt.with_suffix(".npz"), pt)
    stamp_npz(shape, provenance(ShapeRecipe(), {}, command, extra=extra))
    return []


def set_combination(weights: str | os.PathLike, command: str) -> dict:
    """Write :class:`~.recipe.ShapeRecipe`'s combination settings (the PointNet's weight by range
    and the Misc prior) into the bundled shape_gb.npz's meta in folder ``weights``, with a
    provenance that says so; the trees are not touched. For when the rules that choose them, on
    more data, choose otherwise than when the trees were made. Returns the new meta."""
    from .recipe import ShapeRecipe

    r = ShapeRecipe()
    path = Path(weights) / "shape_gb.npz"
    meta = L.ShapeModel.load(path).meta
    before = {"pointnet_weight": meta.get("pointnet_weight"), "misc_logit_bias": meta.get("misc_logit_bias")}
    fields = {"pointnet_weight": {"near": float(r.pointnet_weight[0]), "far": float(r.pointnet_weight[1]),
                                  "near_range": float(r.near_range)},
              "misc_logit_bias": float(r.misc_bias),
              "provenance": provenance(r, {}, command, extra={
                  "inputs_note": "the trees are those made before inputs were recorded; only the combination's "
                                 "settings were set afterwards", "combination_before": before})}
    update_npz_meta(path, fields)
    return meta | fields
