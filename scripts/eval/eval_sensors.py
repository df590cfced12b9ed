"""Other sensors, measured: segmentation recall and found-and-named per sensor profile, on simulated streets.

    python scripts/eval/eval_sensors.py [--scenes N] [--seed S] [--work DIR] [--no-results]

For every profile of delis.sensors (hdl64, hdl32, vlp16, os1-64, os1-128), N street scenes are
simulated from seed S (default 8 scenes, seed 0; the same streets for every profile) into DIR
(default /tmp/delis_sensors; reused when there), and delis runs on them with the profile's
defaults (``--sensor P``) and with the HDL-64E's (``--sensor hdl64``). The reach rule of
delis/sensors.py was chosen on other scenes (seed 900, 20 per profile), not on these. Writes
docs/results/sensors.md (and .json) unless --no-results.
"""

from __future__ import annotations

import argparse
import sys
import time

import delis
from delis.experiments import sensors as E
from delis.experiments.report import recording
from delis.sensors import PROFILES, ring_factor, segment_defaults


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", default="/tmp/delis_sensors")
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--no-results", action="store_true")
    a = ap.parse_args(argv)
    data = (f"{a.scenes} simulated street scenes per profile (`delis simulate --sensor P --scenes {a.scenes} "
            f"--seed {a.seed}`), the same streets for every profile")
    with recording("sensors", "Other sensors: segmentation recall and found-and-named on simulated streets",
                   "scripts/eval/eval_sensors.py", data, argv, folder=False if a.no_results else None) as rec:
        t0 = time.perf_counter()
        results = {}
        for p in a.profiles.split(","):
            folder = E.simulated(a.work, p, a.scenes, a.seed)
            dets = {"own": delis.Detector(sensor=p), "hdl64": delis.Detector(sensor="hdl64")}
            own = E.measure(folder, {"own": dets["own"]})["own"]
            hdl = own if p == "hdl64" else E.measure(folder, {"hdl64": dets["hdl64"]}, name=False)["hdl64"]
            results[p] = {"own": own, "hdl64": hdl}
            print(f"[{p}] {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        print(f"Objects of at least {E.MIN_POINTS} points within {E.MAX_RANGE:.0f} m. Recall: the object's best "
              "cluster reaches point IoU 0.5 (as `delis eval`). Found and named: matched one to one at point "
              "IoU 0.5 and named its class, by the bundled model (trained on real HDL-64E scans), with the "
              "profile's defaults.\n")
        print(E.table(results) + "\n")
        short = E.target_met(results)
        print("Target (the issue): recall >= 90% for Car, Pedestrian and Cyclist on every profile with its "
              "defaults. " + ("Met." if not any(short.values()) else "Not met: " + "; ".join(
                  f"{p} {', '.join(c)}" for p, c in short.items() if c) + "."))
        print("\nThe profiles' reach (delis/sensors.py; f = ring spacing / the HDL-64E's 0.42 deg):\n")
        print("| sensor | beams | ring spacing, deg | columns | f | xy_reach | z_reach | reach_range | "
              "max_reach_scale |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for p in results:
            s, d = PROFILES[p], segment_defaults(PROFILES[p])
            print(f"| {p} | {s.n_beams} | {s.ring_spacing_deg:.3f} | {s.n_columns} | {ring_factor(s):.2f} | "
                  f"{d['adaptive_radius']:.3f} | {d['adaptive_z_radius']:.2f} | {d['adaptive_reach_range']:.2f} | "
                  f"{d['adaptive_max_scale']:.2f} |")
        print(f"\n{time.perf_counter() - t0:.0f} s in all.")
        rec.summary = results


if __name__ == "__main__":
    main(sys.argv[1:])
