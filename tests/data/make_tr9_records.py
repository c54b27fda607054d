"""Make ``tr9_pseudo1_records.json``: the iterations the browser test opens in the app.

A PIDB identification of Kb2, Kb3 on TR9 pseudo data 1 (beta_1C, seed 1) with the app's demo budget,
run by the app's own viewer (``IdentifyViewer``, inline, H = 5, seed 1; about two minutes on one
core), saved in the ``records.json`` format of ``IdentificationResult.save(full=True)``.  To keep the
file small, each posterior is stored as 400 equally weighted draws from it (seeded) without the
sampler's diagnostics; everything else is as the identification produced it.

    OPENBLAS_NUM_THREADS=1 python tests/data/make_tr9_records.py
"""

import json
import time
from pathlib import Path

import numpy as np

from flutterlab.inference import Posterior
from flutterlab.ui.identify import IdentifyViewer, records_json

OUT = Path(__file__).with_name("tr9_pseudo1_records.json")


def main():
    t0 = time.perf_counter()
    iv = IdentifyViewer(threaded=False, use_store=False)
    iv.model = "tr9"  # TR9 pseudo data 1 (beta_1C), data seed 1, prior Kb2 [-40, -15], Kb3 [300, 800]
    assert iv.observations is not None, iv.error
    iv.param.update(method="pidb", budget="demo", harmonics=5, seed=1)
    iv.run()
    assert iv.error == "" and iv.result.status == "completed", (iv.error, iv.status)
    recs = iv.result.records
    for r in recs:
        draws = r.posterior.resample(400, np.random.default_rng([1, int(r.index)]))
        r.posterior = Posterior(samples=draws, weights=None, log_evidence=r.posterior.log_evidence,
                                log_evidence_error=r.posterior.log_evidence_error,
                                n_evaluations=r.posterior.n_evaluations,
                                acceptance_rates=list(r.posterior.acceptance_rates), method=r.posterior.method,
                                names=tuple(r.posterior.names))
    text = records_json(recs, iv.observations)
    json.loads(text)
    OUT.write_text(text)
    print(f"{len(recs)} iterations, {OUT.stat().st_size / 1024:.0f} kB, {time.perf_counter() - t0:.0f} s: {iv.status}")


if __name__ == "__main__":
    main()
