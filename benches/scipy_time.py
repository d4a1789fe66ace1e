"""Times the independent scipy reference (Radau, analytic Jacobian, events by
restarting) on a scenario at a given tolerance, for the benchmark table.

    python benches/scipy_time.py --scenario startup --rtol 1e-6 [--repeat 3]

Prints the best CPU time in seconds. --sampling none (default) integrates
only, sampling nothing between input changes: the solver's own work.
dense also computes every output at each 1 ms point from the dense output;
exact stops the integrator at each 1 ms point, as the reference does when it
makes the traces.
"""

import argparse
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "reference"))
import reference  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="startup")
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sampling", choices=("none", "dense", "exact"), default="none")
    a = ap.parse_args()
    doc = json.loads((ROOT / "tests" / "scenarios.json").read_text())
    scn = next(s for s in doc["scenarios"] if s["name"] == a.scenario)
    best = float("inf")
    for _ in range(a.repeat):
        t0 = time.process_time()
        reference.simulate(scn, doc["dt"], rtol=a.rtol, sampling=a.sampling)
        best = min(best, time.process_time() - t0)
    print(f"{best:.6f}")


if __name__ == "__main__":
    main()
