"""Record branches with the code as it stands, for tests/test_branch_reference.py (issue #11).

    python bench/make_branch_reference.py            # writes tests/data/branch_reference.json

Run once on the code *before* a refactoring (it was run on c9f0571, before the #11 redesign); the
test re-computes the same branches and compares every number.  Cases: the rig (rig-cfg1-lee) at
H = 5 with Hill, with Koopman and with time-domain multipliers on a short branch, and the second
TR9 branch (from the 296.2 m/s onset) at H = 5 with Hill, to 350 m/s.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "branch_reference.json"

CASES = {
    "rig-hill": dict(model="rig-cfg1-lee", harmonics=5, stability="hill", options=dict(v_max=22.0)),
    "rig-koopman": dict(model="rig-cfg1-lee", harmonics=5, stability="koopman", options=dict(v_max=22.0)),
    "rig-time": dict(model="rig-cfg1-lee", harmonics=4, stability="time", options=dict(v_max=22.0, max_points=12)),
    "tr9-hill": dict(model="tr9", harmonics=5, stability="hill", options=dict(v_min=150.0, v_max=350.0, hopf_index=1)),
}


def branch_numbers(case: dict) -> dict:
    """The numbers of one branch: V (m/s), omega (rad/s), the amplitude measure of every DoF,
    mu_max, stability and point kinds."""
    from flutterlab import get_model
    from flutterlab.continuation import continue_lco

    from flutterlab.linear import linear_analysis

    system = get_model(case["model"])
    opts = dict(case["options"])
    k = opts.pop("hopf_index", None)
    if k is not None:  # start from the k-th flutter onset in the range
        la = linear_analysis(system, opts["v_min"], opts["v_max"])
        opts["hopf"] = [c for c in la.flutter if c.direction > 0][k]
    b = continue_lco(system, case["harmonics"], case["stability"], **opts)
    pts = b.points
    return {
        "status": b.status,
        "V": [float(p.V) for p in pts],
        "omega": [float(p.omega) for p in pts],
        "amp": [np.asarray(p.measures["amp"], dtype=float).tolist() for p in pts],
        "mu_max": [None if p.mu_max is None or not np.isfinite(p.mu_max) else float(p.mu_max) for p in pts],
        "stable": [None if p.stable is None else bool(p.stable) for p in pts],
        "kind": [p.kind for p in pts],
    }


def main() -> int:
    import subprocess

    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    data = {"commit": rev, "cases": CASES, "branches": {name: branch_numbers(c) for name, c in CASES.items()}}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1))
    counts = ', '.join(f"{k}: {len(v['V'])} points" for k, v in data['branches'].items())
    print(f"wrote {OUT} ({counts})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
