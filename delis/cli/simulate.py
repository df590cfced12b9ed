"""``delis simulate``: synthetic KITTI-format scans with exact ground truth."""

from __future__ import annotations

import click


@click.command("simulate")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Output KITTI object folder.")
@click.option("--scenes", default=1, show_default=True, type=click.IntRange(min=1), help="Number of scans.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Random seed; same seed, same bytes.")
@click.option("--start", default=0, show_default=True, type=click.IntRange(min=0),
              help="Index of the first frame (frames are named NNNNNN from it).")
@click.option("--sensor", default="hdl64", show_default=True,
              help="The LiDAR simulated: hdl64 (KITTI's Velodyne HDL-64E), hdl32, vlp16, os1-64, os1-128, or a "
                   ".json/.toml profile file: its beam elevations, columns, mounting height and range "
                   "(docs/sensors.md).")
@click.option("--columns", default=None, type=click.IntRange(min=16),
              help="Azimuth columns per revolution.  [default: 2000 for --sensor hdl64 (KITTI's 0.18 deg), "
                   "else the sensor's]")
@click.option("--overwrite", is_flag=True, help="Replace frames that already exist.")
def command(out, scenes, seed, start, sensor, columns, overwrite):
    """Simulate street scenes seen by a spinning LiDAR (default: a Velodyne HDL-64E mounted as in KITTI).

    Writes OUT/velodyne/*.bin, OUT/label_2/*.txt, OUT/calib/*.txt and OUT/labels/*.label
    (SemanticKITTI per-point classes and instances), so every delis command reads OUT like
    real KITTI data. Prints one JSON line per frame (points, labelled objects, seconds).

    \b
    Examples:
      delis simulate --out sim/ --scenes 10 --seed 1
      delis simulate --out sim16/ --scenes 10 --sensor vlp16
      delis run sim/ --out preds/ && delis eval --gt sim/ --pred preds/
    """
    import json
    from ..simulate.config import sensor_config
    from ..simulate.writer import simulate

    import time

    t0 = time.perf_counter()
    from ..errors import ConfigError

    try:
        sensor = sensor_config(sensor, **({} if columns is None else {"n_columns": columns}))
    except ConfigError as e:
        raise ConfigError(f"--sensor: {e}") from None
    summaries = simulate(out, scenes, seed, sensor=sensor, overwrite=overwrite, progress=True, start=start)
    for s in summaries:
        click.echo(json.dumps(s))
    types: dict[str, int] = {}
    for s in summaries:
        for t, n in s["objects"].items():
            types[t] = types.get(t, 0) + n
    per = ", ".join(f"{t} {n}" for t, n in sorted(types.items()))
    secs = time.perf_counter() - t0
    click.echo(f"delis: {len(summaries)} scans simulated in {out}; {sum(types.values())} labelled objects"
               + (f" ({per})" if per else "") + f"; {secs:.1f} s, {len(summaries) / secs:.2f} scans/s", err=True)
