"""``delis train``: train a PointNet classifier checkpoint."""

from __future__ import annotations

import json
import os
import sys

import click

from ._common import default, warn


def _tc(name):
    from ..model.train import TrainConfig

    return default(TrainConfig, name)


def _mc(name):
    from ..model.config import PointNetConfig

    return default(PointNetConfig, name)


@click.command("train")
@click.argument("data", nargs=-1, required=True, metavar="DATA...")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="Checkpoint to write (.pt).")
@click.option("--val", "val", multiple=True, metavar="DATA",
              help="Validation data (repeatable) for early stopping; without it a share of DATA is held out.")
@click.option("--background/--no-background", default=False, show_default=True,
              help="Add segments that match no ground-truth object (walls, poles, trees) as Misc "
                   "(scan inputs with labels only).")
@click.option("--epochs", type=int, default=_tc("epochs"), show_default=True)
@click.option("--patience", type=int, default=_tc("patience"), show_default=True,
              help="Stop after this many epochs without a lower validation loss.")
@click.option("--batch-size", type=int, default=_tc("batch_size"), show_default=True)
@click.option("--lr", type=float, default=_tc("lr"), show_default=True, help="AdamW learning rate (cosine decay).")
@click.option("--label-smoothing", type=float, default=_tc("label_smoothing"), show_default=True)
@click.option("--balance", type=click.Choice(["weights", "sampler", "none"]), default=_tc("balance"),
              show_default=True, help="Class-weighted loss or class-balanced sampler.")
@click.option("--width", type=float, default=_mc("width"), show_default=True,
              help="Channel multiplier (1 = the paper's 64,128,1024).")
@click.option("--tnet-width", type=float, default=None,
              help="Channel multiplier of the two T-nets [default: --width]; the bundled model uses 0.0625.")
@click.option("--input-tnet/--no-input-tnet", default=_mc("input_tnet"), show_default=True)
@click.option("--feature-tnet/--no-feature-tnet", default=_mc("feature_tnet"), show_default=True)
@click.option("--extent/--no-extent", "extent", default=_mc("extent_features"), show_default=True,
              help="Feed the cluster's size in metres (length, width, height, radius) after pooling.")
@click.option("--threads", type=int, default=None, help="Torch CPU threads [default: torch's choice].")
@click.option("--seed", type=int, default=_tc("seed"), show_default=True)
@click.option("--overwrite", is_flag=True, help="Replace MODEL if it exists.")
def command(data, out, val, background, epochs, patience, batch_size, lr, label_smoothing, balance, width,
            tnet_width, input_tnet, feature_tnet, extent, threads, seed, overwrite):
    """Train the PointNet classifier (Car, Pedestrian, Cyclist, Misc).

    DATA is a pre-cut cluster file (.npz with `points` (K, M, 3) metres, `label`,
    `class_names`; or the DELIS thesis's .h5) or anything `delis segment` reads that has ground
    truth: a KITTI object root with label_2/, a SemanticKITTI sequence with labels/, a
    `delis simulate` folder. Objects are the points inside each ground-truth box.

    \b
    Examples:
      delis train kitti/object/training --val val.npz --out my_model.pt
      delis train train.npz sim/ --background --width 0.5 --out my_model.pt
      delis classify val.npz --model my_model.pt --report
    """
    from ..errors import ConfigError, OutputExistsError
    from ..model.checkpoint import save_checkpoint
    from ..model.data import CLASSES, load_data
    from ..model.pointnet import PointNetConfig, count_parameters
    from ..model.train import TrainConfig, train_model

    if os.path.exists(out) and not overwrite:
        raise OutputExistsError("output exists; pass --overwrite to replace it", out)
    if epochs < 1 or batch_size < 2 or width <= 0 or lr <= 0:
        raise ConfigError("--epochs >= 1, --batch-size >= 2, --width > 0 and --lr > 0 are needed")
    tr = load_data(data, background=background, seed=seed)
    va = load_data(val, seed=seed) if val else None
    if not tr.has_labels:
        raise ConfigError("the training data has clusters without labels")
    click.echo(f"delis: training on {len(tr)} objects {tr.class_counts()}"
               + (f", validating on {len(va)} {va.class_counts()}" if va is not None else ""), err=True)
    if min(tr.class_counts().values()) == 0:
        warn("some classes have no training objects: " + ", ".join(c for c, n in tr.class_counts().items() if not n))
    mcfg = PointNetConfig(n_classes=len(CLASSES), width=width, input_tnet=input_tnet, feature_tnet=feature_tnet,
                          extent_features=extent, tnet_width=tnet_width)
    tcfg = TrainConfig(epochs=epochs, patience=patience, batch_size=batch_size, lr=lr,
                       label_smoothing=label_smoothing, balance=balance, threads=threads, seed=seed)
    model, hist = train_model(tr, va, mcfg, tcfg, progress=True)
    meta = {"data": list(data), "val": list(val), "background": background, "n_train": len(tr),
            "train_counts": tr.class_counts(), "best_epoch": hist["best_epoch"], "epochs_run": hist["epochs_run"],
            "val_loss": hist["val_loss"][hist["best_epoch"]], "val_acc": hist["val_acc"][hist["best_epoch"]],
            "train_config": hist["config"], "parameters": count_parameters(model)}
    save_checkpoint(out, model, CLASSES, tcfg.n_points, meta=meta)
    click.echo(f"delis: wrote {out} ({count_parameters(model)} parameters; best epoch {hist['best_epoch'] + 1} of "
               f"{hist['epochs_run']}, validation accuracy {100 * meta['val_acc']:.1f}%)", err=True)
    json.dump({k: meta[k] for k in ("best_epoch", "epochs_run", "val_loss", "val_acc", "parameters")}, sys.stdout)
    sys.stdout.write("\n")
