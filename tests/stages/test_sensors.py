"""delis/sensors.py: the sensor profiles, the defaults they set, ``--sensor`` on the command line
and in the Detector, and the simulator's beams."""

import dataclasses
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import SAMPLE

import delis
from delis.config import SENSOR_OPTIONS, OptionError, PipelineConfig, pipeline_config
from delis.context import ContextConfig
from delis.errors import ConfigError
from delis.segment import SegmentConfig
from delis.ground import GroundConfig
from delis.sensors import PROFILES, context_defaults, ground_defaults, load_profile, ring_factor, segment_defaults


def test_the_built_in_profiles_hold_the_published_beam_layouts():
    assert set(PROFILES) == {"hdl64", "hdl32", "vlp16", "os1-64", "os1-128"}
    v = load_profile("vlp16")
    assert v.n_beams == 16 and (v.elevations_deg[0], v.elevations_deg[-1]) == (15.0, -15.0)
    assert np.allclose(np.diff(v.elevations_deg), -2.0) and v.ring_spacing_deg == pytest.approx(2.0)
    h32 = load_profile("hdl32")
    assert h32.n_beams == 32 and (h32.elevations_deg[0], h32.elevations_deg[-1]) == (10.67, -30.67)
    for name, beams, cols in (("os1-64", 64, 1024), ("os1-128", 128, 2048)):
        p = load_profile(name)
        assert (p.n_beams, p.n_columns) == (beams, cols)
        assert max(p.elevations_deg) - min(p.elevations_deg) == pytest.approx(45.0)
    from delis.simulate.config import hdl64_elevations_deg

    assert np.array_equal(PROFILES["hdl64"].elevations_deg, hdl64_elevations_deg())
    assert all(p.mount_height == 1.73 for p in PROFILES.values())
    # a VLP-16's rings are some 5 times the HDL-64E's apart
    assert ring_factor(v) == pytest.approx(4.77, abs=0.01) and ring_factor(PROFILES["hdl64"]) == 1.0


def test_hdl64_gives_exactly_todays_defaults():
    seg, ctx = SegmentConfig(), ContextConfig()
    assert segment_defaults(PROFILES["hdl64"]) == {f: getattr(seg, f) for f in segment_defaults(PROFILES["hdl64"])}
    assert context_defaults(PROFILES["hdl64"]) == {f: getattr(ctx, f) for f in context_defaults(PROFILES["hdl64"])}
    g = GroundConfig()
    assert ground_defaults(PROFILES["hdl64"]) == {f: getattr(g, f) for f in ground_defaults(PROFILES["hdl64"])}
    assert pipeline_config({"sensor": "hdl64"}) == PipelineConfig() == pipeline_config({})


def test_the_reach_follows_the_ring_spacing():
    h = SegmentConfig()
    rz64 = h.adaptive_z_radius * np.clip(20 / h.adaptive_reach_range, 1, h.adaptive_max_scale)
    for name in ("hdl32", "vlp16", "os1-64", "os1-128"):
        p, f = PROFILES[name], ring_factor(PROFILES[name])
        d = segment_defaults(p)
        c = pipeline_config({"sensor": name})
        assert c.sensor == name
        if f < 1:   # denser rings than the HDL-64E's: its reach and its ground
            assert d == {k: getattr(h, k) for k in d}
            assert (c.ground.n_rings, c.ground.distance) == (24, 0.15)
        else:
            # the vertical reach at 20 m spans the same number of ring gaps as the HDL-64E's
            rz = d["adaptive_z_radius"] * np.clip(20 / d["adaptive_reach_range"], 1, d["adaptive_max_scale"])
            assert rz / (20 * np.radians(p.ring_spacing_deg)) == pytest.approx(
                rz64 / (20 * np.radians(PROFILES["hdl64"].ring_spacing_deg)))
            assert rz == pytest.approx(rz64 * f) and c.segment.adaptive_reach_range == pytest.approx(10 / f)
            # beyond 10 m the horizontal reach is the HDL-64E's
            assert d["adaptive_radius"] * 20 / d["adaptive_reach_range"] == pytest.approx(0.3 * 20 / 10)
            # the ground grid: fewer, wider range rings and a thinner band, never under 0.08 m
            assert c.ground.n_rings == max(4, round(24 / f)) and c.ground.distance == max(0.08, 0.15 / f)
        # the range image: a row per ring, and every beam inside its rows
        assert c.context.row_deg == pytest.approx(0.4 * f)
        top = c.context.min_elev_deg + c.context.n_rows * c.context.row_deg
        assert c.context.min_elev_deg < min(p.elevations_deg) and top > max(p.elevations_deg)


def test_an_option_given_wins_over_the_profiles_default():
    c = pipeline_config({"sensor": "vlp16", "z_reach": 0.5, "xy_reach": None})
    assert c.segment.adaptive_z_radius == 0.5
    assert c.segment.adaptive_radius == segment_defaults(PROFILES["vlp16"])["adaptive_radius"]
    # the hdl64 value given explicitly is kept, too
    c = pipeline_config({"sensor": "vlp16", "reach_range": 10.0})
    assert c.segment.adaptive_reach_range == 10.0
    assert pipeline_config({"sensor": "vlp16", "ground_distance": 0.2}).ground.distance == 0.2
    assert pipeline_config({"sensor": "vlp16", "ground_distance": None}).ground.distance == 0.08
    d = delis.Detector(sensor="vlp16", max_reach_scale=2.0)
    assert d.config.segment.adaptive_max_scale == 2.0
    assert d.options["sensor"] == "vlp16" and d.options["xy_reach"] == pytest.approx(0.3 / ring_factor(PROFILES["vlp16"]))
    assert set(SENSOR_OPTIONS) <= set(d.options)


def test_a_profile_file_in_json_or_toml(tmp_path):
    j = tmp_path / "mine.json"
    j.write_text(json.dumps({"elevations_deg": [2.0, 0.0, -2.0, -4.0], "columns": 900, "max_range": 80,
                             "mount_height": 2.1}))
    p = load_profile(j)
    assert (p.name, p.n_beams, p.n_columns, p.max_range, p.mount_height) == ("mine", 4, 900, 80.0, 2.1)
    assert p.ring_spacing_deg == pytest.approx(2.0)
    t = tmp_path / "uniform.toml"
    t.write_text('name = "lidar"\nmin_elevation_deg = -15\nmax_elevation_deg = 15\nbeams = 16\n'
                 'columns = 1800\nmax_range = 100\n')
    q = load_profile(str(t))
    assert q.elevations_deg == PROFILES["vlp16"].elevations_deg and q.mount_height == 1.73 and q.name == "lidar"
    assert pipeline_config({"sensor": str(t)}).segment == pipeline_config({"sensor": "vlp16"}).segment
    assert delis.Detector(sensor=t).config.sensor == str(t)
    from delis.simulate.config import sensor_config

    s = sensor_config(j)
    assert (s.n_columns, s.mount_height, s.max_range) == (900, 2.1, 80.0)
    assert np.allclose(np.degrees(s.elevations()), [2, 0, -2, -4])


@pytest.mark.parametrize("text, words", [
    ('{"columns": 10, "max_range": 50, "beams": 16, "min_elevation_deg": -15, "max_elevation_deg": 15}',
     ["'columns' must be at least 16"]),
    ('{"columns": 1800, "beams": 16, "min_elevation_deg": -15, "max_elevation_deg": 15}', ["no 'max_range'"]),
    ('{"columns": 1800, "max_range": 100}', ["needs 'elevations_deg'", "'beams'"]),
    ('{"columns": 1800, "max_range": 100, "elevations_deg": [1]}', ["'elevations_deg' must be a list of two"]),
    ('{"columns": 1800, "max_range": -1, "elevations_deg": [1, 0]}', ["'max_range' must be a positive number"]),
    ('{"columns": 1800, "max_range": 100, "elevations_deg": [1, 0], "rpm": 600}', ["unknown key(s) rpm"]),
    ('{"columns": 1800, ', ["not valid JSON"]),
    ('[1, 2]', ["must be a table of keys"]),
])
def test_a_bad_profile_file_is_named_with_what_is_wrong(tmp_path, text, words):
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_profile(f)
    msg = str(e.value)
    assert msg.startswith(str(f) + ": ") and all(w in msg for w in words), msg
    with pytest.raises(OptionError, match="^sensor: " + str(f)):
        delis.Detector(sensor=str(f))


def test_an_unknown_profile_names_the_known_ones(tmp_path):
    with pytest.raises(OptionError) as e:
        pipeline_config({"sensor": "vlp32"})
    assert "unknown sensor 'vlp32'" in str(e.value) and "hdl32, vlp16, os1-64, os1-128" in str(e.value)
    with pytest.raises(OptionError, match="cannot read the sensor profile"):
        pipeline_config({"sensor": str(tmp_path / "missing.toml")})
    with pytest.raises(OptionError, match="sensor must be a string"):
        pipeline_config({"sensor": 16})


@pytest.mark.slow
def test_the_command_line_takes_sensor(tmp_path):
    r = subprocess.run([sys.executable, "-m", "delis", "segment", str(SAMPLE / "velodyne" / "000000.bin"),
                        "--sensor", "vlp16", "--out", str(tmp_path / "a"), "--no-jsonl"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "delis", "segment", str(SAMPLE), "--sensor", "vlp99",
                        "--out", str(tmp_path / "b")], capture_output=True, text=True)
    assert r.returncode == 2 and "--sensor: unknown sensor 'vlp99'" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "delis", "simulate", "--out", str(tmp_path / "sim"), "--scenes", "1",
                        "--sensor", "vlp16"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pts = np.fromfile(tmp_path / "sim" / "velodyne" / "000000.bin", np.float32).reshape(-1, 4)
    elev = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    assert elev.max() < 15.5 and elev.min() > -15.5 and len(pts) < 30000   # 16 x 1800 rays at most


def _found(scan, det) -> tuple[int, int]:
    """(found, counted) Car, Pedestrian and Cyclist within 40 m of a labelled scan."""
    from delis.evaluate.segmentation import match_objects, object_point_sets

    labels = det.segment(scan).labels
    recs = [r for r in match_objects(labels, object_point_sets(scan))
            if r["status"] != "sparse" and r["range"] < 40 and r["type"] in ("Car", "Pedestrian", "Cyclist")]
    return sum(r["status"] == "found" for r in recs), len(recs)


@pytest.mark.slow
def test_vlp16_scenes_segment_better_with_the_vlp16_defaults(tmp_path):
    from delis.io.readers import open_input
    from delis.simulate.config import sensor_config
    from delis.simulate.writer import simulate

    simulate(tmp_path, 6, 6, sensor=sensor_config("vlp16"))
    own = hdl = counted = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vlp, default = delis.Detector(sensor="vlp16"), delis.Detector()
        for scan in open_input(str(tmp_path)):
            (a, n), (b, _) = _found(scan, vlp), _found(scan, default)
            own, hdl, counted = own + a, hdl + b, counted + n
    assert counted >= 12 and own > hdl, (own, hdl, counted)


def test_the_simulators_hdl64_is_its_default_sensor():
    from delis.simulate.config import SensorConfig, sensor_config

    assert sensor_config("hdl64") == SensorConfig()
    v = sensor_config("vlp16", range_noise=0.0)
    assert v.n_columns == 1800 and v.max_range == 100.0 and v.range_noise == 0.0
    assert dataclasses.replace(v, range_noise=0.02) == sensor_config("vlp16")
