"""Train the bundled classifier delis/model/weights/delis_pointnet.pt.

Data (all named in the checkpoint's meta and printed at the end):
  * the DELIS thesis training set   ../shared/delis_clusters/train.npz (2,048 real KITTI clusters);
  * real KITTI ground-truth objects ../shared/kitti/object/training (the 6 labelled frames),
    plus their background segments (segments that match no GT box) as Misc;
  * simulated scenes: `delis simulate` frames (SIM_SCENES scenes, seed SIM_SEED), generated into
    --sim-dir when it is missing, their GT objects and background segments.
Model selection: early stopping on the thesis validation set ../shared/delis_clusters/val.npz
(so the accuracy on that set is optimistic: it chose the epoch).

The defaults made the bundled model (150 background segments per frame, width 0.125, T-nets at
width 0.0625, 80 epochs, patience 15, seed 1, 1 thread): best epoch 59 of 74, 360 s of
training on the 2 shared cores, 97.1% on the thesis val set (Car/Pedestrian/Cyclist 100%, Misc
88.3%). With 30 background segments per frame and otherwise the same: 96.9%.

    python scripts/train_bundled.py                 # writes delis/model/weights/delis_pointnet.pt
    python scripts/train_bundled.py --out /tmp/m.pt --no-kitti --epochs 10

The collected clusters are cached in --cache (an npz per source) so reruns and
scripts/ablation.py skip the segmentation.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
THESIS = SHARED / "delis_clusters"
KITTI = SHARED / "kitti" / "object" / "training"
SIM_SCENES, SIM_SEED = 40, 100


def log(msg: str) -> None:
    print(f"[train_bundled] {msg}", file=sys.stderr, flush=True)


def ensure_sim(sim_dir: Path, scenes: int = SIM_SCENES, seed: int = SIM_SEED) -> Path:
    """The simulated KITTI folder, generated (deterministically) if it is not there."""
    velo = sim_dir / "velodyne"
    if velo.is_dir() and len(list(velo.glob("*.bin"))) >= scenes:
        return sim_dir
    from delis.simulate.writer import simulate

    log(f"simulating {scenes} scenes (seed {seed}) into {sim_dir}")
    simulate(str(sim_dir), scenes, seed, overwrite=True, progress=True)
    return sim_dir


def source_sets(cache: Path, sim_dir: Path | None, kitti: bool = True, background: bool = True,
                max_background: int = 30) -> dict:
    """name -> ClusterSet for every training source, cached as npz in ``cache``.
    ``max_background``: background segments kept per frame (as Misc)."""
    from delis.model.data import ClusterSet, load_cluster_file, load_data

    cache.mkdir(parents=True, exist_ok=True)
    out = {"thesis_train": load_cluster_file(THESIS / "train.npz")}
    specs = []
    if kitti and KITTI.exists():
        specs.append(("kitti", KITTI))
    if sim_dir is not None:
        specs.append(("sim", sim_dir))
    for name, root in specs:
        tag = ("_bg" + (str(max_background) if max_background != 30 else "")) if background else ""
        f = cache / f"{name}{tag}.npz"
        if f.exists():
            out[name] = ClusterSet.load(f)
        else:
            t = time.time()
            out[name] = load_data([str(root)], background=background, max_background=max_background, seed=0)
            out[name].save(f)
            log(f"{name}: {len(out[name])} objects from {root} in {time.time() - t:.0f} s")
    return out


def repeat_misc(clusters, times: int):
    """``clusters`` with every Misc object listed ``times`` times (1: unchanged).

    Used on the thesis training set: its Misc objects are real vans, trucks and other large
    objects, the ones that border on Car by size, while most Misc training objects are
    background segments (walls, poles, vegetation). Repeating the thesis Misc objects shifts the
    Misc class's share of the (class-weighted) loss towards the large vehicles; every repeat
    gets its own point draw and augmentation each epoch. The class weights are computed after
    the repeat, so the Misc class as a whole keeps the same total weight."""
    import numpy as np

    if times <= 1:
        return clusters
    from delis.model.data import CLASSES

    misc = np.flatnonzero(clusters.labels == CLASSES.index("Misc"))
    idx = np.concatenate([np.arange(len(clusters))] + [misc] * (times - 1))
    return clusters.subset(idx)


def describe(sets: dict) -> dict:
    from delis.model.data import CLASSES

    d = {}
    for name, s in sets.items():
        kinds = {k: int((s.kinds == k).sum()) for k in sorted(set(s.kinds))}
        d[name] = {"objects": len(s), "classes": s.class_counts(), "kinds": kinds,
                   "frames": sorted({g.rsplit(":", 1)[-1] for g in s.groups}) if name != "thesis_train" else None}
    d["classes"] = list(CLASSES)
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(REPO / "delis" / "model" / "weights" / "delis_pointnet.pt"))
    ap.add_argument("--sim-dir", default="/tmp/delis_bundled_sim", help="simulated KITTI folder (made if missing)")
    ap.add_argument("--cache", default="/tmp/delis_bundled_cache", help="cache of collected clusters")
    ap.add_argument("--no-sim", action="store_true")
    ap.add_argument("--no-kitti", action="store_true")
    ap.add_argument("--width", type=float, default=0.125)
    ap.add_argument("--tnet-width", type=float, default=0.0625,
                    help="channel multiplier of the two T-nets (kept narrow for CPU speed)")
    ap.add_argument("--epochs", type=int, default=80)
    ap.add_argument("--patience", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-background", type=int, default=150, help="background segments per frame (Misc)")
    ap.add_argument("--misc-bias", type=float, default=1.0,
                    help="Misc logit offset stored in the checkpoint (Classifier applies it); 1.0 was chosen "
                         "with scripts/ablation.py --only kitti (leave-frames-out) and the thesis val set")
    ap.add_argument("--thesis-misc-repeat", type=int, default=1,
                    help="list the thesis training set's Misc objects this many times (1: the bundled model). "
                         "3 was tried: thesis val 97.7%% (Misc 92.2%%, Pedestrian 98.4%%) with the Misc "
                         "prior 1.0, against 98.2%% (Misc 93.0%%) for 1, so it is off")
    args = ap.parse_args(argv)

    import numpy as np

    from delis.model.checkpoint import save_checkpoint
    from delis.model.classify import classification_figures
    from delis.model.data import CLASSES, ClusterSet, load_cluster_file, make_inputs
    from delis.model.pointnet import PointNetConfig, count_parameters
    from delis.model.train import TrainConfig, train_model

    if not (THESIS / "train.npz").exists():
        log(f"missing {THESIS}/train.npz")
        return 2
    t0 = time.time()
    sim = None if args.no_sim else ensure_sim(Path(args.sim_dir))
    sets = source_sets(Path(args.cache), sim, kitti=not args.no_kitti, max_background=args.max_background)
    sets["thesis_train"] = repeat_misc(sets["thesis_train"], args.thesis_misc_repeat)
    train = ClusterSet.concat(list(sets.values()))
    val = load_cluster_file(THESIS / "val.npz")
    log(f"training on {len(train)} objects {train.class_counts()}; validating on {len(val)}")
    mcfg = PointNetConfig(n_classes=len(CLASSES), width=args.width, tnet_width=args.tnet_width)
    tcfg = TrainConfig(epochs=args.epochs, patience=args.patience, threads=args.threads, seed=args.seed)
    t1 = time.time()
    model, hist = train_model(train, val, mcfg, tcfg, progress=True, log=log)
    train_s = time.time() - t1

    import torch

    x, e = make_inputs(val.points, 128, np.random.default_rng(0))
    with torch.no_grad():
        pred = model(torch.from_numpy(x), torch.from_numpy(e))[0].argmax(1).numpy()
    fig = classification_figures(val.labels, pred)
    data = describe(sets)
    if sim is not None:
        data["sim"].update({"dir": str(sim), "scenes": SIM_SCENES, "seed": SIM_SEED,
                            "made_by": f"delis simulate --scenes {SIM_SCENES} --seed {SIM_SEED}"})
    data["thesis_train"]["path"] = "shared/delis_clusters/train.npz"
    if "kitti" in data:
        data["kitti"]["path"] = "shared/kitti/object/training"
    meta = {"script": "scripts/train_bundled.py", "data": data, "val": "shared/delis_clusters/val.npz",
            "val_figures": fig, "best_epoch": hist["best_epoch"], "epochs_run": hist["epochs_run"],
            "train_seconds": round(train_s, 1), "torch_threads": args.threads,
            "max_background": args.max_background, "thesis_misc_repeat": args.thesis_misc_repeat,
            "misc_logit_bias": args.misc_bias,
            "val_figures_note": "val_figures are without misc_logit_bias",
            "parameters": count_parameters(model), "train_config": hist["config"]}
    save_checkpoint(args.out, model, CLASSES, 128, meta=meta)
    summary = {"out": args.out, "size_bytes": os.path.getsize(args.out), "parameters": count_parameters(model),
               "val_accuracy": fig["accuracy"], "val_per_class": fig["per_class"], "confusion": fig["confusion"],
               "best_epoch": hist["best_epoch"] + 1, "epochs_run": hist["epochs_run"],
               "train_seconds": round(train_s, 1), "total_seconds": round(time.time() - t0, 1), "data": data}
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
