"""The Python reference's K sweep, the anchor of `slipmap bench train` (run by it, embedded in the
slipmap binary): automatic supervision (em_ref.fit, the paper's joint EM) for K = 1..KMAX with
N_INIT k-means restarts each, K chosen by BIC, on the sample table given; one BLAS thread;
CSV reading included in the time. Prints one JSON line: {"n", "seconds", "k", "bic_by_k"}.
usage: python3 ref_sweep.py REF_DIR TABLE.csv [--kmax 6] [--n-init 5] [--seed 0]"""
import argparse
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ap = argparse.ArgumentParser()
ap.add_argument("ref_dir")
ap.add_argument("table")
ap.add_argument("--kmax", type=int, default=6)
ap.add_argument("--n-init", type=int, default=5)
ap.add_argument("--seed", type=int, default=0)
a = ap.parse_args()
sys.path.insert(0, a.ref_dir)
import numpy as np  # noqa: E402
import em_ref  # noqa: E402

t0 = time.perf_counter()
rows = np.genfromtxt(a.table, delimiter=",", names=True, dtype=None, encoding="utf-8")
fcols = [c for c in rows.dtype.names if c.startswith("f") and c[1:].isdigit()]
X = np.column_stack([rows[c].astype(float) for c in fcols])
y = rows["slope_deg"].astype(float)
z = rows["slip_pct"].astype(float)
n, d = X.shape
G = em_ref.design(y)
bic = {}
for k in range(1, a.kmax + 1):
    model = em_ref.fit(X, y, z, k, "automatic", n_init=a.n_init, seed=a.seed)
    _, ll = em_ref.e_step(model, X, G, z)
    n_params = (k - 1) + k * (d + d * (d + 1) // 2) + k * (G.shape[1] + 1)
    bic[k] = -2.0 * ll + n_params * np.log(n)
seconds = time.perf_counter() - t0
best = min(bic, key=bic.get)
print(json.dumps({"n": n, "seconds": seconds, "k": best, "bic_by_k": bic}))
